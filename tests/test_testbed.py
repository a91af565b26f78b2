"""The point-mass testbed: its dynamics and constraints, and the direction of SASD's result on it."""

from __future__ import annotations

import math

import pytest
import torch

from safe_skills.config_utils import ConfigError
from safe_skills.envs.pointmass import PointMassCfg, PointMassSafetyCfg, RegionCfg, SpeedCfg


def make_pointmass(num_envs: int = 4, **kwargs):
    from safe_skills.envs.pointmass import PointMassEnv

    return PointMassEnv(PointMassCfg(num_envs=num_envs, **kwargs), device="cpu", seed=0)


def test_full_force_reaches_the_top_speed_and_leaves_the_disk():
    env = make_pointmass(num_envs=2)
    actions = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    region, speed = 1 << 0, 1 << 1
    seen = torch.zeros(2, dtype=torch.int32)
    first_region = None
    with torch.inference_mode():
        for t in range(40):
            obs, _, _, extras = env.step(actions)
            seen |= extras["constraint_mask"]
            if first_region is None and extras["constraint_mask"][0] & region:
                first_region = t
    # top speed force_gain / damping = 0.5 m/s; the speed limit 0.4 is crossed, then the disk edge at 1 m
    assert obs["policy"][0, 2].item() == pytest.approx(0.5, abs=1e-3) and obs["policy"][1, 2:].abs().max() == 0
    assert seen.tolist() == [region | speed, 0]
    assert 20 <= first_region <= 26  # about (1 m - 0.1 m) / 0.5 m/s + the 0.5 s to speed up, at 10 Hz
    assert extras["unsafe"].tolist() == [1.0, 0.0]


def test_the_hold_brakes_the_point_and_brings_it_back_to_its_anchor():
    """HRL's task.hold_within on the testbed: a PD law on the position where the hold began stops a moving point
    and returns it there, without breaking the speed limit."""
    env = make_pointmass(num_envs=2)
    with torch.inference_mode():
        for _ in range(6):  # world 0 at 0.35 m/s along x (below the 0.4 limit), world 1 at rest
            obs, _, _, extras = env.step(torch.tensor([[1.0, 0.0], [0.0, 0.0]]))
        assert 0.3 < float(obs["policy"][0, 2]) < 0.4 and extras["unsafe"].sum() == 0
        anchor = env.hold_anchor()
        farthest = 0.0
        for _ in range(30):
            obs, _, _, extras = env.step(env.hold_actions(anchor))
            farthest = max(farthest, float((obs["policy"][0, :2] - anchor[0]).norm()))
            assert extras["unsafe"].sum() == 0
    assert 0.02 < farthest < 0.15  # it overshoots while it brakes at full force (v^2 / 2a < 6 cm)
    assert (obs["policy"][:, :2] - anchor).norm(dim=-1).max() < 0.01 and obs["policy"][:, 2:].abs().max() < 0.02


def test_resets_start_at_rest_inside_the_reset_disk_and_episodes_time_out():
    env = make_pointmass(num_envs=256, episode_length=5)
    obs = env.get_observations()
    assert obs["policy"][:, :2].norm(dim=-1).max() <= 0.1 + 1e-6 and obs["policy"][:, 2:].abs().max() == 0
    assert torch.equal(obs["position"], obs["policy"][:, :2])
    with torch.inference_mode():
        for t in range(5):
            _, _, done, extras = env.step(torch.zeros(256, 2))
    assert done.all() and extras["time_outs"].all()
    assert env.safety.totals_summary()["episodes"] == 256.0


def test_a_violation_between_two_policy_steps_counts():
    """The constraints are checked at every integration substep. Without drag, half force out for 1 s then full
    force back for 1 s: the point ends both policy steps at 0.25 m, but peaks at 0.375 m half-way through the
    second, beyond the 0.3 m disk: that step is unsafe."""
    env = make_pointmass(num_envs=1, substeps=50, control_dt=1.0, reset_radius=0.0, damping=0.0, force_gain=1.0,
                         safety=PointMassSafetyCfg(region=RegionCfg(radius=0.3), speed=SpeedCfg(enabled=False)))
    with torch.inference_mode():
        _, _, _, out = env.step(torch.tensor([[0.5, 0.0]]))
        assert out["unsafe"].item() == 0.0 and env.get_observations()["position"][0, 0].item() == pytest.approx(0.25, abs=0.01)
        _, _, _, back = env.step(torch.tensor([[-1.0, 0.0]]))
    assert env.get_observations()["position"][0, 0].item() == pytest.approx(0.25, abs=0.01)
    assert back["unsafe"].item() == 1.0


def test_bad_testbed_config_names_the_key():
    with pytest.raises(ConfigError, match="env.reset_radius"):
        PointMassCfg(reset_radius=2.0)
    with pytest.raises(ConfigError, match="env.safety.speed.max_speed"):
        PointMassSafetyCfg(speed=SpeedCfg(max_speed=0.0))
    with pytest.raises(ConfigError, match="env.name"):
        PointMassCfg(name="ambidex_box")


