"""The safety constraints of the paper (section IV) as Warp kernels, and the registry for new ones.

Each constraint owns one bit of a per-world int32 mask. Its kernel runs with one thread per world and
ORs its bit into ``mask[world]`` when the world's current state violates it. Kernels of different
constraints run one after another on the same stream, so no atomics are needed.

To add a constraint, subclass :class:`SafetyConstraint`, give it a config dataclass and a Warp kernel,
and decorate it with :func:`register_constraint`; docs/safety.md walks through an example.
"""

from __future__ import annotations

from typing import Any, ClassVar

import warp as wp

from safe_skills.envs.ambidex_box_cfg import (
    ContactForceCfg,
    HandSpeedCfg,
    JointPositionCfg,
    JointVelocityCfg,
    WorkspaceCfg,
)


@wp.struct
class SceneView:
    """Read-only per-world views of the simulation state that constraint kernels may use.

    All arrays are indexed ``[world, ...]``; positions are in the world frame of the simulator, subtract
    ``env_origin[world]`` to get them relative to the world's own origin.
    """

    joint_q: wp.array2d(dtype=wp.float32)  # (worlds, coordinates per world)
    joint_qd: wp.array2d(dtype=wp.float32)  # (worlds, dofs per world)
    body_q: wp.array2d(dtype=wp.transform)  # (worlds, bodies per world)
    body_qd: wp.array2d(dtype=wp.spatial_vector)  # (worlds, bodies per world): linear, angular
    robot_contact_force: wp.array2d(dtype=wp.float32)  # (worlds, robot bodies): |net contact force| in N
    env_origin: wp.array(dtype=wp.vec3)
    robot_q_start: wp.int32  # first robot joint coordinate within a world
    robot_qd_start: wp.int32  # first robot dof within a world
    robot_dof_count: wp.int32
    joint_lower: wp.array(dtype=wp.float32)  # (robot dofs,)
    joint_upper: wp.array(dtype=wp.float32)
    pad_bodies: wp.array(dtype=wp.int32)  # body indices within a world of the hand pads
    box_body: wp.int32  # body index within a world of the box


class SafetyConstraint:
    """One unsafe-state indicator. Subclasses set ``name``, ``config_type`` and implement :meth:`launch`."""

    name: ClassVar[str] = ""
    config_type: ClassVar[type] = object

    def __init__(self, cfg: Any, bit: int) -> None:
        self.cfg = cfg
        self.bit = bit

    def launch(self, scene: SceneView, num_worlds: int, mask: wp.array, device: Any) -> None:
        """Launch the kernel that ORs ``1 << self.bit`` into ``mask[w]`` for every violating world ``w``."""
        raise NotImplementedError


CONSTRAINTS: dict[str, type[SafetyConstraint]] = {}
"""Registered constraints by name, in bit order (the five built-in ones first)."""


