"""Downstream tasks on the box scene: a goal per episode, the reward built from the distance to it (paper IV-C).

  orientation  reorient the box to a target yaw: distance theta(R, R_g), the geodesic angle
  position     move the box to a target point on the table: distance ||p - p_g||
  pose         both: distance position_weight ||p - p_g|| + rotation_weight theta(R, R_g)

A goal is drawn at every reset of a world: position uniform within +-``position_range`` of the box's start
in x and y (same height: the box rests on the table), yaw uniform in +-``yaw_range`` of the box's start yaw
(``yaw_reference: start``; ``world``: of the world's x axis, whatever quarter turn the box started at, so that
the turn still to do is spread over the whole circle for any ``yaw_range`` >= pi/4). An episode succeeds
when, at its last step, the distance is within the tolerance(s) of the task. The scene a box task reads is
the 12-value box pose (position, row-major rotation matrix), the env's ``box_pose`` group.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from safe_skills.config_utils import ConfigError, require
from safe_skills.rotations import rotation_angle, yaw_of, yaw_rotation
from safe_skills.tasks.goal_task import GoalTask, GoalTaskCfg

TASKS = ("orientation", "position", "pose")
YAW_REFERENCES = ("start", "world")


@dataclass
class TaskCfg(GoalTaskCfg):
    """Goal sampling, reward weights and success tolerances of a box task."""

    name: str = "orientation"
    position_range: float = 0.15
    """Goal x, y within +-this (m) of the box's start position."""
    yaw_range: float = math.pi
    """Goal yaw within +-this (rad) of ``yaw_reference``."""
    yaw_reference: str = "start"
    """``start``: the goal yaw is the box's start yaw plus the draw, as goal positions are drawn around its start;
    ``world``: the draw itself (the box starts at a random quarter turn, so the turn to do is up to pi whatever
    ``yaw_range``; the behaviour before 2026-12-20)."""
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
        super().__post_init__()
        require(0.0 <= self.position_range <= 0.3, "task.position_range", self.position_range, "metres in [0, 0.3]")
        require(0.0 <= self.yaw_range <= math.pi, "task.yaw_range", self.yaw_range, "radians in [0, pi]")
        require(self.yaw_reference in YAW_REFERENCES, "task.yaw_reference", self.yaw_reference,
                " or ".join(YAW_REFERENCES))
        require(self.position_tolerance > 0, "task.position_tolerance", self.position_tolerance, "a length > 0")
        require(self.rotation_tolerance > 0, "task.rotation_tolerance", self.rotation_tolerance, "an angle > 0")
        require(self.position_weight >= 0 and self.rotation_weight >= 0, "task.position_weight/rotation_weight",
                (self.position_weight, self.rotation_weight), "weights >= 0")


class BoxTask(GoalTask):
    """Box-pose goals: [p_g (3), R_g (9)] per world; the policy sees R_g, p_g or both (and/or the errors)."""

    goal_size = 12

    def __init__(self, cfg: TaskCfg, num_envs: int, device: str | torch.device, seed: int = 0) -> None:
        self.absolute_size = {"orientation": 9, "position": 3, "pose": 12}[cfg.name]
        self.relative_size = self.absolute_size
        super().__init__(cfg, num_envs, device, seed)
        self.goal[:, 3:] = torch.eye(3, device=self.device).reshape(9)

    @property
    def goal_position(self) -> torch.Tensor:
        """(N, 3) goal positions (a view of the goals)."""
        return self.goal[:, :3]

    @property
    def goal_rotation(self) -> torch.Tensor:
        """(N, 3, 3) goal rotation matrices (a view of the goals)."""
        return self.goal[:, 3:].view(self.num_envs, 3, 3)

    def _draw(self, box_pose: torch.Tensor) -> torch.Tensor:
        n = self.num_envs
        offset = (torch.rand(n, 2, generator=self.generator, device=self.device) * 2 - 1) * self.cfg.position_range
        position = box_pose[:, :3].clone()
        position[:, :2] += offset
        yaw = (torch.rand(n, generator=self.generator, device=self.device) * 2 - 1) * self.cfg.yaw_range
        if self.cfg.yaw_reference == "start":
            yaw = yaw + yaw_of(box_pose[:, 3:].reshape(n, 3, 3))
        return torch.cat([position, yaw_rotation(yaw).reshape(n, 9)], dim=-1)

    def planar_offset(self, box_pose: torch.Tensor) -> torch.Tensor | None:
        """p_g - p in x, y for the position and pose tasks (None for orientation)."""
        if self.name == "orientation":
            return None
        return self.goal[:, :2] - box_pose[:, :2]

    def set_goals(self, position: torch.Tensor, rotation: torch.Tensor) -> None:
        """Set every world's goal explicitly (tests, scripted evaluations)."""
        self.goal.copy_(torch.cat([position, rotation.reshape(self.num_envs, 9)], dim=-1))

    def _absolute(self) -> torch.Tensor:
        return {"orientation": self.goal[:, 3:], "position": self.goal[:, :3], "pose": self.goal}[self.name]

    def _relative(self, box_pose: torch.Tensor) -> torch.Tensor:
        """p_g - p and R_g R^T (the rotation still to do, in the world frame), as the task needs them."""
        n = self.num_envs
        dp = self.goal[:, :3] - box_pose[:, :3]
        dr = (self.goal_rotation @ box_pose[:, 3:].reshape(n, 3, 3).transpose(-1, -2)).reshape(n, 9)
        return {"orientation": dr, "position": dp, "pose": torch.cat([dp, dr], dim=-1)}[self.name]

    def errors(self, box_pose: torch.Tensor) -> dict[str, torch.Tensor]:
        """``position_error`` (m) and geodesic ``rotation_error`` (rad) of 12-value box poses."""
        position_error = (box_pose[:, :3] - self.goal[:, :3]).norm(dim=-1)
        rotation_error = rotation_angle(box_pose[:, 3:].reshape(-1, 3, 3), self.goal_rotation)
        return {"position_error": position_error, "rotation_error": rotation_error}

    def distance(self, box_pose: torch.Tensor) -> torch.Tensor:
        """theta, ||p - p_g|| or their weighted sum."""
        e = self.errors(box_pose)
        d, theta = e["position_error"], e["rotation_error"]
        if self.name == "orientation":
            return theta
        if self.name == "position":
            return d
        return self.cfg.position_weight * d + self.cfg.rotation_weight * theta

    def success(self, box_pose: torch.Tensor, margin: float = 1.0) -> torch.Tensor:
        """Bool per world: within the task's tolerance(s), each scaled by ``margin``."""
        e = self.errors(box_pose)
        pos_ok = e["position_error"] < margin * self.cfg.position_tolerance
        rot_ok = e["rotation_error"] < margin * self.cfg.rotation_tolerance
        return {"orientation": rot_ok, "position": pos_ok, "pose": pos_ok & rot_ok}[self.name]
