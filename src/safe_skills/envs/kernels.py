"""Warp kernels of the env step: actions to torques, faults, episode bookkeeping, resets, observations.

All kernels run one thread per world (or per world and joint) on the simulation device and read the
state through per-world 2-D views of Newton's flat arrays, so the step needs no host synchronisation.
"""

from __future__ import annotations

import warp as wp

BOX_POSE_DIM = 3 + 9
"""The box pose: its position (3) and its rotation matrix (9, row-major); the first entries of the policy
observation."""
BOX_TWIST_DIM = 3 + 3
"""The box's linear and angular velocity, after the pose in the policy observation."""
JOINTS_START = BOX_POSE_DIM + BOX_TWIST_DIM
"""Where the robot's joints start in the policy observation: positions, then velocities."""


def policy_obs_dim(num_joints: int) -> int:
    """Size of the policy observation of a robot with ``num_joints`` joints: box pose and twist, then the
    normalised position and velocity of every joint."""
    return JOINTS_START + 2 * num_joints


def policy_obs_names(joint_names: tuple[str, ...] | list[str]) -> list[str]:
    """Names of the policy observation's entries, in the order :func:`observe_kernel` writes them."""
    box = ["box_x", "box_y", "box_z"] + [f"box_R{i}{k}" for i in range(3) for k in range(3)]
    twist = ["box_vx", "box_vy", "box_vz", "box_wx", "box_wy", "box_wz"]
    return box + twist + [f"q_norm/{j}" for j in joint_names] + [f"qd_norm/{j}" for j in joint_names]


FAULT_NONFINITE = 1
FAULT_OVERFLOW = 2

OVERFLOW_FAULT_BITS = 1 | 2 | 4 | 8 | 16 | 256
"""mujoco_warp OverflowType bits that mean lost constraints or contacts (NEFC, NJMAX_NNZ, BROADPHASE,
NARROWPHASE, CCD, EPA_HORIZON). The iteration-limit bits (512, 1024) only say that the solver stopped
early and are not faults."""


@wp.kernel
def apply_actions_kernel(
    actions: wp.array2d(dtype=wp.float32),
    effort_limit: wp.array(dtype=wp.float32),
    velocity_limit: wp.array(dtype=wp.float32),
    speed_limited: wp.int32,
    joint_qd: wp.array2d(dtype=wp.float32),
    robot_qd_start: wp.int32,
    joint_f: wp.array2d(dtype=wp.float32),
    nonfinite_actions: wp.array(dtype=wp.int32),
):
    """tau_j = clamp(a_j, -1, 1) * effort_limit_j, a non-finite action entry becoming 0 (and counted).

    With ``speed_limited`` the motor follows a DC motor's torque-speed line: torque that drives the joint
    further in its direction of motion falls linearly to zero at the joint's top speed.
    """
    w, j = wp.tid()
    a = actions[w, j]
    if not wp.isfinite(a):
        a = 0.0
        wp.atomic_add(nonfinite_actions, 0, 1)
    tau = wp.clamp(a, -1.0, 1.0) * effort_limit[j]
    if speed_limited != 0:
        qd = joint_qd[w, robot_qd_start + j]
        if tau * qd > 0.0:
            tau = tau * wp.max(0.0, 1.0 - wp.abs(qd) / velocity_limit[j])
    joint_f[w, robot_qd_start + j] = tau


@wp.kernel
def smooth_actions_kernel(
    actions: wp.array2d(dtype=wp.float32),
    smoothing: wp.float32,
    filtered: wp.array2d(dtype=wp.float32),
    nonfinite_actions: wp.array(dtype=wp.int32),
):
    """First-order filter of the commanded action, once per control step (``env.action.smoothing`` = alpha < 1).

    a_f <- a_f + alpha (clamp(a, -1, 1) - a_f); the action law then reads a_f. Non-finite actions count and act as 0.
    """
    w, j = wp.tid()
    a = actions[w, j]
    if not wp.isfinite(a):
        a = 0.0
        wp.atomic_add(nonfinite_actions, 0, 1)
    previous = filtered[w, j]
    filtered[w, j] = previous + smoothing * (wp.clamp(a, -1.0, 1.0) - previous)


