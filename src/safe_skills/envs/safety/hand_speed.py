"""Constraint (4) of the paper: a hand moving too fast."""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from safe_skills.envs.safety.registry import ConstraintCfg
from safe_skills.envs.safety.scene_view import SceneView


@wp.kernel
def hand_speed_kernel(scene: SceneView, max_speed: wp.float32, bit: wp.int32, mask: wp.array(dtype=wp.int32)):
    """|v| > max_speed for the linear velocity v of some pad body."""
    w = wp.tid()
    for i in range(scene.pad_bodies.shape[0]):
        v = wp.spatial_top(scene.body_qd[w, scene.pad_bodies[i]])
        if wp.length(v) > max_speed:
            mask[w] = mask[w] | (1 << bit)


@dataclass
class HandSpeedCfg(ConstraintCfg, name="hand_speed", kernel=hand_speed_kernel):
    """A hand pad's linear (centre of mass) speed exceeds ``max_speed`` (m/s)."""

    max_speed: float = 2.0
