"""Constraint (5) of the paper: the box outside the robot's reachable workspace."""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from safe_skills.config_utils import ConfigError
from safe_skills.envs.safety.registry import ConstraintCfg
from safe_skills.envs.safety.scene_view import SceneView


@wp.kernel
def workspace_kernel(scene: SceneView, lower: wp.vec3, upper: wp.vec3, bit: wp.int32, mask: wp.array(dtype=wp.int32)):
    """The box centre p (relative to the world origin) outside [lower, upper] on some axis."""
    w = wp.tid()
    p = wp.transform_get_translation(scene.body_q[w, scene.box_body]) - scene.env_origin[w]
    inside = p[0] >= lower[0] and p[0] <= upper[0] and p[1] >= lower[1] and p[1] <= upper[1]
    inside = inside and p[2] >= lower[2] and p[2] <= upper[2]
    if not inside:
        mask[w] = mask[w] | (1 << bit)


@dataclass
class WorkspaceCfg(ConstraintCfg, name="workspace", kernel=workspace_kernel):
    """The box centre leaves the axis-aligned region [lower, upper] (metres, the world's own frame).

    The default is the robot's reachable region above the table: the table top's extent in x and y,
    from just below the top surface (a box that slid off the table) to 0.5 m above it.
    """

    lower: tuple[float, float, float] = (0.12, -0.45, 0.72)
    upper: tuple[float, float, float] = (0.72, 0.45, 1.20)

    def check(self, key: str) -> None:
        """Finite corners with ``lower < upper`` on every axis (a non-empty region)."""
        super().check(key)
        for i, (lo, hi) in enumerate(zip(self.lower, self.upper)):
            if not lo < hi:
                raise ConfigError(f"{key}: lower[{i}]={lo} must be below upper[{i}]={hi} (a non-empty region)")
