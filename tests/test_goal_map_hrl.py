"""``algo.goal_map``: the high-level policy imitates the learned goal-to-skill map, or corrects its proposals (CPU)."""

from __future__ import annotations

import json
import math

import pytest
import torch
from tensordict import TensorDict

from cli_runner import run_cli
from safe_skills.algorithms.residual_ppo import PriorKLTerm
from safe_skills.algorithms.goal_map_hrl import (GoalMapCfg, GoalMapPrior, fit_policy_mean, goal_map_settings,
                                                set_policy_std, start_residual, task_goal_view)
from safe_skills.config_utils import ConfigError
from safe_skills.tasks.box_tasks import BoxTask, TaskCfg

SMALL_MAP = ["algo.goal_map.rounds=2", "algo.goal_map.steps=30", "algo.goal_map.epochs=5",
             "algo.goal_map.learned.candidates=8", "algo.goal_map.learned.plan_depth=1", "algo.goal_map.learned.epochs=3"]


def _actor(obs_dim: int, skill_dim: int = 3, std: float = 1.0):
    from rsl_rl.models import MLPModel

    example = TensorDict({"policy": torch.zeros(2, obs_dim)}, batch_size=[2])
    return MLPModel(example, {"actor": ["policy"]}, "actor", skill_dim, hidden_dims=[64, 64], activation="elu",
                    obs_normalization=True,
                    distribution_cfg={"class_name": "GaussianDistribution", "init_std": std, "std_type": "scalar"})


def test_the_policy_mean_learns_a_known_goal_to_skill_map():
    """Regression of omega's mean onto labels that are a known function of the observation (the bearing of a goal
    from a point, in 3-d): after the fit the mean points where the labels do, on held-out observations too."""
    torch.manual_seed(0)
    obs = torch.randn(2048, 6) * torch.tensor([1.0, 1.0, 1.0, 5.0, 5.0, 5.0])  # [p, g], goals on a larger scale
    bearing = lambda o: torch.nn.functional.normalize(o[:, 3:] - o[:, :3], dim=-1)  # noqa: E731
    actor = _actor(6)
    actor.update_normalization(TensorDict({"policy": obs}, batch_size=[2048]))
    with torch.no_grad():
        before = torch.nn.functional.cosine_similarity(actor(TensorDict({"policy": obs}, batch_size=[2048])),
                                                       bearing(obs), dim=-1).mean()
    cosine = fit_policy_mean(actor, obs, bearing(obs), GoalMapCfg(epochs=30, batch_size=256), seed=0)
    held = torch.randn(512, 6) * torch.tensor([1.0, 1.0, 1.0, 5.0, 5.0, 5.0])
    with torch.no_grad():
        after = torch.nn.functional.cosine_similarity(actor(TensorDict({"policy": held}, batch_size=[512])),
                                                      bearing(held), dim=-1)
    assert abs(float(before)) < 0.3 and cosine > 0.95 and float(after.mean()) > 0.9
    assert int(actor.obs_normalizer.count) == 2048  # the normaliser was updated, the fit did not change it
    set_policy_std(actor, 0.25)
    assert torch.allclose(actor.distribution.std_param, torch.full((3,), 0.25))