def register_constraint(cls: type[SafetyConstraint]) -> type[SafetyConstraint]:
    """Class decorator that adds a :class:`SafetyConstraint` subclass to :data:`CONSTRAINTS`."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} needs a non-empty class attribute 'name'")
    if cls.name in CONSTRAINTS and CONSTRAINTS[cls.name] is not cls:
        raise ValueError(f"a safety constraint named {cls.name!r} is already registered")
    if len(CONSTRAINTS) >= 31 and cls.name not in CONSTRAINTS:
        raise ValueError("at most 31 safety constraints fit the int32 mask")
    CONSTRAINTS[cls.name] = cls
    return cls


# --------------------------------------------------------------------------------------------------
# (1) joint position beyond a fraction of its range


@wp.kernel
def _joint_position_kernel(scene: SceneView, fraction: wp.float32, bit: wp.int32, mask: wp.array(dtype=wp.int32)):
    w = wp.tid()
    violated = int(0)
    for j in range(scene.robot_dof_count):
        lo = scene.joint_lower[j]
        hi = scene.joint_upper[j]
        q = scene.joint_q[w, scene.robot_q_start + j]
        # normalised position in [-1, 1] over the joint's range
        u = 2.0 * (q - 0.5 * (lo + hi)) / (hi - lo)
        if wp.abs(u) > fraction:
            violated = 1
    if violated:
        mask[w] = mask[w] | (1 << bit)


@register_constraint
class JointPositionConstraint(SafetyConstraint):
    """(1) Some robot joint is more than ``fraction`` of its half-range away from the middle."""

    name = "joint_position"
    config_type = JointPositionCfg

    def launch(self, scene: SceneView, num_worlds: int, mask: wp.array, device: Any) -> None:
        wp.launch(
            _joint_position_kernel, dim=num_worlds, inputs=[scene, self.cfg.fraction, self.bit, mask], device=device
        )


# --------------------------------------------------------------------------------------------------
# (2) joint speed


@wp.kernel
def _joint_velocity_kernel(scene: SceneView, max_speed: wp.float32, bit: wp.int32, mask: wp.array(dtype=wp.int32)):
    w = wp.tid()
    violated = int(0)
    for j in range(scene.robot_dof_count):
        if wp.abs(scene.joint_qd[w, scene.robot_qd_start + j]) > max_speed:
            violated = 1
    if violated:
        mask[w] = mask[w] | (1 << bit)


@register_constraint
class JointVelocityConstraint(SafetyConstraint):
    """(2) Some robot joint turns faster than ``max_speed`` rad/s."""

    name = "joint_velocity"
    config_type = JointVelocityCfg

    def launch(self, scene: SceneView, num_worlds: int, mask: wp.array, device: Any) -> None:
        wp.launch(
            _joint_velocity_kernel, dim=num_worlds, inputs=[scene, self.cfg.max_speed, self.bit, mask], device=device
        )


# --------------------------------------------------------------------------------------------------
# (3) contact force on a robot link


@wp.kernel
def _contact_force_kernel(scene: SceneView, max_force: wp.float32, bit: wp.int32, mask: wp.array(dtype=wp.int32)):
    w = wp.tid()
    violated = int(0)
    for b in range(scene.robot_contact_force.shape[1]):
        if scene.robot_contact_force[w, b] >= max_force:
            violated = 1
    if violated:
        mask[w] = mask[w] | (1 << bit)


@register_constraint
class ContactForceConstraint(SafetyConstraint):
    """(3) A contact force of ``max_force`` N or more acts on some robot link."""

    name = "contact_force"
    config_type = ContactForceCfg

    def launch(self, scene: SceneView, num_worlds: int, mask: wp.array, device: Any) -> None:
        wp.launch(
            _contact_force_kernel, dim=num_worlds, inputs=[scene, self.cfg.max_force, self.bit, mask], device=device
        )


# --------------------------------------------------------------------------------------------------
# (4) hand speed


@wp.kernel
def _hand_speed_kernel(scene: SceneView, max_speed: wp.float32, bit: wp.int32, mask: wp.array(dtype=wp.int32)):
    w = wp.tid()
    violated = int(0)
    for i in range(scene.pad_bodies.shape[0]):
        v = wp.spatial_top(scene.body_qd[w, scene.pad_bodies[i]])
        if wp.length(v) > max_speed:
            violated = 1
    if violated:
        mask[w] = mask[w] | (1 << bit)


@register_constraint
class HandSpeedConstraint(SafetyConstraint):
    """(4) A hand pad moves faster than ``max_speed`` m/s."""

    name = "hand_speed"
    config_type = HandSpeedCfg

    def launch(self, scene: SceneView, num_worlds: int, mask: wp.array, device: Any) -> None:
        wp.launch(_hand_speed_kernel, dim=num_worlds, inputs=[scene, self.cfg.max_speed, self.bit, mask], device=device)


# --------------------------------------------------------------------------------------------------
# (5) box outside the reachable workspace


@wp.kernel
def _workspace_kernel(
    scene: SceneView, lower: wp.vec3, upper: wp.vec3, bit: wp.int32, mask: wp.array(dtype=wp.int32)
):
    w = wp.tid()
    p = wp.transform_get_translation(scene.body_q[w, scene.box_body]) - scene.env_origin[w]
    inside = p[0] >= lower[0] and p[0] <= upper[0] and p[1] >= lower[1] and p[1] <= upper[1]
    inside = inside and p[2] >= lower[2] and p[2] <= upper[2]
    if not inside:
        mask[w] = mask[w] | (1 << bit)


@register_constraint
class WorkspaceConstraint(SafetyConstraint):
    """(5) The box centre leaves the axis-aligned workspace region [lower, upper]."""

    name = "workspace"
    config_type = WorkspaceCfg

    def launch(self, scene: SceneView, num_worlds: int, mask: wp.array, device: Any) -> None:
        lo, hi = wp.vec3(*self.cfg.lower), wp.vec3(*self.cfg.upper)
        wp.launch(_workspace_kernel, dim=num_worlds, inputs=[scene, lo, hi, self.bit, mask], device=device)
