"""Constraint (3) of the paper: a large contact force on a robot link."""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from safe_skills.envs.safety.registry import ConstraintCfg
from safe_skills.envs.safety.scene_view import SceneView


@wp.kernel
def contact_force_kernel(scene: SceneView, max_force: wp.float32, bit: wp.int32, mask: wp.array(dtype=wp.int32)):
    """|F| >= max_force on some robot body (the magnitudes the env writes after each physics step)."""
    w = wp.tid()
    forces = scene.robot_contact_force
    for b in range(forces.shape[1]):
        if forces[w, b] >= max_force:
            mask[w] = mask[w] | (1 << bit)


@dataclass
class ContactForceCfg(ConstraintCfg, name="contact_force", kernel=contact_force_kernel):
    """A net contact force of ``max_force`` (N) or more acts on some robot link."""

    max_force: float = 100.0
