"""What every downstream task is made of: per-world goals, their observation, a distance, a reward, success.

A task reads the scene through the env's discovery observation (the box pose on AMBIDEX, the position on the
point-mass testbed: what the skills were made to change). Its settings shared by all tasks:

- ``episode_length``: the task's horizon T in control steps (``null``: the env's), i.e. how many skills of n
  steps fit one episode (T / n);
- ``steps_per_skill``: n, the control steps HRL holds each chosen skill (``null``: the skills' n_train);
- ``reward``: ``distance`` (the paper's: minus the distance to the goal after every control step) or
  ``progress`` (how much closer the step came: d(s_t, g) - d(s_{t+1}, g); summed over a skill it is the
  distance the skill gained; the same optimum, a denser signal);
- ``goal_observation``: what the task policy sees of the goal: ``absolute`` (the goal itself, the paper's
  omega(z|s,g)), ``relative`` (the error from the current state to the goal) or ``both``;
- ``hold_within``: HRL only: where the scene is within this fraction of the tolerance at a skill boundary, the
  robot holds its present posture for the next n steps instead of running a skill (0: off, the paper's set-up;
  ``null``: the method's default, :data:`HRL_HOLD_WITHIN` (1.0) for HRL, 0 for SafeRL and raw-torque skills);
- ``hold_check``: when such a hold may begin: ``boundary`` (at skill boundaries) or ``step`` (also at the control
  step the scene comes within, in the middle of a skill);
- ``max_switch_angle``: HRL only: the largest angle (degrees) between a skill and the next on the skill sphere; a
  choice farther from the skill in use is turned toward it to this angle (180: off, the paper's set-up);
- ``switch_blend_steps``: HRL only: the first m control steps of a new skill run on skills along the great circle
  from the one in use to it, so the arm's equilibrium moves over m + 1 steps instead of one (0: off, the paper's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from safe_skills.config_utils import require

REWARDS = ("distance", "progress")
GOAL_OBSERVATIONS = ("absolute", "relative", "both")
HOLD_CHECKS = ("boundary", "step")
"""When HRL's hold (``hold_within``) may begin: at skill boundaries only, or at any control step."""


@dataclass
class GoalTaskCfg:
    """Settings every task has (see the module docstring)."""

    name: str = ""
    episode_length: int | None = None
    """Horizon T of the task's episodes in control steps (``None``: the env's ``episode_length``)."""
    steps_per_skill: int | None = None
    """HRL: control steps each chosen skill is held (``None``: the skills' n_train)."""
    reward: str = "distance"
    """``distance``: -d(s_{t+1}, g) per control step (paper IV-C); ``progress``: d(s_t, g) - d(s_{t+1}, g)."""
    goal_observation: str = "absolute"
    """``absolute``: the goal; ``relative``: the error from the state to the goal; ``both``: the two."""
    hold_within: float | None = None
    """HRL: at a skill boundary, a world whose scene is within this fraction of the success tolerance(s) runs no
    skill for the next n control steps: the env holds it where it is (AMBIDEX: the impedance law's equilibrium set
    to the joint positions; the point mass: a PD law on its position), whatever the task policy chose. No skill of
    SD or SASD stands still, so without it a goal once reached is passed through (0: off, the paper's set-up;
    ``None``: 1.0 for HRL where the action law can hold, else 0)."""

    hold_check: str = "boundary"
    """HRL with a hold: ``boundary``: a hold begins only at a skill boundary; ``step``: also at the control step the
    scene comes within, cutting the skill short."""

    max_switch_angle: float = 180.0
    """HRL: a chosen skill more than this many degrees from the one in use is turned toward it to this angle, so
    that the arm is not reversed mid-motion; a world's first skill of an episode that began at a skill boundary,
    and its first after a hold that lasted to a boundary, are free (180: off)."""

    switch_blend_steps: int = 0
    """HRL: at a switch the first m control steps of the new skill run on skills (k + 1) / (m + 1) of the way from
    the one in use to it on the great circle (after ``max_switch_angle``); free where that limit is free; m < n
    (0: off)."""

    def __post_init__(self) -> None:
        require(self.episode_length is None or 1 <= self.episode_length <= 100000, "task.episode_length",
                self.episode_length, "an integer in [1, 100000] or null (the env's)")
        require(self.steps_per_skill is None or self.steps_per_skill >= 1, "task.steps_per_skill",
                self.steps_per_skill, "an integer >= 1 or null (the skills' n_train)")
        require(self.reward in REWARDS, "task.reward", self.reward, " or ".join(REWARDS))
        require(self.goal_observation in GOAL_OBSERVATIONS, "task.goal_observation", self.goal_observation,
                ", ".join(GOAL_OBSERVATIONS))
        require(self.hold_check in HOLD_CHECKS, "task.hold_check", self.hold_check, " or ".join(HOLD_CHECKS))
        require(isinstance(self.max_switch_angle, (int, float)) and not isinstance(self.max_switch_angle, bool)
                and math.isfinite(self.max_switch_angle) and 0.0 < self.max_switch_angle <= 180.0,
                "task.max_switch_angle", self.max_switch_angle, "degrees in (0, 180] (180: off)")
        require(isinstance(self.switch_blend_steps, int) and not isinstance(self.switch_blend_steps, bool)
                and 0 <= self.switch_blend_steps and (self.steps_per_skill is None
                                                      or self.switch_blend_steps < self.steps_per_skill),
                "task.switch_blend_steps", self.switch_blend_steps,
                "an integer in [0, n) with n = " + (f"task.steps_per_skill = {self.steps_per_skill}"
                                                    if self.steps_per_skill is not None else "the skills' n_train")
                + " (0: off)")
        require(self.hold_within is None or (math.isfinite(self.hold_within) and 0.0 <= self.hold_within <= 1.0),
                "task.hold_within", self.hold_within, "a fraction of the tolerance in [0, 1] (0: off) or null "
                "(the method's default: 1.0 for HRL, 0 for SafeRL)")


