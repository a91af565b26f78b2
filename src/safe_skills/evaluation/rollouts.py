"""Batched rollouts of frozen skills under a composition scheme p(tau_z; n, H), with safety bookkeeping.

Every world starts from a fresh reset and runs exactly ``horizon`` control steps; the env's own episode
length is set above the horizon by the caller, so only a fault can end a world early (a fault counts as a
violation: the state went non-finite or the solver overflowed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from safe_skills.skills.skill_policy import FrozenSkills
from safe_skills.skills.skill_sampler import SkillSampler


@dataclass
class RolloutRecord:
    """What one batch of rollouts saw, all on the env's device (N worlds, H steps, C constraints)."""

    first_unsafe: torch.Tensor
    """(N,) first step t (1-based: the state after t steps) with I(s_t) = 1; ``horizon + 1`` if never."""
    constraint_first: torch.Tensor
    """(N, C) first step at which each constraint fired; ``horizon + 1`` if never."""
    constraint_active: torch.Tensor
    """(H, C) share of worlds in which each constraint is violated after step t."""
    faults: torch.Tensor
    """(N,) bool: the world faulted (and was reset) before the horizon."""
    box_positions: torch.Tensor | None
    """(H + 1, N, 3) box positions relative to the robot's torso, if recorded."""
    box_rotations: torch.Tensor | None
    """(H + 1, N, 3, 3) box rotation matrices, if recorded."""
    body_positions: torch.Tensor | None
    """(H + 1, N_render, B, 3) body origins of the first worlds, if recorded (for animations)."""
    horizon: int

    def safety_rate(self, horizon: int) -> float:
        """Share of worlds with no violation in their first ``horizon`` steps."""
        return float((self.first_unsafe > horizon).float().mean())

    def safety_curve(self) -> torch.Tensor:
        """(H,) safety rate at every horizon 1..H."""
        steps = torch.arange(1, self.horizon + 1, device=self.first_unsafe.device)
        return (self.first_unsafe.unsqueeze(0) > steps.unsqueeze(1)).float().mean(1)

    def constraint_rates(self, horizon: int) -> torch.Tensor:
        """(C,) share of worlds in which each constraint fired within ``horizon`` steps."""
        return (self.constraint_first <= horizon).float().mean(0)


SkillChooser = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
"""(box_pose, state, switch_mask) -> new skills for all worlds (used where switch_mask is True)."""


@torch.no_grad()
def run_skill_rollouts(
    env,
    skills: FrozenSkills,
    steps_per_skill: int,
    horizon: int,
    *,
    seed: int = 0,
    stochastic: bool = False,
    record_box: bool = False,
    render_worlds: int = 0,
    body_positions: Callable[[], torch.Tensor] | None = None,
    choose_skill: SkillChooser | None = None,
) -> RolloutRecord:
    """Reset every world, then run ``horizon`` steps of skills switched every ``steps_per_skill`` steps.

    Skills come from the uniform prior (Eq. 11) unless ``choose_skill`` picks them (goal following).
    """
    if env.max_episode_length <= horizon:
        raise ValueError(f"the env's episode length ({env.max_episode_length}) must exceed the horizon ({horizon})")
    n, dev = env.num_envs, torch.device(env.device)
    names = env.safety.names
    # a rollout shorter than one skill (an animation of a few steps) holds its first skill throughout
    sampler = SkillSampler(n, skills.skill_dim, steps_per_skill, max(horizon, steps_per_skill), dev, seed=seed)
    obs = env.reset()
    if choose_skill is not None:
        sampler.skills.copy_(choose_skill(obs["box_pose"], obs["policy"], torch.ones(n, dtype=torch.bool, device=dev)))
    never = horizon + 1
    first_unsafe = torch.full((n,), never, dtype=torch.long, device=dev)
    constraint_first = torch.full((n, len(names)), never, dtype=torch.long, device=dev)
    constraint_active = torch.zeros(horizon, len(names), device=dev)
    faulted = torch.zeros(n, dtype=torch.bool, device=dev)
    bits = (1 << torch.arange(len(names), device=dev)).to(torch.int32)
    boxes = torch.zeros(horizon + 1, n, 3, device=dev) if record_box else None
    rots = torch.zeros(horizon + 1, n, 3, 3, device=dev) if record_box else None
    bodies = None
    if render_worlds and body_positions is not None:
        first = body_positions()[:render_worlds]
        bodies = torch.zeros(horizon + 1, *first.shape, device=dev)
        bodies[0] = first
    if record_box:
        boxes[0], rots[0] = obs["box_pose"][:, :3], obs["box_pose"][:, 3:].reshape(n, 3, 3)
    for t in range(1, horizon + 1):
        actions = skills.act(obs["policy"], sampler.skills, stochastic=stochastic)
        obs, _, dones, extras = env.step(actions)
        fault = dones.to(torch.bool) & ~faulted  # no time-out can happen before the horizon
        faulted |= fault
        violated = (extras["constraint_mask"].unsqueeze(-1) & bits) != 0  # (N, C)
        constraint_active[t - 1] = violated.float().mean(0)
        constraint_first = torch.where(violated & (constraint_first == never), t, constraint_first)
        unsafe = (extras["unsafe"] > 0) | fault
        first_unsafe = torch.where(unsafe & (first_unsafe == never), t, first_unsafe)
        if record_box:
            # a faulted world restarts from a reset: its box path is cut at the fault (held there)
            held = faulted.unsqueeze(-1)
            boxes[t] = torch.where(held, boxes[t - 1], obs["box_pose"][:, :3])
            rots[t] = torch.where(held.unsqueeze(-1), rots[t - 1], obs["box_pose"][:, 3:].reshape(n, 3, 3))
        if bodies is not None:
            bodies[t] = body_positions()[:render_worlds]
        switch = sampler.step(dones)
        if choose_skill is not None:
            chosen = choose_skill(obs["box_pose"], obs["policy"], switch)
            sampler.skills.copy_(torch.where(switch.unsqueeze(-1), chosen, sampler.skills))
    # after a fault the world is no longer the one we followed: it stays counted as unsafe
    return RolloutRecord(first_unsafe, constraint_first, constraint_active, faulted, boxes, rots, bodies, horizon)
