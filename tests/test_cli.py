"""The ``safe-skills`` command line, run as a user would (subprocess, CPU)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run(
        [sys.executable, "-m", "safe_skills", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600
    )


def test_rollout_prints_rates_and_writes_json(tmp_path):
    out = tmp_path / "run"
    proc = run_cli(
        "rollout", "env.num_envs=8", "rollout.steps=75", "env.decimation=2", "device=cpu", "seed=1", f"hydra.run.dir={out}", cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("joint_position", "joint_velocity", "contact_force", "hand_speed", "workspace", "safety rate"):
        assert name in proc.stdout
    assert "env steps/s" in proc.stdout
    result = json.loads((out / "rollout.json").read_text())
    assert result["episodes_finished"] == 8 and result["num_envs"] == 8
    assert set(result["violation_rates"]) == {
        "joint_position", "joint_velocity", "contact_force", "hand_speed", "workspace"
    }
    assert 0.0 <= result["safety_rate"] <= 1.0
    assert (out / ".hydra" / "config.yaml").is_file()


def test_negative_env_count_names_the_key(tmp_path):
    proc = run_cli("rollout", "env.num_envs=-3", "device=cpu", f"hydra.run.dir={tmp_path}/r", cwd=tmp_path)
    assert proc.returncode == 2
    assert "env.num_envs=-3" in proc.stderr and "allowed" in proc.stderr


def test_threshold_out_of_range_names_the_key(tmp_path):
    proc = run_cli(
        "rollout", "safety.joint_position.fraction=1.7", "device=cpu", f"hydra.run.dir={tmp_path}/r", cwd=tmp_path
    )
    assert proc.returncode == 2
    assert "safety.joint_position.fraction=1.7" in proc.stderr


def test_missing_urdf_names_the_path(tmp_path):
    proc = run_cli("rollout", "env.urdf=/no/such/robot.urdf", "device=cpu", f"hydra.run.dir={tmp_path}/r", cwd=tmp_path)
    assert proc.returncode == 2
    assert "/no/such/robot.urdf" in proc.stderr


def test_misspelt_key_and_unknown_command_fail(tmp_path):
    proc = run_cli("rollout", "env.num_env=3", "device=cpu", cwd=tmp_path)
    assert proc.returncode != 0 and "num_env" in proc.stderr
    proc = run_cli("rollot", cwd=tmp_path)
    assert proc.returncode == 2 and "unknown command" in proc.stderr
    proc = run_cli("rollout", "device=tpu", f"hydra.run.dir={tmp_path}/r", cwd=tmp_path)
    assert proc.returncode == 2 and "device='tpu'" in proc.stderr
