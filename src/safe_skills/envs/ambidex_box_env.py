"""The batched AMBIDEX box environment: N worlds on Newton's SolverMuJoCo, with safety on the device.

It follows rsl-rl-lib's VecEnv contract: ``step(actions)`` returns ``(obs, rewards, dones, extras)``,
resets finished worlds itself, reports truncations in ``extras["time_outs"]`` and metrics in
``extras["log"]``. Everything in a step runs as Warp kernels and torch ops on the simulation device
(captured in one CUDA graph on GPUs), so a step never waits for the host. One policy step is
``env.decimation`` physics steps; the action law and the safety indicators run at every physics step.

Rewards are zero: the skill-discovery reward is computed by the learning algorithm from the box pose
observations, and task wrappers add their own.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import warp as wp
from tensordict import TensorDict

import newton
from safe_skills.config_utils import ConfigError
from safe_skills.envs import kernels as K
from safe_skills.envs.actions import impedance_gains, joint_inertias
from safe_skills.envs.ambidex_box_cfg import EnvCfg, SimCfg
from safe_skills.envs.safety import SafetyCfg, SceneView
from safe_skills.envs.safety.monitor import SafetyMonitor
from safe_skills.envs.scene import build_model, resolve_urdf
from safe_skills.envs.simulator import contact_sensing, make_solver
from safe_skills.envs.warp_vec_env import WarpVecEnv
from safe_skills.robots.ambidex import HOME_POSE, load_robot_spec

MAX_ABS_JOINT_SPEED = 1.0e3
"""A world whose joint speed exceeds this (rad/s or m/s) is treated as diverged and reset."""


def default_num_envs(device: str) -> int:
    """The env count used when ``env.num_envs`` is not set: 4096 on CUDA, 16 on the CPU."""
    return 4096 if str(device).startswith("cuda") else 16


class AmbidexBoxEnv(WarpVecEnv):
    """N worlds of the 14-DoF force-controlled AMBIDEX-like robot, a table and a free box.

    Observation groups (``TensorDict`` with ``batch_size=[num_envs]``):

    - ``policy`` (46 for the 14 joints): box position (3, m, relative to the world origin), box rotation matrix (9, row
      major), box linear (3, m/s) and angular (3, rad/s) velocity, joint positions normalised to [-1, 1]
      over their ranges (14) and joint velocities divided by their speed limits (14);
    - ``box_pose`` (12): the box position and rotation matrix, the skill discriminator's input.

    ``extras`` of a step hold, besides rsl-rl-lib's ``time_outs`` and ``log``: ``unsafe`` (I(s_{t+1}) as
    float: 1 if any constraint was violated at any physics step of this policy step), ``constraint_mask``
    (its per-constraint bits), and ``next_state``/``next_box_pose``, the policy observation and box pose of
    s_{t+1} *before* the auto-reset (they differ from ``obs`` where ``done``).
    """

    discovery_group = "box_pose"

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
        self.num_envs = env_cfg.num_envs or default_num_envs(str(device))
        self.max_episode_length = env_cfg.episode_length
        self.physics_dt = 1.0 / sim_cfg.physics_hz
        self.decimation = env_cfg.decimation
        self.control_dt = self.physics_dt * self.decimation
        self.seed = int(seed)
        self.spec = load_robot_spec(resolve_urdf(env_cfg.urdf))
        self.num_actions = len(self.spec.joint_names)
        home = np.asarray(env_cfg.home_pose if env_cfg.home_pose is not None else HOME_POSE, dtype=np.float64)
        outside = np.flatnonzero((home < self.spec.lower) | (home > self.spec.upper))
        if outside.size:
            names = [self.spec.joint_names[i] for i in outside]
            raise ConfigError(f"env.home_pose puts {names} outside their joint ranges")
        self.home_pose = home
        self._init_device(device, sim_cfg.cuda_graph)
        with wp.ScopedDevice(self._wp_device):
            self._build()
            self._allocate()
            self.reset()

    # ------------------------------------------------------------------------------------------
    # construction

    def _build(self) -> None:
        self.model, self.layout = build_model(self.cfg, self.sim_cfg, self.spec, self.num_envs, self.device)
        self.solver = make_solver(self.model, self.sim_cfg)
        self._state_a = self.model.state()
        self._state_b = self.model.state()
        self.state = self._state_a
        self.control = self.model.control()
        self.collision_pipeline, self.contacts, self.contact_sensor, self.observables = contact_sensing(
            self.model, self.solver, self.layout)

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
        self._home_q = arr(self.home_pose)
        action = self.cfg.action
        self.joint_inertia = joint_inertias(self.solver.mj_model, self.spec.joint_names, self.home_pose)
        self.stiffness, self.damping = impedance_gains(action, self.joint_inertia)
        self._stiffness, self._damping = arr(self.stiffness), arr(self.damping)
        self._target_half_range = arr(0.5 * action.target_range * (self.spec.upper - self.spec.lower))
        self._target_from_current = int(action.target_reference == "current")

        # per-world 2-D views of Newton's flat arrays (zero-copy), for both states of the substep ping-pong
        def views(state: newton.State) -> dict[str, wp.array]:
            return {
                "joint_q": state.joint_q.reshape((n, lay.coords_per_world)),
                "joint_qd": state.joint_qd.reshape((n, lay.dofs_per_world)),
                "body_q": state.body_q.reshape((n, lay.bodies_per_world)),
                "body_qd": state.body_qd.reshape((n, lay.bodies_per_world)),
            }

        self._views = views(self._state_a)
        self._views_b = views(self._state_b)
        self._joint_f = self.control.joint_f.reshape((n, lay.dofs_per_world))

        newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self._state_a)
        torso = self._views["body_q"].numpy()[:, 0, :3]
        self._env_origin = wp.array(torso.astype(f32), dtype=wp.vec3, device=dev)

        self._robot_contact_force = wp.zeros((n, len(lay.robot_bodies)), dtype=wp.float32, device=dev)
        self._total_force_view = self.contact_sensor.total_force.reshape((n, len(lay.robot_bodies)))

        def scene_view(v: dict[str, wp.array]) -> SceneView:
            scene = SceneView()
            scene.joint_q, scene.joint_qd, scene.body_q, scene.body_qd = (
                v["joint_q"], v["joint_qd"], v["body_q"], v["body_qd"])
            scene.robot_contact_force = self._robot_contact_force
            scene.env_origin = self._env_origin
            scene.robot_q_start = lay.robot_q_start
            scene.robot_qd_start = lay.robot_qd_start
            scene.robot_dof_count = lay.robot_dof_count
            scene.joint_lower = self._joint_lower
            scene.joint_upper = self._joint_upper
            scene.pad_bodies = self._pad_bodies
            scene.box_body = lay.box_body
            return scene

        self.scene = scene_view(self._views)
        self._scene_b = scene_view(self._views_b)
        self.safety = SafetyMonitor(self.safety_cfg, n, dev)

        reset = self.cfg.reset
        p = K.ResetParams()
        p.seed = self.seed
        p.home_q = self._home_q
        p.joint_lower, p.joint_upper = self._joint_lower, self._joint_upper
        p.joint_noise = reset.joint_noise
        p.robot_q_start, p.robot_qd_start, p.robot_dof_count = lay.robot_q_start, lay.robot_qd_start, lay.robot_dof_count
        p.box_q_start, p.box_qd_start = lay.box_q_start, lay.box_qd_start
        p.box_home = wp.vec3(self.cfg.box.home_x, self.cfg.box.home_y, lay.box_rest_z)
        p.box_x_noise, p.box_y_noise = reset.box_x_noise, reset.box_y_noise
        p.box_yaw_quarter_turns, p.box_yaw_noise = int(reset.box_yaw_quarter_turns), reset.box_yaw_noise
        self._reset_params = p

        zeros = lambda shape, dtype: wp.zeros(shape, dtype=dtype, device=dev)  # noqa: E731
        self._actions = zeros((n, self.num_actions), wp.float32)
        self._targets = zeros((n, self.num_actions), wp.float32)  # the impedance law's q* for this control step
        self._smoothing = float(self.cfg.action.smoothing)
        self._filtered_actions = zeros((n, self.num_actions), wp.float32)  # a_f of env.action.smoothing (a = 0: home)
        self._rng_counter = zeros(n, wp.int32)
        self._continue_probability, self._max_continued = 0.0, 0  # off: every episode from s_0
        self._continue_draws = zeros(n, wp.int32)
        self._continued = zeros(n, wp.int32)  # episodes in a row that began where the one before ended
        self._episode_length = zeros(n, wp.int32)
        self._fault = zeros(n, wp.int32)
        self._overflow = zeros(n, wp.int32)
        self._time_out = zeros(n, wp.bool)
        self._done = zeros(n, wp.bool)
        self._reset_world_mask = zeros(n + 1, wp.bool)  # last entry: global world -1, never reset
        self._articulation_mask = zeros(self.model.articulation_count, wp.bool)
        self._fault_totals = zeros(2, wp.int32)  # [non-finite, overflow]
        self._nonfinite_actions = zeros(1, wp.int32)
        self._saturated = zeros(1, wp.int32)  # (world, joint, physics step) triples with a clamped torque, this step
        self._obs = zeros((n, self.state_dim), wp.float32)
        self._box_pose = zeros((n, K.BOX_POSE_DIM), wp.float32)
        self._next_obs = zeros((n, self.state_dim), wp.float32)
        self._next_box_pose = zeros((n, K.BOX_POSE_DIM), wp.float32)

        t = wp.to_torch
        self._actions_t = t(self._actions)
        self._episode_length_t = t(self._episode_length)
        self._continued_t = t(self._continued)
        self._obs_t = t(self._obs)
        self._box_pose_t = t(self._box_pose)
        self._next_obs_t = t(self._next_obs)
        self._next_box_pose_t = t(self._next_box_pose)
        self._time_out_t = t(self._time_out)
        self._done_t = t(self._done)
        self._fault_t = t(self._fault)
        self._fault_totals_t = t(self._fault_totals)
        self._nonfinite_actions_t = t(self._nonfinite_actions)
        self._saturated_t = t(self._saturated)
        self._reset_world_mask_t = t(self._reset_world_mask)
        self._rewards_t = torch.zeros(n, device=self._torch_device)
        self._observations = TensorDict(
            {"policy": self._obs_t, "box_pose": self._box_pose_t}, batch_size=[n], device=self._torch_device
        )

    @property
    def state_dim(self) -> int:
        """Size of the policy observation (the safety critic's state), from the robot's joint count."""
        return K.policy_obs_dim(self.num_actions)

    def describe_state(self) -> dict:
        """The policy observation as a robot must rebuild it: entry names, units, frames and the constants of
        the joint normalisation (JSON-ready)."""
        return {
            "names": K.policy_obs_names(self.spec.joint_names),
            "meaning": "box position (m) relative to the world origin (the robot torso's base position) and its "
                       "rotation matrix (row-major), both in the world frame (z up); box linear (m/s) and angular "
                       "(rad/s) velocity in the world frame; q_norm = 2 (q - (lower + upper) / 2) / (upper - lower) "
                       "per joint (-1 at the lower limit, +1 at the upper); qd_norm = qd / velocity_limit",
            "joint_names": list(self.spec.joint_names),
            "joint_lower": self.spec.lower.tolist(),
            "joint_upper": self.spec.upper.tolist(),
            "joint_velocity_limit": self.spec.velocity_limit.tolist(),
        }

    @property
    def can_hold(self) -> bool:
        """True when :meth:`hold_anchor` and :meth:`hold_actions` exist for this action law (the impedance law)."""
        return self.cfg.action.can_hold

    def hold_anchor(self) -> torch.Tensor:
        """(N, 14) what a hold that starts now keeps: the actions whose equilibrium is each world's present joint
        position (the robot's weight is compensated; the damping stops it). With ``target_reference`` home that is
        a = (q - q_home) / (target_range half_range), clamped to [-1, 1]; with ``current`` it is a = 0."""
        if not self.can_hold:
            raise ValueError(f"env.action.type={self.cfg.action.type}: only the impedance law has a hold action")
        n = self.num_envs
        if self.cfg.action.target_reference == "current":
            return torch.zeros(n, self.num_actions, device=self._torch_device)
        start = self.layout.robot_q_start
        q = wp.to_torch(self._views["joint_q"])[:, start: start + self.num_actions]
        home = wp.to_torch(self._home_q).view(1, -1)
        half_range = wp.to_torch(self._target_half_range).view(1, -1)
        return ((q - home) / half_range).clamp(-1.0, 1.0)

    def hold_actions(self, anchor: torch.Tensor) -> torch.Tensor:
        """(N, 14) this control step's action of a hold anchored at ``anchor``: the anchor itself (a posture target)."""
        return anchor

    def describe_actions(self) -> dict:
        """What the env does with an action a (one entry per joint): the action law and its constants, as this
        env applies them (JSON-ready)."""
        a, sim = self.cfg.action, self.sim_cfg
        common = {
            "names": list(self.spec.joint_names),
            "type": a.type,
            "clamp": "each entry is clamped to [-1, 1] first; a non-finite entry becomes 0",
            "smoothing": a.smoothing,
            "filter": ("none: the law acts on a" if a.smoothing >= 1.0 else
                       f"once per control step a_f <- a_f + {a.smoothing} (a - a_f), a_f = 0 at a reset; "
                       "the law below acts on a_f in place of a"),
            "control_hz": 1.0 / self.control_dt,
            "physics_hz": sim.physics_hz,
            "decimation": self.decimation,
            "motor_speed_limit": sim.motor_speed_limit,
            "gravity_compensation": sim.gravity_compensation,
            "effort_limit": self.spec.effort_limit.tolist(),
            "velocity_limit": self.spec.velocity_limit.tolist(),
        }
        speed_line = ("then, with motor_speed_limit, where tau * qd > 0: tau *= max(0, 1 - |qd| / velocity_limit); "
                      if sim.motor_speed_limit else "")
        gravity = "the robot's weight is compensated separately (gravity_compensation)" \
            if sim.gravity_compensation else "no gravity compensation"
        if a.type == "torque":
            return {**common, "law": f"tau = clamp(a, -1, 1) * effort_limit (N m), held over the control step; "
                                     f"{speed_line}{gravity}"}
        reference = "q_home" if a.target_reference == "home" else "q (the joint's position at the step's start)"
        return {
            **common,
            "law": f"q* = clip({reference} + clamp(a, -1, 1) * target_half_range, lower, upper) (rad), set at the "
                   "start of the control step and held over it; at every physics step "
                   "tau = clamp(Kp (q* - q) - Kd qd, -effort_limit, effort_limit) (N m); "
                   f"{speed_line}{gravity}",
            "target_reference": a.target_reference,
            "q_home": self.home_pose.tolist(),
            "target_half_range": (0.5 * a.target_range * (self.spec.upper - self.spec.lower)).tolist(),
            "lower": self.spec.lower.tolist(),
            "upper": self.spec.upper.tolist(),
            "Kp": np.asarray(self.stiffness, dtype=np.float64).tolist(),
            "Kd": np.asarray(self.damping, dtype=np.float64).tolist(),
        }

    # ------------------------------------------------------------------------------------------
    # the step, as a sequence of device launches (capturable)

    def _step_extras(self) -> dict:
        return {
            "time_outs": self._time_out_t,
            "unsafe": self.safety.torch["unsafe"],
            "constraint_mask": self.safety.torch["mask"],
            "next_state": self._next_obs_t,
            "next_box_pose": self._next_box_pose_t,
            "log": self._log_metrics(),
        }

    def _apply_actions(self, views: dict[str, wp.array], first: bool) -> None:
        """The action law at the current state: impedance before every physics step, torque once per policy step."""
        n, dev, lay = self.num_envs, self._wp_device, self.layout
        speed_limited = int(self.sim_cfg.motor_speed_limit)
        actions = self._actions
        if self._smoothing < 1.0:  # the law acts on the filtered action a_f (env.action.smoothing)
            actions = self._filtered_actions
            if first:
                wp.launch(K.smooth_actions_kernel, dim=(n, self.num_actions), device=dev, inputs=[
                    self._actions, self._smoothing, self._filtered_actions, self._nonfinite_actions])
        if self.cfg.action.type == "torque":
            if first:
                wp.launch(K.apply_actions_kernel, dim=(n, self.num_actions), device=dev, inputs=[
                    actions, self._effort_limit, self._velocity_limit, speed_limited, views["joint_qd"],
                    lay.robot_qd_start, self._joint_f, self._nonfinite_actions])
            return
        if first:
            wp.launch(K.impedance_target_kernel, dim=(n, self.num_actions), device=dev, inputs=[
                actions, self._home_q, self._target_half_range, self._joint_lower, self._joint_upper,
                self._target_from_current, views["joint_q"], lay.robot_q_start, self._targets, self._nonfinite_actions])
        wp.launch(K.impedance_torque_kernel, dim=(n, self.num_actions), device=dev, inputs=[
            self._targets, self._stiffness, self._damping, self._effort_limit, self._velocity_limit, speed_limited,
            views["joint_q"], views["joint_qd"], lay.robot_q_start, lay.robot_qd_start, self._joint_f,
            self._saturated])

    def _step_kernels(self) -> None:
        n, dev = self.num_envs, self._wp_device
        self._overflow.zero_()
        self._saturated.zero_()
        self.safety.begin_step()
        state_in, state_out = self._state_a, self._state_b
        views_in, views_out = self._views, self._views_b
        scene_in, scene_out = self.scene, self._scene_b
        for substep in range(self.decimation):
            self._apply_actions(views_in, substep == 0)
            self.solver.step(
                state_in, state_out, self.control, self.contacts, self.physics_dt, observables=self.observables
            )
            wp.launch(
                K.accumulate_overflow_kernel, dim=n, inputs=[self.observables.overflow, self._overflow], device=dev
            )
            # I(s) at every physics step: a violation between two policy steps counts, and the contact force
            # is the largest over the physics steps, whatever the time step
            self.contact_sensor.update(None, self.contacts, observables=self.observables)
            wp.launch(
                K.contact_force_magnitude_kernel,
                dim=self._robot_contact_force.shape,
                inputs=[self._total_force_view, self._robot_contact_force],
                device=dev,
            )
            self.safety.check(scene_out)
            state_in, state_out = state_out, state_in
            views_in, views_out = views_out, views_in
            scene_in, scene_out = scene_out, scene_in
        if state_in is not self._state_a:  # odd physics step count: the result sits in _state_b
            self._state_a.assign(state_in)
        self.safety.finish_step()  # I(s_{t+1}) on the state the action led to (and the way there)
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
        if self._continue_probability > 0.0:
            wp.launch(K.continue_episodes_kernel, dim=n, device=dev,
                      inputs=[self._time_out, self.safety.last_episode_mask, self._continue_probability,
                              self._max_continued, self.seed + 424242, self._continue_draws, self._continued,
                              self._episode_length, self._reset_world_mask])
        self._observe(self._next_obs, self._next_box_pose)  # s_{t+1} before any reset replaces it
        self._reset_masked_worlds()
        self._observe()

    def continue_episodes(self, probability: float, max_in_a_row: int) -> None:
        """Let a world whose episode timed out safe start its next one from its present state, with ``probability``,
        at most ``max_in_a_row`` episodes in a row (then from s_0); faulted and unsafe episodes always reset.
        The learner still sees a time-out (``done`` and ``time_outs`` set), so values bootstrap and a new skill is
        drawn. Set before the first step (a CUDA graph holds the step as it was captured)."""
        if self._graph is not None:
            raise RuntimeError("continue_episodes must be set before the env's first step (its CUDA graph is captured)")
        self._continue_probability, self._max_continued = float(probability), int(max_in_a_row)

    def reset(self, env_mask: torch.Tensor | None = None) -> TensorDict:
        """:meth:`WarpVecEnv.reset`; the worlds reset here also restart their count of continued episodes."""
        obs = super().reset(env_mask)
        self.continued_episodes.masked_fill_(self._reset_world_mask_t[: self.num_envs], 0)
        return obs

    @property
    def continued_episodes(self) -> torch.Tensor:
        """Per world, the episodes in a row so far that began where the one before ended (int32, device)."""
        return self._continued_t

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
        if self._smoothing < 1.0:
            wp.launch(K.reset_filtered_actions_kernel, dim=(self.num_envs, self.num_actions), device=dev,
                      inputs=[self._reset_world_mask, self._filtered_actions])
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
        if self._continue_probability > 0.0:  # skill.continue_probability: how far from s_0 the episodes run
            log["Episodes/continued_share"] = (self.continued_episodes > 0).float().mean()
            log["Episodes/mean_continued"] = self.continued_episodes.float().mean()
        if self.cfg.action.type == "impedance":
            log["Action/torque_saturation"] = self._saturated_t[0].float() / (
                self.num_envs * self.num_actions * self.decimation)
        return log

    # ------------------------------------------------------------------------------------------
    # host reads

    def fault_totals(self) -> dict[str, int]:
        """Worlds reset because their state went non-finite or their solver buffers overflowed (host read)."""
        totals = self._fault_totals.numpy()
        return {
            "nonfinite_worlds": int(totals[0]),
            "overflow_worlds": int(totals[1]),
            "nonfinite_actions": int(self._nonfinite_actions.numpy()[0]),
        }
