"""What a constraint kernel may read of the simulation state: per-world views on the simulation device."""

from __future__ import annotations

import warp as wp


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