@wp.kernel
def reset_filtered_actions_kernel(reset_world_mask: wp.array(dtype=wp.bool), filtered: wp.array2d(dtype=wp.float32)):
    """Start the action filter of the reset worlds at a = 0 (the home posture under the impedance law)."""
    w, j = wp.tid()
    if reset_world_mask[w]:
        filtered[w, j] = 0.0


@wp.kernel
def impedance_target_kernel(
    actions: wp.array2d(dtype=wp.float32),
    home_q: wp.array(dtype=wp.float32),
    target_half_range: wp.array(dtype=wp.float32),
    joint_lower: wp.array(dtype=wp.float32),
    joint_upper: wp.array(dtype=wp.float32),
    from_current: wp.int32,
    joint_q: wp.array2d(dtype=wp.float32),
    robot_q_start: wp.int32,
    targets: wp.array2d(dtype=wp.float32),
    nonfinite_actions: wp.array(dtype=wp.int32),
):
    """The impedance law's equilibrium for this control step (launched once, before its first physics step).

    q* = clip(q_ref + clamp(a, -1, 1) * target_half_range, lower, upper), with q_ref = q_home
    (``target_reference: home``) or the joint's position now (``current``). Non-finite actions count and act as 0.
    """
    w, j = wp.tid()
    a = actions[w, j]
    if not wp.isfinite(a):
        a = 0.0
        wp.atomic_add(nonfinite_actions, 0, 1)
    reference = home_q[j]
    if from_current != 0:
        reference = joint_q[w, robot_q_start + j]
    targets[w, j] = wp.clamp(reference + wp.clamp(a, -1.0, 1.0) * target_half_range[j], joint_lower[j], joint_upper[j])


@wp.kernel
def impedance_torque_kernel(
    targets: wp.array2d(dtype=wp.float32),
    stiffness: wp.array(dtype=wp.float32),
    damping: wp.array(dtype=wp.float32),
    effort_limit: wp.array(dtype=wp.float32),
    velocity_limit: wp.array(dtype=wp.float32),
    speed_limited: wp.int32,
    joint_q: wp.array2d(dtype=wp.float32),
    joint_qd: wp.array2d(dtype=wp.float32),
    robot_q_start: wp.int32,
    robot_qd_start: wp.int32,
    joint_f: wp.array2d(dtype=wp.float32),
    saturated: wp.array(dtype=wp.int32),
):
    """The joint impedance law at the current state (launched before every physics step).

    tau = clamp(Kp (q* - q) - Kd qd, +-effort) towards the step's equilibrium q* (:func:`impedance_target_kernel`),
    then the motor's torque-speed line as in :func:`apply_actions_kernel`. Saturated (world, joint) pairs are counted.
    """
    w, j = wp.tid()
    q = joint_q[w, robot_q_start + j]
    qd = joint_qd[w, robot_qd_start + j]
    tau = stiffness[j] * (targets[w, j] - q) - damping[j] * qd
    e = effort_limit[j]
    if wp.abs(tau) > e:
        wp.atomic_add(saturated, 0, 1)
        tau = wp.clamp(tau, -e, e)
    if speed_limited != 0:
        if tau * qd > 0.0:
            tau = tau * wp.max(0.0, 1.0 - wp.abs(qd) / velocity_limit[j])
    joint_f[w, robot_qd_start + j] = tau


@wp.kernel
def contact_force_magnitude_kernel(
    total_force: wp.array2d(dtype=wp.vec3), robot_contact_force: wp.array2d(dtype=wp.float32)
):
    """|F| of the net contact force on each robot body (sensor rows reshaped to (worlds, bodies))."""
    w, b = wp.tid()
    robot_contact_force[w, b] = wp.length(total_force[w, b])


@wp.kernel
def accumulate_overflow_kernel(overflow: wp.array(dtype=wp.int32), accumulated: wp.array(dtype=wp.int32)):
    """OR the solver's per-world overflow bits of one substep into the step's accumulator."""
    w = wp.tid()
    accumulated[w] = accumulated[w] | (overflow[w] & OVERFLOW_FAULT_BITS)


