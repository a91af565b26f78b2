"""tools/benchmark_scaling.py, the multi-GPU scaling measurement, run on the CPU over gloo with tiny settings."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import benchmark_scaling as scaling  # noqa: E402

TINY = ["env.decimation=2", "train.num_steps_per_env=8", "env.episode_length=30", "skill.steps_per_skill=10",
        "policy.hidden_dims=[32,32]", "value.hidden_dims=[32,32]", "algo.discriminator.hidden_dims=[32,32]",
        "algo.safety_critic.hidden_dims=[32,32]"]
"""Four worlds of 8 steps per iteration and small networks: a launch costs its start-up, little else."""


def test_one_and_two_gloo_ranks_are_timed_and_end_with_identical_parameters(tmp_path, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    rows = scaling.measure_scaling([1, 2], worlds=4, iterations=2, warmup=1, device="cpu", work_dir=tmp_path,
                                   overrides=TINY, timeout=300, say=lambda _: None)
    assert [row["ranks"] for row in rows] == [1, 2]
    for row in rows:  # one timed iteration after the warm-up, of 8 steps x 4 worlds on each rank
        assert row["timed_iterations"] == 1
        assert row["timed_env_steps"] == 8 * 4 * row["ranks"]
        assert row["env_steps_per_s"] > 0 and row["timed_seconds"] > 0
        assert row["command"].startswith(f"torchrun --standalone --nproc_per_node={row['ranks']} ")
    assert rows[0]["parameters"] is None and rows[0]["speedup"] == 1.0
    assert rows[1]["speedup"] == pytest.approx(rows[1]["env_steps_per_s"] / rows[0]["env_steps_per_s"])
    assert rows[1]["efficiency"] == pytest.approx(rows[1]["speedup"] / 2)
    agreement = rows[1]["parameters"]
    assert agreement["identical"] and agreement["max_abs_diff"] <= scaling.TOLERANCE
    assert agreement["entries"] > 50  # networks, normalisers, optimiser states, lambda: not an empty comparison

    lines = scaling.markdown_table(rows).splitlines()
    assert len(lines) == 4
    assert lines[2].startswith("| 1 | 4 | ") and lines[2].endswith("| 1.00x | 100% | - (one rank) |")
    assert lines[3].startswith("| 2 | 4 | ") and "| yes" in lines[3]

    # each rank wrote its own state, and the check does see a rank that drifted
    state_dir = tmp_path / "ranks_2" / "state"
    drifted = torch.load(state_dir / "rank1.pt", weights_only=True)
    key = next(k for k, v in drifted["state"].items() if k.startswith("actor_state_dict") and v.is_floating_point())
    drifted["state"][key] = drifted["state"][key] + 1e-3
    torch.save(drifted, state_dir / "rank1.pt")
    verdict = scaling.compare_rank_states(state_dir, 2)
    assert not verdict["identical"] and not verdict["bitwise"]
    assert verdict["where"] == f"rank1.pt: {key}" and verdict["max_abs_diff"] == pytest.approx(1e-3, rel=1e-3)


def test_more_ranks_than_gpus_is_refused_naming_the_value(monkeypatch):
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(scaling.ScalingError, match=r"--ranks 2 is not allowed: .* shows 1 CUDA device.*"
                                                   r"allowed: 1 to 1"):
        scaling.check_ranks([1, 2], "cuda")
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 0)
    with pytest.raises(scaling.ScalingError, match="no CUDA device is visible.*--device cpu"):
        scaling.check_ranks([1], "cuda")
    scaling.check_ranks([1, 2], "cpu")  # gloo: as many processes as asked for


def test_no_torchrun_is_said_plainly(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "torch.distributed.run" else real(name, *a))
    with pytest.raises(scaling.ScalingError, match=r"torchrun \(torch.distributed.run\) is not available"):
        scaling.launcher()


def test_a_failing_rank_is_named_with_the_end_of_its_log(tmp_path):
    script = tmp_path / "fails_on_rank_1.py"
    script.write_text("import os\nif os.environ['RANK'] == '1':\n    raise SystemExit('rank 1 gives up here')\n")
    directory = tmp_path / "launch"
    command = [*scaling.launcher(), "--standalone", "--nproc_per_node=2", "--log-dir", str(directory / "logs"),
               "--redirects", "3", "--tee", "3", str(script)]
    with pytest.raises(scaling.ScalingError) as failure:
        scaling.launch(command, directory, timeout=120)
    message = str(failure.value)
    assert message.startswith("rank 1 failed (exit code 1)")
    assert "attempt_0/1/stderr.log" in message and "rank 1 gives up here" in message
