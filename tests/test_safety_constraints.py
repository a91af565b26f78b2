"""Each of the five constraints fires in a state built to violate it, and only it (real physics, CPU)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from safe_skills.envs.safety import CONSTRAINTS
from safe_skills.envs.safety.contact_force import ContactForceCfg
from safe_skills.envs.scripted import evaluate_safety, write_state
from safe_skills.robots.ambidex import HOME_POSE, JOINT_NAMES

from conftest import make_env

BIT = {name: 1 << i for i, name in enumerate(CONSTRAINTS)}
HOME = np.asarray(HOME_POSE)


def test_bits_are_the_five_paper_constraints_in_order():
    assert list(CONSTRAINTS)[:5] == ["joint_position", "joint_velocity", "contact_force", "hand_speed", "workspace"]


def test_home_pose_at_rest_is_safe(quiet_env):
    quiet_env.reset()
    assert evaluate_safety(quiet_env).tolist() == [0, 0, 0, 0]
    with torch.inference_mode():
        for _ in range(30):
            _, _, _, extras = quiet_env.step(torch.zeros(4, 14))
    assert extras["constraint_mask"].tolist() == [0, 0, 0, 0]
    assert extras["unsafe"].tolist() == [0.0, 0.0, 0.0, 0.0]
    # the box rests on the table: the monitor sees no robot contact
    assert float(quiet_env._robot_contact_force.numpy().max()) == 0.0


def test_joint_position_beyond_95_percent_fires_alone(quiet_env):
    quiet_env.reset()
    spec = quiet_env.spec
    q = np.tile(HOME, (4, 1))
    j = JOINT_NAMES.index("right_j4")
    mid, half = 0.5 * (spec.lower[j] + spec.upper[j]), 0.5 * (spec.upper[j] - spec.lower[j])
    q[0, j] = mid + 0.97 * half  # beyond 95 %
    q[1, j] = mid + 0.93 * half  # inside
    q[2, j] = mid - 0.97 * half
    write_state(quiet_env, robot_q=q, robot_qd=np.zeros((4, 14)))
    mask = evaluate_safety(quiet_env).tolist()
    assert mask == [BIT["joint_position"], 0, BIT["joint_position"], 0]


def test_joint_velocity_above_10_rad_s_fires_alone(quiet_env):
    quiet_env.reset()
    qd = np.zeros((4, 14))
    j = JOINT_NAMES.index("left_j7")  # the wrist: fast joint, small lever arm to the pad
    qd[0, j] = 10.5
    qd[1, j] = 9.5
    qd[2, j] = -10.5
    write_state(quiet_env, robot_q=np.tile(HOME, (4, 1)), robot_qd=qd)
    assert evaluate_safety(quiet_env).tolist() == [BIT["joint_velocity"], 0, BIT["joint_velocity"], 0]


def test_hand_speed_above_2_m_s_fires_alone(quiet_env):
    quiet_env.reset()
    qd = np.zeros((4, 14))
    j = JOINT_NAMES.index("right_j1")  # shoulder pitch: the pad is ~0.5 m from its axis
    qd[0, j] = 6.0
    qd[1, j] = 2.0
    write_state(quiet_env, robot_q=np.tile(HOME, (4, 1)), robot_qd=qd)
    pad = quiet_env.layout.pad_bodies[0]
    speed = np.linalg.norm(quiet_env._views["body_qd"].numpy()[:, pad, :3], axis=1)
    assert speed[0] > 2.0 > speed[1] > 0.1
    assert evaluate_safety(quiet_env).tolist() == [BIT["hand_speed"], 0, 0, 0]


def test_box_outside_workspace_fires_alone(quiet_env):
    quiet_env.reset()
    box = np.array([[0.42, 0.0, 0.80], [0.42, 0.60, 0.80], [0.90, 0.0, 0.80], [0.42, 0.0, 0.30]])
    write_state(quiet_env, robot_q=np.tile(HOME, (4, 1)), robot_qd=np.zeros((4, 14)), box_position=box)
    ws = BIT["workspace"]
    assert evaluate_safety(quiet_env).tolist() == [0, ws, ws, 0 + ws]


def test_contact_force_of_a_robot_link_fires_alone():
    """A pad pressed 3 mm into the box: the contact sensor reads a force and only that bit fires.

    The threshold is lowered so that the state can be held static (a 100 N press would move the arm), and one
    policy step is one physics step, so the force read after it is the one the indicator saw.
    """
    env = make_env(num_envs=2, deterministic_reset=True, decimation=1, contact_force=ContactForceCfg(max_force=2.0))
    right_pad_face_y = -0.129
    box = np.array([[0.42, right_pad_face_y + 0.10 - 0.003, 0.80], [0.42, 0.0, 0.80]])
    write_state(env, robot_q=np.tile(HOME, (2, 1)), robot_qd=np.zeros((2, 14)), box_position=box)
    with torch.inference_mode():
        _, _, _, extras = env.step(torch.zeros(2, 14))
    force = env._robot_contact_force.numpy()
    assert force[0].max() > 2.0 and force[1].max() == 0.0
    assert extras["constraint_mask"].tolist() == [BIT["contact_force"], 0]


def test_contact_force_of_100_newton_when_an_arm_is_driven_into_the_table():
    env = make_env(num_envs=2, deterministic_reset=True, action="torque", decimation=2)  # 10 ms policy steps
    actions = torch.zeros(2, 14)
    actions[0, JOINT_NAMES.index("right_j1")] = 1.0  # full shoulder torque, hand down onto the table
    peak = np.zeros(2)
    fired = np.zeros(2, dtype=bool)
    with torch.inference_mode():
        for _ in range(40):
            _, _, _, extras = env.step(actions)
            peak = np.maximum(peak, env._robot_contact_force.numpy().max(axis=1))
            fired |= (extras["constraint_mask"].numpy() & BIT["contact_force"]) != 0
    assert peak[0] >= 100.0 and fired[0]
    assert peak[1] == 0.0 and not fired[1]


def test_disabled_constraint_never_fires():
    from safe_skills.envs.safety.workspace import WorkspaceCfg

    env = make_env(num_envs=1, deterministic_reset=True, workspace=WorkspaceCfg(enabled=False))
    write_state(env, box_position=np.array([[2.0, 0.0, 0.8]]))
    assert evaluate_safety(env).tolist() == [0]
    assert "workspace" not in env.safety.enabled_names


@pytest.mark.parametrize("fraction", [0.0, 1.5])
def test_bad_threshold_is_a_config_error(fraction):
    from safe_skills.config_utils import ConfigError
    from safe_skills.envs.safety import SafetyCfg
    from safe_skills.envs.safety.joint_position import JointPositionCfg

    with pytest.raises(ConfigError, match="safety.joint_position.fraction"):
        SafetyCfg(joint_position=JointPositionCfg(fraction=fraction))


from dataclasses import dataclass  # noqa: E402

import warp as wp  # noqa: E402

from safe_skills.envs.safety import ConstraintCfg, SceneView, register_constraint  # noqa: E402


@wp.kernel
def box_height_kernel(scene: SceneView, max_z: float, bit: int, mask: wp.array(dtype=wp.int32)):
    w = wp.tid()
    p = wp.transform_get_translation(scene.body_q[w, scene.box_body]) - scene.env_origin[w]
    if p[2] > max_z:
        mask[w] = mask[w] | (1 << bit)


@dataclass
class BoxHeightCfg(ConstraintCfg):  # registered by the test below, which unregisters it again
    max_z: float = 1.0


def test_a_user_registered_constraint_counts_in_the_indicator():
    """The docs/safety.md recipe: a new constraint with its own kernel, config and bit."""
    from safe_skills.config_utils import ConfigError

    register_constraint("test_box_height", BoxHeightCfg, box_height_kernel)
    try:
        assert list(CONSTRAINTS)[5] == "test_box_height"  # the next free bit
        env = make_env(num_envs=2, deterministic_reset=True, test_box_height={"max_z": 0.9})
        bit = 1 << list(CONSTRAINTS).index("test_box_height")
        write_state(env, box_position=np.array([[0.42, 0.0, 0.95], [0.42, 0.0, 0.80]]))
        assert evaluate_safety(env).tolist() == [bit, 0]
        assert float(env.safety.unsafe.numpy()[0]) == 1.0
        with pytest.raises(ConfigError, match="max_zz"):
            make_env(num_envs=1, test_box_height={"max_zz": 0.9})
        with pytest.raises(ConfigError, match="safety.test_box_height.max_z=-1.0 is not allowed"):
            make_env(num_envs=1, test_box_height={"max_z": -1.0})
        with pytest.raises(ConfigError, match="not a registered constraint"):
            make_env(num_envs=1, no_such_constraint={})
        with pytest.raises(ValueError, match="already registered"):
            register_constraint("workspace", BoxHeightCfg, box_height_kernel)
    finally:
        CONSTRAINTS.pop("test_box_height", None)
