"""Constraint (1) of the paper: a robot joint near the end of its range."""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from safe_skills.config_utils import require
from safe_skills.envs.safety.registry import ConstraintCfg
from safe_skills.envs.safety.scene_view import SceneView


@wp.kernel
def joint_position_kernel(scene: SceneView, fraction: wp.float32, bit: wp.int32, mask: wp.array(dtype=wp.int32)):
    """abs(u) > fraction for some robot joint's position u, normalised to [-1, 1] over the joint's range."""
    w = wp.tid()
    for j in range(scene.robot_dof_count):
        lo = scene.joint_lower[j]
        hi = scene.joint_upper[j]
        u = 2.0 * (scene.joint_q[w, scene.robot_q_start + j] - 0.5 * (lo + hi)) / (hi - lo)
        if wp.abs(u) > fraction:
            mask[w] = mask[w] | (1 << bit)


@dataclass
class JointPositionCfg(ConstraintCfg, name="joint_position", kernel=joint_position_kernel):
    """Some robot joint is more than ``fraction`` of its half-range away from the middle of its range."""

    fraction: float = 0.95

    def check(self, key: str) -> None:
        """``fraction`` must lie in (0, 1]."""
        require(0.0 < self.fraction <= 1.0, f"{key}.fraction", self.fraction, "a fraction in (0, 1]")
