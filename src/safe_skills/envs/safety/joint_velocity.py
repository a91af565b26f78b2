"""Constraint (2) of the paper: a robot joint turning too fast."""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from safe_skills.envs.safety.registry import ConstraintCfg
from safe_skills.envs.safety.scene_view import SceneView


@wp.kernel
def joint_velocity_kernel(scene: SceneView, max_speed: wp.float32, bit: wp.int32, mask: wp.array(dtype=wp.int32)):
    """abs(qd) > max_speed for some robot dof."""
    w = wp.tid()
    for j in range(scene.robot_dof_count):
        if wp.abs(scene.joint_qd[w, scene.robot_qd_start + j]) > max_speed:
            mask[w] = mask[w] | (1 << bit)


@dataclass
class JointVelocityCfg(ConstraintCfg, name="joint_velocity", kernel=joint_velocity_kernel):
    """Some robot joint turns faster than ``max_speed`` (rad/s)."""

    max_speed: float = 10.0