def test_the_map_plans_on_the_task_s_own_features():
    """Position goals count x, y in units of the position tolerance and not the yaw; orientation the reverse;
    pose both; the goals' features are the task's goals."""
    task = BoxTask(TaskCfg(name="position", position_tolerance=0.04), 3, "cpu", seed=0)
    task.resample(torch.cat([torch.zeros(3, 3), torch.eye(3).reshape(1, 9).expand(3, 9)], dim=-1))
    view = task_goal_view(task, "cpu")
    assert torch.allclose(view.scale, torch.tensor([0.04, 0.04, 0.0]))
    assert torch.allclose(view.goal_features(task)[:, :2], task.goal[:, :2])
    rot = task_goal_view(BoxTask(TaskCfg(name="orientation", rotation_tolerance=0.3), 3, "cpu"), "cpu")
    assert torch.allclose(rot.scale, torch.tensor([0.0, 0.0, 0.3]))
    pose = task_goal_view(BoxTask(TaskCfg(name="pose"), 3, "cpu"), "cpu")
    assert bool((pose.scale > 0).all())
    # rotation_weight 0.5: the yaw's unit doubles for pose goals (it counts half); orientation has the yaw alone
    half = task_goal_view(BoxTask(TaskCfg(name="pose"), 3, "cpu"), "cpu", rotation_weight=0.5)
    assert torch.allclose(half.scale, pose.scale * torch.tensor([1.0, 1.0, 2.0]))
    rot_half = task_goal_view(BoxTask(TaskCfg(name="orientation", rotation_tolerance=0.3), 3, "cpu"), "cpu", 0.5)
    assert torch.allclose(rot_half.scale, rot.scale)


def test_goal_map_settings_refuse_bad_values():
    cfg, learned = goal_map_settings({"use": "imitate", "rounds": 2, "learned": {"candidates": 16}})
    assert cfg.use == "imitate" and cfg.rounds == 2 and learned.candidates == 16
    with pytest.raises(ConfigError, match="algo.goal_map.use"):
        goal_map_settings({"use": "always"})
    with pytest.raises(ConfigError, match="algo.goal_map.rounds"):
        goal_map_settings({"rounds": 0})
    with pytest.raises(ConfigError, match="algo.goal_map.learned.plan_depth"):
        goal_map_settings({"learned": {"plan_depth": 3}})
    with pytest.raises(ConfigError, match="algo.goal_map.replan_every"):
        goal_map_settings({"learned": {"practice_replan_every": 2}})
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="algo.goal_map.kl_coef"):
            goal_map_settings({"kl_coef": bad})


@pytest.fixture(scope="module")
def testbed_skills(tmp_path_factory):
    """One SASD iteration on the point-mass testbed (32 worlds)."""
    run_dir = tmp_path_factory.mktemp("pm_skills") / "run"
    proc = run_cli("train", "env=pointmass", "+experiment=sasd_eps005", "env.num_envs=32", "device=cpu",
                   "train.max_iterations=1", f"hydra.run.dir={run_dir}", cwd=run_dir.parent)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return run_dir / "checkpoints" / "latest.pt"


