"""User errors end in one message and an exit code: no traceback, and no run directory left behind."""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import time

import pytest
import torch

from cli_runner import process_env, read_until, run_cli, start_cli

TINY = ["+experiment=sasd_eps005", "env.num_envs=2", "env.decimation=2", "env.episode_length=30", "skill.steps_per_skill=10",
        "device=cpu", "train.num_steps_per_env=8"]


def assert_clean_failure(proc: subprocess.CompletedProcess, code: int, *phrases: str) -> None:
    """Exit ``code``, every phrase in stderr, and no Python traceback anywhere."""
    assert proc.returncode == code, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    for phrase in phrases:
        assert phrase in proc.stderr, (phrase, proc.stderr)
    assert "Traceback" not in proc.stderr + proc.stdout


def test_unwritable_and_impossible_run_directories(tmp_path):
    proc = run_cli("train", *TINY, "hydra.run.dir=/proc/safe-skills-test/run", cwd=tmp_path)
    assert_clean_failure(proc, 2, "hydra.run.dir=/proc/safe-skills-test/run is not allowed", "cannot be made")
    a_file = tmp_path / "notes.txt"
    a_file.write_text("a file, not a directory\n")
    proc = run_cli("train", *TINY, f"hydra.run.dir={a_file}/run", cwd=tmp_path)
    assert_clean_failure(proc, 2, f"{a_file} is a file, so no directory can be made in it")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_unknown_algorithm_key_is_refused_up_front_with_the_allowed_keys(tmp_path):
    start = time.perf_counter()
    proc = run_cli("train", *TINY, "+algo.epsilom=0.1", cwd=tmp_path)
    assert_clean_failure(proc, 2, "unknown key algo.epsilom (added with +algo.epsilom=...)",
                         "allowed keys of algo:", "epsilon", "safety_critic")
    proc = run_cli("train", *TINY, "+algo.ppo.clip=0.1", cwd=tmp_path)
    assert_clean_failure(proc, 2, "unknown key algo.ppo.clip", "clip_param")
    assert time.perf_counter() - start < 120  # two answers, no simulator built (about 30 s today)
    assert not (tmp_path / "runs").exists()


def test_config_errors_come_before_warp_and_newton_are_imported(tmp_path):
    code = ("import sys\nfrom safe_skills.cli import main\n"
            "try:\n    main(['train', '+experiment=sasd_eps005', 'algo.epsilon=1.5'])\n"
            "except SystemExit as stop:\n"
            "    print('exit', stop.code, sorted(m for m in ('warp', 'newton', 'mujoco_warp') if m in sys.modules))\n")
    env = process_env()
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert "exit 2 []" in proc.stdout, (proc.stdout, proc.stderr)
    assert "algo.epsilon=1.5 is not allowed" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "runs").exists()


def test_failure_after_the_run_directory_was_made_removes_it(tmp_path):
    # the URDF is looked up when the scene is built, after Hydra made runs/train/<date>
    proc = run_cli("train", *TINY, "env.urdf=/no/such/robot.urdf", cwd=tmp_path)
    assert_clean_failure(proc, 2, "/no/such/robot.urdf")
    assert not (tmp_path / "runs").exists(), list((tmp_path / "runs").rglob("*"))


def test_any_garbage_checkpoint_gets_our_message(tmp_path):
    """Random bytes make torch's reader fail in many ways (measured: 1 in 12 raised a bare IndexError or
    KeyError, with a pickle-protocol warning first): every one is our message, and nothing else is printed."""
    import warnings

    from safe_skills.runners.checkpoints import CheckpointError, load_checkpoint

    rng = random.Random(0)
    junk = tmp_path / "junk.pt"
    for _ in range(300):
        junk.write_bytes(rng.randbytes(4096))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(CheckpointError, match="not a complete PyTorch file"):
                load_checkpoint(junk)


def test_random_bytes_checkpoint_gets_our_message(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(random.Random(1).randbytes(4096))
    proc = run_cli("train", *TINY, f"resume={junk}", cwd=tmp_path)
    assert_clean_failure(proc, 2, f"checkpoint {junk} cannot be read as a safe-skills checkpoint",
                         "not a complete PyTorch file")
    assert "weights_only" not in proc.stderr
    proc = run_cli("eval", f"checkpoint={junk}", "device=cpu", cwd=tmp_path)
    assert_clean_failure(proc, 2, "not a complete PyTorch file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.pt"]


def test_resume_refuses_changed_environment_settings_and_names_them(skill_checkpoint, tmp_path):
    proc = run_cli("train", *TINY, "env.episode_length=20", "algo.epsilon=0.1", "train.max_iterations=2",
                   f"resume={skill_checkpoint}", cwd=tmp_path)
    assert_clean_failure(proc, 2, "env.episode_length: checkpoint 30, now 20", "algo.epsilon: checkpoint 0.05, now 0.1",
                         "resume_allow_changes=true")
    assert not (tmp_path / "runs").exists()
    # the batch size may change; with the switch, other changes are listed as a warning, before the model dumps
    out = tmp_path / "resumed"
    proc = run_cli("train", *TINY, "env.num_envs=3", "algo.epsilon=0.1", "resume_allow_changes=true",
                   "train.max_iterations=2", "log.verbose=true", f"resume={skill_checkpoint}", f"hydra.run.dir={out}",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    warning = proc.stdout.index("algo.epsilon: checkpoint 0.05, now 0.1")
    assert "env.num_envs" not in proc.stdout[:proc.stdout.index("Actor Model")]
    assert warning < proc.stdout.index("Actor Model")
    assert torch.load(out / "checkpoints" / "latest.pt", weights_only=True)["iter"] == 2


def test_ctrl_c_saves_interrupted_pt_says_how_to_resume_and_exits_130(tmp_path):
    # started as a shell script's `cmd &` starts it: with SIGINT ignored (so also when pytest runs in the background)
    out = tmp_path / "run"
    proc = start_cli("train", *TINY, "train.max_iterations=100000", f"hydra.run.dir={out}", cwd=tmp_path,
                     sigint_ignored=True)
    stdout = read_until(proc, "iteration 1/")
    proc.send_signal(signal.SIGINT)
    rest, stderr = proc.communicate(timeout=120)
    stdout += rest
    assert proc.returncode == 130, (stdout[-2000:], stderr[-2000:])
    assert "Traceback" not in stdout + stderr
    assert "safe-skills train: interrupted (SIGINT)" in stderr
    saved = out / "checkpoints" / "interrupted.pt"
    assert "saved run/checkpoints/interrupted.pt" in stdout  # paths as typed in the directory the user is in
    assert "resume=run/checkpoints/interrupted.pt" in stdout
    assert "to go on from there: safe-skills train +experiment=sasd_eps005" in stdout
    ckpt = torch.load(saved, weights_only=True)
    assert ckpt["iter"] >= 1
    assert not (out / "FAILED").exists()


def test_ctrl_c_before_the_first_iteration_leaves_no_run_directory(tmp_path):
    proc = start_cli("train", *TINY, "train.max_iterations=100000", cwd=tmp_path, sigint_ignored=True)
    stdout = read_until(proc, "[train] SASD")
    proc.send_signal(signal.SIGINT)
    rest, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, (stdout + rest, stderr[-2000:])
    assert "Traceback" not in stdout + rest + stderr
    assert "nothing was saved" in stdout + rest
    assert not (tmp_path / "runs").exists(), list((tmp_path / "runs").rglob("*"))
