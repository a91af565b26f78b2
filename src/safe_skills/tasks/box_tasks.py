"""Downstream tasks on the box scene: a goal per episode, reward = minus the distance to it (paper IV-C).

  orientation  reorient the box to a target yaw: reward -theta(R, R_g), the geodesic angle
  position     move the box to a target point on the table: reward -||p - p_g||
  pose         both: reward -(position_weight ||p - p_g|| + rotation_weight theta(R, R_g))

A goal is drawn at every reset of a world: position uniform within +-``position_range`` of the box's start
in x and y (same height: the box rests on the table), yaw uniform in +-``yaw_range``. An episode succeeds
when, at its last step, the distance is within the tolerance(s) of the task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from safe_skills.config_utils import ConfigError, require
from safe_skills.rotations import rotation_angle, yaw_rotation

TASKS = ("orientation", "position", "pose")


@dataclass
class TaskCfg:
    """Goal sampling, reward weights and success tolerances of a box task."""

    name: str = "orientation"
    position_range: float = 0.15
    """Goal x, y within +-this (m) of the box's start position."""
    yaw_range: float = math.pi
    """Goal yaw within +-this (rad)."""
    position_tolerance: float = 0.05
    """Success: final box position within this of the goal (m)."""
    rotation_tolerance: float = 0.35
    """Success: final box rotation within this geodesic angle of the goal (rad, 20 degrees)."""
    position_weight: float = 5.0
    """pose: weight of the position error (per m; 0.2 m weighs as much as 1 rad)."""
    rotation_weight: float = 1.0
    """pose: weight of the rotation error (per rad)."""

    def __post_init__(self) -> None:
        if self.name not in TASKS:
            raise ConfigError(f"task={self.name!r} is not allowed: expected one of {', '.join(TASKS)}")
        require(0.0 <= self.position_range <= 0.3, "task.position_range", self.position_range, "metres in [0, 0.3]")
        require(0.0 <= self.yaw_range <= math.pi, "task.yaw_range", self.yaw_range, "radians in [0, pi]")
        require(self.position_tolerance > 0, "task.position_tolerance", self.position_tolerance, "a length > 0")
        require(self.rotation_tolerance > 0, "task.rotation_tolerance", self.rotation_tolerance, "an angle > 0")
        require(self.position_weight >= 0 and self.rotation_weight >= 0, "task.position_weight/rotation_weight",
                (self.position_weight, self.rotation_weight), "weights >= 0")


class BoxTask:
    """Per-world goals on the device, their observation, the reward and the success test."""

    def __init__(self, cfg: TaskCfg, num_envs: int, device: str | torch.device, seed: int = 0) -> None:
        self.cfg = cfg
        self.name = cfg.name
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed) + 31337)
        self.goal_position = torch.zeros(num_envs, 3, device=self.device)
        self.goal_rotation = torch.eye(3, device=self.device).repeat(num_envs, 1, 1)
        self.goal_dim = {"orientation": 9, "position": 3, "pose": 12}[self.name]
        self._goal_obs = torch.zeros(num_envs, self.goal_dim, device=self.device)

    def resample(self, box_pose: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Draw new goals for the worlds in ``mask`` (all when ``None``) around their current box pose."""
        n = self.num_envs
        if mask is None:
            mask = torch.ones(n, dtype=torch.bool, device=self.device)
        offset = (torch.rand(n, 2, generator=self.generator, device=self.device) * 2 - 1) * self.cfg.position_range
        position = box_pose[:, :3].clone()
        position[:, :2] += offset
        yaw = (torch.rand(n, generator=self.generator, device=self.device) * 2 - 1) * self.cfg.yaw_range
        self.goal_position.copy_(torch.where(mask.unsqueeze(-1), position, self.goal_position))
        self.goal_rotation.copy_(torch.where(mask.view(n, 1, 1), yaw_rotation(yaw), self.goal_rotation))
        self._update_obs()

    def set_goals(self, position: torch.Tensor, rotation: torch.Tensor) -> None:
        """Set every world's goal explicitly (tests, scripted evaluations)."""
        self.goal_position.copy_(position)
        self.goal_rotation.copy_(rotation)
        self._update_obs()

    def _update_obs(self) -> None:
        rot = self.goal_rotation.reshape(self.num_envs, 9)
        if self.name == "orientation":
            self._goal_obs.copy_(rot)
        elif self.name == "position":
            self._goal_obs.copy_(self.goal_position)
        else:
            self._goal_obs.copy_(torch.cat([self.goal_position, rot], dim=-1))

    @property
    def goal_obs(self) -> torch.Tensor:
        """What the task policy sees of the goal: R_g (9), p_g (3) or both (12)."""
        return self._goal_obs

    def errors(self, box_pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Position error (m) and geodesic rotation error (rad) of 12-value box poses."""
        position_error = (box_pose[:, :3] - self.goal_position).norm(dim=-1)
        rotation_error = rotation_angle(box_pose[:, 3:].reshape(-1, 3, 3), self.goal_rotation)
        return position_error, rotation_error

    def reward(self, box_pose: torch.Tensor) -> torch.Tensor:
        """Minus the task's distance to the goal."""
        d, theta = self.errors(box_pose)
        if self.name == "orientation":
            return -theta
        if self.name == "position":
            return -d
        return -(self.cfg.position_weight * d + self.cfg.rotation_weight * theta)

    def success(self, box_pose: torch.Tensor) -> torch.Tensor:
        """Bool per world: within the task's tolerance(s)."""
        d, theta = self.errors(box_pose)
        pos_ok, rot_ok = d < self.cfg.position_tolerance, theta < self.cfg.rotation_tolerance
        return {"orientation": rot_ok, "position": pos_ok, "pose": pos_ok & rot_ok}[self.name]
