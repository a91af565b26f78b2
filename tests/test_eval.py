"""``safe-skills eval`` on the CPU: metrics on known cases, goal skills, eval.json and plots, bad input."""

from __future__ import annotations

import json
import math

import torch

from safe_skills.evaluation import metrics
from safe_skills.rotations import rotation_angle, tilt_of, yaw_rotation
from cli_runner import run_cli


def test_unique_cells_counts_hand_made_paths():
    # a straight path along x from 0.01 to 0.29 m crosses cells 0..5 of 5 cm; the same path again adds none
    x = torch.linspace(0.01, 0.29, 50)
    path = torch.stack([x, torch.full_like(x, 0.01), torch.full_like(x, 0.01)], dim=-1)
    assert metrics.unique_cells(path, 0.05) == 6
    assert metrics.unique_cells(torch.stack([path, path]), 0.05) == 6
    # a copy shifted up by 10 cm: 6 new 3-D cells, no new x-y cells; negative coordinates get their own cells
    lifted = path + torch.tensor([0.0, 0.0, 0.1])
    assert metrics.unique_cells(torch.cat([path, lifted]), 0.05, dims=3) == 12
    assert metrics.unique_cells(torch.cat([path, lifted]), 0.05, dims=2) == 6
    assert metrics.unique_cells(-path, 0.05) == 6
    assert metrics.unique_cells(path, 0.10) == 3
    # non-finite points are ignored
    assert metrics.unique_cells(torch.tensor([[float("nan"), 0.0, 0.0], [0.0, 0.0, 0.0]]), 0.05) == 1


