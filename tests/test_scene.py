"""The scene a safety critic can learn from: action spaces, control rate, clean resets, time-step-free contact
force, and every constraint reachable by a scripted action sequence (real physics, CPU)."""

from __future__ import annotations

from pathlib import Path

import newton
import numpy as np
import pytest
import torch

from safe_skills.config_utils import ConfigError
from safe_skills.envs.ambidex_box_cfg import ActionCfg
from safe_skills.envs.safety import CONSTRAINTS
from safe_skills.envs.scripted import write_state
from safe_skills.robots.ambidex import HOME_POSE, JOINT_NAMES

from conftest import make_env

BIT = {name: 1 << i for i, name in enumerate(CONSTRAINTS)}
J = JOINT_NAMES.index


def run_script(env, script, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Step ``script(t) -> (N, 14) actions``; return the OR of each world's constraint bits and the box positions."""
    seen = np.zeros(env.num_envs, dtype=np.int64)
    with torch.inference_mode():
        for t in range(steps):
            _, _, _, extras = env.step(script(t))
            seen |= extras["constraint_mask"].numpy()
    return seen, env.get_observations()["policy"][:, :3].numpy()


def test_torque_mode_is_bit_for_bit_the_scene_of_2c1788e():
    """env.action.type=torque at 2 physics steps per policy step reproduces the torque-controlled scene of commit
    2c1788e (its 10 ms control step at 200 Hz physics): the joint trajectory saved from that commit, exactly."""
    reference = np.load(Path(__file__).parent / "data" / "torque_mode_2c1788e.npy")
    env = make_env(num_envs=2, deterministic_reset=True, action="torque", decimation=2)
    generator = torch.Generator().manual_seed(0)
    trajectory = []
    with torch.inference_mode():
        for _ in range(reference.shape[0]):
            env.step(torch.rand(2, 14, generator=generator) * 0.6 - 0.3)
            trajectory.append(env._views["joint_q"].numpy().copy())
    assert np.array_equal(np.stack(trajectory), reference)


def test_impedance_law_holds_home_and_tracks_a_target_like_its_stiffness():
    env = make_env(num_envs=2, deterministic_reset=True, decimation=8)
    assert 1.0 / env.control_dt == pytest.approx(25.0)  # the policy rate
    # gains from the joint inertias at home: every joint a critically damped 1.5 Hz oscillator
    omega = 2 * np.pi * 1.5
    assert np.allclose(env.stiffness, env.joint_inertia * omega**2)
    assert np.allclose(env.damping, 2 * env.joint_inertia * omega)
    assert (env.joint_inertia > 0.01).all() and (env.joint_inertia < 1.0).all()
    j = J("right_j4")  # the elbow
    half = 0.5 * (env.spec.upper[j] - env.spec.lower[j])
    actions = torch.zeros(2, 14)
    actions[1, j] = 0.1  # the equilibrium moves by 0.1 half-ranges
    qs = []
    with torch.inference_mode():
        for _ in range(25):  # 1 s
            obs, *_ = env.step(actions)
            qs.append(env._views["joint_q"].numpy()[:, env.layout.robot_q_start + j].copy())
    qs = np.array(qs)
    assert np.abs(qs[:, 0] - HOME_POSE[j]).max() < 1e-3  # zero action holds the home pose
    step = 0.1 * half
    moved = (qs[:, 1] - HOME_POSE[j]) / step
    # a critically damped 1.5 Hz joint: 1 - (1 + w t) exp(-w t) is 0.23 at 0.12 s, 0.77 at 0.32 s, 0.99 at 1 s;
    # coupling to the rest of the arm and gravity compensation blur it a little
    assert 0.1 < moved[2] < 0.45 and 0.6 < moved[7] < 0.95 and 0.9 < moved[-1] < 1.1
    tau = env._joint_f.numpy()[:, env.layout.robot_qd_start : env.layout.robot_qd_start + 14]
    assert np.all(np.abs(tau) <= env.spec.effort_limit + 1e-6)


def test_impedance_steps_from_the_current_position_keep_a_held_action_moving():
    """target_reference=current: q* = q + a * delta each control step, so a held action is a steady joint speed."""
    from safe_skills.envs.ambidex_box_cfg import ActionCfg

    env = make_env(num_envs=2, deterministic_reset=True, action_cfg=ActionCfg(target_range=0.05,
                                                                             target_reference="current"))
    j = J("right_j4")
    delta = 0.05 * 0.5 * (env.spec.upper[j] - env.spec.lower[j])
    actions = torch.zeros(2, 14)
    actions[1, j] = -1.0
    qs = []
    with torch.inference_mode():
        for _ in range(50):  # 2 s
            env.step(actions)
            qs.append(env._views["joint_q"].numpy()[:, env.layout.robot_q_start + j].copy())
    qs = np.array(qs)
    assert np.abs(qs[:, 0] - HOME_POSE[j]).max() < 1e-3  # zero action: the joint stays where it is
    moved = HOME_POSE[j] - qs[:, 1]
    # the law's steady speed: Kp (delta - v dt / 2) = (Kd + c) v, c the joint's own damping (sim.joint_damping);
    # the rest of the arm, held by its own impedance, gives a little (measured: 0.22 rad/s against 0.28)
    kp, kd, dt = env.stiffness[j], env.damping[j] + env.sim_cfg.joint_damping, env.control_dt
    speed = kp * delta / (kd + kp * dt / 2)
    second = moved[49] - moved[24]  # the second second: at steady speed, no settling
    assert 0.6 * speed < second < 1.2 * speed
    assert moved[49] > 5 * delta  # an absolute target of the same action would have stopped after one delta
    with pytest.raises(ValueError, match="env.action.target_reference"):
        ActionCfg(target_reference="here")


def test_action_smoothing_filters_the_command_and_settles_where_the_raw_action_does():
    """env.action.smoothing = alpha: the law acts on a_f <- a_f + alpha (a - a_f); a held action ends at the same
    posture, an alternating (noise-like) one moves the joint far less, a reset starts a_f at 0."""
    alpha, j = 0.25, J("right_j4")
    raw = make_env(num_envs=2, deterministic_reset=True)
    smooth = make_env(num_envs=2, deterministic_reset=True, action_cfg=ActionCfg(smoothing=alpha))
    half = 0.5 * (raw.spec.upper[j] - raw.spec.lower[j])
    held = torch.zeros(2, 14)
    held[1, j] = -0.5
    q = {}
    with torch.inference_mode():
        for k in range(1, 51):
            for name, env in (("raw", raw), ("smooth", smooth)):
                env.step(held)
                q[name] = env._views["joint_q"].numpy()[:, env.layout.robot_q_start + j].copy()
            if k in (1, 3):  # the filter's state and the equilibrium it sets, after k control steps
                expected = -0.5 * (1.0 - (1.0 - alpha) ** k)
                assert smooth._filtered_actions.numpy()[1, j] == pytest.approx(expected, rel=1e-5)
                assert smooth._targets.numpy()[1, j] == pytest.approx(HOME_POSE[j] + expected * half, abs=1e-5)
                assert raw._targets.numpy()[1, j] == pytest.approx(HOME_POSE[j] - 0.5 * half, abs=1e-5)
    assert abs(q["smooth"][0] - HOME_POSE[j]) < 1e-3  # a = 0 holds home either way
    assert abs(q["smooth"][1] - q["raw"][1]) < 0.01 and abs(q["raw"][1] - HOME_POSE[j]) > 0.3  # same posture, 2 s
    # an action that flips sign every step (sampling noise at its worst): the filtered joint hardly moves
    swing = {}
    with torch.inference_mode():
        for name, env in (("raw", raw), ("smooth", smooth)):
            env.reset()
            path = []
            for k in range(30):
                env.step(held * (1.0 if k % 2 else -1.0))
                path.append(env._views["joint_q"].numpy()[1, env.layout.robot_q_start + j])
            swing[name] = float(np.abs(np.diff(path[10:])).mean())  # the joint's step-to-step motion
    assert swing["smooth"] < 0.3 * swing["raw"]  # measured: 0.0027 against 0.0188 rad
    # a reset starts the filter at 0; a non-finite entry counts and acts as 0, the filter stays finite
    with torch.inference_mode():
        smooth.step(torch.full((2, 14), 0.2))
        before = smooth._filtered_actions.numpy().copy()
        smooth.reset(torch.tensor([False, True]))
        assert np.abs(smooth._filtered_actions.numpy()[1]).max() == 0.0
        np.testing.assert_array_equal(smooth._filtered_actions.numpy()[0], before[0])  # the other world keeps it
        bad = torch.zeros(2, 14)
        bad[0, 0] = float("nan")
        smooth.step(bad)
    assert smooth.fault_totals()["nonfinite_actions"] == 1 and np.isfinite(smooth._filtered_actions.numpy()).all()
    assert "a_f" in smooth.describe_actions()["filter"] and raw.describe_actions()["smoothing"] == 1.0


#: a posture whose pad centres (IK on the URDF, pad orientation kept as at home) meet at the box's centre line
#: (y = 0) 20 cm toward the robot (x = 0.22), z = 0.80: the pads squeeze the box and drag it back
SQUEEZE_AND_PULL = [0.214, 0.296, 0.048, -0.159, 0.26, 0.402, -0.101,
                    0.214, -0.296, -0.048, -0.159, -0.26, 0.402, 0.101]


def test_the_box_can_be_pulled_toward_the_robot_safely_but_not_under_unfiltered_noise():
    """The known answer behind env.action.smoothing: a held squeeze-and-pull posture moves the box toward the robot
    (-x) within every constraint; the same posture with per-step action noise of 0.1 (a trained policy's noise is
    larger) trips the contact-force limit in most worlds, and through the filter (alpha = 0.2) in few."""
    def run(noise: float, smoothing: float) -> tuple[np.ndarray, np.ndarray]:
        env = make_env(num_envs=16, seed=1, episode_length=200, action_cfg=ActionCfg(smoothing=smoothing))
        start = env.get_observations()["policy"][:, :3].numpy().copy()
        g = torch.Generator().manual_seed(0)
        pull = torch.tensor(SQUEEZE_AND_PULL)
        seen, end = run_script(env, lambda t: pull + noise * torch.randn(16, 14, generator=g), 75)
        return seen, end - start

    seen, moved = run(0.0, 1.0)
    assert (seen == 0).all() and moved[:, 0].mean() < -0.03  # measured: every world safe, -5.2 cm on average
    seen, _ = run(0.1, 1.0)
    assert (seen & BIT["contact_force"] != 0).mean() > 0.6  # measured: all 16 worlds
    seen, moved = run(0.1, 0.2)
    assert (seen != 0).mean() < 0.25 and moved[:, 0].mean() < -0.02  # measured: none, -4.6 cm


def test_impedance_torque_saturates_at_the_effort_limit_and_is_logged():
    env = make_env(num_envs=1, deterministic_reset=True)
    with torch.inference_mode():
        _, _, _, extras = env.step(torch.full((1, 14), 5.0))  # clipped to 1: every target at a range end
    tau = env._joint_f.numpy()[0, env.layout.robot_qd_start : env.layout.robot_qd_start + 14]
    assert np.all(np.abs(tau) <= env.spec.effort_limit + 1e-6) and np.all(np.abs(tau) > 0.0)
    assert 0.0 < float(extras["log"]["Action/torque_saturation"]) <= 1.0


def test_a_violation_between_two_policy_steps_counts():
    """0.5 s policy steps (decimation 100): the wrist is held at one end of its range, then its target jumps to the
    other end. Within that one policy step the joint peaks above 10 rad/s and has slowed below it by the step's end.
    The indicator, evaluated at every physics step, fires; the end-of-step state alone is safe."""
    env = make_env(num_envs=1, deterministic_reset=True, decimation=100)
    j = J("right_j7")
    with torch.inference_mode():
        for target in (-1.0, -1.0, -1.0, 1.0):
            actions = torch.zeros(1, 14)
            actions[0, j] = target
            _, _, _, extras = env.step(actions)
    end_speed = abs(env._views["joint_qd"].numpy()[0, env.layout.robot_qd_start + j])
    assert end_speed < 10.0
    assert extras["constraint_mask"][0] & BIT["joint_velocity"]


def test_noisy_resets_start_clear_of_contact_and_stay_put():
    """1024 draws of s_0: after 10 zero-action policy steps no constraint has fired, no robot link touches
    anything, and the box has moved less than 5 mm."""
    env = make_env(num_envs=1024, seed=3)
    start = env.get_observations()["policy"][:, :3].clone()
    env.safety.reset_totals()
    seen = np.zeros(1024, dtype=np.int64)
    peak = np.zeros(1024)
    with torch.inference_mode():
        for _ in range(10):
            obs, _, _, extras = env.step(torch.zeros(1024, 14))
            seen |= extras["constraint_mask"].numpy()
            peak = np.maximum(peak, env._robot_contact_force.numpy().max(axis=1))
    moved = (obs["policy"][:, :3] - start).norm(dim=-1)
    assert int((seen != 0).sum()) == 0
    assert float(peak.max()) == 0.0
    assert float(moved.max()) < 0.005
    # the draws are spread: box x over +-4 cm, four yaw quarter-turns
    assert float(start[:, 0].max() - start[:, 0].min()) > 0.06
    r = obs["policy"][:, 3:12].reshape(-1, 3, 3)
    yaw = torch.atan2(r[:, 1, 0], r[:, 0, 0])
    quarters = torch.round(yaw / (np.pi / 2)).remainder(4)
    assert set(quarters.int().tolist()) == {0, 1, 2, 3}


@pytest.mark.parametrize("speed, unsafe", [(6.0, True), (0.5, False)])
def test_an_impact_gets_the_same_contact_verdict_at_200_and_1000_hz_physics(speed, unsafe):
    """The box thrown at the right pad: the contact-force indicator takes the largest force over the physics steps,
    so a 6 m/s hit is unsafe and a 0.5 m/s touch is safe at 5 ms and at 1 ms physics steps alike."""
    verdicts = []
    for physics_hz, decimation in ((200.0, 8), (1000.0, 40)):
        env = make_env(num_envs=1, deterministic_reset=True, physics_hz=physics_hz, decimation=decimation)
        write_state(env, box_velocity=np.array([[0.0, -speed, 0.0]], dtype=np.float32))
        seen, _ = run_script(env, lambda t: torch.zeros(1, 14), 6)
        verdicts.append(bool(seen[0] & BIT["contact_force"]))
    assert verdicts == [unsafe, unsafe]


def test_each_constraint_is_tripped_by_a_scripted_action_sequence():
    """Under the default impedance action at 25 Hz, one scripted sequence per constraint makes it fire."""
    env = make_env(num_envs=5, deterministic_reset=True, episode_length=100)
    sweep = torch.tensor([-1, 1, 0, -1, -1, 0, 0, -1, -1, -1, 1, -1, 1, 0], dtype=torch.float32)

    def script(t):
        a = torch.zeros(5, 14)
        a[0, J("right_j4")] = -1.0                           # (1) fold the elbow to its range end
        a[1, J("right_j7")] = -1.0 if t < 12 else 1.0        # (2) full-range wrist swing
        a[2, J("right_j1")] = 1.0                            # (3) shoulder pitch: the hand strikes hard
        a[3, J("right_j2")] = -1.0                           # (4) fast shoulder-roll stroke
        a[4] = sweep                                         # (5) a two-arm sweep that pushes the box off the table
        return a

    seen, box = run_script(env, script, 40)
    for world, name in enumerate(("joint_position", "joint_velocity", "contact_force", "hand_speed", "workspace")):
        assert seen[world] & BIT[name], (name, seen[world])
    assert box[4, 2] < 0.72  # the box fell off the table


def test_bad_action_config_names_the_key():
    with pytest.raises(ConfigError, match="env.action.type"):
        ActionCfg(type="velocity")
    with pytest.raises(ConfigError, match="env.action.stiffness_hz"):
        ActionCfg(stiffness_hz=0.0)
    with pytest.raises(ConfigError, match="env.action.stiffness"):
        ActionCfg(stiffness=[1.0] * 3)
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="env.action.smoothing"):
            ActionCfg(smoothing=bad)


