"""Recording what the frozen skills do in the simulator, and fitting the learned goal-to-skill map on it.

Skills from the uniform prior, each held for a random number of control steps, act with their mean action (as in
goal following) in every world from a reset; every (s_t, z, change of the goal features after h steps) the
rollout shows is a training sample of :class:`~safe_skills.skills.goal_to_skill.SkillOutcomeModel`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import torch

from safe_skills.rotations import yaw_of
from safe_skills.skills.goal_to_skill import (FitReport, GoalSkillSelector, GoalToSkillCfg, OutcomeSamples,
                                              SkillOutcomeModel, fit_outcome_model, outcome_samples)
from safe_skills.skills.skill_policy import FrozenSkills
from safe_skills.skills.skill_sampler import sample_unit_sphere


def box_goal_features(box_pose: torch.Tensor) -> torch.Tensor:
    """(N, 3) the box's x, y and yaw (about +z, from the row-major rotation matrix) of 12-value box poses."""
    return torch.stack([box_pose[:, 0], box_pose[:, 1], yaw_of(box_pose[:, 3:].reshape(-1, 3, 3))], dim=-1)


def point_goal_features(position: torch.Tensor) -> torch.Tensor:
    """(N, 2) the point's x, y (the testbed's ``position`` group itself)."""
    return position[:, :2]


@dataclass
class GoalFeatures:
    """Which observation group the goal features are read from, how, and which of them are angles."""

    group: str
    read: Callable[[torch.Tensor], torch.Tensor]
    angular: tuple[bool, ...]

    def angular_mask(self, device: torch.device | str) -> torch.Tensor:
        """(F,) bool: the features whose differences wrap around 2 pi."""
        return torch.tensor(self.angular, dtype=torch.bool, device=device)


BOX_FEATURES = GoalFeatures("box_pose", box_goal_features, (False, False, True))


def box_goal_scale(kind: str, position_tolerance: float, rotation_tolerance: float, rotation_weight: float = 1.0,
                   device: torch.device | str = "cpu") -> torch.Tensor:
    """(3,) the unit of each of :data:`BOX_FEATURES`' errors (x, y, yaw) in the map's cost for a box goal of ``kind``
    (0: not counted): position goals x, y in position tolerances, orientation goals the yaw in rotation tolerances,
    pose goals both, the yaw's unit divided by ``rotation_weight``."""
    pos, rot = float(position_tolerance), float(rotation_tolerance)
    pos, rot = {"position": (pos, 0.0), "orientation": (0.0, rot), "pose": (pos, rot / float(rotation_weight))}[kind]
    return torch.tensor([pos, pos, rot], device=device)


POINT_FEATURES = GoalFeatures("position", point_goal_features, (False, False))


@dataclass
class PracticeGoals:
    """Goals the map practises on before it is measured: ``draw(observation)`` gives (N, F) goal features for the
    worlds just reset, ``scale`` (F,) the per-feature unit of the distance (0: the feature does not count)."""

    draw: Callable[[Any], torch.Tensor]
    scale: torch.Tensor


