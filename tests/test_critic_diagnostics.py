"""The two safety-critic diagnostics of tools/: the critic trained on a frozen policy, and Q_safe around failures."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from conftest import SKILL_RUN

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def load_tool(name: str):
    """The module of tools/NAME.py, imported by its path (tools/ is not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def run_tool(name: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOLS / name), *args], capture_output=True, text=True, timeout=600,
                          cwd=cwd)


def test_critic_convergence_keeps_the_policy_and_trains_the_critic(skill_checkpoint, tmp_path):
    run_dir = tmp_path / "frozen"
    keep = [a for a in SKILL_RUN if not a.startswith("train.max_iterations=")]
    done = run_tool("critic_convergence.py", *keep, f"resume={skill_checkpoint}", "train.max_iterations=3",
                    "algo.safety_critic.target_tau=0.5", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    before = torch.load(skill_checkpoint, weights_only=True, map_location="cpu")
    after = torch.load(run_dir / "checkpoints" / "latest.pt", weights_only=True, map_location="cpu")
    assert after["iter"] == 3
    for name, value in before["actor_state_dict"].items():  # the policy (and its normaliser) untouched
        assert torch.equal(value, after["actor_state_dict"][name]), name
    moved = max((value.float() - after["safety_critic_state_dict"][name].float()).abs().max().item()
                for name, value in before["safety_critic_state_dict"].items())
    assert moved > 0.0  # the critic went on learning
    assert after["lagrange"]["value"] != before["lagrange"]["value"]


@pytest.mark.parametrize("argv, message", [([], "Does the safety critic"),
                                           (["train.max_iterations=3"], "resume=CKPT is required")])
def test_critic_convergence_names_what_is_missing(argv, message, tmp_path):
    done = run_tool("critic_convergence.py", *argv, cwd=tmp_path)
    assert done.returncode != 0 and message in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_failure_states_splits_q_safe_over_the_rollout(skill_checkpoint, tmp_path):
    done = run_tool("failure_states.py", str(skill_checkpoint), "--worlds", "4", "--episodes", "2", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = {line.split(":")[0]: line for line in done.stdout.splitlines()}
    assert "episodes failing" in lines and "T_train = 30, n_train = 10" in done.stdout
    rate = float(lines["episodes failing"].split()[2])
    assert 0.0 <= rate <= 1.0
    overall = float(done.stdout.split("E[Q_safe] over all states ")[1].split()[0])
    assert 0.0 <= overall <= 1.0


def test_failure_states_names_a_missing_checkpoint(tmp_path):
    done = run_tool("failure_states.py", str(tmp_path / "missing.pt"), cwd=tmp_path)
    assert done.returncode != 0 and "does not exist" in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_concentration_scale_keeps_the_mean_and_shrinks_the_std():
    import argparse

    from safe_skills.models.distributions import BetaPolicyDistribution

    tool = load_tool("failure_states")
    raw = torch.randn(64, 2, 3)
    trained = BetaPolicyDistribution(3, init_std=0.25)
    trained.update(raw)
    scaled = BetaPolicyDistribution(3, init_std=0.25)
    tool.scale_concentrations(scaled, 4.0, argparse.ArgumentParser())
    scaled.update(raw)
    assert torch.allclose(scaled.mean, trained.mean, atol=1e-6)
    ratio = (scaled.std / trained.std).flatten()
    # var = m (1 - m) / (alpha + beta + 1): the ratio is sqrt((A + 1) / (4 A + 1)), in [1/2, sqrt(3/9)] for A >= 2
    assert ratio.min() >= 0.5 - 1e-4 and ratio.max() <= 3**0.5 / 3 + 1e-4


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_failure_states_refuses_a_bad_concentration_scale(value, skill_checkpoint, tmp_path):
    done = run_tool("failure_states.py", str(skill_checkpoint), "--concentration-scale", value, cwd=tmp_path)
    assert done.returncode != 0 and "--concentration-scale must be > 0" in done.stderr, done.stderr


def _skill_stress():
    tool = load_tool("skill_stress")
    return tool


def test_skill_stress_turns_by_the_angle_asked():
    gen = torch.Generator().manual_seed(3)
    a = torch.nn.functional.normalize(torch.randn(200, 3, generator=gen), dim=-1)
    angle = torch.rand(200, generator=gen) * torch.pi
    b = _skill_stress().at_angle(a, angle, gen)
    assert torch.allclose(b.norm(dim=-1), torch.ones(200), atol=1e-5)
    assert torch.allclose((a * b).sum(-1), torch.cos(angle), atol=1e-5)


def test_skill_stress_counts_a_failure_in_the_phase_of_its_step():
    """The windows' edges: A held at steps 10..14, B at 15..19; a world that fails at 9 is not safe at A's start, at
    14 it failed while held, at 15 and 19 after the switch, at 20 (past the window) and never it is safe."""
    first = torch.tensor([9, 14, 15, 19, 20, 99])
    a_start, switch_at, end = torch.full((6,), 10), torch.full((6,), 15), torch.full((6,), 20)
    safe_at_a, during, at_switch, after = _skill_stress().phase_masks(first, a_start, switch_at, end,
                                                                      torch.ones(6, dtype=torch.bool))
    assert safe_at_a.tolist() == [False, True, True, True, True, True]
    assert during.tolist() == [False, True, False, False, False, False]
    assert at_switch.tolist() == [False, False, True, True, True, True]
    assert after.tolist() == [False, False, True, True, False, False]


def test_skill_stress_accounts_for_every_world(skill_checkpoint, tmp_path):
    import json

    out = tmp_path / "stress.json"
    done = run_tool("skill_stress.py", str(skill_checkpoint), "--num-envs", "8", "--warmup", "3", "--holds", "2", "4",
                    "--angles", "0", "180", "--after", "3", "--blend", "2", "--out", str(out), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(out.read_text())
    cells = result["cells"]
    assert [(c["hold"], c["angle_deg"]) for c in cells] == [(2, 0.0), (2, 180.0), (4, 0.0), (4, 180.0)]
    assert sum(c["worlds"] for c in cells) == 8 and result["n_train"] == 10
    for c in cells:
        assert c["safe_at_start_of_a"] <= c["worlds"]
        assert c["safe_at_switch"] == c["safe_at_start_of_a"] - c["failed_while_held"]
        assert 0 <= c["failed_after_switch"] <= c["safe_at_switch"]
        assert sum(c["constraints_after_switch"].values()) >= c["failed_after_switch"]
    assert done.stdout.count("hold ") == 4


@pytest.mark.parametrize("argv, message", [(["--blend", "3", "--after", "3"], "0 <= --blend < --after"),
                                           (["--angles", "200"], "expected degrees in [0, 180]")])
def test_skill_stress_names_a_bad_argument(argv, message, skill_checkpoint, tmp_path):
    done = run_tool("skill_stress.py", str(skill_checkpoint), *argv, cwd=tmp_path)
    assert done.returncode != 0 and message in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_skill_stress_names_a_missing_checkpoint(tmp_path):
    done = run_tool("skill_stress.py", str(tmp_path / "missing.pt"), cwd=tmp_path)
    assert done.returncode != 0 and "missing.pt" in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_skill_reach_names_a_run_directory_or_missing_checkpoint_in_one_line(tmp_path):
    for target in (tmp_path, tmp_path / "missing.pt"):
        done = run_tool("skill_reach.py", str(target), cwd=tmp_path)
        assert done.returncode != 0 and "Traceback" not in done.stderr and "skill_reach:" in done.stderr, done.stderr


def test_skill_reach_blended_prior_switches_every_k_and_blends_the_first_steps():
    tool = load_tool("skill_reach")
    choose = tool.blended_prior(4, 2, 3, "cpu", seed=0)
    box, state, mask = torch.zeros(6, 12), torch.zeros(6, 46), torch.ones(6, dtype=torch.bool)
    z = [choose(box, state, mask) for _ in range(12)]
    assert all(torch.allclose(v.norm(dim=-1), torch.ones(6), atol=1e-5) for v in z)
    assert all(torch.equal(z[t], z[0]) for t in range(4))  # the first skill: unblended, held 4 steps
    first, second = z[0], z[7]  # the second skill, reached after its 2 blended steps
    assert torch.equal(z[6], second) and not torch.allclose(first, second)
    full = torch.arccos((first * second).sum(-1).clamp(-1, 1))
    for t, share in ((4, 1 / 3), (5, 2 / 3)):  # the angle from the first grows by a third per blended step
        angle = torch.arccos((first * z[t]).sum(-1).clamp(-1, 1))
        assert torch.allclose(angle, share * full, atol=1e-4)
    assert not torch.allclose(z[8], second)  # the third skill's first blended step
    plain = tool.blended_prior(4, 0, 3, "cpu", seed=0)
    same = [plain(box, state, mask) for _ in range(12)]
    assert torch.equal(same[4], z[7]) and torch.equal(same[8], z[10])  # the same draws without the blend




def test_phi_sensitivity_reads_a_known_encoder_and_is_not_fooled_by_no_grad():
    tool = load_tool("phi_sensitivity")
    weights = torch.zeros(3, 12)
    weights[0, 1] = 10.0  # phi_0 = 10 y
    weights[1, 6] = 3.0  # phi_1 = 3 R[1, 0] = 3 sin(yaw)
    encoder = torch.nn.Linear(12, 3, bias=False)
    encoder.weight.data.copy_(weights)

    @torch.no_grad()
    def under_no_grad(pose):
        return encoder(pose)

    result = tool.sensitivity(encoder, 0.42, 0.0, 0.8, yaws=(0.0,))
    assert result["gains"] == pytest.approx([0.0, 10.0, 3.0], abs=1e-5)
    assert result["singular_values"] == pytest.approx([10.0, 3.0, 0.0], abs=1e-5)
    with pytest.raises(ValueError, match="no gradient"):  # not a Jacobian of zeros
        tool.sensitivity(under_no_grad, 0.42, 0.0, 0.8)
    turned = tool.sensitivity(encoder, 0.42, 0.0, 0.8, yaws=(math.pi / 3,))  # d sin / d yaw = cos
    assert turned["gains"][2] == pytest.approx(3.0 * math.cos(math.pi / 3), abs=1e-5)
    pose = tool.planar_box_pose(torch.tensor([0.1, -0.2, math.pi / 2]), 0.8)
    assert pose[:3].tolist() == pytest.approx([0.1, -0.2, 0.8])
    assert pose[3:].tolist() == pytest.approx([0, -1, 0, 1, 0, 0, 0, 0, 1], abs=1e-6)  # row-major R_z(pi/2)


def test_phi_sensitivity_on_a_committed_repertoire_respects_phi_s_lipschitz_bound(tmp_path):
    ckpt = Path(__file__).resolve().parents[1] / "results/checkpoints/h100-2026-12-21/sasd_eps005_seed0_it300.pt"
    done = run_tool("phi_sensitivity.py", str(ckpt), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    values = [float(v) for v in done.stdout.splitlines()[2].split("singular values")[1].split("/")]
    assert len(values) == 3 and values == sorted(values, reverse=True) and values[0] > 0
    assert values[0] <= 10.0 * 1.02  # LSD's phi is 1-Lipschitz in its input, which is the position x 10
    missing = run_tool("phi_sensitivity.py", str(tmp_path / "none.pt"), cwd=tmp_path)
    assert missing.returncode == 1 and "no checkpoint at" in missing.stderr and "Traceback" not in missing.stderr
    (tmp_path / "corrupt.pt").write_bytes(b"not a checkpoint")
    corrupt = run_tool("phi_sensitivity.py", str(tmp_path / "corrupt.pt"), cwd=tmp_path)
    assert corrupt.returncode == 1 and "cannot be read" in corrupt.stderr and "Traceback" not in corrupt.stderr