def test_rotation_angle_and_per_skill_motion():
    eye = torch.eye(3)
    flip = torch.diag(torch.tensor([1.0, -1.0, -1.0]))  # a box turned upside down
    assert math.isclose(float(rotation_angle(eye, flip)), math.pi, rel_tol=1e-5)
    assert math.isclose(float(rotation_angle(eye, yaw_rotation(torch.tensor(0.3)))), 0.3, rel_tol=1e-5)
    # tilt: a turn on the table keeps the box upright, a roll about x by 0.7 rad tilts it by 0.7, a flip by pi
    c, s = math.cos(0.7), math.sin(0.7)
    roll = torch.tensor([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    tilts = tilt_of(torch.stack([eye, yaw_rotation(torch.tensor(2.0)), roll, yaw_rotation(torch.tensor(1.0)) @ roll, flip]))
    assert torch.allclose(tilts, torch.tensor([0.0, 0.0, 0.7, 0.7, math.pi]), atol=1e-3)
    # 2 skills of 5 steps: the box moves 0.1 m per skill along y and turns 0.2 rad per skill
    t = torch.arange(11, dtype=torch.float32)
    pos = torch.stack([torch.zeros(11), 0.02 * t, torch.zeros(11)], -1).unsqueeze(1)
    rot = yaw_rotation(0.04 * t).unsqueeze(1)
    motion = metrics.per_skill_motion(pos, rot, 5)
    assert motion["segments"] == 2
    assert math.isclose(motion["mean_displacement_m"], 0.1, rel_tol=1e-4)
    assert math.isclose(motion["mean_rotation_rad"], 0.2, rel_tol=1e-3)


def test_success_by_bearing_of_hand_made_goals():
    # eight goals, one on each compass axis and diagonal, plus two more toward +x just inside its sector's edges
    angles = torch.arange(8) * (math.pi / 4)
    offsets = torch.stack([torch.cos(angles), torch.sin(angles)], -1) * 0.1
    edge = torch.tensor([[0.1, 0.1 * math.tan(math.pi / 8 - 0.01)], [0.1, -0.1 * math.tan(math.pi / 8 - 0.01)]])
    offsets = torch.cat([offsets, edge])
    assert metrics.compass_sectors(offsets).tolist() == [0, 1, 2, 3, 4, 5, 6, 7, 0, 0]
    reached = torch.tensor([True, False, True, False, False, False, True, False, False, True])
    table = metrics.success_by_bearing(offsets, reached)
    assert list(table) == list(metrics.COMPASS_SECTORS)
    assert table["+x"] == {"goals": 3, "success": round(2 / 3, 3)} and table["-x"] == {"goals": 1, "success": 0.0}
    assert table["+y"]["success"] == 1.0 and sum(v["goals"] for v in table.values()) == 10
    empty = metrics.success_by_bearing(offsets[:1], reached[:1])
    assert empty["-y"] == {"goals": 0, "success": None}
    assert metrics.bearing_summary(empty).startswith("+x 1.00 (1), +x+y - (0)")


def test_goal_skill_points_from_phi_s_toward_phi_g(skill_checkpoint):
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint

    skills = FrozenSkills(read_skill_checkpoint(skill_checkpoint), "cpu")
    gen = torch.Generator().manual_seed(1)
    s, g = torch.randn(32, 12, generator=gen), torch.randn(32, 12, generator=gen)
    z = skills.goal_skill(s, g)
    direction = skills.encode(g) - skills.encode(s)
    assert torch.allclose(z.norm(dim=-1), torch.ones(32), atol=1e-5)
    cos = (z * direction).sum(-1) / direction.norm(dim=-1)
    assert torch.allclose(cos, torch.ones(32), atol=1e-4)  # parallel to phi(g) - phi(s), same sense
    # following z from s increases the discovery reward direction: (phi(g) - phi(s))^T z > 0
    assert ((direction * z).sum(-1) > 0).all()
    assert not any(p.requires_grad for p in skills.parameters())


def test_eval_writes_eval_json_and_plots(skill_checkpoint, tmp_path):
    # the animation is shorter than one skill (6 < n_train = 10): it holds the first skill
    out = tmp_path / "eval"
    proc = run_cli("eval", f"checkpoint={skill_checkpoint}", "env.num_envs=8", "device=cpu",
                   "eval.steps_per_skill=[5,10,30]", "eval.render.steps=6", "eval.render.num_skills=2",
                   "eval.goal.method=metra", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "eval.json").read_text())
    assert set(result["safety_rate_per_n"]) == {"5", "10", "30"}
    assert result["T_train"] == 30 and result["horizon"] == 90
    for n, curve in result["safety_rate_over_horizon"].items():
        assert len(curve) == 90
        assert all(0.0 <= v <= 1.0 for v in curve)
        assert all(a >= b for a, b in zip(curve, curve[1:])), "a safety rate cannot rise with the horizon"
        assert math.isclose(curve[29], result["safety_rate_per_n"][n])
    names = result["constraints"]
    assert names == ["joint_position", "joint_velocity", "contact_force", "hand_speed", "workspace"]
    for name in names:
        assert 0.0 <= result["constraint_violation_rate"][name] <= result["constraint_violation_rate_over_horizon"][name]
        assert len(result["constraint_time_course"][name]) == 90
    cov = result["coverage"]
    assert cov["num_skills"] == 8 and 1 <= cov["start_cells_3d"] <= cov["cells_3d"]
    assert cov["cells_xy"] <= cov["cells_3d"] and cov["mean_displacement_m"] >= 0.0
    goal = result["goal_following"]
    assert 0.0 <= goal["pose_success_rate"] <= goal["position_success_rate"] <= 1.0
    assert goal["mean_start_position_error_m"] > 0.0
    for g in (g for g in result["goal_following_runs"] if g["kind"] == "position"):
        # the path includes its start and its end: the least error is at most either, reaching covers success
        assert g["mean_least_position_error_m"] <= min(g["mean_start_position_error_m"],
                                                       g["mean_final_position_error_m"]) + 1e-6
        assert g["position_success_rate"] <= g["position_reached_at_any_step_rate"] <= 1.0
        bearings = g["position_success_by_goal_bearing"]
        assert sum(v["goals"] for v in bearings.values()) == g["num_goals"] == 8
        assert all(v["success"] is None or 0.0 <= v["success"] <= 1.0 for v in bearings.values())
    assert "by the goal's bearing from the start (goals): +x " in proc.stdout
    assert [g["method"] for g in result["goal_following_runs"]] == ["metra"] * 4 and "goal_to_skill_fit" not in result
    assert "z = normalise(phi(g) - phi(s)) re-planned every 1 steps" in proc.stdout
    calibration = result["calibration"]
    assert [c["stochastic"] for c in calibration] == [True, False]
    for c in calibration:
        assert c["extra_steps"] == 60 and c["t_train"] == 30  # up to the longest horizon, 3 T_train
        assert sum(b["count"] for b in c["bins"]) == c["num_states"] > 0
        assert 0.0 <= c["mean_predicted"] <= 1.0 and 0.0 <= c["mean_measured"] <= 1.0
        assert c["episode_failure_rate_at_t_train"] <= c["episode_failure_rate_at_horizon"]
        assert 0.0 <= c["expected_calibration_error"] <= 1.0
    for name in ("safety_vs_n.png", "safety_vs_horizon.png", "constraint_time_course.png", "box_trajectories.png",
                 "calibration.png", "skills.gif"):
        assert (out / name).stat().st_size > 1000, name
        assert name in result["files"]
    assert "safety@T_train" in proc.stdout


def test_goal_horizon_longer_than_the_safety_horizon_is_run_whole(skill_checkpoint, tmp_path):
    # a downstream-length goal (45 steps) on skills trained with T = 30, safety measured to 1 x T_train only:
    # the goals must run their 45 steps, not be cut to the safety horizon
    out = tmp_path / "long_goals"
    proc = run_cli("eval", f"checkpoint={skill_checkpoint}", "env.num_envs=4", "device=cpu", "eval.steps_per_skill=[10]",
                   "eval.horizon_factor=1", "eval.goal.horizon=45", "eval.goal.method=metra", "eval.goal.replan_every=5",
                   "eval.goal.kinds=[orientation,position]", "eval.render.enabled=false",
                   "eval.calibration.enabled=false", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "eval.json").read_text())
    assert result["horizon"] == 30 and len(result["safety_rate_over_horizon"]["10"]) == 30
    runs = result["goal_following_runs"]
    assert [g["kind"] for g in runs] == ["orientation", "position"] and {g["horizon"] for g in runs} == {45}
    # each kind's success is its own: the yaw within 0.35 rad for orientation goals, 5 cm for position goals
    assert runs[0]["success_rate"] == runs[0]["orientation_success_rate"]
    assert runs[1]["success_rate"] == runs[1]["position_success_rate"]
    assert all(0.0 <= g["pose_success_rate"] <= min(g["orientation_success_rate"], g["position_success_rate"])
               for g in runs)
    assert "horizon 30, goals 45 steps" in proc.stdout and "goal following (orientation goals" in proc.stdout


