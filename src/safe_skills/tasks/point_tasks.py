"""The point-mass testbed's downstream task, where the right answer is known.

  reach   bring the point to a goal inside the safe disk: distance ||p - p_g||

Goals are drawn at every reset, uniform over the area of the ring ``min_goal_radius`` <= |p_g| <=
``goal_radius`` around the origin (the reset disk's centre), inside the disk of radius 1 m the point must not
leave. Safe skills that move in every direction reach every goal and stay safe; SD's skills cross the disk at
top speed and are unsafe on the way. Success: within ``tolerance`` of the goal at the episode's last step.
The scene a point task reads is the env's ``position`` group (the point's x, y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from safe_skills.config_utils import ConfigError, require
from safe_skills.tasks.goal_task import GoalTask, GoalTaskCfg

TASKS = ("reach",)


@dataclass
class PointTaskCfg(GoalTaskCfg):
    """Goal ring and success tolerance of the point-mass reach task."""

    name: str = "reach"
    goal_radius: float = 0.7
    """Goals lie at most this far from the origin (m; the safe disk has radius 1 m by default)."""
    min_goal_radius: float = 0.2
    """... and at least this far (m), so that a goal is never reached by standing still."""
    tolerance: float = 0.15
    """Success: the final position within this of the goal (m)."""

    def __post_init__(self) -> None:
        if self.name not in TASKS:
            raise ConfigError(f"task={self.name!r} is not allowed with env=pointmass: expected one of {', '.join(TASKS)}")
        super().__post_init__()
        require(self.goal_radius > 0, "task.goal_radius", self.goal_radius, "a radius > 0 m")
        require(0 <= self.min_goal_radius <= self.goal_radius, "task.min_goal_radius", self.min_goal_radius,
                f"a radius in [0, task.goal_radius = {self.goal_radius}]")
        require(self.tolerance > 0, "task.tolerance", self.tolerance, "a length > 0 m")


class PointReachTask(GoalTask):
    """Position goals in the plane: the policy sees p_g (absolute) and/or p_g - p (relative)."""

    goal_size = absolute_size = relative_size = 2

    def _draw(self, position: torch.Tensor) -> torch.Tensor:
        n, c = self.num_envs, self.cfg
        u = torch.rand(n, generator=self.generator, device=self.device)
        radius = torch.sqrt(c.min_goal_radius**2 + u * (c.goal_radius**2 - c.min_goal_radius**2))  # uniform area
        angle = torch.rand(n, generator=self.generator, device=self.device) * (2 * math.pi)
        return torch.stack([radius * torch.cos(angle), radius * torch.sin(angle)], dim=-1)

    def _relative(self, position: torch.Tensor) -> torch.Tensor:
        return self.goal - position

    def planar_offset(self, position: torch.Tensor) -> torch.Tensor:
        """p_g - p."""
        return self.goal - position

    def errors(self, position: torch.Tensor) -> dict[str, torch.Tensor]:
        """``position_error``: the distance to the goal (m)."""
        return {"position_error": self.distance(position)}

    def distance(self, position: torch.Tensor) -> torch.Tensor:
        """||p - p_g||."""
        return (position - self.goal).norm(dim=-1)

    def success(self, position: torch.Tensor, margin: float = 1.0) -> torch.Tensor:
        """Bool per world: within ``margin`` times ``tolerance`` of the goal."""
        return self.distance(position) < margin * self.cfg.tolerance
