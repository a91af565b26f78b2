#!/usr/bin/env python3
"""Where the dual's E[Q_safe] comes from: states before a world's first failure, unsafe states, and states after.

    python tools/failure_states.py CHECKPOINT [--worlds 128] [--episodes 3] [--seed 0] [--concentration-scale K]

An AMBIDEX episode goes on after an unsafe state, so the rollouts the dual step of Algorithm 1 (line 14) averages
Q_safe over hold states after a failure too. This tool runs the checkpoint's training composition (T_train steps,
skills from the prior switched every n_train steps, sampled actions as in training) for ``--episodes`` episodes of
``--worlds`` worlds and prints the episode failure rate, the critic's mean Q_safe(s, a) over all states (what the
dual sees), over the states before each world's first failure, over unsafe states and over states after a failure,
and the share of the sum that the last ones carry. ``--concentration-scale K`` multiplies a Beta policy's two
concentrations by K (the same mean, a std about 1/sqrt(K) times the trained one): how much of the failure is the
policy's noise. Measured with it: ``docs/sasd.md``, "The critic lags".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def scale_concentrations(distribution, scale: float, parser: argparse.ArgumentParser) -> None:
    """Multiply a Beta policy's two concentrations by ``scale`` (its mean unchanged), on top of any noise schedule:
    :class:`~safe_skills.models.distributions.BetaPolicyDistribution` applies ``concentration_scale`` in ``update``."""
    from safe_skills.models.distributions import BetaPolicyDistribution

    if not isinstance(distribution, BetaPolicyDistribution):
        parser.error(f"--concentration-scale needs a Beta policy; this one's is {type(distribution).__name__}")
    distribution.concentration_scale *= scale


def main() -> None:
    """Parse the arguments, roll out, print the shares."""
    from safe_skills.commands.eval import build_eval_env
    from safe_skills.evaluation.calibration import load_safety_critic
    from safe_skills.runners.checkpoints import CheckpointError
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.skills.skill_sampler import SkillSampler

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--worlds", type=int, default=128)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--concentration-scale", type=float, default=1.0,
                        help="multiply a Beta policy's alpha and beta by this (> 0; 4 halves its std)")
    args = parser.parse_args()
    if args.worlds < 1 or args.episodes < 1:
        parser.error("--worlds and --episodes must be >= 1")
    if not args.concentration_scale > 0.0:  # also refuses nan
        parser.error(f"--concentration-scale must be > 0, got {args.concentration_scale}")
    torch.set_num_threads(1)
    try:
        ckpt = read_skill_checkpoint(args.checkpoint)
    except CheckpointError as error:
        raise SystemExit(f"failure_states: {error}") from None
    critic = load_safety_critic(ckpt, args.device)
    if critic is None:
        raise SystemExit(f"failure_states: {args.checkpoint} has no safety critic (slimmed); use the run's own checkpoint")
    t_train, n_train = ckpt.episode_length, ckpt.steps_per_skill
    env = build_eval_env(ckpt, OmegaConf.create({"env": {"num_envs": args.worlds}, "seed": args.seed}), args.device,
                         t_train * args.episodes)
    skills = FrozenSkills(ckpt, args.device)
    if args.concentration_scale != 1.0:
        scale_concentrations(skills.actor.distribution, args.concentration_scale, parser)
    dev = torch.device(env.device)
    torch.manual_seed(args.seed)
    q_rows, unsafe_rows, after_rows, failed_episodes = [], [], [], []
    for episode in range(args.episodes):
        sampler = SkillSampler(env.num_envs, skills.skill_dim, n_train, t_train, dev, seed=args.seed + episode)
        obs = env.reset()
        failed = torch.zeros(env.num_envs, dtype=torch.bool, device=dev)
        unsafe_now = torch.zeros_like(failed)
        for _ in range(t_train):
            state = obs["policy"]
            actions = skills.act(state, sampler.skills, stochastic=True)
            with torch.no_grad():
                q_rows.append(critic(state, actions))
            unsafe_rows.append(unsafe_now.clone())
            after_rows.append(failed.clone())
            obs, _, dones, extras = env.step(actions)
            unsafe_now = extras["unsafe"] > 0
            failed |= unsafe_now
            sampler.step(dones)
        failed_episodes.append(failed.float().mean().item())
    q, unsafe, after = torch.stack(q_rows), torch.stack(unsafe_rows), torch.stack(after_rows)

    def mean_over(mask: torch.Tensor) -> str:
        return f"{q[mask].mean().item():.4f}" if mask.any() else "-"

    noise = "" if args.concentration_scale == 1.0 else f", concentrations x {args.concentration_scale:g}"
    print(f"{ckpt.label}: {args.episodes} episodes x {env.num_envs} worlds, T_train = {t_train}, n_train = {n_train}, "
          f"sampled actions{noise}")
    print(f"episodes failing: {sum(failed_episodes) / len(failed_episodes):.3f} "
          f"({', '.join(f'{f:.3f}' for f in failed_episodes)})")
    print(f"E[Q_safe] over all states {q.mean().item():.4f} | before the first failure {mean_over(~after)} | "
          f"unsafe states {mean_over(unsafe)} | after a failure {mean_over(after)}")
    print(f"share of the states: unsafe {unsafe.float().mean().item():.4f}, after a failure {after.float().mean().item():.4f}; "
          f"share of the sum of Q_safe after a failure {((q * after).sum() / q.sum().clamp(min=1e-12)).item():.3f}")


if __name__ == "__main__":
    main()