def test_hrl_starts_from_the_map_and_counts_its_env_steps(testbed_skills, tmp_path):
    """The command records and fits the map, runs the DAgger rounds, reports them and counts their env steps in
    the run's (checkpoint, budget); a resume does not imitate again."""
    out = tmp_path / "hrl"
    common = ["hrl", "env=pointmass", "task=reach", f"skills={testbed_skills}", "env.num_envs=16", "device=cpu",
              "algo.num_steps_per_env=2", "algo.goal_map.use=imitate", *SMALL_MAP]
    proc = run_cli(*common, "train.max_iterations=1", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for line in ("omega imitates it for 2 DAgger round(s)", "imitation round 2/2",
                 "success of the map", "success of omega's mean", "PPO starts"):
        assert line in proc.stdout, line
    report = json.loads((out / "goal_map.json").read_text())
    # the map: 30 steps recorded + 30 practised per world; DAgger: 2 rounds of 3 skills of n = 10; 16 worlds
    assert report["map"]["env_steps"] == 30 * 2 * 16 and report["imitation"]["env_steps"] == 2 * 3 * 10 * 16
    assert report["env_steps"] == (30 * 2 + 2 * 3 * 10) * 16
    rounds = report["imitation"]["rounds"]
    assert [r["acting"] for r in rounds] == ["map", "policy"]
    assert rounds[1]["labels"] == 2 * 3 * 16 and -1.0 <= rounds[1]["fit_cosine"] <= 1.0
    ckpt = torch.load(out / "checkpoints" / "latest.pt", weights_only=True)
    assert ckpt["env_steps"] == report["env_steps"] + 2 * 16 * 10
    std = ckpt["actor_state_dict"]["distribution.std_param"]
    assert torch.all((std - 0.3).abs() < 0.1), std  # set to algo.goal_map.std, one PPO update since
    assert "goal_map" not in ckpt  # imitation leaves a plain omega
    proc = run_cli(*common, "train.max_iterations=2", f"resume={out / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "imitation round" not in proc.stdout
    resumed = torch.load(tmp_path / "resumed" / "checkpoints" / "latest.pt", weights_only=True)
    assert resumed["env_steps"] == ckpt["env_steps"] + 2 * 16 * 10


def test_hrl_refuses_bad_goal_map_settings(testbed_skills, tmp_path):
    proc = run_cli("hrl", "env=pointmass", "task=reach", f"skills={testbed_skills}", "device=cpu",
                   "algo.goal_map.use=imitate", "algo.goal_map.std=0", cwd=tmp_path)
    assert proc.returncode == 2 and "algo.goal_map.std" in proc.stderr and "Traceback" not in proc.stderr


class _FixedPrior:
    """Proposes skill e_x in every world and records what it was shown."""

    def __init__(self):
        self.calls = []

    def propose(self, env_obs, task, in_use=None):
        self.calls.append(None if in_use is None else in_use.clone())
        n = env_obs["policy"].shape[0]
        return torch.tensor([[1.0, 0.0, 0.0]]).expand(n, 3).clone()


def test_proposals_are_seen_by_the_policy_and_corrected_by_its_action(skill_checkpoint):
    """With proposals the observation ends with z_p (zero until a prior is set) and the skill held is
    normalise(z_p + a): a = 0 holds the proposal itself."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from conftest import make_env
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.tasks.task_env import HierarchicalSkillEnv
    from test_hrl import _RecordingSkills

    env = make_env(num_envs=2)
    skills = _RecordingSkills(FrozenSkills(read_skill_checkpoint(skill_checkpoint), "cpu"))
    hrl = HierarchicalSkillEnv(env, skills, BoxTask(TaskCfg(name="position"), 2, "cpu"), steps_per_skill=2,
                               proposals=True)
    obs = hrl.get_observations()["policy"]
    assert obs.shape == (2, 46 + 3 + 3) and torch.equal(obs[:, -3:], torch.zeros(2, 3))
    prior = _FixedPrior()
    hrl.set_skill_prior(prior)
    assert torch.equal(hrl.get_observations()["policy"][:, -3:], torch.tensor([[1.0, 0.0, 0.0]] * 2))
    obs, _, _, _ = hrl.step(torch.tensor([[0.0, 0.0, 0.0], [-2.0, 1.0, 0.0]]))
    expected = torch.tensor([[1.0, 0.0, 0.0], [-1.0, 1.0, 0.0]]) / torch.tensor([[1.0], [2.0 ** 0.5]])
    assert len(skills.calls) == 2 and all(torch.allclose(held, expected) for held in skills.calls)
    assert torch.allclose(prior.calls[-1], expected)  # the skill just held is a candidate of the next choice
    assert torch.equal(obs["policy"][:, -3:], torch.tensor([[1.0, 0.0, 0.0]] * 2))
    plain = HierarchicalSkillEnv(env, skills, BoxTask(TaskCfg(name="position"), 2, "cpu"), steps_per_skill=2)
    with pytest.raises(ValueError, match="without proposals"):
        plain.set_skill_prior(prior)


def test_a_residual_policy_starts_at_zero_correction():
    actor = _actor(5)
    start_residual(actor, 0.2)
    with torch.no_grad():
        mean = actor(TensorDict({"policy": torch.randn(7, 5) * 10}, batch_size=[7]))
    assert torch.equal(mean, torch.zeros(7, 3))
    assert torch.allclose(actor.distribution.std_param, torch.full((3,), 0.2))


def test_the_kl_to_the_map_pulls_the_correction_back_and_leaves_the_noise_to_ppo():
    """PriorKLTerm: KL(N(mu, s^2) || N(0, s^2)) = sum mu^2 / (2 s^2) on omega's last forward pass; its gradient
    steps shrink omega's mean correction towards the map's proposal (a = 0) and do not touch the std."""
    torch.manual_seed(0)
    actor = _actor(5, std=0.3)
    start_residual(actor, 0.3)
    last = [layer for layer in actor.mlp if isinstance(layer, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.bias.copy_(torch.tensor([0.4, -0.2, 0.1]))
    obs = TensorDict({"policy": torch.randn(64, 5)}, batch_size=[64])
    term = PriorKLTerm(2.0)
    actor(obs, stochastic_output=True)
    loss = term.compute_loss(actor, None, 64)
    assert float(loss.detach()) == pytest.approx(2.0 * (0.16 + 0.04 + 0.01) / (2 * 0.09), rel=1e-5)
    optimiser = torch.optim.SGD(actor.parameters(), lr=0.01)
    norms = []
    for _ in range(30):
        optimiser.zero_grad()
        actor(obs, stochastic_output=True)
        norms.append(float(actor.output_mean.detach().norm(dim=-1).mean()))
        term.compute_loss(actor, None, 64).backward()
        assert actor.distribution.std_param.grad is None or not actor.distribution.std_param.grad.any()
        optimiser.step()
    assert norms[0] == pytest.approx(0.21 ** 0.5, rel=1e-5)
    assert norms[-1] < 0.3 * norms[0] and all(b < a for a, b in zip(norms, norms[1:]))
    stats = term.pop_stats()
    assert norms[-1] < stats["correction_norm"] < norms[0] and stats["prior_kl"] > 0 and term.pop_stats() == {}
    assert PriorKLTerm.kl(torch.zeros(4, 3), torch.full((4, 3), 0.3)).abs().max() == 0
    with pytest.raises(ValueError, match="kl_coef"):
        PriorKLTerm(-1.0)


def test_hrl_residual_on_the_map_saves_it_and_resumes_with_it(testbed_skills, tmp_path):
    """`algo.goal_map.use=residual`: the map is fitted once, proposes the skills, lives in every checkpoint, and a
    resume takes it from there (no refit); the fingerprint keeps plain-HRL checkpoints apart."""
    out = tmp_path / "hrl"
    common = ["hrl", "env=pointmass", "task=reach", f"skills={testbed_skills}", "env.num_envs=16", "device=cpu",
              "algo.num_steps_per_env=2", "algo.goal_map.use=residual", *SMALL_MAP]
    proc = run_cli(*common, "train.max_iterations=1", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "omega learns a correction" in proc.stdout and "imitation round" not in proc.stdout
    report = json.loads((out / "goal_map.json").read_text())
    assert report["use"] == "residual" and report["env_steps"] == 30 * 2 * 16
    ckpt = torch.load(out / "checkpoints" / "latest.pt", weights_only=True)
    assert ckpt["env_steps"] == report["env_steps"] + 2 * 16 * 10 and ckpt["fingerprint"]["goal_map"] == "residual"
    state = ckpt["goal_map"]
    assert state["plan_depth"] == 1 and state["candidates"] == 8 and state["skill_dim"] == 2
    view = task_goal_view(__import__("safe_skills.tasks.point_tasks", fromlist=["x"]).PointReachTask(
        __import__("safe_skills.tasks.point_tasks", fromlist=["x"]).PointTaskCfg(), 4, "cpu"), "cpu")
    prior = GoalMapPrior.from_state(state, view, 10, "cpu")
    assert torch.equal(prior.selector.model.state_dict()["net.0.weight"], state["model"]["net.0.weight"])
    first = ckpt["actor_state_dict"]
    assert first["mlp.0.weight"].shape[1] == 4 + 2 + 2  # [position, velocity], goal, proposal
    last = max(k for k in first if k.startswith("mlp.") and k.endswith(".weight"))
    # the value warm-up (10 iterations by default) kept omega's zero correction while the critic learned
    assert torch.equal(first[last], torch.zeros_like(first[last]))
    assert torch.equal(first[last.replace("weight", "bias")], torch.zeros_like(first[last.replace("weight", "bias")]))
    proc = run_cli(*common, "train.max_iterations=2", f"resume={out / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "the map of the checkpoint proposes" in proc.stdout and "recording" not in proc.stdout
    resumed = torch.load(tmp_path / "resumed" / "checkpoints" / "latest.pt", weights_only=True)
    assert torch.equal(resumed["goal_map"]["model"]["net.0.weight"], state["model"]["net.0.weight"])
    assert torch.equal(resumed["actor_state_dict"][last], first[last])  # still in the warm-up after the resume
    assert not torch.equal(resumed["critic_state_dict"]["mlp.0.weight"], ckpt["critic_state_dict"]["mlp.0.weight"])
    # T = 30: the map's recorded and practised episodes (30 steps each) finish before PPO, omega's first in its
    # second iteration (2 high-level steps of n = 10 per iteration)
    proc = run_cli(*common, "train.max_iterations=2", "algo.goal_map.value_warmup=0", "algo.goal_map.kl_coef=0.5",
                   "task.episode_length=30", f"hydra.run.dir={tmp_path / 'no_warmup'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    before = json.loads((tmp_path / "no_warmup" / "goal_map.json").read_text())["safety_rate_before_ppo"]
    assert 0.0 <= before <= 1.0 and "of their last episodes (not logged as PPO's)" in proc.stdout
    moved = torch.load(tmp_path / "no_warmup" / "checkpoints" / "latest.pt", weights_only=True)["actor_state_dict"]
    assert not torch.equal(moved[last], torch.zeros_like(moved[last]))  # without it PPO moves omega at once
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "no_warmup"))
    events.Reload()
    kl = [e.value for e in events.Scalars("Loss/prior_kl")]
    norm = [e.value for e in events.Scalars("Loss/correction_norm")]
    # logged every update: the correction starts at 0 and the first update's later mini-batches have moved it
    assert len(kl) == len(norm) == 2 and all(0.0 < v < float("inf") for v in kl + norm)
    # the logged safety rate is over omega's own episodes: NaN (not the map's) until its first ones finish
    safety = [e.value for e in events.Scalars("Safety/safety_rate")]
    assert len(safety) == 2 and math.isnan(safety[0]) and 0.0 <= safety[1] <= 1.0, safety
    plain = run_cli("hrl", "env=pointmass", "task=reach", f"skills={testbed_skills}", "env.num_envs=16", "device=cpu",
                    "algo.num_steps_per_env=2", "train.max_iterations=2", "resume_allow_changes=true",
                    f"resume={out / 'checkpoints' / 'latest.pt'}", f"hydra.run.dir={tmp_path / 'plain'}", cwd=tmp_path)
    assert plain.returncode != 0 and "goal_map" in plain.stderr and "Traceback" not in plain.stderr


def test_hold_check_step_holds_from_the_control_step_the_goal_is_reached(testbed_skills):
    """task.hold_check=step: a world whose point comes within the tolerance in the middle of a skill is held from the
    next control step on, anchored where it was then; with `boundary` it runs the skill to its end."""
    from safe_skills.envs.pointmass import PointMassCfg, PointMassEnv
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.tasks.point_tasks import PointReachTask, PointTaskCfg
    from safe_skills.tasks.task_env import HierarchicalSkillEnv

    skills = FrozenSkills(read_skill_checkpoint(testbed_skills), "cpu")
    z = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    z = torch.cat([z, torch.zeros(2, skills.skill_dim - 2)], dim=-1) if skills.skill_dim > 2 else z

    def one_skill(check: str, goal: torch.Tensor | None):
        env = PointMassEnv(PointMassCfg(num_envs=2), device="cpu", seed=0)
        task = PointReachTask(PointTaskCfg(name="reach", tolerance=1e-4), 2, "cpu")  # 0.1 mm
        hrl = HierarchicalSkillEnv(env, skills, task, steps_per_skill=8, hold_within=1.0, hold_check=check)
        start = env.get_observations()["position"].clone()
        task.goal[:] = start + 0.5 if goal is None else goal  # far from both worlds unless given
        path, original_step = [], env.step

        def recording_step(actions):
            out = original_step(actions)
            path.append(out[0]["position"].clone())
            return out

        env.step = recording_step
        with torch.inference_mode():
            _, _, _, extras = hrl.step(z)
        return torch.stack(path), hrl, extras

    probe, _, _ = one_skill("boundary", None)  # (8 control steps, 2 worlds, 2)
    # one iteration's skills move the point slowly, but by more than the tolerance from one control step to the next
    assert min((probe[k, 0] - probe[k + 1, 0]).norm() for k in range(7)) > 2e-4
    goal = torch.stack([probe[2, 0], probe[0, 1] + 0.5])  # world 0's point passes its goal at control step 3
    boundary, _, extras_b = one_skill("boundary", goal)
    step, hrl, extras_s = one_skill("step", goal)
    assert torch.allclose(boundary, probe)  # held only at boundaries: the skill runs to its end, as without a goal
    assert torch.allclose(step[:3], probe[:3]) and torch.allclose(step[:, 1], probe[:, 1])  # until then, and world 1
    assert torch.allclose(hrl._hold_anchor[0], probe[2, 0])  # anchored where the goal was reached
    assert (step[-1, 0] - goal[0]).norm() < (probe[-1, 0] - goal[0]).norm()  # the hold brakes it toward the anchor
    assert float(extras_b["log"]["Task/held_share"]) == 0.0 and float(extras_s["log"]["Task/held_share"]) == 0.5


def test_turn_at_most_keeps_near_choices_and_turns_far_ones_to_the_limit():
    import math

    from safe_skills.tasks.task_env import turn_at_most

    gen = torch.Generator().manual_seed(3)
    z_from = torch.nn.functional.normalize(torch.randn(500, 3, generator=gen), dim=-1)
    z_to = torch.nn.functional.normalize(torch.randn(500, 3, generator=gen), dim=-1)
    z_to[0] = -z_from[0]  # a reversal: turned toward the axis least aligned with z_from
    free = torch.zeros(500, dtype=torch.bool)
    free[1] = True
    out = turn_at_most(z_from, z_to, math.radians(60), free)
    angle = torch.rad2deg(torch.acos((z_from * out).sum(-1).clamp(-1, 1)))
    assert torch.allclose(out.norm(dim=-1), torch.ones(500), atol=1e-5)
    before = torch.rad2deg(torch.acos((z_from * z_to).sum(-1).clamp(-1, 1)))
    near, far = (before <= 60) | free, (before > 60) & ~free
    assert torch.equal(out[near], z_to[near])  # within the limit, or free: unchanged
    assert torch.allclose(angle[far], torch.full_like(angle[far], 60.0), atol=1e-3)
    # a turned choice lies on the great circle from z_from toward z_to: closer to z_to than z_from was
    assert ((out[far] * z_to[far]).sum(-1) > (z_from[far] * z_to[far]).sum(-1)).all()
    assert far[0] and not far[1]  # the reversal was turned; the free world was not


def test_max_switch_angle_limits_hrl_s_switches_except_after_a_reset(testbed_skills):
    """task.max_switch_angle: the skill in use after a reversal is the limit's angle from the one before; a world's
    first skill of an episode is free."""
    import math

    from safe_skills.envs.pointmass import PointMassCfg, PointMassEnv
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.tasks.point_tasks import PointReachTask, PointTaskCfg
    from safe_skills.tasks.task_env import HierarchicalSkillEnv

    skills = FrozenSkills(read_skill_checkpoint(testbed_skills), "cpu")
    env = PointMassEnv(PointMassCfg(num_envs=3), device="cpu", seed=0)
    task = PointReachTask(PointTaskCfg(name="reach"), 3, "cpu")
    with pytest.raises(ValueError, match="max_switch_angle"):
        HierarchicalSkillEnv(env, skills, task, steps_per_skill=4, max_switch_angle=0.0)
    hrl = HierarchicalSkillEnv(env, skills, task, steps_per_skill=4, max_switch_angle=45.0)
    z = torch.nn.functional.normalize(torch.randn(3, skills.skill_dim, generator=torch.Generator().manual_seed(0)), dim=-1)
    with torch.inference_mode():
        hrl.step(z)
        assert torch.allclose(hrl._in_use, z)  # the first skill of an episode: free
        hrl.step(-z)
        cos = (hrl._in_use * z).sum(-1)
        assert torch.allclose(cos, torch.full((3,), math.cos(math.radians(45.0))), atol=1e-5)
        before = hrl._in_use.clone()
        hrl.reset()
        hrl.step(-before)
        assert torch.allclose(hrl._in_use, -before)  # after a reset: free again, a reversal goes through
        # an episode that ends inside a high-level step keeps the limit (the rest of its skill ran into the next
        # one); one that ends at its last control step does not
        short = HierarchicalSkillEnv(PointMassEnv(PointMassCfg(num_envs=3, episode_length=6), device="cpu", seed=0),
                                     skills, PointReachTask(PointTaskCfg(name="reach"), 3, "cpu"), steps_per_skill=4,
                                     max_switch_angle=45.0)
        short.step(z)
        short.step(-z)  # control steps 5-8: the episode of 6 ends at the 2nd of them
        limited = short._in_use.clone()
        short.step(-limited)
        assert torch.allclose((short._in_use * limited).sum(-1), torch.full((3,), math.cos(math.radians(45.0))),
                              atol=1e-5)
        exact = HierarchicalSkillEnv(PointMassEnv(PointMassCfg(num_envs=3, episode_length=8), device="cpu", seed=0),
                                     skills, PointReachTask(PointTaskCfg(name="reach"), 3, "cpu"), steps_per_skill=4,
                                     max_switch_angle=45.0)
        exact.step(z)
        exact.step(z)  # the episode of 8 ends at the last control step
        exact.step(-z)
        assert torch.allclose(exact._in_use, -z)


def test_along_great_circle_goes_from_one_skill_to_the_other_at_the_fraction_s_angle():
    import math

    from safe_skills.tasks.task_env import along_great_circle

    gen = torch.Generator().manual_seed(0)
    z_from = torch.nn.functional.normalize(torch.randn(400, 4, generator=gen), dim=-1)
    z_to = torch.nn.functional.normalize(torch.randn(400, 4, generator=gen), dim=-1)
    z_to[0] = -z_from[0]  # a reversal: through the axis least aligned with z_from
    z_to[1] = z_from[1]  # no switch
    full = torch.acos((z_from * z_to).sum(-1).clamp(-1, 1))
    assert torch.allclose(along_great_circle(z_from, z_to, 0.0), z_from, atol=1e-5)
    assert torch.allclose(along_great_circle(z_from, z_to, 1.0), z_to, atol=1e-5)
    for fraction in (1 / 3, 2 / 3):  # a repeated skill stays itself
        assert torch.allclose(along_great_circle(z_from[1:2], z_to[1:2], fraction), z_from[1:2], atol=1e-6)
    for fraction in (0.25, 0.5, 2 / 3):
        out = along_great_circle(z_from, z_to, fraction)
        assert torch.allclose(out.norm(dim=-1), torch.ones(400), atol=1e-5)
        from_start = torch.acos((z_from * out).sum(-1).clamp(-1, 1))
        to_end = torch.acos((out * z_to).sum(-1).clamp(-1, 1))
        assert torch.allclose(from_start, fraction * full, atol=1e-3)  # on the great circle: the two arcs add up
        assert torch.allclose(from_start + to_end, full, atol=1e-3)
    assert math.isclose(float(torch.acos((z_from[0] * along_great_circle(z_from, z_to, 0.5)[0]).sum())), math.pi / 2,
                        abs_tol=1e-3)
    with pytest.raises(ValueError, match="at least 2 dimensions"):
        along_great_circle(torch.ones(3, 1), -torch.ones(3, 1), 0.5)


class _SkillsSeen(torch.nn.Module):
    """The real frozen skills, recording the skill of every control step they execute."""

    def __init__(self, inner):
        super().__init__()
        self.inner, self.skill_dim, self.seen = inner, inner.skill_dim, []

    def act(self, state, skill, stochastic=False):
        self.seen.append(skill.clone())
        return self.inner.act(state, skill, stochastic)


def test_switch_blend_steps_run_a_new_skill_s_first_steps_on_the_way_from_the_old_one(testbed_skills):
    """task.switch_blend_steps = m: control step k < m of a switched skill runs (k + 1) / (m + 1) of the way along the
    great circle from the skill in use; the rest, and the first skill of an episode, run the chosen skill."""
    import math

    from safe_skills.envs.pointmass import PointMassCfg, PointMassEnv
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.tasks.point_tasks import PointReachTask, PointTaskCfg
    from safe_skills.tasks.task_env import HierarchicalSkillEnv

    skills = _SkillsSeen(FrozenSkills(read_skill_checkpoint(testbed_skills), "cpu"))

    def hrl_env(**kw):
        return HierarchicalSkillEnv(PointMassEnv(PointMassCfg(num_envs=3), device="cpu", seed=0), skills,
                                    PointReachTask(PointTaskCfg(name="reach"), 3, "cpu"), steps_per_skill=4, **kw)

    for bad in (4, -1):
        with pytest.raises(ValueError, match="switch_blend_steps"):
            hrl_env(switch_blend_steps=bad)
    hrl = hrl_env(switch_blend_steps=2)
    z = torch.nn.functional.normalize(torch.randn(3, skills.skill_dim, generator=torch.Generator().manual_seed(0)), dim=-1)

    def angles_from(reference):
        return [torch.rad2deg(torch.acos((s * reference).sum(-1).clamp(-1, 1))) for s in skills.seen]

    with torch.inference_mode():
        hrl.step(z)  # the episode's first skill: free, every control step on z
        assert all(torch.allclose(s, z) for s in skills.seen)
        skills.seen.clear()
        hrl.step(-z)  # a reversal: 60 and 120 degrees on the way, then -z
        got = angles_from(z)
        for k, expected in enumerate((60.0, 120.0, 180.0, 180.0)):
            assert torch.allclose(got[k], torch.full((3,), expected), atol=0.05), (k, got[k])
        assert torch.allclose(hrl._in_use, -z)  # the skill in use is the chosen one, not a blend
        skills.seen.clear()
        hrl.reset(torch.tensor([True, False, False]))
        hrl.step(z)  # after a reset: world 0 free again, worlds 1 and 2 blended from -z
        got = angles_from(-z)
        for k, expected in enumerate((60.0, 120.0, 180.0, 180.0)):
            assert torch.allclose(got[k][0], torch.tensor(180.0), atol=0.05), (k, got[k])
            assert torch.allclose(got[k][1:], torch.full((2,), expected), atol=0.05), (k, got[k])
        with pytest.raises(ValueError, match="switch_blend_steps"):
            hrl_env(switch_blend_steps=True)
        # with a switch limit the blend goes to the limited skill: 45 degrees in thirds
        limited = hrl_env(switch_blend_steps=2, max_switch_angle=45.0)
        limited.step(z)
        skills.seen.clear()
        limited.step(-z)
        got = angles_from(z)
        for k, expected in enumerate((15.0, 30.0, 45.0, 45.0)):
            assert torch.allclose(got[k], torch.full((3,), expected), atol=0.05), (k, got[k])
        assert torch.allclose((limited._in_use * z).sum(-1), torch.full((3,), math.cos(math.radians(45.0))), atol=1e-5)
