"""Scripted states of the AMBIDEX scene, for tests and hand-made scenes: write a state, judge it unstepped."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import warp as wp


def write_state(
    env,
    robot_q: np.ndarray | None = None,
    robot_qd: np.ndarray | None = None,
    box_position: np.ndarray | None = None,
    worlds: Any = None,
    box_velocity: np.ndarray | None = None,
) -> None:
    """Overwrite parts of the state of some worlds of an :class:`~safe_skills.envs.AmbidexBoxEnv` (host-side).

    ``robot_q``/``robot_qd`` are 14 values (or one row per selected world); ``box_position`` is relative
    to the world origin; ``box_velocity`` is the box's linear velocity (m/s, world frame). Body poses and
    observations are refreshed; nothing is simulated.
    """
    import newton  # the env exists, so Newton is loaded: importing this module stays cheap

    lay, views = env.layout, env._views
    q = views["joint_q"].numpy()
    qd = views["joint_qd"].numpy()
    sel = slice(None) if worlds is None else worlds
    if robot_q is not None:
        q[sel, lay.robot_q_start : lay.robot_q_start + lay.robot_dof_count] = robot_q
    if robot_qd is not None:
        qd[sel, lay.robot_qd_start : lay.robot_qd_start + lay.robot_dof_count] = robot_qd
    if box_position is not None:
        origin = env.scene.env_origin.numpy()[sel]
        q[sel, lay.box_q_start : lay.box_q_start + 3] = origin + np.asarray(box_position)
    if box_velocity is not None:
        qd[sel, lay.box_qd_start : lay.box_qd_start + 3] = np.asarray(box_velocity)
        qd[sel, lay.box_qd_start + 3 : lay.box_qd_start + 6] = 0.0
    views["joint_q"].assign(q)
    views["joint_qd"].assign(qd)
    newton.eval_fk(env.model, env.state.joint_q, env.state.joint_qd, env.state)
    env._observe()


def evaluate_safety(env) -> torch.Tensor:
    """Evaluate the constraints on the env's current state without stepping; returns the per-world bitmask.

    Contact forces are those of the last simulated step. The result is also folded into the running
    episodes' accumulators.
    """
    with wp.ScopedDevice(env._wp_device):
        env.safety.evaluate(env.scene)
    return wp.to_torch(env.safety.mask)
