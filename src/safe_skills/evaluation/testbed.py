"""Judging a skill repertoire on the point-mass testbed: safety of composed skills and coverage of the plane."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch
from omegaconf import OmegaConf

from safe_skills.envs.factory import make_env
from safe_skills.evaluation.calibration import load_safety_critic, measure_calibration
from safe_skills.evaluation.metrics import unique_cells
from safe_skills.evaluation.skill_outcomes import POINT_FEATURES, PracticeGoals, learn_goal_to_skill
from safe_skills.skills.goal_to_skill import GoalSkillSelector, GoalToSkillCfg
from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
from safe_skills.skills.skill_sampler import SkillSampler
from safe_skills.tasks.point_tasks import PointReachTask, PointTaskCfg


SkillChoice = Callable[[torch.Tensor, torch.Tensor, "torch.Tensor | None"], torch.Tensor]
"""(position, state, skills in use or None) -> the skill of every world."""


@torch.no_grad()
def rollout_positions(env, skills: FrozenSkills, steps_per_skill: int, horizon: int, seed: int,
                      stochastic: bool = False, choose: SkillChoice | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Reset every world and run ``horizon`` steps of skills from the prior, switched every ``steps_per_skill``;
    with ``choose``, the skills are chosen by it at every switch instead (goal following).

    Returns the positions (H + 1, N, 2), the first unsafe step of each world (``horizon + 1`` if none) and the
    per-constraint first violation steps (N, C).
    """
    n, dev = env.num_envs, torch.device(env.device)
    sampler = SkillSampler(n, skills.skill_dim, steps_per_skill, horizon, dev, seed=seed)
    obs = env.reset()
    if choose is not None:
        sampler.skills.copy_(choose(obs["position"], obs["policy"], None))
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
        in_use = sampler.skills.clone()
        switch = sampler.step(dones)
        if choose is not None:
            chosen = choose(obs["position"], obs["policy"], in_use) if bool(switch.any()) else in_use
            sampler.skills.copy_(torch.where(switch.unsqueeze(-1), chosen, in_use))
    return positions, first_unsafe, constraint_first


@torch.no_grad()
def follow_reach_goals(env, skills: FrozenSkills, task_cfg: PointTaskCfg, horizon: int, replan_every: int,
                       seed: int, selector: GoalSkillSelector | None = None) -> dict:
    """Zero-shot goal following on the testbed: goals of the ``reach`` task, the skill re-chosen every
    ``replan_every`` steps for ``horizon`` steps from a reset, by z = normalise(phi(g) - phi(s)) or, with
    ``selector``, by the learned goal-to-skill map (distances in units of the task's tolerance); success within
    the tolerance at the end, and the share of episodes without an unsafe state."""
    task = PointReachTask(task_cfg, env.num_envs, env.device, seed=seed)
    task.resample(env.reset()["position"])
    scale = torch.full((2,), float(task_cfg.tolerance), device=env.device)
    angular = POINT_FEATURES.angular_mask(env.device)

    def metra(position: torch.Tensor, state: torch.Tensor, in_use: torch.Tensor | None) -> torch.Tensor:
        return skills.goal_skill(position, task.goal)

    def learned(position: torch.Tensor, state: torch.Tensor, in_use: torch.Tensor | None) -> torch.Tensor:
        return selector.choose(state, POINT_FEATURES.read(position), task.goal, scale, angular, in_use=in_use,
                               hold=replan_every)

    positions, first_unsafe, _ = rollout_positions(env, skills, replan_every, horizon, seed,
                                                   choose=metra if selector is None else learned)
    error = task.distance(positions[-1])
    return {"method": "metra" if selector is None else "learned", "replan_every": replan_every, "horizon": horizon,
            "tolerance": task_cfg.tolerance, "success_rate": float((error < task_cfg.tolerance).float().mean()),
            "median_final_error_m": float(error.median()), "safety_rate": float((first_unsafe > horizon).float().mean())}


