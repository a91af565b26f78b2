"""Downstream tasks and ``safe-skills hrl`` on the CPU: rewards, the hierarchical wrapper, frozen skills, runs."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from safe_skills.config_utils import ConfigError
from safe_skills.rotations import yaw_rotation
from safe_skills.tasks.box_tasks import BoxTask, TaskCfg
from cli_runner import run_cli

TRAIN_SHORT = ["env.num_envs=4", "env.decimation=2", "env.episode_length=30", "device=cpu"]
SHORT = [*TRAIN_SHORT[:2], "task.episode_length=30", "device=cpu"]  # a task's horizon is task.episode_length


def _pose(position: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    return torch.cat([position, rotation.reshape(-1, 9)], dim=-1)


@pytest.mark.parametrize("name", ["orientation", "position", "pose"])
def test_task_reward_is_zero_at_the_goal_and_negative_elsewhere(name):
    task = BoxTask(TaskCfg(name=name), 3, "cpu")
    goal_p = torch.tensor([[0.4, 0.0, -0.1], [0.5, 0.1, -0.1], [0.3, -0.1, -0.1]])
    goal_r = yaw_rotation(torch.tensor([0.0, 1.0, -2.0]))
    task.set_goals(goal_p, goal_r)
    at_goal = task.distance(_pose(goal_p, goal_r))
    assert torch.allclose(at_goal, torch.zeros(3), atol=1e-3)
    assert task.success(_pose(goal_p, goal_r)).all()
    moved = _pose(goal_p + torch.tensor([0.1, 0.0, 0.0]), goal_r @ yaw_rotation(torch.tensor([0.5, 0.5, 0.5])))
    d = task.distance(moved)
    expected = {"orientation": 0.5, "position": 0.1, "pose": 5.0 * 0.1 + 0.5}[name]
    assert torch.allclose(d, torch.full((3,), expected), atol=1e-4)
    # the paper's reward is minus the distance after the step; `progress` is how much closer the step came
    assert torch.allclose(task.reward(d, at_goal), -at_goal)
    progress = BoxTask(TaskCfg(name=name, reward="progress"), 3, "cpu")
    assert torch.allclose(progress.reward(d, at_goal), d - at_goal) and (progress.reward(at_goal, d) < 0).all()
    assert not task.success(moved).any()


def test_geodesic_angle_of_a_flipped_box_is_pi():
    task = BoxTask(TaskCfg(name="orientation"), 1, "cpu")
    task.set_goals(torch.zeros(1, 3), torch.eye(3).unsqueeze(0))
    flipped = torch.diag(torch.tensor([1.0, -1.0, -1.0])).unsqueeze(0)
    assert math.isclose(float(task.distance(_pose(torch.zeros(1, 3), flipped))), math.pi, rel_tol=1e-5)


def test_goals_are_resampled_only_where_masked():
    task = BoxTask(TaskCfg(name="pose"), 4, "cpu", seed=3)
    start = _pose(torch.tensor([[0.4, 0.0, -0.1]]).repeat(4, 1), torch.eye(3).repeat(4, 1, 1))
    task.resample(start)
    before_p, before_r = task.goal_position.clone(), task.goal_rotation.clone()
    assert ((before_p[:, :2] - 0.4 * torch.tensor([1.0, 0.0])).abs() <= 0.15 + 1e-6).all()
    assert torch.equal(before_p[:, 2], start[:, 2])  # the goal rests on the table like the box
    task.resample(start, torch.tensor([False, True, False, False]))
    assert torch.equal(task.goal_position[[0, 2, 3]], before_p[[0, 2, 3]])
    assert not torch.equal(task.goal_position[1], before_p[1])
    assert torch.equal(task.goal_rotation[[0, 2, 3]], before_r[[0, 2, 3]])
    assert task.observe(start).shape == (4, 12) and task.goal_dim == 12


def test_outcomes_log_success_per_bearing_of_the_goal_from_the_episode_start():
    from safe_skills.tasks.task_env import _EpisodeOutcomes

    task = BoxTask(TaskCfg(name="position"), 4, "cpu", seed=0)
    start = _pose(torch.tensor([[0.4, 0.0, 0.8]]).repeat(4, 1), torch.eye(3).repeat(4, 1, 1))
    goals = torch.tensor([[0.5, 0.0, 0.8], [0.3, 0.0, 0.8], [0.3, 0.01, 0.8], [0.4, 0.1, 0.8]])  # +x, -x, -x, +y
    task.set_goals(goals, torch.eye(3).repeat(4, 1, 1))
    outcomes = _EpisodeOutcomes(4, torch.device("cpu"), ("position_error", "rotation_error"))
    outcomes.start(task.planar_offset(start))
    assert outcomes.log()["Task/success_by_bearing/+x"].isnan()  # nothing finished yet
    final = start.clone()
    final[:, :3] = goals + torch.tensor([[0.01, 0, 0], [0.2, 0, 0], [0.0, 0.01, 0], [0.0, 0.0, 0.0]])
    outcomes.end(torch.tensor([True, True, True, False]), task, final)
    log = outcomes.log()
    assert log["Task/success_rate"] == pytest.approx(2 / 3)
    assert log["Task/success_by_bearing/+x"] == 1.0 and log["Task/success_by_bearing/-x"] == 0.5
    assert log["Task/success_by_bearing/+y"].isnan()  # its episode has not ended
    # a new goal for world 1 only (now toward -y): its next finished episode counts there, the others keep theirs
    task.set_goals(torch.tensor([[0.5, 0.0, 0.8], [0.4, -0.1, 0.8], [0.3, 0.01, 0.8], [0.4, 0.1, 0.8]]),
                   torch.eye(3).repeat(4, 1, 1))
    outcomes.start(task.planar_offset(start), torch.tensor([False, True, False, False]))
    outcomes.end(torch.tensor([False, True, False, True]), task, start)  # both fail: the box stayed at the start
    log = outcomes.log()
    assert log["Task/success_by_bearing/-y"] == 0.0 and log["Task/success_by_bearing/-x"] == 1.0
    assert log["Task/success_by_bearing/+y"] == 0.0
    assert BoxTask(TaskCfg(name="orientation"), 4, "cpu").planar_offset(start) is None


@pytest.mark.parametrize("name,size", [("orientation", 9), ("position", 3), ("pose", 12)])
def test_relative_goal_view_is_zero_at_the_goal(name, size):
    """``goal_observation=relative`` shows what is left to do: p_g - p and R_g R^T (the identity at the goal)."""
    task = BoxTask(TaskCfg(name=name, goal_observation="both"), 2, "cpu")
    goal_p, goal_r = torch.tensor([[0.4, 0.1, -0.1], [0.5, 0.0, -0.1]]), yaw_rotation(torch.tensor([0.3, -2.0]))
    task.set_goals(goal_p, goal_r)
    view = task.observe(_pose(goal_p, goal_r))
    assert view.shape == (2, 2 * size) and task.goal_dim == 2 * size
    absolute, relative = view[:, :size], view[:, size:]
    identity = torch.eye(3).reshape(9).repeat(2, 1)
    expected_rel = {"orientation": identity, "position": torch.zeros(2, 3),
                    "pose": torch.cat([torch.zeros(2, 3), identity], dim=-1)}[name]
    assert torch.allclose(relative, expected_rel, atol=1e-6)
    expected_abs = {"orientation": goal_r.reshape(2, 9), "position": goal_p,
                    "pose": torch.cat([goal_p, goal_r.reshape(2, 9)], dim=-1)}[name]
    assert torch.allclose(absolute, expected_abs)
    # a box 0.1 m short in x and turned 0.5 rad short: p_g - p = +0.1 x, R_g R^T = a yaw of +0.5
    moved = _pose(goal_p - torch.tensor([0.1, 0.0, 0.0]), goal_r @ yaw_rotation(torch.tensor([-0.5, -0.5])))
    rel = BoxTask(TaskCfg(name="pose", goal_observation="relative"), 2, "cpu")
    rel.set_goals(goal_p, goal_r)
    out = rel.observe(moved)
    assert torch.allclose(out[:, :3], torch.tensor([[0.1, 0.0, 0.0]] * 2), atol=1e-6)
    assert torch.allclose(out[:, 3:], yaw_rotation(torch.tensor([0.5, 0.5])).reshape(2, 9), atol=1e-5)


def test_point_reach_goals_lie_in_their_ring_and_success_is_the_tolerance():
    from safe_skills.tasks.point_tasks import PointReachTask, PointTaskCfg

    task = PointReachTask(PointTaskCfg(goal_radius=0.7, min_goal_radius=0.2, tolerance=0.1), 4096, "cpu", seed=1)
    task.resample(torch.zeros(4096, 2))
    r = task.goal.norm(dim=-1)
    assert r.min() >= 0.2 - 1e-6 and r.max() <= 0.7 + 1e-6
    # uniform over the ring's area: the share inside radius 0.5 is (0.25 - 0.04) / (0.49 - 0.04) = 0.467
    assert abs(float((r < 0.5).float().mean()) - 0.467) < 0.03
    angles = torch.atan2(task.goal[:, 1], task.goal[:, 0])
    assert abs(float((angles > 0).float().mean()) - 0.5) < 0.03
    near = task.goal + torch.tensor([0.05, 0.0])
    assert task.success(near).all() and not task.success(task.goal + torch.tensor([0.0, 0.2])).any()
    assert torch.allclose(task.observe(near), task.goal)
    assert task.errors(near)["position_error"].allclose(torch.full((4096,), 0.05), atol=1e-6)


def test_tasks_are_refused_on_the_other_scene():
    from safe_skills.tasks.registry import task_settings

    with pytest.raises(ConfigError, match="task=reach is not allowed with env=ambidex_box.*orientation, position, pose"):
        task_settings({"name": "reach"}, "ambidex_box")
    with pytest.raises(ConfigError, match="task=orientation is not allowed with env=pointmass.*reach"):
        task_settings({"name": "orientation"}, "pointmass")
    with pytest.raises(ConfigError, match="task.reward"):
        task_settings({"name": "position", "reward": "sparse"}, "ambidex_box")
    with pytest.raises(ConfigError, match="task.min_goal_radius"):
        task_settings({"name": "reach", "goal_radius": 0.3, "min_goal_radius": 0.5}, "pointmass")


def test_goal_yaw_is_drawn_around_the_start_yaw_unless_the_world_frame_is_asked_for():
    # boxes start at quarter turns (env.reset.box_yaw_quarter_turns): the turn to do must stay within yaw_range
    start_yaw = torch.tensor([0.0, math.pi / 2, math.pi, -math.pi / 2]).repeat(256)
    start = _pose(torch.tensor([[0.4, 0.0, -0.1]]).repeat(1024, 1), yaw_rotation(start_yaw))
    around_start = BoxTask(TaskCfg(name="orientation", yaw_range=0.5), 1024, "cpu", seed=1)
    around_start.resample(start)
    turn = around_start.errors(start)["rotation_error"]
    assert float(turn.max()) <= 0.5 + 1e-5 and float(turn.max()) > 0.45  # uniform in +-0.5 around each start
    world = BoxTask(TaskCfg(name="orientation", yaw_range=0.5, yaw_reference="world"), 1024, "cpu", seed=1)
    world.resample(start)
    turn = world.errors(start)["rotation_error"]
    assert float(turn.max()) > math.pi - 0.5 - 1e-3  # the box at pi, the goal near 0: nearly a half turn
    assert torch.allclose(turn[2::4], math.pi - world.errors(_pose(start[:, :3], torch.eye(3).repeat(1024, 1, 1)))
                          ["rotation_error"][2::4], atol=1e-4)
    with pytest.raises(ConfigError, match="task.yaw_reference"):
        TaskCfg(name="orientation", yaw_reference="table")


def test_unknown_task_is_refused():
    with pytest.raises(ConfigError, match="task='push' is not allowed"):
        TaskCfg(name="push")


class _RecordingSkills(torch.nn.Module):
    """Wraps FrozenSkills and records every skill it is asked to execute."""

    def __init__(self, inner):
        super().__init__()
        self.inner, self.skill_dim, self.calls = inner, inner.skill_dim, []

    def act(self, state, skill, stochastic=False):
        self.calls.append(skill.clone())
        return self.inner.act(state, skill, stochastic)


def test_hierarchical_env_holds_z_for_n_steps_and_sums_rewards(skill_checkpoint):
    from conftest import make_env
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.tasks.task_env import HierarchicalSkillEnv

    env = make_env(num_envs=3)
    skills = _RecordingSkills(FrozenSkills(read_skill_checkpoint(skill_checkpoint), "cpu"))
    task = BoxTask(TaskCfg(name="position"), 3, "cpu")
    hrl = HierarchicalSkillEnv(env, skills, task, steps_per_skill=7)
    assert hrl.num_actions == 3 and hrl.max_episode_length == math.ceil(env.max_episode_length / 7)
    # an rsl-rl-lib VecEnv with its own (high-level) episode counters; config and device are the env's
    from rsl_rl.env import VecEnv

    assert isinstance(hrl, VecEnv) and hrl.unwrapped is env and hrl.cfg is env.cfg and hrl.device == env.device
    assert hrl.episode_length_buf.tolist() == [0, 0, 0] and hrl.episode_length_buf is not env.episode_length_buf
    # the reward of a high-level step is the sum of the 7 low-level task rewards (recomputed here)
    rewards, original_step = [], env.step

    def recording_step(actions):
        out = original_step(actions)
        rewards.append(-task.distance(out[3]["next_box_pose"]))
        return out

    env.step = recording_step
    action = torch.tensor([[2.0, 0.0, 0.0], [0.0, -3.0, 0.0], [1.0, 1.0, 1.0]])
    obs, reward, dones, extras = hrl.step(action)
    assert len(skills.calls) == 7 and len(rewards) == 7
    z = action / action.norm(dim=-1, keepdim=True)
    for held in skills.calls:
        assert torch.allclose(held, z)  # the same unit-norm skill at every low-level step
    assert torch.allclose(reward, torch.stack(rewards).sum(0), atol=1e-5)
    assert obs["policy"].shape == (3, 46 + 3) and not dones.any()
    assert "Task/success_rate" in extras["log"] and "Safety/safety_rate" in extras["log"]


def test_hierarchical_env_holds_the_robot_still_where_the_goal_is_reached(skill_checkpoint):
    """task.hold_within: a world within the tolerance at a skill boundary runs no skill: its low-level action is
    the env's hold action (equilibrium = the joint positions at the hold's start), kept while it stays within, and
    the robot stops; the others run their skills; a torque env refuses the option."""
    import warp as wp
    from conftest import make_env
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.tasks.task_env import HierarchicalSkillEnv

    env = make_env(num_envs=3)
    skills = FrozenSkills(read_skill_checkpoint(skill_checkpoint), "cpu")
    task = BoxTask(TaskCfg(name="position"), 3, "cpu")
    hrl = HierarchicalSkillEnv(env, skills, task, steps_per_skill=4, hold_within=0.5)
    applied, original_step = [], env.step

    def recording_step(actions):
        applied.append(actions.clone())
        return original_step(actions)

    env.step = recording_step
    action = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    far = lambda box: box[:, :3] + torch.tensor([0.15, 0.0, 0.0])  # noqa: E731
    box = env.get_observations()["box_pose"]
    task.set_goals(far(box), box[:, 3:].reshape(3, 3, 3))
    for _ in range(3):  # every world runs its skill: the arms move
        hrl.step(action)
    assert (torch.stack(applied).abs().amax(dim=-1) > 1e-3).all()
    # world 1 reaches its goal: from the next boundary on it holds the posture it has there
    box = env.get_observations()["box_pose"]
    task.set_goals(torch.stack([far(box)[0], box[1, :3], far(box)[2]]), box[:, 3:].reshape(3, 3, 3))
    expected = env.hold_anchor()[1].clone()
    applied.clear()
    _, _, _, extras = hrl.step(action)
    assert math.isclose(float(extras["log"]["Task/held_share"]), 1 / 3, rel_tol=1e-6)
    for _ in range(5):
        hrl.step(action)
    steps = torch.stack(applied)  # (24, 3 worlds, 14)
    assert torch.equal(steps[:, 1], expected.expand(24, -1))  # one hold action, kept over the boundaries
    assert not torch.equal(steps[0, 0], steps[-1, 0])  # world 0 still runs its skill
    # ... and world 1's robot stays where the hold began (within 5 % of each joint's half-range)
    assert (env.hold_anchor()[1] - expected).abs().max() < 0.05
    # the hold action's equilibrium is the joint position: q_home + a * target_range * half_range
    home = torch.as_tensor(env.home_pose, dtype=torch.float32)
    half = 0.5 * env.cfg.action.target_range * torch.as_tensor(env.spec.upper - env.spec.lower, dtype=torch.float32)
    start = env.layout.robot_q_start
    q = wp.to_torch(env._views["joint_q"])[:, start: start + 14]
    assert torch.allclose(home + env.hold_anchor() * half, q.clamp(home - half, home + half), atol=1e-5)
    # a tolerance of 0.5: a goal 0.6 tolerances away is not held (position tolerance 5 cm: 3 cm off)
    task.set_goals(box[:, :3] + torch.tensor([0.03, 0.0, 0.0]), box[:, 3:].reshape(3, 3, 3))
    assert not task.success(box, 0.5).any() and task.success(box).all()
    with pytest.raises(ValueError, match="hold_within"):
        HierarchicalSkillEnv(make_env(num_envs=2, action="torque"), skills, BoxTask(TaskCfg(name="position"), 2, "cpu"),
                             steps_per_skill=4, hold_within=0.5)


def test_hold_within_outside_0_1_is_a_config_error():
    with pytest.raises(ConfigError, match="task.hold_within"):
        TaskCfg(name="orientation", hold_within=1.5)
    with pytest.raises(ConfigError, match="task.hold_within"):
        TaskCfg(name="orientation", hold_within=float("nan"))
    with pytest.raises(ConfigError, match="task.hold_check"):
        TaskCfg(name="orientation", hold_check="always")


def test_hold_within_null_is_the_methods_default():
    """task.hold_within: null (the default) holds at 1.0 tolerance for HRL on impedance skills, not for SafeRL or
    for raw-torque skills (no hold action); an explicit hold either cannot do is refused, naming the key."""
    from hydra import compose, initialize_config_dir

    from safe_skills.commands.hrl import with_hold_within
    from safe_skills.paths import config_dir

    def composed(*overrides):
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
            return compose("hrl", overrides=[*SHORT, *overrides])

    hrl = composed("task=orientation")
    assert hrl.task.hold_within is None
    assert with_hold_within(hrl).task.hold_within == 1.0 and hrl.task.hold_within is None  # a copy, not in place
    assert with_hold_within(composed("task=position", "algo=saferl")).task.hold_within == 0.0
    assert with_hold_within(composed("task=pose", "env.action.type=torque")).task.hold_within == 0.0
    assert with_hold_within(composed("task=pose", "task.hold_within=0.5")).task.hold_within == 0.5
    assert with_hold_within(composed("task=pose", "task.hold_within=0")).task.hold_within == 0.0
    with pytest.raises(ConfigError, match="task.hold_within=0.5.*torque"):
        with_hold_within(composed("task=pose", "env.action.type=torque", "task.hold_within=0.5"))
    with pytest.raises(ConfigError, match="task.hold_within"):
        with_hold_within(composed("task=pose", "task.hold_within=yes"))
    # the box tasks hold from the control step the goal is reached (measured: docs/hrl.md); the testbed's reach at
    # skill boundaries, what its table was measured with
    assert [composed(f"task={t}").task.hold_check for t in ("position", "orientation", "pose")] == ["step"] * 3


def test_the_horizons_and_the_goal_map_preset_compose_as_documented(skill_checkpoint):
    """Orientation's T is 375 (SASD's skills turn the box more slowly: docs/hrl.md), position's and pose's 250; the
    preset +experiment=hrl_goal_map sets the GPU runs' set-up and nothing else, and refuses to go where it has no
    meaning (SafeRL, skill training) with a message that says where it belongs."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from safe_skills.commands.hrl import validate
    from safe_skills.paths import config_dir

    def composed(*overrides, short=True):
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
            return compose("hrl", overrides=[*(SHORT if short else ()), *overrides])

    assert [composed(f"task={t}", short=False).task.episode_length for t in ("orientation", "position", "pose")] == [
        375, 250, 250]
    plain, preset = composed("task=pose"), composed("task=pose", "+experiment=hrl_goal_map")
    mapped = preset.algo.goal_map
    assert (preset.task.steps_per_skill, mapped.use, mapped.std, mapped.kl_coef) == (5, "residual", 0.05, 0.1)
    assert (mapped.learned.path_cost, mapped.learned.settle_within, mapped.learned.batch_size) == ("closest", 1.0, 8192)
    assert (plain.task.steps_per_skill, plain.algo.goal_map.use) == (10, "none")  # the paper's without it
    differ = {k for k in OmegaConf.to_container(plain, resolve=False) if plain[k] != preset[k]}
    assert differ == {"task", "algo"}
    validate(composed("task=pose", "+experiment=hrl_goal_map", f"skills={skill_checkpoint}"))
    with pytest.raises(ConfigError, match=r"algo.goal_map belongs to algo=hrl"):
        validate(composed("task=pose", "algo=saferl", "+experiment=hrl_goal_map"))
    # the skill-switch limit is HRL's: SafeRL chooses no skills; a value out of (0, 180] names the key
    assert composed("task=pose").task.max_switch_angle == 180
    with pytest.raises(ConfigError, match=r"task.max_switch_angle=90 is not allowed with algo=saferl"):
        validate(composed("task=pose", "algo=saferl", "task.max_switch_angle=90"))
    with pytest.raises(ConfigError, match=r"task.max_switch_angle=0.*degrees in \(0, 180\]"):
        validate(composed("task=pose", "task.max_switch_angle=0", f"skills={skill_checkpoint}"))
    # the blend of a switch: HRL's, shorter than a skill (n = 10: pose's task.steps_per_skill; null: the skills'
    # n_train, 10 for these skills)
    assert composed("task=pose").task.switch_blend_steps == 0
    with pytest.raises(ConfigError, match=r"task.switch_blend_steps=10 is not allowed: expected an integer in \[0, n\) "
                                          r"with n = 10 control steps per skill"):
        validate(composed("task=pose", "task.steps_per_skill=null", "task.switch_blend_steps=10",
                          f"skills={skill_checkpoint}"))
    validate(composed("task=pose", "task.switch_blend_steps=9", f"skills={skill_checkpoint}"))
    with pytest.raises(ConfigError, match=r"task.switch_blend_steps=10 is not allowed: expected an integer in \[0, n\) "
                                          r"with n = task.steps_per_skill = 10"):
        validate(composed("task=pose", "task.switch_blend_steps=10", f"skills={skill_checkpoint}"))
    with pytest.raises(ConfigError, match=r"task.switch_blend_steps=5 is not allowed"):
        validate(composed("task=pose", "+experiment=hrl_goal_map", "task.switch_blend_steps=5",
                          f"skills={skill_checkpoint}"))
    with pytest.raises(ConfigError, match=r"task.switch_blend_steps=2 is not allowed with algo=saferl"):
        validate(composed("task=pose", "algo=saferl", "task.switch_blend_steps=2"))
    with pytest.raises(ConfigError, match=r"task.switch_blend_steps=True is not allowed"):
        validate(composed("task=pose", "task.switch_blend_steps=true", f"skills={skill_checkpoint}"))


