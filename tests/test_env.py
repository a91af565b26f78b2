"""The batched env: VecEnv contract, observations, masked resets, faults, determinism (real physics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from safe_skills.config_utils import ConfigError
from safe_skills.envs.ambidex_box_cfg import EnvCfg, SimCfg
from safe_skills.envs.safety import SafetyCfg
from safe_skills.envs.scripted import write_state

from conftest import make_env


def random_rollout(env, steps: int, seed: int = 0, scale: float = 1.0):
    g = torch.Generator().manual_seed(seed)
    actions = torch.empty(env.num_envs, env.num_actions)
    history = []
    with torch.inference_mode():
        for _ in range(steps):
            actions.uniform_(-scale, scale, generator=g)
            obs, rew, done, extras = env.step(actions)
            history.append(obs["policy"].clone())
    return torch.stack(history), extras


def test_observation_groups_shapes_and_ranges():
    env = make_env(num_envs=3)
    obs = env.get_observations()
    assert obs.batch_size == torch.Size([3])
    assert obs["policy"].shape == (3, 46) and obs["box_pose"].shape == (3, 12)
    policy = obs["policy"]
    # box on the table near its home position, rotation a proper rotation matrix (yaw only)
    pos = policy[:, :3]
    assert torch.allclose(pos[:, 2], torch.full((3,), 0.80), atol=2e-3)
    assert ((pos[:, 0] - 0.42).abs() <= 0.04 + 1e-5).all() and (pos[:, 1].abs() <= 0.01 + 1e-5).all()
    R = policy[:, 3:12].reshape(3, 3, 3)
    assert torch.allclose(R @ R.transpose(1, 2), torch.eye(3).expand(3, 3, 3), atol=1e-5)
    assert torch.allclose(torch.linalg.det(R), torch.ones(3), atol=1e-5)
    assert torch.equal(obs["box_pose"], policy[:, :12])
    # at rest: zero velocities; joints normalised inside [-1, 1]
    assert policy[:, 12:18].abs().max() < 1e-6 and policy[:, 32:46].abs().max() < 1e-6
    assert policy[:, 18:32].abs().max() <= 1.0


def test_rollout_stays_finite_and_reports_metrics():
    env = make_env(num_envs=4, seed=3)
    history, extras = random_rollout(env, 80)
    assert torch.isfinite(history).all()
    assert set(extras) >= {"time_outs", "log", "unsafe", "constraint_mask"}
    log = extras["log"]
    # every world finished its first episode at step T = 75: the rates are defined and in [0, 1]
    assert 0.0 <= float(log["Safety/safety_rate"]) <= 1.0
    for name in ("joint_position", "joint_velocity", "contact_force", "hand_speed", "workspace"):
        assert 0.0 <= float(log[f"Safety/violation_rate/{name}"]) <= 1.0
    summary = env.safety.totals_summary()
    assert summary["episodes"] == 4.0
    # uniformly random full-range actions are unsafe (the paper's motivation)
    assert summary["safety_rate"] < 0.5
    # forgetting the finished episodes (HRL does, after the map's recording): NaN until the next ones finish
    env.safety.clear_recent()
    assert all(math.isnan(float(v)) for v in env.safety.recent_episode_stats().values())
    _, extras = random_rollout(env, 75, seed=1)
    assert 0.0 <= float(extras["log"]["Safety/safety_rate"]) <= 1.0


def test_time_out_at_the_horizon_and_auto_reset():
    env = make_env(num_envs=2)
    assert env.max_episode_length == 75  # default T: 3 s at 25 Hz
    env.episode_length_buf = torch.tensor([72, 0])  # rsl-rl-lib assigns random start lengths like this
    zeros = torch.zeros(2, 14)
    with torch.inference_mode():
        for step in range(3):
            _, _, done, extras = env.step(zeros)
            expect = step == 2
            assert done.tolist() == [expect, False]
            assert extras["time_outs"].tolist() == [expect, False]
    assert env.episode_length_buf.tolist() == [0, 3]


def test_masked_reset_changes_only_masked_worlds():
    env = make_env(num_envs=4, seed=1)
    random_rollout(env, 20, scale=0.3)
    before_q = env._views["joint_q"].numpy().copy()
    before_obs = env.get_observations()["policy"].clone()
    lengths = env.episode_length_buf.clone()
    mask = torch.tensor([True, False, True, False])
    obs = env.reset(mask)
    after_q = env._views["joint_q"].numpy()
    assert np.array_equal(after_q[~mask.numpy()], before_q[~mask.numpy()])
    assert torch.equal(obs["policy"][~mask], before_obs[~mask])
    assert not np.allclose(after_q[mask.numpy()], before_q[mask.numpy()])
    assert env.episode_length_buf.tolist() == [0, int(lengths[1]), 0, int(lengths[3])]
    # the reset worlds are at rest near the home pose
    assert obs["policy"][mask][:, 32:46].abs().max() == 0.0
    with pytest.raises(ValueError, match="shape"):
        env.reset(torch.tensor([True, False]))


def test_fixed_seed_gives_the_same_rollout():
    a, _ = random_rollout(make_env(num_envs=2, seed=7), 40, seed=5)
    b, _ = random_rollout(make_env(num_envs=2, seed=7), 40, seed=5)
    c, _ = random_rollout(make_env(num_envs=2, seed=8), 40, seed=5)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_non_finite_world_is_reset_and_counted_without_touching_the_others():
    env = make_env(num_envs=3, seed=2)
    random_rollout(env, 5, scale=0.2)
    qd = env._views["joint_qd"].numpy()[:, env.layout.robot_qd_start : env.layout.robot_qd_start + 14].copy()
    qd[1, 3] = math.nan
    write_state(env, robot_qd=qd)
    other_before = env._views["joint_q"].numpy()[[0, 2]].copy()
    with torch.inference_mode():
        obs, _, done, extras = env.step(torch.zeros(3, 14))
    assert done.tolist() == [False, True, False]
    assert extras["time_outs"].tolist() == [False, False, False]
    assert env.fault_totals()["nonfinite_worlds"] == 1
    assert float(extras["log"]["Faults/nonfinite_worlds_total"]) == 1.0
    assert torch.isfinite(obs["policy"]).all()
    # the healthy worlds simulated on normally: finite and only slightly moved
    other_after = env._views["joint_q"].numpy()[[0, 2]]
    assert np.isfinite(other_after).all() and np.abs(other_after - other_before).max() < 0.05


def test_non_finite_actions_are_zeroed_and_counted():
    env = make_env(num_envs=2)
    actions = torch.zeros(2, 14)
    actions[0, 0] = math.nan
    with torch.inference_mode():
        obs, _, _, _ = env.step(actions)
    assert torch.isfinite(obs["policy"]).all()
    assert env.fault_totals()["nonfinite_actions"] == 1


def test_torques_are_clamped_to_effort_limits():
    env = make_env(num_envs=1, action="torque")
    with torch.inference_mode():
        env.step(torch.full((1, 14), 5.0))
    tau = env._joint_f.numpy()[0, env.layout.robot_qd_start : env.layout.robot_qd_start + 14]
    assert np.all(np.abs(tau) <= env.spec.effort_limit + 1e-6)
    assert np.all(np.abs(tau) > 0.0)


def test_bad_env_config_is_rejected():
    with pytest.raises(ConfigError, match="env.num_envs"):
        EnvCfg(num_envs=-4)
    with pytest.raises(ConfigError, match="sim.physics_hz"):
        SimCfg(physics_hz=0.0)
    with pytest.raises(ConfigError, match="env.decimation"):
        EnvCfg(decimation=0)
    from safe_skills.envs.ambidex_box_env import AmbidexBoxEnv

    with pytest.raises(FileNotFoundError, match="no_such.urdf"):
        AmbidexBoxEnv(EnvCfg(num_envs=1, urdf="/nonexistent/no_such.urdf"), SimCfg(), SafetyCfg())


def test_wrappers_are_vec_envs_that_forward_the_env_and_redraw_only_reset_worlds():
    from rsl_rl.env import VecEnv

    from safe_skills.envs.skill_env import SkillConditionedEnv
    from safe_skills.skills.skill_sampler import SkillSampler
    from safe_skills.tasks.box_tasks import BoxTask, TaskCfg
    from safe_skills.tasks.task_env import TaskConditionedEnv

    env = make_env(num_envs=3)
    skill_env = SkillConditionedEnv(env, SkillSampler(3, 2, 5, env.max_episode_length, "cpu"))
    task_env = TaskConditionedEnv(env, BoxTask(TaskCfg(name="position"), 3, "cpu"))
    for wrapper, width in ((skill_env, 2), (task_env, 3)):
        assert isinstance(wrapper, VecEnv) and wrapper.unwrapped is env and wrapper.cfg is env.cfg
        assert (wrapper.num_envs, wrapper.num_actions, wrapper.max_episode_length) == (3, 14, env.max_episode_length)
        obs = wrapper.get_observations()
        assert obs["policy"].shape == (3, 46 + width) and torch.equal(obs["discovery"], obs["box_pose"])
        assert torch.equal(obs["policy"][:, 46:], obs["skill"]) and torch.equal(obs["state"], obs["policy"][:, :46])
    with torch.inference_mode():
        skill_env.step(torch.zeros(3, 14))
    assert skill_env.episode_length_buf is env.episode_length_buf and env.episode_length_buf.tolist() == [1, 1, 1]
    skills = skill_env.get_observations()["skill"].clone()
    obs = skill_env.reset(torch.tensor([False, True, False]))
    assert torch.equal(obs["skill"][[0, 2]], skills[[0, 2]]) and not torch.equal(obs["skill"][1], skills[1])
    assert env.episode_length_buf.tolist() == [1, 0, 1]


def test_continued_episodes_start_where_the_last_safe_one_ended():
    """skill.continue_probability = 1 with max_continued = 2: a world whose episode timed out safe starts the next
    one from its own state (twice in a row, then from s_0); an unsafe episode always resets; the learner sees a
    time-out either way."""
    env = make_env(num_envs=3, seed=2, episode_length=4)
    env.continue_episodes(1.0, 2)
    qd = np.zeros((3, 14), dtype=np.float32)
    qd[2, 3] = 15.0  # world 2 starts over the 10 rad/s joint-speed limit: its first episode is unsafe
    write_state(env, robot_qd=qd)
    actions = torch.full((3, 14), 0.3)
    with torch.inference_mode():
        for episode in range(4):
            for step in range(4):
                obs, _, done, extras = env.step(actions)
            assert done.tolist() == [True] * 3 and extras["time_outs"].tolist() == [True] * 3
            assert env.episode_length_buf.tolist() == [0, 0, 0]
            went_on = [bool(torch.equal(obs["policy"][w], extras["next_state"][w])) for w in range(3)]
            if episode == 0:
                assert int(env.safety.torch["last_episode_mask"][2]) != 0  # the set-up made world 2 unsafe
                assert went_on == [True, True, False]
            elif episode == 1:
                assert went_on[:2] == [True, True]  # the second episode in a row from its own state
            elif episode == 2:
                assert went_on[:2] == [False, False]  # max_continued = 2: then from s_0
            else:
                assert went_on[:2] == [True, True]
    assert env.continued_episodes.tolist()[:2] == [1, 1]
    # a fault always resets, continuation or not (and restarts the count)
    start = env.layout.robot_qd_start
    qd = env._views["joint_qd"].numpy()[:, start : start + 14].copy()
    qd[0, 3] = math.nan
    write_state(env, robot_qd=qd)
    with torch.inference_mode():
        obs, _, done, extras = env.step(actions)
    assert done.tolist()[:2] == [True, False] and not bool(extras["time_outs"][0])
    assert env.continued_episodes.tolist()[:2] == [0, 1] and torch.isfinite(obs["policy"]).all()
    # an explicit reset restarts the count too
    env.reset(torch.tensor([False, True, False]))
    assert env.continued_episodes.tolist()[:2] == [0, 0]