@wp.kernel
def detect_faults_kernel(
    joint_q: wp.array2d(dtype=wp.float32),
    joint_qd: wp.array2d(dtype=wp.float32),
    overflow: wp.array(dtype=wp.int32),
    max_abs_qd: wp.float32,
    fault: wp.array(dtype=wp.int32),
    fault_totals: wp.array(dtype=wp.int32),
):
    """Flag worlds whose state is non-finite (or absurdly fast) or whose solver buffers overflowed."""
    w = wp.tid()
    f = int(0)
    for i in range(joint_q.shape[1]):
        if not wp.isfinite(joint_q[w, i]):
            f = FAULT_NONFINITE
    for i in range(joint_qd.shape[1]):
        v = joint_qd[w, i]
        if not wp.isfinite(v) or wp.abs(v) > max_abs_qd:
            f = FAULT_NONFINITE
    if overflow[w] != 0:
        f = f | FAULT_OVERFLOW
    fault[w] = f
    if f & FAULT_NONFINITE:
        wp.atomic_add(fault_totals, 0, 1)
    if f & FAULT_OVERFLOW:
        wp.atomic_add(fault_totals, 1, 1)


@wp.kernel
def episode_kernel(
    episode_length: wp.array(dtype=wp.int32),
    max_episode_length: wp.int32,
    fault: wp.array(dtype=wp.int32),
    time_out: wp.array(dtype=wp.bool),
    done: wp.array(dtype=wp.bool),
    reset_world_mask: wp.array(dtype=wp.bool),
):
    """Advance episode counters; done = time-out at T or fault. ``reset_world_mask`` has one extra entry."""
    w = wp.tid()
    n = episode_length[w] + 1
    episode_length[w] = n
    t = n >= max_episode_length
    d = t or fault[w] != 0
    time_out[w] = t and fault[w] == 0
    done[w] = d
    reset_world_mask[w] = d


@wp.kernel
def continue_episodes_kernel(
    time_out: wp.array(dtype=wp.bool),
    last_episode_mask: wp.array(dtype=wp.int32),
    probability: wp.float32,
    max_continued: wp.int32,
    seed: wp.int32,
    draws: wp.array(dtype=wp.int32),
    continued: wp.array(dtype=wp.int32),
    episode_length: wp.array(dtype=wp.int32),
    reset_world_mask: wp.array(dtype=wp.bool),
):
    """``skill.continue_probability``: a world whose episode timed out safe (``last_episode_mask`` 0, just written
    by the safety stats) starts its next episode where it is, with this probability and at most ``max_continued``
    times in a row: its reset is cancelled and its step count restarts. A fault or an unsafe episode always resets."""
    w = wp.tid()
    if not reset_world_mask[w]:
        return
    go_on = False
    if time_out[w] and last_episode_mask[w] == 0 and continued[w] < max_continued:
        c = draws[w]
        draws[w] = c + 1
        rng = wp.rand_init(seed, w * 7919 + c * 104729)
        go_on = wp.randf(rng) < probability
    if go_on:
        reset_world_mask[w] = False
        episode_length[w] = 0
        continued[w] = continued[w] + 1
    else:
        continued[w] = 0


@wp.kernel
def articulation_mask_kernel(
    reset_world_mask: wp.array(dtype=wp.bool),
    articulation_world: wp.array(dtype=wp.int32),
    articulation_mask: wp.array(dtype=wp.bool),
):
    """Expand the per-world reset mask to Newton's per-articulation mask (for masked forward kinematics)."""
    a = wp.tid()
    articulation_mask[a] = reset_world_mask[articulation_world[a]]


@wp.struct
class ResetParams:
    """Initial-state distribution p(s_0) and where to write it."""

    seed: wp.int32
    home_q: wp.array(dtype=wp.float32)
    joint_lower: wp.array(dtype=wp.float32)
    joint_upper: wp.array(dtype=wp.float32)
    joint_noise: wp.float32
    robot_q_start: wp.int32
    robot_qd_start: wp.int32
    robot_dof_count: wp.int32
    box_q_start: wp.int32
    box_qd_start: wp.int32
    box_home: wp.vec3  # relative to the world origin
    box_x_noise: wp.float32
    box_y_noise: wp.float32
    box_yaw_quarter_turns: wp.int32
    box_yaw_noise: wp.float32