def test_hrl_training_leaves_the_skill_policy_unchanged(skill_checkpoint, tmp_path):
    from hydra import compose, initialize_config_dir

    from safe_skills.commands import hrl
    from safe_skills.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("hrl", overrides=[*SHORT, f"skills={skill_checkpoint}", "algo.num_steps_per_env=2"])
    runner, env, skills = hrl.build(cfg, tmp_path / "run")
    before = {k: v.clone() for k, v in skills.state_dict().items()}
    runner.learn(2, init_at_random_ep_len=False)
    after = skills.state_dict()
    assert before.keys() == after.keys()
    for key in before:
        assert torch.equal(before[key], after[key]), key
    assert not any(p.requires_grad for p in skills.parameters())
    # while the task policy did change
    assert runner.completed_iterations == 2
    assert runner.run_config["task"]["hold_within"] == 1.0  # null resolved: the value a resume compares against


def test_hrl_applies_the_skills_actions_as_their_training_did(skill_checkpoint, tmp_path, capsys):
    """The downstream env takes the action law and control rate from the skills' checkpoint, whatever this run's
    config says (skills trained under one law are other skills under another), and says what it changed."""
    from hydra import compose, initialize_config_dir

    from safe_skills.commands import hrl
    from safe_skills.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("hrl", overrides=[*SHORT, f"skills={skill_checkpoint}", "algo.num_steps_per_env=2",
                                        "env.decimation=4", "env.action.target_reference=current",
                                        "env.action.target_range=0.2", "env.box.mass=0.9"])
    runner, env, _ = hrl.build(cfg, tmp_path / "run")
    base = env.env
    assert base.decimation == 2  # the skills' (SKILL_RUN), not this run's 4
    assert base.cfg.action.target_reference == "home" and base.cfg.action.target_range == 1.0
    assert base.cfg.box.mass == pytest.approx(0.9)  # the scene is the task's to change
    printed = capsys.readouterr().out
    assert "the skills' action law" in printed and "env.decimation: 4 -> 2" in printed
    assert "env.action.target_reference: 'current' -> 'home'" in printed
    assert runner.run_config["env"]["decimation"] == 2  # what a resume compares against
    # a checkpoint from before env.action.smoothing existed ran unfiltered: its skills keep running so
    older = {k: v for k, v in runner.run_config.items()}
    older["env"] = {**older["env"], "action": {k: v for k, v in older["env"]["action"].items() if k != "smoothing"}}
    filtered = cfg.copy()
    filtered.env.action.smoothing = 0.2
    adopted, changes = hrl.with_skill_control(filtered, older)
    assert adopted.env.action.smoothing == 1.0 and "env.action.smoothing: 0.2 -> 1.0" in changes
    adopted, changes = hrl.with_skill_control(cfg, {"env": {"name": "pointmass", "damping": 3.0}})
    assert changes == [] and adopted.env.decimation == 4  # another scene's settings are not mixed in


