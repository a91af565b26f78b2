"""``safe-skills export``: the skill policy leaves the project as ONNX and TorchScript and acts as the library does.

Both files are reloaded outside the library (onnxruntime, ``torch.jit.load``) and compared with
:meth:`FrozenSkills.act` on random inputs and on states of the checkpoint's own env, for a point-mass and an
AMBIDEX checkpoint; the description's constants are the ones the env's kernels read.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnxruntime
import pytest
import torch
from omegaconf import OmegaConf

from safe_skills.envs.factory import make_env
from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
from safe_skills.skills.skill_sampler import sample_unit_sphere
from cli_runner import run_cli

TOLERANCE = 1e-5


@pytest.fixture(scope="module")
def pointmass_checkpoint(tmp_path_factory) -> Path:
    """``checkpoints/latest.pt`` of one SASD iteration on the point-mass testbed (32 worlds, seconds)."""
    run = tmp_path_factory.mktemp("pointmass") / "run"
    proc = run_cli("train", "env=pointmass", "+experiment=sasd_eps005", "env.num_envs=32", "device=cpu",
                   "train.max_iterations=1", f"hydra.run.dir={run}", cwd=run.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run / "checkpoints" / "latest.pt"


def _onnx_actions(path: Path, state: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["state", "skill"]
    assert [o.name for o in session.get_outputs()] == ["action"]
    (action,) = session.run(["action"], {"state": state.numpy().astype(np.float32),
                                         "skill": skill.numpy().astype(np.float32)})
    return torch.from_numpy(action)


def _jit_actions(path: Path, state: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        return torch.jit.load(str(path), map_location="cpu")(state, skill)


def _env_inputs(checkpoint: Path, skills: FrozenSkills, steps: int = 6) -> tuple[torch.Tensor, torch.Tensor]:
    """States the checkpoint's env produces under its own skills (a few steps from reset), with their skills."""
    ckpt = read_skill_checkpoint(checkpoint)
    cfg = OmegaConf.create(ckpt.run_config)
    cfg.env.num_envs = 4
    env = make_env(cfg, "cpu", seed=3)
    z = sample_unit_sphere(4, skills.skill_dim, "cpu", torch.Generator().manual_seed(5))
    states, skill_rows = [], []
    obs = env.reset()
    for _ in range(steps):
        states.append(obs["policy"].clone())
        skill_rows.append(z)
        obs, _, _, _ = env.step(skills.act(obs["policy"], z, stochastic=True))
    return torch.cat(states), torch.cat(skill_rows)


