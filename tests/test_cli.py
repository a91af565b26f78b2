"""The ``safe-skills`` command line, run as a user would (CPU)."""

from __future__ import annotations

import json

from cli_runner import run_cli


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


USER_CONSTRAINT = '''
from dataclasses import dataclass

import warp as wp

from safe_skills.envs.safety import ConstraintCfg, SceneView


@wp.kernel
def box_below_kernel(scene: SceneView, min_z: float, bit: int, mask: wp.array(dtype=wp.int32)):
    w = wp.tid()
    p = wp.transform_get_translation(scene.body_q[w, scene.box_body]) - scene.env_origin[w]
    if p[2] < min_z:
        mask[w] = mask[w] | (1 << bit)


@dataclass
class BoxBelowCfg(ConstraintCfg, name="box_below", kernel=box_below_kernel):
    min_z: float = 0.5
'''


def test_a_constraint_from_a_user_module_fires_and_is_reported(tmp_path):
    """A sixth constraint: one module on PYTHONPATH, named in safety.modules, configured like the built-in ones.
    (In this process: the runner takes the registration back, so later tests see the five built-in ones.)"""
    plugins = tmp_path / "plugins"
    plugins.mkdir()
    (plugins / "my_constraints.py").write_text(USER_CONSTRAINT)
    out = tmp_path / "run"
    # the box rests with its centre 0.80 m up: below 0.9 m it violates the constraint at every step
    proc = run_cli("rollout", "env.num_envs=2", "env.episode_length=10", "rollout.steps=10", "device=cpu",
                   "safety.modules=[my_constraints]", "+safety.box_below.min_z=0.9", f"hydra.run.dir={out}",
                   cwd=tmp_path, python_path=(plugins,))
    assert proc.returncode == 0, proc.stderr
    assert any(line.split() == ["box_below", "1.000"] for line in proc.stdout.splitlines()), proc.stdout
    result = json.loads((out / "rollout.json").read_text())
    assert result["episodes_finished"] == 2
    assert list(result["violation_rates"]) == [
        "joint_position", "joint_velocity", "contact_force", "hand_speed", "workspace", "box_below"]
    assert result["violation_rates"]["box_below"] == 1.0 and result["safety_rate"] == 0.0

    # its settings are checked like the built-in ones', before anything is built
    proc = run_cli("rollout", "device=cpu", "safety.modules=[my_constraints]", "+safety.box_below.min_zz=0.9",
                   f"hydra.run.dir={tmp_path}/r", cwd=tmp_path, python_path=(plugins,))
    assert proc.returncode == 2 and "unknown key safety.box_below.min_zz" in proc.stderr and "min_z" in proc.stderr
    proc = run_cli("rollout", "device=cpu", "safety.modules=[my_constraints]", "+safety.box_below.min_z=-1",
                   f"hydra.run.dir={tmp_path}/r", cwd=tmp_path, python_path=(plugins,))
    assert proc.returncode == 2 and "safety.box_below.min_z=-1.0 is not allowed" in proc.stderr
    proc = run_cli("rollout", "device=cpu", "safety.modules=[no_such_module]", f"hydra.run.dir={tmp_path}/r",
                   cwd=tmp_path)
    assert proc.returncode == 2 and "safety.modules: cannot import 'no_such_module'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "r").exists()