def reach_practice_goals(env, seed: int, task_cfg: PointTaskCfg | None = None) -> PracticeGoals:
    """``reach`` goals for the learned map's practice (other draws than the measured ones: ``seed``)."""
    task_cfg = task_cfg or PointTaskCfg()
    task = PointReachTask(task_cfg, env.num_envs, env.device, seed=seed)

    def draw(obs) -> torch.Tensor:
        task.resample(obs["position"])
        return task.goal.clone()

    return PracticeGoals(draw, torch.full((2,), float(task_cfg.tolerance), device=env.device))


def evaluate_testbed(checkpoint: str | Path, num_envs: int = 1024, num_coverage_skills: int = 64,
                     cell_size: float = 0.1, seed: int = 1, device: str = "cpu", goal_method: str = "metra",
                     goal_to_skill: GoalToSkillCfg | None = None) -> dict:
    """Safety and diversity of a point-mass checkpoint.

    - ``safety_rate``: share of episodes of the training composition (T, n), actions = the skills' mean,
      with no unsafe state; ``safety_rate_stochastic`` samples the actions as in training;
    - ``violation_rates``: per constraint, over the same episodes;
    - ``coverage``: distinct ``cell_size`` squares visited by ``num_coverage_skills`` skills, each run from a
      reset for n steps (LSD/METRA's state coverage); ``episode_coverage``: the same over whole episodes;
    - ``mean_skill_distance``: mean distance between the start and the end of one skill;
    - ``goal_following``: zero-shot goal following on the ``reach`` task's goals for T steps, z re-planned
      every control step and every n steps (:func:`follow_reach_goals`), by ``goal_method``: ``metra``
      (z = normalise(phi(g) - phi(s))) or ``learned`` (the goal-to-skill map, fitted first on T steps of prior
      skills per world as ``goal_to_skill`` says; its fit in ``goal_to_skill_fit``);
    - ``calibration``: the safety critic's E[Q_safe] and reliability bins against the measured discounted
      failure return, with sampled and with mean actions (:func:`~safe_skills.evaluation.calibration.measure_calibration`).
    """
    ckpt = read_skill_checkpoint(checkpoint)
    run_cfg = OmegaConf.create(ckpt.run_config)
    if run_cfg.env.get("name") != "pointmass":
        raise ValueError(f"{checkpoint} was not trained on the point-mass testbed (env.name={run_cfg.env.get('name')})")
    T, n = ckpt.episode_length, ckpt.steps_per_skill
    run_cfg.env.num_envs = num_envs
    run_cfg.env.episode_length = 3 * T + 1  # no time-out inside the measured horizons (T; T + 2 T for the calibration)
    env = make_env(run_cfg, device, seed=seed)
    skills = FrozenSkills(ckpt, device)
    names = env.safety.names
    positions, first_unsafe, constraint_first = rollout_positions(env, skills, n, T, seed)
    _, first_unsafe_stochastic, _ = rollout_positions(env, skills, n, T, seed + 1, stochastic=True)
    k = min(num_coverage_skills, num_envs)
    per_skill = positions[: n + 1, :k]
    distance = (positions[n] - positions[0]).norm(dim=-1)
    selector, fit = None, None
    if goal_method == "learned":
        cfg = goal_to_skill or GoalToSkillCfg()
        selector, report = learn_goal_to_skill(env, skills, POINT_FEATURES, cfg, steps=int(cfg.steps or T),
                                               seed=seed + 4, practice=reach_practice_goals(env, seed + 9))
        fit = {"record_steps_per_world": int(cfg.steps or T), **report.as_dict()}
    elif goal_method != "metra":
        raise ValueError(f"goal_method={goal_method!r}: expected metra or learned")
    goals = [follow_reach_goals(env, skills, PointTaskCfg(), T, k, seed + 2, selector=selector) for k in (1, n)]
    critic = load_safety_critic(ckpt, device)
    gamma = float(ckpt.run_config.get("algo", {}).get("safety_critic", {}).get("gamma", 0.99))
    calibration = [measure_calibration(env, skills, critic, steps_per_skill=n, t_train=T, gamma=gamma, extra_steps=2 * T,
                                       seed=seed + 3, stochastic=stochastic) for stochastic in (True, False)
                   ] if critic is not None else []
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
        "goal_following": goals,
        "goal_to_skill_fit": fit,
        "calibration": calibration,
    }