@pytest.mark.parametrize("task", ["orientation", "position", "pose"])
def test_two_iteration_hrl_run_of_each_task(skill_checkpoint, tmp_path, task):
    out = tmp_path / "run"
    proc = run_cli("hrl", f"task={task}", f"skills={skill_checkpoint}", *SHORT, "train.max_iterations=2",
                   f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "[hrl] iteration 2/2" in proc.stdout
    _check_events(out, ("Task/success_rate", "Task/mean_reward_per_step", "Task/step_reward", "Safety/safety_rate"))
    bearing_tags = ("Task/success_by_bearing/+x", "Task/success_by_bearing/-x+y")
    if task == "orientation":  # no position goal, no bearing
        assert not any("success_by_bearing" in tag for tag in _scalar_tags(out))
    else:
        _check_events(out, bearing_tags)
    # the first episodes (T = 30) end half-way through iteration 1 (6 skills x n = 10): it logs their rate
    for tag in ("Safety/safety_rate", "Task/success_rate"):
        values = _event_values(out, tag)
        assert len(values) == 2 and all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in values), (tag, values)
    ckpt = torch.load(out / "checkpoints" / "latest.pt", weights_only=True)
    assert ckpt["fingerprint"]["task"] == task and ckpt["iter"] == 2


def test_hrl_failures_tool_accounts_for_every_failing_episode(skill_checkpoint, tmp_path):
    """tools/hrl_failures.py on a short HRL run: every failing episode has a first step within the horizon and at
    least one constraint bit, and the counts add up to the safety rate it reports."""
    import json
    import subprocess
    import sys

    out = tmp_path / "run"
    proc = run_cli("hrl", "task=orientation", f"skills={skill_checkpoint}", *SHORT, "train.max_iterations=1",
                   f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    root = Path(__file__).resolve().parents[1]
    report = tmp_path / "failures.json"
    done = subprocess.run([sys.executable, str(root / "tools" / "hrl_failures.py"), str(out / "checkpoints" / "latest.pt"),
                           "--num-envs", "8", "--out", str(report)], capture_output=True, text=True, cwd=root)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(report.read_text())
    assert result["num_episodes"] == 8 and result["horizon"] == 30 and result["t_train"] >= 1
    steps = result["first_failure_steps"]
    assert len(steps) == round((1.0 - result["safety_rate"]) * 8)
    assert all(1 <= s <= 30 for s in steps) and sum(result["first_failure"].values()) == len(steps)
    assert sum(result["constraints_at_first_failure"].values()) >= len(steps)
    # each failing episode is counted once by where in its skill it failed and by whether the robot was held
    assert sum(result["first_failure_step_within_skill"].values()) == len(steps)
    assert sum(result["first_failure_hold"].values()) == len(steps)
    # one fastest joint per joint-velocity failure
    assert sum(result["fastest_joint_at_velocity_failure"].values()) == result["constraints_at_first_failure"][
        "joint_velocity"]
    assert (result["speed_over_top_at_velocity_failure"] is None) == (
        result["constraints_at_first_failure"]["joint_velocity"] == 0)
    switches = result["switch_cosine_share"]  # at most one switch per world and later high-level step
    assert 0 <= switches["count"] <= 8 * (result["horizon"] // result["steps_per_skill"] - 1)
    if switches["count"]:
        assert sum(v for k, v in switches.items() if k != "count") == pytest.approx(1, abs=1e-3)
    assert result["switch_cosine_share_at_failure"]["count"] <= len(steps)
    runs = result["same_skill_steps_share"]  # one per world and high-level step before its first failure
    assert 8 <= runs["count"] <= 8 * (result["horizon"] // result["steps_per_skill"])
    assert sum(v for k, v in runs.items() if k != "count") == pytest.approx(1, abs=1e-3)
    assert result["same_skill_steps_share_at_failure"]["count"] <= len(steps)
    bins = result["success_by_goal_turn_deg"]  # orientation goals: yaw bins, no travel bins
    assert sum(b["episodes"] for b in bins.values()) == 8 and result["success_by_goal_travel_cm"] is None
    binned = sum(b["success_rate"] * b["episodes"] for b in bins.values() if b["episodes"]) / 8
    assert binned == pytest.approx(result["success_rate"], abs=1e-6)  # each world ran exactly one episode
    assert result["success_at_any_step_rate"] >= result["success_rate"]  # the last step is one of the steps
    done = subprocess.run([sys.executable, str(root / "tools" / "hrl_failures.py"), str(out / "checkpoints" / "latest.pt"),
                           "--num-envs", "4", "--skills", str(tmp_path / "missing.pt")], capture_output=True,
                          text=True, cwd=root)
    assert done.returncode != 0 and "missing.pt" in done.stderr  # --skills is the path the run loads
    done = subprocess.run([sys.executable, str(root / "tools" / "hrl_failures.py"), str(out / "checkpoints" / "latest.pt"),
                           "--act", "prior"], capture_output=True, text=True, cwd=root)
    assert done.returncode != 0 and "--act prior needs a residual policy" in done.stderr


def test_hrl_failures_follows_another_task_with_a_runs_map(tmp_path):
    """tools/hrl_failures.py --act prior --task: the committed position run's map (fitted at GPU scale) follows
    orientation goals; omega's networks are not loaded, the run's n and the hold carry over, and --task needs the
    map alone and a task that exists."""
    import json
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    ckpt = root / "results/checkpoints/h100-2026-12-22-horizon/hrl_pos_t75std005_s0_it50.pt"
    skills = root / "results/checkpoints/h100-2026-12-21/sasd_eps005_seed0_it300.pt"
    tool = [sys.executable, str(root / "tools" / "hrl_failures.py"), str(ckpt), "--skills", str(skills)]
    report = tmp_path / "failures.json"
    done = subprocess.run([*tool, "--num-envs", "4", "--act", "prior", "--task", "orientation", "--override",
                           "task.episode_length=10", "--override", "task.hold_within=1.0", "--out", str(report)],
                          capture_output=True, text=True, cwd=root)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(report.read_text())
    assert result["task"] == "orientation" and result["horizon"] == 10 and result["steps_per_skill"] == 5
    assert result["success_by_goal_travel_cm"] is None  # orientation goals: no distance to travel
    assert sum(b["episodes"] for b in result["success_by_goal_turn_deg"].values()) == 4
    done = subprocess.run([*tool, "--num-envs", "4", "--act", "sample", "--task", "pose", "--override",
                           "task.episode_length=10", "--out", str(report)], capture_output=True, text=True, cwd=root)
    assert done.returncode == 0, done.stderr[-3000:]  # omega as a residual run starts: the map plus its noise
    result = json.loads(report.read_text())
    assert result["task"] == "pose" and result["act"] == "sample" and result["success_by_goal_travel_cm"] is not None
    done = subprocess.run([*tool, "--task", "orientation"], capture_output=True, text=True, cwd=root)
    assert done.returncode != 0 and "use it with --act prior" in done.stderr  # --act mean: omega's own networks
    done = subprocess.run([*tool, "--act", "prior", "--task", "poses"], capture_output=True, text=True, cwd=root)
    assert done.returncode != 0 and "'poses'" in done.stderr and "orientation" in done.stderr


def test_saferl_two_iterations_and_resume(tmp_path):
    out = tmp_path / "run"
    common = ["hrl", "task=position", "algo=saferl", *SHORT, "algo.num_steps_per_env=16"]
    proc = run_cli(*common, "train.max_iterations=2", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "lambda" in proc.stdout and "SafeRL" in proc.stdout
    _check_events(out, ("Task/success_rate", "Task/step_reward", "Safety/safety_rate", "SASD/lambda", "SASD/task_reward"))
    proc = run_cli(*common, "train.max_iterations=3", f"resume={out / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "[hrl] iteration 3/3" in proc.stdout and "after 2 iterations" in proc.stdout


def test_hrl_bad_input(skill_checkpoint, tmp_path):
    proc = run_cli("hrl", "task=orientation", *SHORT, f"hydra.run.dir={tmp_path / 'a'}", cwd=tmp_path)
    assert proc.returncode == 2 and "skills=null is not allowed" in proc.stderr
    proc = run_cli("hrl", "task=push", f"skills={skill_checkpoint}", *SHORT, f"hydra.run.dir={tmp_path / 'b'}",
                   cwd=tmp_path)
    assert proc.returncode != 0 and "push" in proc.stderr and "orientation" in proc.stderr
    # the hold acts at skill boundaries: the flat SafeRL policy has none, so it refuses the key rather than ignore it
    proc = run_cli("hrl", "task=position", "algo=saferl", *SHORT, "task.hold_within=0.5",
                   f"hydra.run.dir={tmp_path / 'e'}", cwd=tmp_path)
    assert proc.returncode == 2 and "task.hold_within=0.5" in proc.stderr and "algo=hrl" in proc.stderr
    # an HRL checkpoint is not a skills checkpoint
    run_dir = tmp_path / "c"
    proc = run_cli("hrl", "task=position", "algo=saferl", *SHORT, "algo.num_steps_per_env=4",
                   "train.max_iterations=1", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    proc = run_cli("hrl", "task=position", f"skills={run_dir / 'checkpoints' / 'latest.pt'}", *SHORT,
                   f"hydra.run.dir={tmp_path / 'd'}", cwd=tmp_path)
    assert proc.returncode == 2 and "safe-skills/hrl-1" in proc.stderr
    # resuming HRL on skills of another skill dimension is refused by the fingerprint
    other = tmp_path / "other"
    proc = run_cli("train", *TRAIN_SHORT, "skill.dim=5", "skill.steps_per_skill=10", "train.num_steps_per_env=8",
                   "train.max_iterations=1", f"hydra.run.dir={other}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    hrl_run = tmp_path / "e"
    proc = run_cli("hrl", "task=pose", f"skills={skill_checkpoint}", *SHORT, "algo.num_steps_per_env=1",
                   "train.max_iterations=1", f"hydra.run.dir={hrl_run}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    proc = run_cli("hrl", "task=pose", f"skills={other / 'checkpoints' / 'latest.pt'}", *SHORT,
                   "algo.num_steps_per_env=1", "train.max_iterations=2", f"resume={hrl_run / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'f'}", cwd=tmp_path)
    assert proc.returncode == 2 and "skill_dim" in proc.stderr


def _event_values(run_dir: Path, tag: str) -> list[float]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return [s.value for s in events.Scalars(tag)]


def _scalar_tags(run_dir: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return set(events.Tags()["scalars"])


def _check_events(run_dir: Path, tags: tuple[str, ...]) -> None:
    found = _scalar_tags(run_dir)
    for tag in tags:
        assert any(t == tag or t.endswith("/" + tag) for t in found), (tag, sorted(found))


def test_hrl_on_the_testbed_with_a_slim_skills_checkpoint(tmp_path):
    """`safe-skills hrl env=pointmass task=reach` on a point-mass repertoire reduced by tools/slim_checkpoint.py
    to what HRL needs (policy and phi): the horizon and skill count are announced, the task's errors logged."""
    import subprocess
    import sys

    skills = tmp_path / "skills"
    proc = run_cli("train", "env=pointmass", "+experiment=sasd_eps005", "env.num_envs=32", "device=cpu",
                   "train.max_iterations=1", f"hydra.run.dir={skills}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    slim = tmp_path / "slim.pt"
    tool = Path(__file__).resolve().parents[1] / "tools" / "slim_checkpoint.py"
    done = subprocess.run([sys.executable, str(tool), str(skills / "checkpoints" / "latest.pt"), str(slim)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    payload = torch.load(slim, weights_only=True)
    assert "actor_state_dict" in payload and not any("optimizer" in k for k in payload)
    assert "critic_state_dict" not in payload and "safety_critic_state_dict" in payload  # for eval's calibration
    policy_only = tmp_path / "policy.pt"  # --keep policy: the committed form, without the safety critic
    done = subprocess.run([sys.executable, str(tool), str(skills / "checkpoints" / "latest.pt"), str(policy_only),
                           "--keep", "policy"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    payload = torch.load(policy_only, weights_only=True)
    assert "actor_state_dict" in payload and "discriminator_state_dict" in payload
    assert "safety_critic_state_dict" not in payload and policy_only.stat().st_size < slim.stat().st_size
    out = tmp_path / "hrl"
    proc = run_cli("hrl", "env=pointmass", "task=reach", f"skills={policy_only}", "env.num_envs=32", "device=cpu",
                   "train.max_iterations=3", "algo.num_steps_per_env=4", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "episodes of T = 90 control steps (env.episode_length) = 9 skills of n = 10" in proc.stdout
    _check_events(out, ("Task/success_rate", "Task/final_position_error", "Safety/safety_rate"))
    errors = _event_values(out, "Task/final_position_error")
    assert all(0.0 <= e <= 2.0 for e in errors if math.isfinite(e)) and any(math.isfinite(e) for e in errors)
    proc = run_cli("hrl", "env=pointmass", "task=orientation", f"skills={slim}", "device=cpu", cwd=tmp_path)
    assert proc.returncode == 2 and "task=orientation is not allowed with env=pointmass" in proc.stderr
