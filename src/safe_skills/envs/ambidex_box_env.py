"""The batched AMBIDEX box environment: N worlds on Newton's SolverMuJoCo, with safety on the device.

It follows rsl-rl-lib's VecEnv contract: ``step(actions)`` returns ``(obs, rewards, dones, extras)``,
resets finished worlds itself, reports truncations in ``extras["time_outs"]`` and metrics in
``extras["log"]``. Everything in a step runs as Warp kernels and torch ops on the simulation device
(captured in one CUDA graph on GPUs), so a step never waits for the host.

Rewards are zero: the skill-discovery reward is computed by the learning algorithm from the box pose
observations, and task wrappers add their own.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
import torch
import warp as wp
from tensordict import TensorDict

import newton
from newton.solvers import SolverMuJoCo
from safe_skills.config_utils import ConfigError
from safe_skills.envs import kernels as K
from safe_skills.envs.ambidex_box_cfg import EnvCfg, SafetyCfg, SimCfg
from safe_skills.envs.safety import SafetyMonitor, SceneView
from safe_skills.envs.scene import build_model, resolve_urdf
from safe_skills.robots.ambidex import HOME_POSE, load_robot_spec

if not os.environ.get("SAFE_SKILLS_WARP_VERBOSE"):
    # Warp prints one line per loaded kernel module otherwise.
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = wp.LOG_WARNING
    else:  # older Warp
        wp.config.quiet = True

MAX_ABS_JOINT_SPEED = 1.0e3
"""A world whose joint speed exceeds this (rad/s or m/s) is treated as diverged and reset."""


def default_num_envs(device: str) -> int:
    """The env count used when ``env.num_envs`` is not set: 4096 on CUDA, 16 on the CPU."""
    return 4096 if str(device).startswith("cuda") else 16


class AmbidexBoxEnv:
    """N worlds of the 14-DoF force-controlled AMBIDEX-like robot, a table and a free box.

    Observation groups (``TensorDict`` with ``batch_size=[num_envs]``):

    - ``policy`` (46): box position (3, m, relative to the world origin), box rotation matrix (9, row
      major), box linear (3, m/s) and angular (3, rad/s) velocity, joint positions normalised to [-1, 1]
      over their ranges (14) and joint velocities divided by their speed limits (14);
    - ``box_pose`` (12): the box position and rotation matrix, the skill discriminator's input.

    ``extras`` of a step hold, besides rsl-rl-lib's ``time_outs`` and ``log``: ``unsafe`` (I(s_{t+1}) as
    float), ``constraint_mask`` (its per-constraint bits), and ``next_state``/``next_box_pose``, the policy
    observation and box pose of s_{t+1} *before* the auto-reset (they differ from ``obs`` where ``done``).

    The returned tensors are the env's own buffers, overwritten by the next step.
    """

    def __init__(
        self,
        env_cfg: EnvCfg,
        sim_cfg: SimCfg,
        safety_cfg: SafetyCfg,
        device: str = "cpu",
        seed: int = 0,
    ) -> None:
        self.cfg = env_cfg
        self.sim_cfg = sim_cfg
        self.safety_cfg = safety_cfg
        self.device = str(device)
        self.num_envs = env_cfg.num_envs or default_num_envs(self.device)
        self.max_episode_length = env_cfg.episode_length
        self.control_dt = 1.0 / env_cfg.control_hz
        self.physics_dt = self.control_dt / sim_cfg.substeps
        self.seed = int(seed)
        self.spec = load_robot_spec(resolve_urdf(env_cfg.urdf))
        self.num_actions = len(self.spec.joint_names)
        home = np.asarray(env_cfg.home_pose if env_cfg.home_pose is not None else HOME_POSE, dtype=np.float64)
        outside = np.flatnonzero((home < self.spec.lower) | (home > self.spec.upper))
        if outside.size:
            names = [self.spec.joint_names[i] for i in outside]
            raise ConfigError(f"env.home_pose puts {names} outside their joint ranges")
        self.home_pose = home

        self._wp_device = wp.get_device(self.device)
        self._torch_device = torch.device(self.device)
        if self._wp_device.is_cuda:
            self._share_stream_with_torch()

        with wp.ScopedDevice(self._wp_device):
            self._build()
            self._allocate()
            self.reset()
        self._graph = None
        self._use_graph = self._wp_device.is_cuda and sim_cfg.cuda_graph

    # ------------------------------------------------------------------------------------------
    # construction

    def _build(self) -> None:
        n = self.num_envs
        self.model, self.layout = build_model(self.cfg, self.sim_cfg, self.spec, n, self.device)
        sim = self.sim_cfg
        self.solver = SolverMuJoCo(
            self.model,
            use_mujoco_cpu=False,
            separate_worlds=True,
            njmax=sim.njmax,
            nconmax=sim.nconmax,
            iterations=sim.iterations,
            ls_iterations=sim.ls_iterations,
            solver=sim.solver,
            integrator=sim.integrator,
            cone=sim.cone,
        )
        import mujoco_warp as mjw

        # Warn (printf from kernels) only about real overflows, not about hitting the iteration limit.
        quiet = mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS
        self.solver.mjw_model.opt.warn_overflow = int(mjw.OverflowType.ALL & ~quiet)
        self._state_a = self.model.state()
        self._state_b = self.model.state()
        self.state = self._state_a
        self.control = self.model.control()
        self.collision_pipeline = newton.CollisionPipeline(
            self.model, rigid_contact_max=self.solver.get_max_contact_count(), soft_contact_max=0
        )
        self.contacts = self.collision_pipeline.contacts()
        lay = self.layout
        robot_bodies = [w * lay.bodies_per_world + b for w in range(n) for b in lay.robot_bodies]
        self.contact_sensor = newton.sensors.SensorContact(
            self.model, sensing_bodies=robot_bodies, measure_total=True, request_contact_attributes=False
        )
        kinds = set(self.contact_sensor.solver_observable_kinds) | {SolverMuJoCo.ObservableKind.OVERFLOW}
        self.observables = self.solver.observables(kinds, contacts=self.contacts)

    def _allocate(self) -> None:
        n, lay, dev = self.num_envs, self.layout, self._wp_device
        f32 = np.float32

        def arr(values: np.ndarray, dtype: Any = wp.float32) -> wp.array:
            return wp.array(np.asarray(values, dtype=f32 if dtype == wp.float32 else None), dtype=dtype, device=dev)

        self._joint_lower = arr(self.spec.lower)
        self._joint_upper = arr(self.spec.upper)
        self._velocity_limit = arr(self.spec.velocity_limit)
        self._effort_limit = arr(self.spec.effort_limit)
        self._pad_bodies = wp.array(np.asarray(lay.pad_bodies, dtype=np.int32), dtype=wp.int32, device=dev)

        # per-world 2-D views of Newton's flat arrays (zero-copy)
        def views(state: newton.State) -> dict[str, wp.array]:
            return {
                "joint_q": state.joint_q.reshape((n, lay.coords_per_world)),
                "joint_qd": state.joint_qd.reshape((n, lay.dofs_per_world)),
                "body_q": state.body_q.reshape((n, lay.bodies_per_world)),
                "body_qd": state.body_qd.reshape((n, lay.bodies_per_world)),
            }

        self._views = views(self._state_a)
        self._joint_f = self.control.joint_f.reshape((n, lay.dofs_per_world))

        newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self._state_a)
        torso = self._views["body_q"].numpy()[:, 0, :3]
        self._env_origin = wp.array(torso.astype(f32), dtype=wp.vec3, device=dev)

        self._robot_contact_force = wp.zeros((n, len(lay.robot_bodies)), dtype=wp.float32, device=dev)
        self._total_force_view = self.contact_sensor.total_force.reshape((n, len(lay.robot_bodies)))
        sensed = np.asarray(self.contact_sensor.sensing_indices if hasattr(self.contact_sensor, "sensing_indices") else [])
        expected = np.array([w * lay.bodies_per_world + b for w in range(n) for b in lay.robot_bodies])
        if sensed.size and not np.array_equal(np.asarray(sensed).ravel(), expected):
            raise RuntimeError("contact sensor rows are not ordered world-major by body index")

        self.scene = SceneView()
        self.scene.joint_q = self._views["joint_q"]
        self.scene.joint_qd = self._views["joint_qd"]
        self.scene.body_q = self._views["body_q"]
        self.scene.body_qd = self._views["body_qd"]
        self.scene.robot_contact_force = self._robot_contact_force
        self.scene.env_origin = self._env_origin
        self.scene.robot_q_start = lay.robot_q_start
        self.scene.robot_qd_start = lay.robot_qd_start
        self.scene.robot_dof_count = lay.robot_dof_count
        self.scene.joint_lower = self._joint_lower
        self.scene.joint_upper = self._joint_upper
        self.scene.pad_bodies = self._pad_bodies
        self.scene.box_body = lay.box_body

        self.safety = SafetyMonitor(self.safety_cfg, n, dev)

        reset = self.cfg.reset
        self._reset_params = K.ResetParams()
        self._reset_params.seed = self.seed
        self._reset_params.home_q = arr(self.home_pose)
        self._reset_params.joint_lower = self._joint_lower
        self._reset_params.joint_upper = self._joint_upper
        self._reset_params.joint_noise = reset.joint_noise
        self._reset_params.robot_q_start = lay.robot_q_start
        self._reset_params.robot_qd_start = lay.robot_qd_start
        self._reset_params.robot_dof_count = lay.robot_dof_count
        self._reset_params.box_q_start = lay.box_q_start
        self._reset_params.box_qd_start = lay.box_qd_start
        self._reset_params.box_home = wp.vec3(self.cfg.box.home_x, self.cfg.box.home_y, lay.box_rest_z)
        self._reset_params.box_xy_noise = reset.box_xy_noise
        self._reset_params.box_yaw_range = reset.box_yaw_range

        zeros = lambda shape, dtype: wp.zeros(shape, dtype=dtype, device=dev)  # noqa: E731
        self._actions = zeros((n, self.num_actions), wp.float32)
        self._rng_counter = zeros(n, wp.int32)
        self._episode_length = zeros(n, wp.int32)
        self._fault = zeros(n, wp.int32)
        self._overflow = zeros(n, wp.int32)
        self._time_out = zeros(n, wp.bool)
        self._done = zeros(n, wp.bool)
        self._reset_world_mask = zeros(n + 1, wp.bool)  # last entry: global world -1, never reset
        self._articulation_mask = zeros(self.model.articulation_count, wp.bool)
        self._fault_totals = zeros(2, wp.int32)  # [non-finite, overflow]
        self._nonfinite_actions = zeros(1, wp.int32)
        self._obs = zeros((n, K.OBS_DIM), wp.float32)
        self._box_pose = zeros((n, K.BOX_POSE_DIM), wp.float32)
        self._next_obs = zeros((n, K.OBS_DIM), wp.float32)
        self._next_box_pose = zeros((n, K.BOX_POSE_DIM), wp.float32)

        t = wp.to_torch
        self._actions_t = t(self._actions)
        self._episode_length_t = t(self._episode_length)
        self._obs_t = t(self._obs)
        self._box_pose_t = t(self._box_pose)
        self._next_obs_t = t(self._next_obs)
        self._next_box_pose_t = t(self._next_box_pose)
        self._time_out_t = t(self._time_out)
        self._done_t = t(self._done)
        self._fault_t = t(self._fault)
        self._fault_totals_t = t(self._fault_totals)
        self._nonfinite_actions_t = t(self._nonfinite_actions)
        self._reset_world_mask_t = t(self._reset_world_mask)
        self._rewards_t = torch.zeros(n, device=self._torch_device)
        self._observations = TensorDict(
            {"policy": self._obs_t, "box_pose": self._box_pose_t}, batch_size=[n], device=self._torch_device
        )

    # ------------------------------------------------------------------------------------------
    # VecEnv interface

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Steps taken in the running episode of each world (int32, on the env device)."""
        return self._episode_length_t

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl-rl-lib assigns random start lengths; copy them into the device buffer the kernels use.
        self._episode_length_t.copy_(value.to(self._episode_length_t.dtype))

    @property
    def unwrapped(self) -> AmbidexBoxEnv:
        """This env (for wrappers that look for the innermost env)."""
        return self

    def get_observations(self) -> TensorDict:
        """A copy of the current observations (no simulation step); the env's own buffers change in place."""
        return self._observations.clone()

    def _share_stream_with_torch(self) -> None:
        """Put Warp and torch on one capturable stream, so their work is ordered without host syncs.

        torch's default is the legacy null stream, which CUDA graphs cannot capture; in that case a new
        stream becomes torch's current stream for this thread (after one synchronisation, here at build).
        """
        stream = torch.cuda.current_stream(self._torch_device)
        if stream.cuda_stream == 0:
            torch.cuda.synchronize(self._torch_device)
            stream = torch.cuda.Stream(device=self._torch_device)
            torch.cuda.set_stream(stream)
        wp.set_stream(wp.stream_from_torch(stream), device=self._wp_device)

    def reset(self, env_mask: torch.Tensor | None = None) -> TensorDict:
        """Draw new initial states for the worlds in ``env_mask`` (bool, per world; all when ``None``).

        The running episodes of those worlds are discarded without being counted in the safety stats.
        """
        with wp.ScopedDevice(self._wp_device):
            if env_mask is None:
                self._reset_world_mask_t[: self.num_envs] = True
            else:
                mask = torch.as_tensor(env_mask, device=self._torch_device, dtype=torch.bool)
                if mask.shape != (self.num_envs,):
                    raise ValueError(f"env_mask must have shape ({self.num_envs},), got {tuple(mask.shape)}")
                self._reset_world_mask_t[: self.num_envs] = mask
            self._reset_world_mask_t[self.num_envs] = False
            self.safety.discard_episodes(self._reset_world_mask_t[: self.num_envs])
            self._reset_masked_worlds()
            self._observe()
        return self._observations.clone()

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Apply joint torques ``actions`` in [-1, 1]^14 (scaled by effort limits) for one control step."""
        self._actions_t.copy_(actions)
        with wp.ScopedDevice(self._wp_device):
            if self._use_graph:
                if self._graph is None:
                    self._step_kernels()  # warm up (compiles kernels, allocates solver scratch)
                    with wp.ScopedCapture(device=self._wp_device) as capture:
                        self._step_kernels()
                    self._graph = capture.graph
                else:
                    wp.capture_launch(self._graph)
            else:
                self._step_kernels()
        extras = {
            "time_outs": self._time_out_t,
            "unsafe": wp.to_torch(self.safety.unsafe),
            "constraint_mask": wp.to_torch(self.safety.mask),
            "next_state": self._next_obs_t,
            "next_box_pose": self._next_box_pose_t,
            "log": self._log_metrics(),
        }
        # A copy: rsl-rl-lib keeps the observation passed to act() and stores it only after the next step,
        # which overwrites these buffers in place (and the CUDA graph writes into fixed addresses).
        return self._observations.clone(), self._rewards_t, self._done_t, extras

    # ------------------------------------------------------------------------------------------
    # the step, as a sequence of device launches (capturable)

    def _step_kernels(self) -> None:
        n, dev = self.num_envs, self._wp_device
        wp.launch(
            K.apply_actions_kernel,
            dim=(n, self.num_actions),
            inputs=[
                self._actions,
                self._effort_limit,
                self._velocity_limit,
                int(self.sim_cfg.motor_speed_limit),
                self._views["joint_qd"],
                self.layout.robot_qd_start,
                self._joint_f,
                self._nonfinite_actions,
            ],
            device=dev,
        )
        self._overflow.zero_()
        state_in, state_out = self._state_a, self._state_b
        for _ in range(self.sim_cfg.substeps):
            self.solver.step(
                state_in, state_out, self.control, self.contacts, self.physics_dt, observables=self.observables
            )
            wp.launch(
                K.accumulate_overflow_kernel, dim=n, inputs=[self.observables.overflow, self._overflow], device=dev
            )
            state_in, state_out = state_out, state_in
        if state_in is not self._state_a:  # odd substep count: the result sits in _state_b
            self._state_a.assign(state_in)
        self.contact_sensor.update(None, self.contacts, observables=self.observables)
        wp.launch(
            K.contact_force_magnitude_kernel,
            dim=self._robot_contact_force.shape,
            inputs=[self._total_force_view, self._robot_contact_force],
            device=dev,
        )
        self.safety.evaluate(self.scene)  # I(s_{t+1}) on the state the action led to
        wp.launch(
            K.detect_faults_kernel,
            dim=n,
            inputs=[
                self._views["joint_q"],
                self._views["joint_qd"],
                self._overflow,
                MAX_ABS_JOINT_SPEED,
                self._fault,
                self._fault_totals,
            ],
            device=dev,
        )
        wp.launch(
            K.episode_kernel,
            dim=n,
            inputs=[
                self._episode_length,
                self.max_episode_length,
                self._fault,
                self._time_out,
                self._done,
                self._reset_world_mask,
            ],
            device=dev,
        )
        self.safety.end_episodes(self._done)
        self._observe(self._next_obs, self._next_box_pose)  # s_{t+1} before any reset replaces it
        self._reset_masked_worlds()
        self._observe()

    def _reset_masked_worlds(self) -> None:
        """Write s_0 into the worlds selected by ``_reset_world_mask`` and refresh their body poses."""
        dev = self._wp_device
        self.solver.reset(self._state_a, world_mask=self._reset_world_mask, flags=0)  # clear warm starts
        wp.launch(
            K.reset_worlds_kernel,
            dim=self.num_envs,
            inputs=[
                self._reset_params,
                self._reset_world_mask,
                self._env_origin,
                self._rng_counter,
                self._views["joint_q"],
                self._views["joint_qd"],
                self._episode_length,
            ],
            device=dev,
        )
        wp.launch(
            K.articulation_mask_kernel,
            dim=self.model.articulation_count,
            inputs=[self._reset_world_mask, self.model.articulation_world, self._articulation_mask],
            device=dev,
        )
        newton.eval_fk(
            self.model, self._state_a.joint_q, self._state_a.joint_qd, self._state_a, mask=self._articulation_mask
        )

    def _observe(self, obs: wp.array | None = None, box_pose: wp.array | None = None) -> None:
        lay = self.layout
        wp.launch(
            K.observe_kernel,
            dim=self.num_envs,
            inputs=[
                self._views["body_q"],
                self._views["body_qd"],
                self._views["joint_q"],
                self._views["joint_qd"],
                self._env_origin,
                lay.box_body,
                lay.robot_q_start,
                lay.robot_qd_start,
                self._joint_lower,
                self._joint_upper,
                self._velocity_limit,
                self._obs if obs is None else obs,
                self._box_pose if box_pose is None else box_pose,
            ],
            device=self._wp_device,
        )

    def _log_metrics(self) -> dict[str, torch.Tensor]:
        """Per-step metrics as device tensors (rsl-rl-lib averages them over an iteration)."""
        log = self.safety.recent_episode_stats()
        log["Faults/nonfinite_worlds_total"] = self._fault_totals_t[0].float()
        log["Faults/overflow_worlds_total"] = self._fault_totals_t[1].float()
        log["Faults/nonfinite_actions_total"] = self._nonfinite_actions_t[0].float()
        return log

    # ------------------------------------------------------------------------------------------
    # helpers for users and tests

    def body_positions(self) -> torch.Tensor:
        """(N, bodies_per_world, 3) body origins relative to each world's torso (a device view, copied)."""
        lay = self.layout
        q = wp.to_torch(self._state_a.body_q).reshape(self.num_envs, lay.bodies_per_world, 7)
        return q[..., :3] - wp.to_torch(self._env_origin).unsqueeze(1)

    def skeleton(self) -> dict:
        """World 0's drawing recipe: (parent, child) body pairs of the robot, the box body and its edge."""
        parent = self.model.joint_parent.numpy()[: self.model.joint_count // self.num_envs]
        child = self.model.joint_child.numpy()[: len(parent)]
        robot = set(self.layout.robot_bodies)
        links = [(int(p), int(c)) for p, c in zip(parent, child) if p in robot and c in robot]
        return {"links": links, "box_body": self.layout.box_body, "box_size": self.cfg.box.size,
                "pad_bodies": list(self.layout.pad_bodies)}

    def fault_totals(self) -> dict[str, int]:
        """Worlds reset because their state went non-finite or their solver buffers overflowed (host read)."""
        totals = self._fault_totals.numpy()
        return {
            "nonfinite_worlds": int(totals[0]),
            "overflow_worlds": int(totals[1]),
            "nonfinite_actions": int(self._nonfinite_actions.numpy()[0]),
        }

    def write_state(
        self,
        robot_q: np.ndarray | None = None,
        robot_qd: np.ndarray | None = None,
        box_position: np.ndarray | None = None,
        worlds: Any = None,
    ) -> None:
        """Overwrite parts of the state of some worlds (host-side; for tests and scripted scenes).

        ``robot_q``/``robot_qd`` are 14 values (or one row per selected world); ``box_position`` is relative
        to the world origin. Body poses and observations are refreshed; nothing is simulated.
        """
        lay = self.layout
        q = self._views["joint_q"].numpy()
        qd = self._views["joint_qd"].numpy()
        sel = slice(None) if worlds is None else worlds
        if robot_q is not None:
            q[sel, lay.robot_q_start : lay.robot_q_start + lay.robot_dof_count] = robot_q
        if robot_qd is not None:
            qd[sel, lay.robot_qd_start : lay.robot_qd_start + lay.robot_dof_count] = robot_qd
        if box_position is not None:
            origin = self._env_origin.numpy()[sel]
            q[sel, lay.box_q_start : lay.box_q_start + 3] = origin + np.asarray(box_position)
        self._views["joint_q"].assign(q)
        self._views["joint_qd"].assign(qd)
        newton.eval_fk(self.model, self._state_a.joint_q, self._state_a.joint_qd, self._state_a)
        self._observe()

    def evaluate_safety(self) -> torch.Tensor:
        """Evaluate the constraints on the current state without stepping; returns the per-world bitmask.

        Contact forces are those of the last simulated step. The result is also folded into the running
        episodes' accumulators.
        """
        with wp.ScopedDevice(self._wp_device):
            self.safety.evaluate(self.scene)
        return wp.to_torch(self.safety.mask)

    def benchmark_clock(self) -> float:
        """Wall-clock time after all device work queued so far has finished (for benchmarks only)."""
        wp.synchronize_device(self._wp_device)
        return time.perf_counter()