def test_a_step_replayed_from_a_captured_graph_is_the_step_launched_directly():
    """The graph path of GPUs, on the CPU (Warp records CPU graphs too): replaying the captured step, across
    two episode ends with their masked resets, gives bit for bit what launching every kernel gives."""
    graphed, direct = make_env(num_envs=8, episode_length=6), make_env(num_envs=8, episode_length=6)
    graphed._use_graph = True
    generator = torch.Generator().manual_seed(0)
    resets = 0
    with torch.inference_mode():
        for _ in range(14):
            actions = torch.rand(8, graphed.num_actions, generator=generator) * 2 - 1
            obs_g, _, done_g, extras_g = graphed.step(actions)
            obs_d, _, done_d, extras_d = direct.step(actions)
            assert torch.equal(obs_g["policy"], obs_d["policy"]) and torch.equal(done_g, done_d)
            assert torch.equal(extras_g["next_state"], extras_d["next_state"])
            assert torch.equal(extras_g["constraint_mask"], extras_d["constraint_mask"])
            resets += int(done_g.sum())
    assert graphed.uses_graph and graphed._graph is not None and graphed.graph_error is None
    assert resets == 16


def test_the_visual_only_shapes_are_left_out_by_default_and_the_physics_is_the_same_without_them(tmp_path):
    """sim.visual_shapes=false (the default) builds each world without the URDF's <visual> shapes: fewer shapes, the
    same colliding ones, the same MuJoCo model and the same trajectory under the same actions; a URDF that names a
    mesh file is given to Newton by its path, visuals and all."""
    from safe_skills.envs.ambidex_box_cfg import EnvCfg, SimCfg
    from safe_skills.envs.ambidex_box_env import AmbidexBoxEnv
    from safe_skills.envs.safety import SafetyCfg
    from safe_skills.envs.scene import build_world, urdf_source
    from safe_skills.robots.ambidex import load_robot_spec

    from conftest import NOISE_FREE_RESET

    spec = load_robot_spec()
    lean, full = (build_world(EnvCfg(), SimCfg(visual_shapes=keep), spec) for keep in (False, True))
    assert lean.shape_count < full.shape_count and lean.body_count == full.body_count
    collide = int(newton.ShapeFlags.COLLIDE_SHAPES)

    def colliders(builder):
        return [(builder.shape_body[s], int(builder.shape_type[s]), tuple(np.round(builder.shape_scale[s], 9)))
                for s in range(builder.shape_count) if int(builder.shape_flags[s]) & collide]

    assert colliders(lean) == colliders(full)
    assert all(int(f) & collide for f in lean.shape_flags)  # no visual-only shape is left
    trajectories, geoms = [], []
    for keep in (False, True):
        env = AmbidexBoxEnv(EnvCfg(num_envs=2, reset=NOISE_FREE_RESET, decimation=2), SimCfg(visual_shapes=keep),
                            SafetyCfg(), device="cpu", seed=0)
        geoms.append(env.solver.mj_model.ngeom)
        generator = torch.Generator().manual_seed(1)
        with torch.inference_mode():
            for _ in range(6):
                env.step(torch.rand(2, 14, generator=generator) * 0.6 - 0.3)
        trajectories.append(env._views["joint_q"].numpy().copy())
    assert geoms[0] == geoms[1]
    assert np.array_equal(trajectories[0], trajectories[1])
    # a URDF with a mesh file keeps its path (the mesh is found relative to it)
    meshed = tmp_path / "meshed.urdf"
    meshed.write_text('<robot name="r"><link name="a"><visual><geometry><box size="1 1 1"/></geometry></visual>'
                      '<collision><geometry><mesh filename="a.stl"/></geometry></collision></link></robot>')
    assert urdf_source(meshed, visual_shapes=False) == str(meshed)
    assert "<visual" not in urdf_source(spec.urdf_path, visual_shapes=False)
    assert urdf_source(spec.urdf_path, visual_shapes=True) == str(spec.urdf_path)