HRL_HOLD_WITHIN = 1.0
"""HRL's default ``task.hold_within`` (resolved by ``commands.hrl.with_hold_within``): hold as soon as the scene is within the tolerance. Measured on one H100
(2026-12-22, docs/results.md, "HRL with the hold at GPU scale"): on SASD's T = 75 skills, success at 16-19 M env
steps 0.90 (position, two seeds), 0.83 (orientation) and 0.37 (pose), against 0.78, 0.60-0.63 and 0.15 without it at
8.5-10 M, with equal or better safety."""



class GoalTask:
    """Per-world goals on the device and everything a task wrapper asks of them; no host synchronisation.

    Subclasses set ``goal_size`` (values stored per goal), ``absolute_size`` and ``relative_size`` (the sizes of
    the two views of it the policy can get) and implement :meth:`_draw`, :meth:`_absolute`, :meth:`_relative`,
    :meth:`errors`, :meth:`distance` and :meth:`success`. ``scene`` is always the env's discovery observation,
    shape (N, D).
    """

    name: str
    goal_size: int
    absolute_size: int
    relative_size: int

    def __init__(self, cfg: GoalTaskCfg, num_envs: int, device: str | torch.device, seed: int = 0) -> None:
        self.cfg = cfg
        self.name = cfg.name
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed) + 31337)
        self.goal = torch.zeros(num_envs, self.goal_size, device=self.device)
        self.goal_dim = {"absolute": self.absolute_size, "relative": self.relative_size,
                         "both": self.absolute_size + self.relative_size}[cfg.goal_observation]
        """Size of :meth:`observe`'s output: the goal's part of the task policy's input."""

    # what a subclass defines -------------------------------------------------------------------------------
    def _draw(self, scene: torch.Tensor) -> torch.Tensor:
        """New goals (N, goal_size) for every world, around the scenes ``scene``."""
        raise NotImplementedError

    def _absolute(self) -> torch.Tensor:
        """The goal as the policy sees it (N, absolute_size)."""
        return self.goal

    def _relative(self, scene: torch.Tensor) -> torch.Tensor:
        """The error from ``scene`` to the goal (N, relative_size)."""
        raise NotImplementedError

    def errors(self, scene: torch.Tensor) -> dict[str, torch.Tensor]:
        """Named errors to the goal, each (N,) (e.g. ``position_error`` in m, ``rotation_error`` in rad)."""
        raise NotImplementedError

    def distance(self, scene: torch.Tensor) -> torch.Tensor:
        """The task's distance to the goal (N,), >= 0 and 0 at the goal; the reward is built from it."""
        raise NotImplementedError

    def success(self, scene: torch.Tensor, margin: float = 1.0) -> torch.Tensor:
        """Bool per world: within the task's tolerance(s), each scaled by ``margin`` (1: the task's success)."""
        raise NotImplementedError

    def planar_offset(self, scene: torch.Tensor) -> torch.Tensor | None:
        """(N, 2) the goal's position minus ``scene``'s in the table plane (world frame), or None for a task
        without a position goal; the outcomes log success per compass sector of it, taken when the goal is drawn."""
        return None

    # shared ------------------------------------------------------------------------------------------------
    def resample(self, scene: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Draw new goals for the worlds in ``mask`` (all when ``None``) around their current scene."""
        new = self._draw(scene)
        if mask is None:
            self.goal.copy_(new)
        else:
            self.goal.copy_(torch.where(mask.unsqueeze(-1), new, self.goal))

    def observe(self, scene: torch.Tensor) -> torch.Tensor:
        """What the task policy sees of the goal from ``scene`` (N, goal_dim), per ``goal_observation``."""
        mode = self.cfg.goal_observation
        if mode == "absolute":
            return self._absolute().clone()
        if mode == "relative":
            return self._relative(scene)
        return torch.cat([self._absolute(), self._relative(scene)], dim=-1)

    def reward(self, distance_before: torch.Tensor, distance_after: torch.Tensor) -> torch.Tensor:
        """The training reward of one control step from the distances before and after it (``task.reward``)."""
        if self.cfg.reward == "progress":
            return distance_before - distance_after
        return -distance_after