@pytest.mark.slow
@pytest.mark.timeout(2400)  # about 9 minutes alone on 2 idle cores; 15 or more while other work shares them
def test_sasd_skills_are_safe_and_compose_safely_where_sd_skills_do_not(tmp_path):
    """The direction of the paper's two results on the known-answer testbed, seeded, one thread (a seeded run's
    numbers depend on the thread count): SASD (epsilon 0.05) and SD trained for 150 iterations of 512 worlds
    (2.3 M env steps each), then the ``reach`` task learned by HRL on each repertoire for 80 iterations of 512
    worlds (2.5 M env steps; the high-level policy has no safety term), and zero-shot goal following.

    Measured 2026-12-16 on the 2-core machine: the repertoires' safety (mean / sampled actions) SASD 1.000 / 0.998,
    81 cells, 0.62 m per skill; SD 0.000 / 0.000, 331 cells. HRL on SASD's skills: safe in every episode of every
    iteration, success 0.46 in the last fifth; on SD's: safety 0.02, success 0.87. Zero-shot (z re-planned every
    step): SASD success 0.49, safety 1.000; SD success 1.00, safety 0.18. Which repertoire reaches goals faster
    depends on the repertoire (tools/benchmark_downstream.py at 1024 worlds: SASD 0.90, SD 0.77); safety does not.
    Those figures are without the hold at the goal; the test runs HRL's default (task.hold_within null: 1.0 since
    2026-12-22) and passed with it (2026-12-22).
    """
    import sys
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from safe_skills.commands import hrl
    from safe_skills.paths import config_dir

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from benchmark_testbed import train_and_judge

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rows = {name: train_and_judge(name, 0, 150, "cpu", ["env.num_envs=512"], tmp_path, eval_envs=512)
                for name in ("sasd_eps005", "sd")}
        histories = {}
        for name, row in rows.items():
            with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
                cfg = compose("hrl", overrides=["env=pointmass", "task=reach", "device=cpu", "env.num_envs=512",
                                                f"skills={row['checkpoint']}", "seed=0"])
            runner, _, _ = hrl.build(cfg, tmp_path / f"hrl_{name}")
            runner.learn(80, init_at_random_ep_len=False)
            histories[name] = runner.history
    finally:
        torch.set_num_threads(threads)
    sasd, sd = rows["sasd_eps005"], rows["sd"]
    # the repertoires: SD's skills run out of the disk; SASD's stay inside and still move
    assert sasd["safety_rate"] >= 0.9 and sasd["safety_rate_stochastic"] >= 0.8
    assert sd["safety_rate"] <= 0.5 and sd["safety_rate_stochastic"] <= 0.5
    assert sasd["mean_skill_distance"] > 0.3 and sasd["coverage"] > 0.15 * sd["coverage"]

    def finite(history: list[dict], key: str) -> list[float]:
        return [h[key] for h in history if math.isfinite(h.get(key, float("nan")))]

    def last_fifth(history: list[dict], key: str) -> float:
        values = finite(history, key)
        return sum(values[-16:]) / len(values[-16:])

    # downstream: HRL on SASD's skills is safe at every iteration and learns the task; on SD's it is unsafe
    hrl_sasd, hrl_sd = histories["sasd_eps005"], histories["sd"]
    safety = finite(hrl_sasd, "Safety/safety_rate")
    assert len(safety) >= 75 and min(safety) >= 0.99, min(safety)
    reward = finite(hrl_sasd, "Task/mean_reward_per_step")
    assert last_fifth(hrl_sasd, "Task/mean_reward_per_step") > reward[0] + 0.1, (reward[0], reward[-1])
    assert last_fifth(hrl_sasd, "Task/success_rate") >= 0.3
    assert last_fifth(hrl_sd, "Safety/safety_rate") <= 0.5
    # zero-shot goal following, z = normalise(phi(g) - phi(s)) every step: safe only with SASD's skills
    zero_sasd, zero_sd = sasd["goal_following"][0], sd["goal_following"][0]
    assert zero_sasd["replan_every"] == 1 and zero_sasd["safety_rate"] >= 0.99 and zero_sasd["success_rate"] >= 0.3
    assert zero_sd["safety_rate"] <= 0.5


def test_a_failed_graph_capture_falls_back_to_plain_steps_with_a_warning():
    # Warp records CPU graphs too; a step that cannot be captured (here: one that refuses while capturing,
    # as a host read does on a GPU) must leave the env stepping without a graph, with the same results.
    import warp as wp

    env, twin = make_pointmass(num_envs=8), make_pointmass(num_envs=8)
    step_kernels = env._step_kernels

    def refuses_capture():
        if wp.get_device(env.device).is_capturing:
            raise RuntimeError("operation not permitted when stream is capturing")
        step_kernels()

    env._step_kernels, env._use_graph = refuses_capture, True
    actions = torch.full((8, 2), 0.5)
    with torch.inference_mode():
        with pytest.warns(RuntimeWarning, match="capture of the env step failed.*not permitted"):
            obs, *_ = env.step(actions)
        assert not env.uses_graph and "not permitted" in env.graph_error
        obs_twin, *_ = twin.step(actions)
        assert torch.equal(obs["policy"], obs_twin["policy"])  # the warm-up launch was the one step taken
        for _ in range(3):
            obs, *_ = env.step(actions)
            obs_twin, *_ = twin.step(actions)
        assert torch.equal(obs["policy"], obs_twin["policy"]) and obs["policy"].abs().max() > 0