def test_eval_follows_goals_with_the_learned_goal_to_skill_map(skill_checkpoint, tmp_path):
    # tiny scale: 8 worlds x 20 steps of prior skills and one practice round, pairs of skills of 4 steps each
    out = tmp_path / "learned"
    proc = run_cli("eval", f"checkpoint={skill_checkpoint}", "env.num_envs=8", "device=cpu", "eval.steps_per_skill=[10]",
                   "eval.render.enabled=false", "eval.calibration.enabled=false", "eval.goal.method=learned",
                   "eval.goal.horizon=12", "eval.goal.replan_every=[1,4]", "eval.goal.learned.steps=20",
                   "eval.goal.learned.horizons=[1,2,4]", "eval.goal.learned.durations=[1,6]",
                   "eval.goal.learned.candidates=8", "eval.goal.learned.later_candidates=4",
                   "eval.goal.learned.practice_rounds=1", "eval.goal.learned.epochs=3",
                   "eval.goal.learned.hidden_dims=[32]", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "eval.json").read_text())
    runs = result["goal_following_runs"]
    assert [(g["kind"], g["method"], g["replan_every"], g["horizon"]) for g in runs] == [
        ("position", "learned", 1, 12), ("position", "learned", 4, 12), ("pose", "learned", 1, 12),
        ("pose", "learned", 4, 12)]
    for g in runs:
        assert 0.0 <= g["pose_success_rate"] <= g["position_success_rate"] <= 1.0
        assert 0.0 <= g["safety_rate"] <= 1.0 and g["mean_final_position_error_m"] >= 0.0
    fit = result["goal_to_skill_fit"]
    assert fit["record_steps_per_world"] == 20 and fit["practice_rounds"] == 1 and fit["plan_depth"] == 2
    # two recordings of 8 worlds x 20 steps, a sample per step whose first step was clean (this scene rarely faults)
    assert 250 <= fit["num_samples"] <= 2 * 8 * 20
    assert len(fit["validation_r2"]) == 3 and all(len(row) == 3 for row in fit["validation_r2"])
    assert "[eval] goal-to-skill map:" in proc.stdout
    for stage in ("recording 20 steps of prior skills in 8 worlds", "fitting the forward model on",
                  "practice round 1/1: following practice goals"):  # progress while the map is built
        assert f"[eval] goal-to-skill map: {stage}" in proc.stdout, stage
    assert "z from the learned goal-to-skill map re-planned every 4 steps" in proc.stdout
    assert "goal following (position goals, learned, re-planned every 1 steps)" in proc.stdout


