"""The point-mass testbed: a known-answer env for safe skill discovery, on Warp like the AMBIDEX scene.

A point in the plane is pushed by a bounded force against drag (see :class:`PointMassCfg`). Two
constraints, both checked in the step kernel at every integration substep: stay inside a disk, and stay
below a speed limit. Plain skill discovery (LSD) rewards distance, so its skills cross the disk at top
speed; skills that brake before the edge and keep under the limit exist and still spread in every
direction. It runs 1024 worlds on a laptop CPU in minutes, so an algorithm can be judged there first.
"""

from __future__ import annotations

import numpy as np
import torch
import warp as wp
from tensordict import TensorDict

from safe_skills.envs.pointmass import kernels as K
from safe_skills.envs.pointmass.cfg import PointMassCfg
from safe_skills.envs.safety.episode_stats import EpisodeSafetyStats
from safe_skills.envs.warp_vec_env import WarpVecEnv

CONSTRAINT_NAMES = ("region", "speed")


def default_num_envs(device: str) -> int:
    """The world count used when ``env.num_envs`` is not set: 4096 on CUDA, 1024 on the CPU."""
    return 4096 if str(device).startswith("cuda") else 1024


class PointMassEnv(WarpVecEnv):
    """N worlds of the 2-D point mass (rsl-rl-lib VecEnv contract; resets inside the step).

    Observation groups: ``policy`` (4: position, velocity) and ``position`` (2, the discriminator's input).
    ``extras`` hold ``time_outs``, ``unsafe`` (I(s_{t+1})), ``constraint_mask``, ``next_state`` and
    ``next_position`` (s_{t+1} before the auto-reset) and ``log``, as :class:`AmbidexBoxEnv`'s do.
    """

    discovery_group = "position"

    def __init__(self, cfg: PointMassCfg, device: str = "cpu", seed: int = 0) -> None:
        self.cfg = cfg
        self.num_envs = cfg.num_envs or default_num_envs(device)
        self.num_actions = 2
        self.max_episode_length = cfg.episode_length
        self.control_dt = cfg.control_dt
        self.seed = int(seed)
        self._init_device(device, cfg.cuda_graph)
        n, dev = self.num_envs, self._wp_device
        s = cfg.safety
        p = K.PointMassParams()
        p.seed, p.dt, p.substeps = self.seed, cfg.control_dt / cfg.substeps, cfg.substeps
        p.force_gain, p.damping = cfg.force_gain, cfg.damping
        p.region_enabled, p.radius = int(s.region.enabled), s.region.radius
        p.speed_enabled, p.max_speed = int(s.speed.enabled), s.speed.max_speed
        p.reset_radius = cfg.reset_radius
        self._params = p
        enabled = [name for name in CONSTRAINT_NAMES if getattr(s, name).enabled]
        self.safety = EpisodeSafetyStats(list(CONSTRAINT_NAMES), enabled, n, dev)

        def zeros(shape, dtype=wp.float32):
            return wp.zeros(shape, dtype=dtype, device=dev)

        self._actions = zeros((n, 2))
        self._position = zeros(n, wp.vec2)
        self._velocity = zeros(n, wp.vec2)
        self._rng_counter = zeros(n, wp.int32)
        self._episode_length = zeros(n, wp.int32)
        self._time_out = zeros(n, wp.bool)
        self._done = zeros(n, wp.bool)
        self._reset_world_mask = zeros(n, wp.bool)
        self._nonfinite_actions = zeros(1, wp.int32)
        self._obs, self._next_obs = zeros((n, K.OBS_DIM)), zeros((n, K.OBS_DIM))
        self._disc, self._next_disc = zeros((n, 2)), zeros((n, 2))
        t = wp.to_torch
        self._actions_t, self._episode_length_t = t(self._actions), t(self._episode_length)
        self._reset_world_mask_t, self._done_t, self._time_out_t = t(self._reset_world_mask), t(self._done), \
            t(self._time_out)
        self._nonfinite_actions_t = t(self._nonfinite_actions)
        self._rewards_t = torch.zeros(n, device=self._torch_device)
        self._observations = TensorDict({"policy": t(self._obs), "position": t(self._disc)}, batch_size=[n],
                                        device=self._torch_device)
        self._extras_static = {
            "time_outs": self._time_out_t, "unsafe": self.safety.torch["unsafe"],
            "constraint_mask": self.safety.torch["mask"], "next_state": t(self._next_obs),
            "next_position": t(self._next_disc),
        }
        with wp.ScopedDevice(dev):
            self.reset()

    @property
    def state_dim(self) -> int:
        """Size of the policy observation (the safety critic's state)."""
        return K.OBS_DIM

    def describe_state(self) -> dict:
        """The policy observation's entry names and units (JSON-ready)."""
        return {"names": ["x", "y", "vx", "vy"],
                "meaning": "position (m) relative to the centre of the safe disk, then velocity (m/s)"}

    can_hold = True
    """The point mass has a hold: a PD law on the position where it began (:meth:`hold_actions`)."""
    HOLD_STIFFNESS = 20.0
    """k_p of the hold's PD law (per m): 5 cm from its anchor the point is pushed back at full force."""

    def hold_anchor(self) -> torch.Tensor:
        """(N, 2) each world's present position: where a hold that starts now keeps the point."""
        return wp.to_torch(self._position).clone()

    def hold_actions(self, anchor: torch.Tensor) -> torch.Tensor:
        """(N, 2) the hold's action now: a = clamp(k_p (anchor - p) - k_d v, -1, 1), a PD law whose closed loop
        (dv/dt = force_gain a - damping v) is critically damped at sqrt(force_gain k_p) rad/s; it brakes the point
        at full force and brings it back to ``anchor``."""
        c = self.cfg
        k_p = self.HOLD_STIFFNESS
        k_d = max(0.0, (2.0 * (c.force_gain * k_p) ** 0.5 - c.damping) / c.force_gain)
        p, v = wp.to_torch(self._position), wp.to_torch(self._velocity)
        return (k_p * (anchor - p) - k_d * v).clamp(-1.0, 1.0)

    def describe_actions(self) -> dict:
        """What the env does with an action a = (ax, ay): the force law and its constants (JSON-ready)."""
        c = self.cfg
        return {
            "names": ["ax", "ay"],
            "type": "force",
            "clamp": "each entry is clamped to [-1, 1] first; a non-finite action becomes (0, 0)",
            "law": "dv/dt = force_gain * clamp(a, -1, 1) - damping * v (m/s^2), held over the control step and "
                   "integrated with `substeps` semi-implicit Euler steps of control_dt / substeps",
            "control_hz": 1.0 / c.control_dt,
            "substeps": c.substeps,
            "force_gain": c.force_gain,
            "damping": c.damping,
        }

    def _step_kernels(self) -> None:
        n, dev = self.num_envs, self._wp_device
        self.safety.begin_step()
        wp.launch(K.step_kernel, dim=n, inputs=[self._params, self._actions, self._position, self._velocity,
                                                  self.safety.mask, self._nonfinite_actions], device=dev)
        self.safety.finish_step()  # I(s_{t+1}), with any violation during the step's substeps
        wp.launch(K.episode_kernel, dim=n, inputs=[self._episode_length, self.max_episode_length, self._time_out,
                                                     self._done, self._reset_world_mask], device=dev)
        self.safety.end_episodes(self._done)
        wp.launch(K.observe_kernel, dim=n, inputs=[self._position, self._velocity, self._next_obs, self._next_disc],
                  device=dev)
        self._reset_masked_worlds()
        self._observe()

    def _reset_masked_worlds(self) -> None:
        wp.launch(K.reset_kernel, dim=self.num_envs, inputs=[self._params, self._reset_world_mask, self._rng_counter,
                                                               self._position, self._velocity, self._episode_length],
                  device=self._wp_device)

    def _observe(self) -> None:
        wp.launch(K.observe_kernel, dim=self.num_envs, inputs=[self._position, self._velocity, self._obs, self._disc],
                  device=self._wp_device)

    def _step_extras(self) -> dict:
        log = self.safety.recent_episode_stats()
        log["Faults/nonfinite_actions_total"] = self._nonfinite_actions_t[0].float()
        return {**self._extras_static, "log": log}

    def fault_totals(self) -> dict[str, int]:
        """Counts of isolated faults (host read): only non-finite action entries can occur here."""
        return {"nonfinite_worlds": 0, "overflow_worlds": 0,
                "nonfinite_actions": int(np.asarray(self._nonfinite_actions.numpy())[0])}
