"""Where runs write: path-safe sweep directories, eval beside its run, checkpoints kept, budgets kept."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch

from safe_skills.commands.run_dir import check_can_create, discard_run_dir, eval_dir, export_dir, sweep_subdir
from safe_skills.config_utils import ConfigError
from safe_skills.runners.checkpoints import config_differences, point_latest, prune_checkpoints
from cli_runner import run_cli

TINY = ["+experiment=sasd_eps005", "env.num_envs=2", "env.decimation=2", "env.episode_length=30", "skill.steps_per_skill=10",
        "device=cpu", "train.num_steps_per_env=8", "train.max_iterations=1"]
QUICK_EVAL = ["device=cpu", "env.num_envs=2", "eval.steps_per_skill=[5,10]", "eval.horizon_factor=1",
              "eval.render.enabled=false", "eval.goal.enabled=false", "eval.coverage.num_skills=2"]


def test_sweep_subdir_names_only_swept_values_path_safe(monkeypatch):
    import safe_skills.commands.run_dir as run_dir

    monkeypatch.setattr(run_dir, "SWEPT_KEYS", {"algo.epsilon", "experiment"})
    name = sweep_subdir(3, ["+experiment=sasd_eps005", "algo.epsilon=0.01", "seed=2", "hydra.run.dir=x"])
    assert name == "3_experiment-sasd_eps005_epsilon-0.01"
    monkeypatch.setattr(run_dir, "SWEPT_KEYS", {"env.home_pose"})
    name = sweep_subdir(0, ["env.home_pose=[0.1,0.2]"])
    assert "=" not in name and "," not in name and "[" not in name and name.startswith("0_home_pose-")


def test_eval_dir_sits_beside_the_run_it_judges(tmp_path):
    run = tmp_path / "runs" / "train" / "2026-01-01_00-00-00"
    (run / "checkpoints").mkdir(parents=True)
    assert eval_dir(str(run / "checkpoints" / "latest.pt"), None, "T") == str(run / "eval" / "T")
    assert eval_dir(str(run), None, "T") == str(run / "eval" / "T")
    assert eval_dir(None, str(tmp_path / "sweep"), "T") == str(tmp_path / "sweep" / "eval" / "T")
    assert eval_dir("a/*/checkpoints/latest.pt", None, "T") == str(Path("runs") / "eval" / "T")


def test_export_dir_sits_beside_the_run_or_the_output(tmp_path):
    run = tmp_path / "runs" / "train" / "2026-01-01_00-00-00"
    (run / "checkpoints").mkdir(parents=True)
    assert export_dir(str(run / "checkpoints" / "latest.pt"), None) == str(run / "export")
    assert export_dir(str(run), None) == str(run / "export")
    assert export_dir(str(tmp_path / "slim.pt"), None) == str(tmp_path / "export")
    assert export_dir(str(run), str(tmp_path / "robot" / "skills.onnx")) == str(tmp_path / "robot")
    assert export_dir(None, None) == str(Path("runs") / "export")


def test_run_directory_probe_and_clean_up(tmp_path):
    target = tmp_path / "a" / "b" / "run"
    assert check_can_create(target, "hydra.run.dir") == tmp_path / "a"
    assert not (tmp_path / "a").exists()  # the probe leaves nothing
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        check_can_create(tmp_path / "file" / "run", "hydra.run.dir")
    # a fresh directory without results goes, with the parents made for it; one with a checkpoint stays, marked
    (target / ".hydra").mkdir(parents=True)
    assert discard_run_dir(target, True, "boom", created_root=tmp_path / "a") == "removed"
    assert not (tmp_path / "a").exists()
    (target / "checkpoints").mkdir(parents=True)
    (target / "checkpoints" / "model_1.pt").write_bytes(b"x")
    assert discard_run_dir(target, True, "boom", created_root=tmp_path / "a").startswith("kept, marked failed")
    assert (target / "FAILED").read_text() == "boom\n"


def test_latest_is_a_link_and_only_the_newest_checkpoints_stay(tmp_path):
    for k in (5, 10, 15, 20):
        (tmp_path / f"model_{k}.pt").write_bytes(str(k).encode())
    point_latest(tmp_path / "model_20.pt")
    (tmp_path / "interrupted.pt").write_bytes(b"i")
    removed = prune_checkpoints(tmp_path, keep=2)
    assert sorted(p.name for p in removed) == ["model_10.pt", "model_5.pt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["interrupted.pt", "latest.pt", "model_15.pt", "model_20.pt"]
    assert os.path.samefile(tmp_path / "latest.pt", tmp_path / "model_20.pt")
    assert prune_checkpoints(tmp_path, keep=None) == []


def test_config_differences_name_every_changed_leaf():
    saved = {"env": {"episode_length": 300, "num_envs": 16, "box": {"mass": 0.6}}, "algo": {"epsilon": 0.05},
             "train": {"max_iterations": 20}}
    now = {"env": {"episode_length": 200, "num_envs": 64, "box": {"mass": 0.6}}, "algo": {"epsilon": 0.05, "new": 1},
           "train": {"max_iterations": 40}}
    diffs = config_differences(saved, now, ("env", "algo"), ignored=("env.num_envs",))
    assert diffs == ["env.episode_length: checkpoint 300, now 200", "algo.new: checkpoint '<absent>', now 1"]
    # a key added after the checkpoint was written reads as the value it ran under (KEYS_ADDED_LATER)
    now["env"]["action"] = {"smoothing": 1.0, "target_reference": "current"}
    diffs = config_differences(saved, now, ("env",), ignored=("env.num_envs",))
    assert diffs == ["env.action.target_reference: checkpoint 'home', now 'current'",
                     "env.episode_length: checkpoint 300, now 200"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """A two-job epsilon sweep of one iteration each, in the default place under the current directory."""
    cwd = tmp_path_factory.mktemp("sweep")
    proc = run_cli("train", "-m", *TINY, "algo.epsilon=0.01,0.1", cwd=cwd)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (sweep_dir,) = (cwd / "runs" / "train-multirun").iterdir()
    assert f"safe-skills eval sweep=runs/train-multirun/{sweep_dir.name}" in proc.stdout
    return sweep_dir


def test_sweep_job_directories_are_short_and_path_safe(sweep):
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert jobs == ["0_epsilon-0.01", "1_epsilon-0.1"]
    for job in jobs:
        assert (sweep / job / "checkpoints" / "latest.pt").is_file()


def test_eval_compares_a_sweep_directory_and_a_glob(sweep):
    cwd = sweep.parents[2]
    proc = run_cli("eval", f"sweep={sweep.relative_to(cwd)}", *QUICK_EVAL, cwd=cwd)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (out,) = (sweep / "eval").iterdir()  # SWEEP/eval/<time>
    rows = json.loads((out / "compare.json").read_text())
    assert [r["label"] for r in rows] == ["SASD eps=0.01", "SASD eps=0.1"]
    assert (out / "compare.md").is_file() and (out / "compare.png").is_file()
    proc = run_cli("eval", f"checkpoints=['{sweep.relative_to(cwd)}/*/checkpoints/latest.pt']", *QUICK_EVAL,
                   "hydra.run.dir=by-glob", cwd=cwd)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(json.loads((cwd / "by-glob" / "compare.json").read_text())) == 2
    proc = run_cli("eval", "checkpoints=['nowhere/*/latest.pt']", *QUICK_EVAL, cwd=cwd)
    assert proc.returncode == 2 and "matches no file" in proc.stderr and "Traceback" not in proc.stderr


def test_eval_of_a_run_writes_into_the_run_by_default(sweep):
    run = sweep / "0_epsilon-0.01"
    cwd = sweep.parents[2]
    before = sorted(p.name for p in cwd.iterdir())
    proc = run_cli("eval", f"checkpoint={run / 'checkpoints' / 'latest.pt'}", *QUICK_EVAL, cwd=cwd)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (out,) = (run / "eval").iterdir()
    assert (out / "eval.json").is_file() and (out / "cli.log").is_file()
    assert sorted(p.name for p in cwd.iterdir()) == before  # nothing new in runs/eval/


def test_hrl_env_step_budget_is_never_overshot(tmp_path):
    common = ["hrl", "task=position", "algo=saferl", "device=cpu", "env.num_envs=2", "task.episode_length=30",
              "algo.num_steps_per_env=8"]  # 16 env steps per iteration
    out = tmp_path / "run"
    proc = run_cli(*common, "train.max_env_steps=40", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "32 env steps done of the train.max_env_steps budget of 40" in proc.stdout
    assert torch.load(out / "checkpoints" / "latest.pt", weights_only=True)["iter"] == 2
    proc = run_cli(*common, "train.max_env_steps=10", cwd=tmp_path)
    assert proc.returncode == 2 and "train.max_env_steps=10 is not allowed" in proc.stderr
    assert "16 env steps" in proc.stderr and "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_the_logger_drops_a_key_s_nan_steps_only_where_it_is_finite_at_another_step():
    """rsl-rl-lib averages each per-step log key over an iteration: a NaN before the first finished episode would
    make the mean NaN, so those steps go; a key NaN at every step stays (nothing to average yet). Numbers and
    tensors of any shape, in one read per device."""
    from safe_skills.runners.run_logger import _without_nan_before_finite

    nan = float("nan")
    steps = [{"a": torch.tensor(nan), "b": 1.0, "c": torch.tensor([nan, 1.0]), "d": torch.tensor(2)},
             {"a": torch.tensor(0.5), "b": nan, "c": torch.tensor(nan), "d": torch.tensor(3)}]
    kept = _without_nan_before_finite(steps)
    assert [list(log) for log in kept] == [["b", "c", "d"], ["a", "c", "d"]]
    assert kept[1]["a"] is steps[1]["a"] and kept[0]["b"] == 1.0 and kept[1]["d"] is steps[1]["d"]
    assert _without_nan_before_finite([]) == [] and _without_nan_before_finite([{}]) == [{}]


def test_resume_ignores_the_settings_that_never_change_a_result_and_names_one_that_does(tmp_path):
    """A checkpoint written before sim.visual_shapes existed (and run with another sim.cuda_graph) resumes without
    resume_allow_changes; a changed physics setting is still refused by name."""
    import torch
    from omegaconf import OmegaConf

    from safe_skills.commands.common import resume_differences
    from safe_skills.runners.checkpoints import CheckpointError

    ckpt = tmp_path / "old.pt"
    torch.save({"fingerprint": {}, "run_config": {"sim": {"physics_hz": 200.0, "cuda_graph": True},
                                                  "env": {"num_envs": 16}}}, ckpt)
    cfg = OmegaConf.create({"resume": str(ckpt), "resume_allow_changes": False,
                            "sim": {"physics_hz": 200.0, "cuda_graph": False, "visual_shapes": False},
                            "env": {"num_envs": 64}})
    assert resume_differences(cfg, ("sim", "env"), ("env.num_envs",), "the physics") == []
    cfg.sim.physics_hz = 400.0
    with pytest.raises(CheckpointError, match="sim.physics_hz: checkpoint 200.0, now 400.0"):
        resume_differences(cfg, ("sim", "env"), ("env.num_envs",), "the physics")