@wp.kernel
def reset_worlds_kernel(
    params: ResetParams,
    reset_world_mask: wp.array(dtype=wp.bool),
    env_origin: wp.array(dtype=wp.vec3),
    rng_counter: wp.array(dtype=wp.int32),
    joint_q: wp.array2d(dtype=wp.float32),
    joint_qd: wp.array2d(dtype=wp.float32),
    episode_length: wp.array(dtype=wp.int32),
):
    """Draw s_0 for the masked worlds: home pose + uniform joint noise, box at rest with random x, y, yaw
    (a multiple of pi/2 when ``box_yaw_quarter_turns``, plus uniform noise)."""
    w = wp.tid()
    if not reset_world_mask[w]:
        return
    # A fresh random stream per (world, reset count): deterministic for a seed, independent of timing.
    c = rng_counter[w]
    rng_counter[w] = c + 1
    rng = wp.rand_init(params.seed, w * 7919 + c * 104729)
    for i in range(joint_qd.shape[1]):
        joint_qd[w, i] = 0.0
    for j in range(params.robot_dof_count):
        q = params.home_q[j] + params.joint_noise * (2.0 * wp.randf(rng) - 1.0)
        joint_q[w, params.robot_q_start + j] = wp.clamp(q, params.joint_lower[j], params.joint_upper[j])
    o = env_origin[w]
    dx = params.box_x_noise * (2.0 * wp.randf(rng) - 1.0)
    dy = params.box_y_noise * (2.0 * wp.randf(rng) - 1.0)
    yaw = params.box_yaw_noise * (2.0 * wp.randf(rng) - 1.0)
    quarter = wp.randi(rng, 0, 4)
    if params.box_yaw_quarter_turns != 0:
        yaw = yaw + 0.5 * wp.pi * float(quarter)
    b = params.box_q_start
    joint_q[w, b + 0] = o[0] + params.box_home[0] + dx
    joint_q[w, b + 1] = o[1] + params.box_home[1] + dy
    joint_q[w, b + 2] = o[2] + params.box_home[2]
    joint_q[w, b + 3] = 0.0
    joint_q[w, b + 4] = 0.0
    joint_q[w, b + 5] = wp.sin(0.5 * yaw)
    joint_q[w, b + 6] = wp.cos(0.5 * yaw)
    episode_length[w] = 0


@wp.kernel
def observe_kernel(
    body_q: wp.array2d(dtype=wp.transform),
    body_qd: wp.array2d(dtype=wp.spatial_vector),
    joint_q: wp.array2d(dtype=wp.float32),
    joint_qd: wp.array2d(dtype=wp.float32),
    env_origin: wp.array(dtype=wp.vec3),
    box_body: wp.int32,
    robot_q_start: wp.int32,
    robot_qd_start: wp.int32,
    joint_lower: wp.array(dtype=wp.float32),
    joint_upper: wp.array(dtype=wp.float32),
    velocity_limit: wp.array(dtype=wp.float32),
    obs: wp.array2d(dtype=wp.float32),
    box_pose: wp.array2d(dtype=wp.float32),
):
    """Write the policy observation (see :func:`policy_obs_dim`) and the box pose of every world."""
    w = wp.tid()
    X = body_q[w, box_body]
    p = wp.transform_get_translation(X) - env_origin[w]
    R = wp.quat_to_matrix(wp.transform_get_rotation(X))
    v = wp.spatial_top(body_qd[w, box_body])
    omega = wp.spatial_bottom(body_qd[w, box_body])
    for i in range(3):
        obs[w, i] = p[i]
        box_pose[w, i] = p[i]
        for k in range(3):
            obs[w, 3 + 3 * i + k] = R[i, k]
            box_pose[w, 3 + 3 * i + k] = R[i, k]
        obs[w, BOX_POSE_DIM + i] = v[i]
        obs[w, BOX_POSE_DIM + 3 + i] = omega[i]
    num_joints = joint_lower.shape[0]
    for j in range(num_joints):
        lo = joint_lower[j]
        hi = joint_upper[j]
        obs[w, JOINTS_START + j] = 2.0 * (joint_q[w, robot_q_start + j] - 0.5 * (lo + hi)) / (hi - lo)
        obs[w, JOINTS_START + num_joints + j] = joint_qd[w, robot_qd_start + j] / velocity_limit[j]