@torch.no_grad()
def record_skill_outcomes(env, skills: FrozenSkills, features: GoalFeatures, cfg: GoalToSkillCfg, *, steps: int,
                          seed: int, stochastic: bool = False, selector: GoalSkillSelector | None = None,
                          practice: PracticeGoals | None = None) -> OutcomeSamples:
    """Run ``steps`` control steps in every world from a reset and return the (s, z, feature change) samples at
    ``cfg.horizons``.

    Without ``selector`` the skills come from the prior, each held for a random number of steps
    (``cfg.durations``); with it (and ``practice``), the selector heads for practice goals, re-planning every
    ``cfg.practice_replan_every`` steps: the states the map itself leads to, where its errors matter."""
    n, dev = env.num_envs, torch.device(env.device)
    gen = torch.Generator(device=dev).manual_seed(int(seed) + 5150)
    low, high = cfg.durations

    def durations() -> torch.Tensor:
        return torch.randint(low, high + 1, (n,), generator=gen, device=dev)

    obs = env.reset()
    angular = features.angular_mask(dev)
    goal = practice.draw(obs) if selector is not None else None

    def chosen(in_use: torch.Tensor | None) -> torch.Tensor:
        return selector.choose(obs["policy"], features.read(obs[features.group]), goal, practice.scale, angular,
                               in_use=in_use, hold=cfg.practice_replan_every)

    skill = sample_unit_sphere(n, skills.skill_dim, dev, gen) if selector is None else chosen(None)
    left = durations()
    segment = torch.zeros(n, dtype=torch.long, device=dev)
    num_f = len(features.angular)
    states = torch.zeros(steps, n, obs["policy"].shape[-1], device=dev)
    next_states = torch.zeros_like(states)
    feats, next_feats = torch.zeros(steps, n, num_f, device=dev), torch.zeros(steps, n, num_f, device=dev)
    skills_used = torch.zeros(steps, n, skills.skill_dim, device=dev)
    segments = torch.zeros(steps, n, dtype=torch.long, device=dev)
    clean = torch.ones(steps, n, dtype=torch.bool, device=dev)
    for t in range(steps):
        states[t], feats[t], skills_used[t], segments[t] = obs["policy"], features.read(obs[features.group]), skill, segment
        obs, _, dones, extras = env.step(skills.act(obs["policy"], skill, stochastic=stochastic))
        dones = dones.to(torch.bool)
        next_states[t], next_feats[t] = extras["next_state"], features.read(extras[f"next_{features.group}"])
        clean[t] = ~(dones & ~extras["time_outs"].to(torch.bool))
        if selector is None:
            left -= 1
            switch = (left <= 0) | dones
            fresh = sample_unit_sphere(n, skills.skill_dim, dev, gen)
            left = torch.where(switch, durations(), left)
        else:
            if bool(dones.any()):  # a world reset after a fault or time-out practises on a fresh goal
                goal = torch.where(dones.unsqueeze(-1), practice.draw(obs), goal)
            replan = (t + 1) % cfg.practice_replan_every == 0
            fresh = chosen(skill) if replan or bool(dones.any()) else skill
            switch = ((fresh != skill).any(-1) & replan) | dones
        skill = torch.where(switch.unsqueeze(-1), fresh, skill)
        segment += switch.long()
    return outcome_samples(states, next_states, feats, next_feats, skills_used, segments, clean, cfg.horizons,
                           angular)


def learn_goal_to_skill(env, skills: FrozenSkills, features: GoalFeatures, cfg: GoalToSkillCfg, *, steps: int,
                        seed: int, stochastic: bool = False, practice: PracticeGoals | None = None,
                        log: Callable[[str], None] | None = None) -> tuple[GoalSkillSelector, FitReport]:
    """Record the skills' outcomes in ``env`` and fit the forward model; then, for ``cfg.practice_rounds`` rounds
    (with ``practice`` goals), follow practice goals with the map, add what it recorded and fit again. Returns the
    selector goal following uses and the last fit's report. ``log`` gets a line as each stage starts (they take
    minutes on a CPU)."""
    say = log or (lambda line: None)
    rounds = cfg.practice_rounds if practice is not None else 0
    t0 = time.perf_counter()
    say(f"recording {steps} steps of prior skills in {env.num_envs} worlds")
    samples = [record_skill_outcomes(env, skills, features, cfg, steps=steps, seed=seed, stochastic=stochastic)]
    for r in range(rounds + 1):
        model: SkillOutcomeModel
        say(f"fitting the forward model on {sum(len(part) for part in samples):,} samples "
            f"({time.perf_counter() - t0:.0f} s in)")
        model, report = fit_outcome_model(OutcomeSamples.concat(samples), cfg, seed=seed)
        selector = GoalSkillSelector(model, skills.skill_dim, cfg.candidates, env.device, seed=seed + r,
                                     plan_depth=cfg.plan_depth, later_candidates=cfg.later_candidates,
                                     path_cost=cfg.path_cost, settle_within=cfg.settle_within)
        if r < rounds:
            say(f"practice round {r + 1}/{rounds}: following practice goals with the map for {steps} steps "
                f"({time.perf_counter() - t0:.0f} s in)")
            samples.append(record_skill_outcomes(env, skills, features, cfg, steps=steps, seed=seed + 1 + r,
                                                 stochastic=stochastic, selector=selector, practice=practice))
    return selector, report