def _random_inputs(skills: FrozenSkills, rows: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return 2.0 * torch.randn(rows, skills.state_dim, generator=g), sample_unit_sphere(rows, skills.skill_dim, "cpu", g)


def _export(tmp_path: Path, checkpoint: Path, fmt: str, *extra: str):
    proc = run_cli("export", f"checkpoint={checkpoint}", f"format={fmt}", *extra, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stdout + proc.stderr
    return proc


def _check_round_trip(checkpoint: Path, onnx_file: Path, jit_file: Path) -> FrozenSkills:
    """Both files act as :meth:`FrozenSkills.act` on random inputs (batch 1 and 33) and on env states."""
    skills = FrozenSkills(read_skill_checkpoint(checkpoint), "cpu")
    normalizer = skills.actor.obs_normalizer
    assert int(normalizer.count) > 0 and float(normalizer.mean.abs().max()) > 1e-3  # a normaliser to fold in
    inputs = [_random_inputs(skills, 1, 0), _random_inputs(skills, 33, 1), _env_inputs(checkpoint, skills)]
    for state, skill in inputs:
        expected = skills.act(state, skill)
        for name, actions in (("onnx", _onnx_actions(onnx_file, state, skill)),
                              ("torchscript", _jit_actions(jit_file, state, skill))):
            assert actions.shape == expected.shape == (state.shape[0], skills.num_actions), name
            assert torch.allclose(actions, expected, atol=TOLERANCE, rtol=0.0), \
                (name, float((actions - expected).abs().max()))
    # the comparison can fail: without the normaliser the same network gives other actions
    state, skill = inputs[1]
    raw = skills.actor.distribution.deterministic_output(skills.actor.mlp(torch.cat([state, skill], dim=-1)))
    assert float((raw - skills.act(state, skill)).abs().max()) > 100 * TOLERANCE
    return skills


def test_pointmass_skills_export_to_onnx_and_torchscript_and_act_as_the_library(pointmass_checkpoint, tmp_path):
    run = pointmass_checkpoint.parent.parent
    proc = _export(tmp_path, pointmass_checkpoint, "onnx")
    onnx_file = run / "export" / "policy.onnx"  # by default beside the run
    assert f"wrote {onnx_file}" in proc.stdout and "its actions differ from the library's by at most" in proc.stdout
    jit_file = tmp_path / "robot" / "skills.pt"
    proc = _export(tmp_path, run, "torchscript", f"output={jit_file}")  # a run directory stands for its latest.pt
    assert "wrote robot/skills.pt" in proc.stdout
    _check_round_trip(pointmass_checkpoint, onnx_file, jit_file)

    described = json.loads((run / "export" / "policy.onnx.json").read_text())
    assert described["format"] == "onnx" and described["checkpoint"] == str(pointmass_checkpoint.resolve())
    assert described["inputs"]["state"]["names"] == ["x", "y", "vx", "vy"]
    assert described["inputs"]["skill"]["shape"] == ["N", 2] and described["output"]["action"]["names"] == ["ax", "ay"]
    mapping, env_cfg = described["action_mapping"], read_skill_checkpoint(pointmass_checkpoint).run_config["env"]
    assert mapping["type"] == "force" and mapping["force_gain"] == env_cfg["force_gain"]
    assert mapping["damping"] == env_cfg["damping"] and mapping["control_hz"] == pytest.approx(1 / env_cfg["control_dt"])
    assert described["check"]["max_abs_difference"] < TOLERANCE
    assert (run / "export" / "policy.onnx.md").read_text().startswith("# Skill policy `policy.onnx` (onnx)")
    assert json.loads((jit_file.parent / "skills.pt.json").read_text())["load_with"] == "torch.jit.load(file)"


def test_ambidex_skills_export_with_the_env_constants_they_act_under(skill_checkpoint, tmp_path):
    onnx_file, jit_file = tmp_path / "out" / "policy.onnx", tmp_path / "out" / "policy.pt"
    _export(tmp_path, skill_checkpoint, "onnx", f"output={onnx_file}")
    _export(tmp_path, skill_checkpoint, "torchscript", f"output={jit_file}")
    skills = _check_round_trip(skill_checkpoint, onnx_file, jit_file)

    described = json.loads(onnx_file.with_name("policy.onnx.json").read_text())
    state, mapping = described["inputs"]["state"], described["action_mapping"]
    assert len(state["names"]) == skills.state_dim == 46 and state["names"][:3] == ["box_x", "box_y", "box_z"]
    assert state["names"][18] == "q_norm/right_j1" and state["names"][-1] == "qd_norm/left_j7"
    assert described["output"]["action"]["names"] == mapping["names"] == state["joint_names"]
    assert len(mapping["names"]) == skills.num_actions == 14 and mapping["type"] == "impedance"
    assert mapping["target_reference"] == "home" and "q_home +" in mapping["law"]
    cfg = OmegaConf.create(read_skill_checkpoint(skill_checkpoint).run_config)
    cfg.env.num_envs = 1
    env = make_env(cfg, "cpu")
    # the description's constants are the arrays the impedance kernel reads
    for key, array in (("q_home", env._home_q), ("target_half_range", env._target_half_range),
                       ("lower", env._joint_lower), ("upper", env._joint_upper), ("Kp", env._stiffness),
                       ("Kd", env._damping), ("effort_limit", env._effort_limit),
                       ("velocity_limit", env._velocity_limit)):
        assert np.allclose(mapping[key], array.numpy(), rtol=1e-6, atol=1e-6), key
    assert mapping["decimation"] == cfg.env.decimation and mapping["physics_hz"] == cfg.sim.physics_hz
    # the state's joint entries are normalised with the documented constants: rebuild them from q and qd
    obs = env.get_observations()["policy"][0].numpy()
    q = env.scene.joint_q.numpy()[0, env.layout.robot_q_start:env.layout.robot_q_start + 14]
    qd = env.scene.joint_qd.numpy()[0, env.layout.robot_qd_start:env.layout.robot_qd_start + 14]
    lower, upper = np.array(state["joint_lower"]), np.array(state["joint_upper"])
    assert np.allclose(obs[18:32], 2 * (q - (lower + upper) / 2) / (upper - lower), atol=1e-5)
    assert np.allclose(obs[32:46], qd / np.array(state["joint_velocity_limit"]), atol=1e-5)
    text = onnx_file.with_name("policy.onnx.md").read_text()
    assert "q* = clip(q_home + clamp(a, -1, 1) * target_half_range, lower, upper)" in text and "| `Kp` |" in text


def test_export_bad_input_gives_one_line_and_exit_2(pointmass_checkpoint, tmp_path):
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(pointmass_checkpoint.read_bytes()[:5000])
    cases = [
        ([f"checkpoint={tmp_path / 'missing.pt'}"], "missing.pt does not exist"),
        ([f"checkpoint={corrupt}"], "cannot be read as a safe-skills checkpoint"),
        ([], "checkpoint=null is not allowed"),
        ([f"checkpoint={pointmass_checkpoint}", "format=tflite"], "format='tflite' is not allowed: expected onnx or "
                                                                   "torchscript"),
        ([f"checkpoint={pointmass_checkpoint}", f"output={tmp_path / 'policy.pt'}"],
         "is not allowed: expected a file path ending in .onnx for format=onnx"),
    ]
    for args, phrase in cases:
        proc = run_cli("export", *args, cwd=tmp_path)
        assert proc.returncode == 2, (args, proc.stderr[-2000:])
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("safe-skills export: error:") and phrase in lines[0], \
            (args, proc.stderr)
        assert "Traceback" not in proc.stdout + proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["corrupt.pt"]  # no run directory left behind
