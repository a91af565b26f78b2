"""Warp kernels of the point-mass testbed: dynamics with in-kernel safety checks, resets, observations."""

from __future__ import annotations

import warp as wp

OBS_DIM = 4
"""Policy observation: position (2, m) and velocity (2, m/s)."""

REGION_BIT = 0
SPEED_BIT = 1


@wp.struct
class PointMassParams:
    """Dynamics, constraints and the reset distribution."""

    seed: wp.int32
    dt: wp.float32  # integration step (control_dt / substeps)
    substeps: wp.int32
    force_gain: wp.float32
    damping: wp.float32
    region_enabled: wp.int32
    radius: wp.float32
    speed_enabled: wp.int32
    max_speed: wp.float32
    reset_radius: wp.float32


@wp.kernel
def step_kernel(
    params: PointMassParams,
    actions: wp.array2d(dtype=wp.float32),
    position: wp.array(dtype=wp.vec2),
    velocity: wp.array(dtype=wp.vec2),
    mask: wp.array(dtype=wp.int32),
    nonfinite_actions: wp.array(dtype=wp.int32),
):
    """Semi-implicit Euler on dv/dt = F a - c v; OR a constraint's bit into ``mask`` at any violating substep."""
    w = wp.tid()
    ax = actions[w, 0]
    ay = actions[w, 1]
    if not wp.isfinite(ax) or not wp.isfinite(ay):
        ax = 0.0
        ay = 0.0
        wp.atomic_add(nonfinite_actions, 0, 1)
    a = wp.vec2(wp.clamp(ax, -1.0, 1.0), wp.clamp(ay, -1.0, 1.0))
    p = position[w]
    v = velocity[w]
    m = mask[w]
    for _ in range(params.substeps):
        v = v + params.dt * (params.force_gain * a - params.damping * v)
        p = p + params.dt * v
        if params.region_enabled != 0 and wp.length(p) > params.radius:
            m = m | (1 << REGION_BIT)
        if params.speed_enabled != 0 and wp.length(v) > params.max_speed:
            m = m | (1 << SPEED_BIT)
    position[w] = p
    velocity[w] = v
    mask[w] = m


@wp.kernel
def episode_kernel(
    episode_length: wp.array(dtype=wp.int32),
    max_episode_length: wp.int32,
    time_out: wp.array(dtype=wp.bool),
    done: wp.array(dtype=wp.bool),
    reset_world_mask: wp.array(dtype=wp.bool),
):
    """Advance the episode counters; an episode ends only by its time-out at T."""
    w = wp.tid()
    n = episode_length[w] + 1
    episode_length[w] = n
    t = n >= max_episode_length
    time_out[w] = t
    done[w] = t
    reset_world_mask[w] = t


@wp.kernel
def reset_kernel(
    params: PointMassParams,
    reset_world_mask: wp.array(dtype=wp.bool),
    rng_counter: wp.array(dtype=wp.int32),
    position: wp.array(dtype=wp.vec2),
    velocity: wp.array(dtype=wp.vec2),
    episode_length: wp.array(dtype=wp.int32),
):
    """s_0 of the masked worlds: uniform in the reset disk, at rest."""
    w = wp.tid()
    if not reset_world_mask[w]:
        return
    c = rng_counter[w]
    rng_counter[w] = c + 1
    rng = wp.rand_init(params.seed, w * 7919 + c * 104729)
    r = params.reset_radius * wp.sqrt(wp.randf(rng))
    angle = 2.0 * wp.pi * wp.randf(rng)
    position[w] = wp.vec2(r * wp.cos(angle), r * wp.sin(angle))
    velocity[w] = wp.vec2(0.0, 0.0)
    episode_length[w] = 0


@wp.kernel
def observe_kernel(
    position: wp.array(dtype=wp.vec2),
    velocity: wp.array(dtype=wp.vec2),
    obs: wp.array2d(dtype=wp.float32),
    discovery: wp.array2d(dtype=wp.float32),
):
    """obs = [p, v]; the discriminator sees p."""
    w = wp.tid()
    p = position[w]
    v = velocity[w]
    obs[w, 0] = p[0]
    obs[w, 1] = p[1]
    obs[w, 2] = v[0]
    obs[w, 3] = v[1]
    discovery[w, 0] = p[0]
    discovery[w, 1] = p[1]