def test_testbed_eval_follows_reach_goals_with_the_learned_map(tmp_path):
    skills = tmp_path / "skills"
    proc = run_cli("train", "env=pointmass", "+experiment=sasd_eps005", "env.num_envs=32", "device=cpu",
                   "train.max_iterations=1", f"hydra.run.dir={skills}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = tmp_path / "eval"
    proc = run_cli("eval", f"checkpoint={skills}", "env.num_envs=32", "device=cpu", "eval.goal.method=learned",
                   "eval.goal.learned.steps=30", "eval.goal.learned.epochs=3", "eval.goal.learned.candidates=8",
                   "eval.goal.learned.later_candidates=4", "eval.goal.learned.hidden_dims=[32]",
                   f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "eval.json").read_text())
    assert [(g["method"], g["replan_every"]) for g in result["goal_following"]] == [("learned", 1), ("learned", 30)]
    assert all(0.0 <= g["success_rate"] <= 1.0 and 0.0 <= g["safety_rate"] <= 1.0 for g in result["goal_following"])
    fit = result["goal_to_skill_fit"]
    assert fit["record_steps_per_world"] == 30 and fit["num_samples"] == 2 * 32 * 30  # the testbed never faults
    assert "goal following (reach goals, z from the learned goal-to-skill map re-planned every 30 steps" in proc.stdout


def test_measured_failure_returns_of_hand_made_worlds():
    from safe_skills.evaluation.calibration import measured_returns, reliability_bins

    gamma = 0.9
    # world 0 is unsafe after 3 steps; world 1 never; world 2 after 7 (past T_train = 5, inside the horizon 8);
    # world 3 after 9 (past the horizon: not seen)
    first_unsafe = torch.tensor([3, 9, 7, 9])
    measured, safe = measured_returns(first_unsafe, t_train=5, horizon=8, gamma=gamma)
    assert safe[:, 0].tolist() == [True, True, True, False, False]  # s_3 is the unsafe state itself
    assert torch.allclose(measured[:3, 0], torch.tensor([gamma ** 3, gamma ** 2, gamma]))
    assert measured[:, 1].eq(0).all() and measured[:, 3].eq(0).all() and safe[:, 1].all()
    assert torch.allclose(measured[:, 2], torch.tensor([gamma ** (7 - t) for t in range(5)]))
    predicted = torch.tensor([0.0, 0.004, 0.5, 0.9])
    bins = reliability_bins(predicted, torch.tensor([0.0, 0.0, 1.0, 1.0]))
    assert sum(b["count"] for b in bins) == 4
    assert bins[0]["count"] == 2 and math.isclose(bins[0]["mean_predicted"], 0.002, rel_tol=1e-6) and bins[0]["mean_measured"] == 0.0
    assert [b["count"] for b in bins if b["low"] >= 0.5] == [1, 1]


