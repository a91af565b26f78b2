#!/usr/bin/env python3
"""How much does the safety critic depend on the action? A probe of Q_safe(s, a) across control rates.

For each policy rate (``--decimations``: physics steps per policy step at ``sim.physics_hz`` = 200 Hz) it
rolls out the *untrained* SASD policy of `safe-skills train` (its initial noise) for ``--seconds`` of
simulated time per world while training only the safety critic (Eq. 4 / TD(lambda), as SASD does), then,
on the states of the last rollout, evaluates Q_safe(s, a) for ``--actions`` uniform random actions per
state. It prints the mean over states of std_a Q(s, a) and of max_a - min_a Q(s, a) (the action's
influence), std_s of the per-state mean (the state's influence), the mean Q and the untrained policy's
safety rate. Episodes are 3 s and skills 1 s at every rate.

    python tools/probe_critic_actions.py --decimations 2 4 8 --worlds 32 --seconds 20
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def probe(decimation: int, worlds: int, seconds: float, num_actions: int, seed: int, overrides: list[str]) -> dict:
    """Train a critic for the untrained policy at one rate and measure Q_safe's spread across actions."""
    import torch
    from hydra import compose, initialize_config_dir

    from safe_skills.commands.train import build_runner
    from safe_skills.paths import config_dir

    rate = 200.0 / decimation
    steps_per_iteration = max(1, int(round(rate)))  # one simulated second per critic update
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=[
            "+experiment=sasd_eps005", "device=cpu", f"seed={seed}", f"env.num_envs={worlds}",
            f"env.decimation={decimation}", f"env.episode_length={int(round(3 * rate))}",
            f"skill.steps_per_skill={int(round(rate))}", f"train.num_steps_per_env={steps_per_iteration}",
            *overrides])
    runner = build_runner(cfg, Path(tempfile.mkdtemp(prefix="probe-")))
    env, alg = runner.env, runner.alg
    obs = env.get_observations()
    env.unwrapped.safety.reset_totals()
    t0 = time.perf_counter()
    for _ in range(max(1, int(round(seconds)))):
        with torch.inference_mode():
            for _ in range(steps_per_iteration):
                actions = alg.act(obs)
                obs, rewards, dones, extras = env.step(actions)
                alg.process_env_step(obs, rewards, dones, extras)
        alg.safety.update_critic(alg.storage, alg.extras, alg.actor)
        states = alg.storage.observations["state"].flatten(0, 1).clone()
        alg.storage.clear()
    summary = env.unwrapped.safety.totals_summary()
    with torch.no_grad():
        generator = torch.Generator().manual_seed(seed)
        actions = torch.rand(num_actions, states.shape[0], env.num_actions, generator=generator) * 2 - 1
        q = torch.stack([alg.safety.critic(states, a) for a in actions])  # (A, S)
    return {
        "decimation": decimation, "policy_hz": rate, "worlds": worlds, "simulated_s": seconds,
        "untrained_safety_rate": summary["safety_rate"], "episodes": summary["episodes"],
        "mean_q": float(q.mean()), "action_std": float(q.std(0).mean()),
        "action_range": float((q.max(0).values - q.min(0).values).mean()),
        "state_std": float(q.mean(0).std()), "seconds": round(time.perf_counter() - t0, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--decimations", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--worlds", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per world (critic updates)")
    parser.add_argument("--actions", type=int, default=32, help="random actions per state")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--override", action="append", default=[], help="a Hydra override for every probe")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    for decimation in args.decimations:
        rows.append(probe(decimation, args.worlds, args.seconds, args.actions, args.seed, args.override))
        print(json.dumps(rows[-1]), flush=True)
    print("\n| policy rate | untrained safety | mean Q_safe | std over actions | max - min over actions | "
          "std over states |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['policy_hz']:.0f} Hz | {r['untrained_safety_rate']:.2f} | {r['mean_q']:.3f} | "
              f"{r['action_std']:.4f} | {r['action_range']:.4f} | {r['state_std']:.4f} |")
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
