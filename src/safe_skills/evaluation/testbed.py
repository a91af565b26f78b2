"""Judging a skill repertoire on the point-mass testbed: safety of composed skills and coverage of the plane."""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import OmegaConf

from safe_skills.evaluation.metrics import unique_cells
from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
from safe_skills.skills.skill_sampler import SkillSampler


@torch.no_grad()
def rollout_positions(env, skills: FrozenSkills, steps_per_skill: int, horizon: int, seed: int,
                      stochastic: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Reset every world and run ``horizon`` steps of skills from the prior, switched every ``steps_per_skill``.

    Returns the positions (H + 1, N, 2), the first unsafe step of each world (``horizon + 1`` if none) and the
    per-constraint first violation steps (N, C).
    """
    n, dev = env.num_envs, torch.device(env.device)
    sampler = SkillSampler(n, skills.skill_dim, steps_per_skill, horizon, dev, seed=seed)
    obs = env.reset()
    never = horizon + 1
    first_unsafe = torch.full((n,), never, dtype=torch.long, device=dev)
    names = env.safety.names
    bits = (1 << torch.arange(len(names), device=dev)).to(torch.int32)
    constraint_first = torch.full((n, len(names)), never, dtype=torch.long, device=dev)
    positions = torch.zeros(horizon + 1, n, 2, device=dev)
    positions[0] = obs["position"]
    for t in range(1, horizon + 1):
        obs, _, dones, extras = env.step(skills.act(obs["policy"], sampler.skills, stochastic=stochastic))
        positions[t] = obs["position"]
        first_unsafe = torch.where((extras["unsafe"] > 0) & (first_unsafe == never), t, first_unsafe)
        violated = (extras["constraint_mask"].unsqueeze(-1) & bits) != 0
        constraint_first = torch.where(violated & (constraint_first == never), t, constraint_first)
        sampler.step(dones)
    return positions, first_unsafe, constraint_first


def evaluate_testbed(checkpoint: str | Path, num_envs: int = 1024, num_coverage_skills: int = 64,
                     cell_size: float = 0.1, seed: int = 1, device: str = "cpu") -> dict:
    """Safety and diversity of a point-mass checkpoint.

    - ``safety_rate``: share of episodes of the training composition (T, n), actions = the skills' mean,
      with no unsafe state; ``safety_rate_stochastic`` samples the actions as in training;
    - ``violation_rates``: per constraint, over the same episodes;
    - ``coverage``: distinct ``cell_size`` squares visited by ``num_coverage_skills`` skills, each run from a
      reset for n steps (LSD/METRA's state coverage); ``episode_coverage``: the same over whole episodes;
    - ``mean_skill_distance``: mean distance between the start and the end of one skill.
    """
    from safe_skills.commands.common import make_env

    ckpt = read_skill_checkpoint(checkpoint)
    run_cfg = OmegaConf.create(ckpt.run_config)
    if run_cfg.env.get("name") != "pointmass":
        raise ValueError(f"{checkpoint} was not trained on the point-mass testbed (env.name={run_cfg.env.get('name')})")
    T, n = ckpt.episode_length, ckpt.steps_per_skill
    run_cfg.env.num_envs = num_envs
    run_cfg.env.episode_length = T + 1  # no time-out inside the measured horizon
    env = make_env(run_cfg, device, seed=seed)
    skills = FrozenSkills(ckpt, device)
    names = env.safety.names
    positions, first_unsafe, constraint_first = rollout_positions(env, skills, n, T, seed)
    _, first_unsafe_stochastic, _ = rollout_positions(env, skills, n, T, seed + 1, stochastic=True)
    k = min(num_coverage_skills, num_envs)
    per_skill = positions[: n + 1, :k]
    distance = (positions[n] - positions[0]).norm(dim=-1)
    return {
        "checkpoint": str(checkpoint), "label": ckpt.label, "iteration": ckpt.payload.get("iter"),
        "num_envs": num_envs, "T": T, "n": n,
        "safety_rate": float((first_unsafe > T).float().mean()),
        "safety_rate_stochastic": float((first_unsafe_stochastic > T).float().mean()),
        "violation_rates": {name: float((constraint_first[:, i] <= T).float().mean())
                            for i, name in enumerate(names) if name in env.safety.enabled_names},
        "coverage": unique_cells(per_skill, cell_size, dims=2),
        "episode_coverage": unique_cells(positions[:, :k], cell_size, dims=2),
        "coverage_skills": k, "cell_size": cell_size,
        "mean_skill_distance": float(distance.mean()),
        "max_radius": float(positions.norm(dim=-1).max(dim=0).values.mean()),
    }