def test_eval_compares_several_checkpoints(skill_checkpoint, tmp_path):
    out = tmp_path / "cmp"
    proc = run_cli("eval", f"checkpoints=[{skill_checkpoint},{skill_checkpoint}]", "env.num_envs=4", "device=cpu",
                   "eval.steps_per_skill=[10]", "eval.goal.enabled=false", "eval.render.enabled=false",
                   f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = json.loads((out / "compare.json").read_text())
    assert len(rows) == 2 and rows[0]["label"] == "SASD eps=0.05"
    assert rows[0]["safety_rate_per_n"] == rows[1]["safety_rate_per_n"]  # same skill_checkpoint, same seeds
    assert (out / "compare.png").stat().st_size > 1000
    assert "| SASD eps=0.05 |" in (out / "compare.md").read_text()


def test_eval_bad_input_gives_clear_errors(skill_checkpoint, tmp_path):
    proc = run_cli("eval", f"checkpoint={tmp_path / 'missing.pt'}", "device=cpu", f"hydra.run.dir={tmp_path / 'a'}",
                   cwd=tmp_path)
    assert proc.returncode == 2 and "missing.pt does not exist" in proc.stderr
    proc = run_cli("eval", "device=cpu", f"hydra.run.dir={tmp_path / 'b'}", cwd=tmp_path)
    assert proc.returncode == 2 and "checkpoint=null is not allowed" in proc.stderr
    other = tmp_path / "other.pt"
    torch.save({"fingerprint": {"format": "something-else"}}, other)
    proc = run_cli("eval", f"checkpoint={other}", "device=cpu", f"hydra.run.dir={tmp_path / 'c'}", cwd=tmp_path)
    assert proc.returncode == 2 and "format 'something-else'" in proc.stderr
    proc = run_cli("eval", f"checkpoint={skill_checkpoint}", "device=cpu", "eval.steps_per_skill=[0,10]",
                   f"hydra.run.dir={tmp_path / 'd'}", cwd=tmp_path)
    assert proc.returncode == 2 and "eval.steps_per_skill" in proc.stderr
    proc = run_cli("eval", f"checkpoint={skill_checkpoint}", "device=cpu", "eval.goal.method=inverse",
                   f"hydra.run.dir={tmp_path / 'e'}", cwd=tmp_path)
    assert proc.returncode == 2 and "eval.goal.method='inverse' is not allowed: expected metra or learned" in proc.stderr
    proc = run_cli("eval", f"checkpoint={skill_checkpoint}", "device=cpu", "eval.goal.learned.plan_depth=3",
                   f"hydra.run.dir={tmp_path / 'f'}", cwd=tmp_path)
    assert proc.returncode == 2 and "eval.goal.learned.plan_depth=3 is not allowed: expected 1 or 2" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = run_cli("eval", f"checkpoint={skill_checkpoint}", "device=cpu", "eval.goal.yaw_reference=table",
                   f"hydra.run.dir={tmp_path / 'g'}", cwd=tmp_path)
    assert proc.returncode == 2 and "eval.goal.yaw_reference='table' is not allowed: expected start or world" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = run_cli("eval", f"checkpoint={skill_checkpoint}", "device=cpu", "eval.goal.kinds=[position,heading]",
                   f"hydra.run.dir={tmp_path / 'h'}", cwd=tmp_path)
    assert proc.returncode == 2 and "eval.goal.kinds=['position', 'heading'] is not allowed" in proc.stderr
    assert "position, orientation, pose" in proc.stderr and "Traceback" not in proc.stderr
