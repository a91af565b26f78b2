"""Every way a run stops: SIGTERM and SIGINT (also when inherited as ignored), a budget, a NaN; and torch's threads."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from cli_runner import process_env, read_until, run_cli, start_cli
from safe_skills.runners.checkpoints import load_checkpoint
from safe_skills.runners.finite_guard import INJECT_ENV, nonfinite_entries
from safe_skills.runners.progress import TrainingProgress
from safe_skills.runners.stop_signals import RunStopped, StopSignals

# the point-mass testbed: an iteration of 32 worlds x 30 steps = 960 env steps takes a fraction of a second
POINT = ["env=pointmass", "+experiment=sasd_eps005", "env.num_envs=32", "device=cpu"]
SAFERL = ["hrl", "env=pointmass", "task=reach", "algo=saferl", "env.num_envs=32", "device=cpu",
          "algo.num_steps_per_env=8"]


def no_traceback(proc) -> bool:
    return "Traceback" not in proc.stdout + proc.stderr


# ----------------------------------------------------------------------------------------------
# signals


def test_a_signal_waits_for_a_safe_point_only_inside_the_loop_and_a_second_one_does_not_wait():
    stops = StopSignals()
    with pytest.raises(RunStopped) as outside:  # no training loop: at once
        stops.handler(signal.SIGTERM, None)
    assert outside.value.exit_code == 143 and not outside.value.forced
    with stops.deferred():
        with pytest.raises(RunStopped):  # in the loop, before its first safe point (a Warp compile): at once
            stops.handler(signal.SIGINT, None)
        stops.raise_if_requested()  # the first env step is done
        stops.handler(signal.SIGINT, None)  # noted, not raised
        assert stops.requested == signal.SIGINT
        with pytest.raises(RunStopped) as again:
            stops.handler(signal.SIGINT, None)
        assert again.value.forced and again.value.exit_code == 130
        with pytest.raises(RunStopped) as at_safe_point:
            stops.raise_if_requested()
        assert not at_safe_point.value.forced and at_safe_point.value.signum == signal.SIGINT
        stops.raise_if_requested()  # nothing pending any more


@pytest.mark.parametrize("command", ["train", "hrl"])
def test_sigterm_saves_interrupted_pt_says_how_to_resume_and_exits_143(tmp_path, command):
    out = tmp_path / "run"
    args = ["train", *POINT] if command == "train" else SAFERL
    proc = start_cli(*args, "train.max_iterations=100000", f"hydra.run.dir={out}", cwd=tmp_path, sigint_ignored=True)
    stdout = read_until(proc, "iteration 1/")
    proc.send_signal(signal.SIGTERM)
    rest, stderr = proc.communicate(timeout=120)
    stdout += rest
    assert proc.returncode == 143, (stdout[-2000:], stderr[-2000:])
    assert "Traceback" not in stdout + stderr
    assert f"safe-skills {command}: interrupted (SIGTERM)" in stderr
    assert "saved run/checkpoints/interrupted.pt" in stdout
    assert f"to go on from there: safe-skills {command} " in stdout
    assert "resume=run/checkpoints/interrupted.pt" in stdout
    saved = load_checkpoint(out / "checkpoints" / "interrupted.pt")
    assert saved["iter"] >= 1 and nonfinite_entries(saved) == []
    assert not (out / "FAILED").exists()
    # the printed command goes on from there
    proc = run_cli(*args, f"train.max_iterations={saved['iter'] + 1}",
                   f"resume={out / 'checkpoints' / 'interrupted.pt'}", f"hydra.run.dir={tmp_path / 'resumed'}",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"after {saved['iter']} iterations" in proc.stdout
    resumed = torch.load(tmp_path / "resumed" / "checkpoints" / "latest.pt", weights_only=True)
    assert resumed["iter"] == saved["iter"] + 1


def test_sigterm_before_the_first_iteration_leaves_nothing(tmp_path):
    proc = start_cli("train", *POINT, "train.max_iterations=100000", cwd=tmp_path)
    stdout = read_until(proc, "[train] SASD")
    proc.send_signal(signal.SIGTERM)
    rest, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, (stdout + rest, stderr[-2000:])
    assert "Traceback" not in stdout + rest + stderr
    assert "interrupted (SIGTERM) before the first iteration finished; nothing was saved" in stdout + rest
    assert not (tmp_path / "runs").exists(), list((tmp_path / "runs").rglob("*"))


def test_sigterm_during_eval_exits_143_with_only_whole_files(skill_checkpoint, tmp_path):
    out = tmp_path / "eval"
    proc = start_cli("eval", f"checkpoint={skill_checkpoint}", "device=cpu", "env.num_envs=4", f"hydra.run.dir={out}",
                     cwd=tmp_path, sigint_ignored=True)
    stdout = read_until(proc, "worlds on cpu")
    time.sleep(3.0)  # into the measurements (a full eval of these 4 worlds takes far longer)
    proc.send_signal(signal.SIGTERM)
    rest, stderr = proc.communicate(timeout=120)
    stdout += rest
    assert proc.returncode == 143, (stdout[-2000:], stderr[-2000:])
    assert "Traceback" not in stdout + stderr
    assert "safe-skills eval: interrupted (SIGTERM)" in stderr and "its eval.json was not written" in stdout
    written = [p for p in out.rglob("*") if p.is_file()] if out.exists() else []
    assert not any("partial" in p.name for p in written), written
    assert not (out / "eval.json").exists()
    from PIL import Image

    for picture in (p for p in written if p.suffix in (".png", ".gif")):
        Image.open(picture).verify()  # each figure written is whole


# ----------------------------------------------------------------------------------------------
# budgets


def _event_wall_times(run_dir: Path, tag: str) -> list[float]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return [s.wall_time for s in events.Scalars(tag)]


def test_max_minutes_ends_at_the_first_iteration_after_it_saves_and_resumes(tmp_path):
    out, budget = tmp_path / "run", 0.05  # 3 s since the command started (set-up included)
    started = time.time()
    proc = run_cli("train", *POINT, f"train.max_minutes={budget}", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    deadline = started + 60 * budget
    ends = _event_wall_times(out, "Perf/env_steps")  # written as each iteration finishes
    k = len(ends)
    assert 1 <= k < 150  # train.max_iterations of env=pointmass is 150: the time budget ended it
    assert ends[-1] >= deadline - 0.05  # ... not before it ran out
    if k > 1:
        assert ends[-2] < deadline + 0.5  # ... at the first iteration that finished after it
    assert f"train.max_minutes=0.05 reached after iteration {k} (" in proc.stdout
    assert "or fewer if train.max_minutes=0.05 runs out first" in proc.stdout
    assert "ETA" in proc.stdout and "(train.max_minutes)" in proc.stdout  # the ETA is the time budget's
    saved = torch.load(out / "checkpoints" / "latest.pt", weights_only=True)
    assert saved["iter"] == k and (out / "checkpoints" / f"model_{k}.pt").is_file()
    assert saved["env_steps"] == 960 * k
    go_on = next(line for line in proc.stdout.splitlines() if line.strip().endswith("# go on"))
    assert "train.max_minutes=0.05" in go_on and "resume=run/checkpoints/latest.pt" in go_on
    proc = run_cli("train", *POINT, f"train.max_minutes={budget}", f"resume={out / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"resumed from {out / 'checkpoints' / 'latest.pt'} after {k} iterations" in proc.stdout
    assert torch.load(tmp_path / "resumed" / "checkpoints" / "latest.pt", weights_only=True)["iter"] > k


def test_max_env_steps_for_train_fits_whole_iterations_and_resume_counts_on(tmp_path):
    out = tmp_path / "run"
    proc = run_cli("train", *POINT, "train.max_env_steps=2500", f"hydra.run.dir={out}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert ("2 iterations of 960 env steps (30 steps x 32 worlds) = 1,920 env steps of the train.max_env_steps "
            "budget of 2,500") in proc.stdout
    assert "[train] iteration 2/2" in proc.stdout
    assert ("train.max_env_steps=2500 reached after iteration 2 (1,920 env steps; one more iteration of 960"
            in proc.stdout)
    saved = torch.load(out / "checkpoints" / "latest.pt", weights_only=True)
    assert saved["iter"] == 2 and saved["env_steps"] == 1920
    go_on = next(line for line in proc.stdout.splitlines() if line.strip().endswith("# go on"))
    assert "train.max_env_steps=3840" in go_on and "train.max_env_steps=2500" not in go_on
    # the budget counts the whole run: a resume to 3,840 adds two iterations
    proc = run_cli("train", *POINT, "train.max_env_steps=3840", f"resume={out / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "[train] iteration 4/4" in proc.stdout
    assert torch.load(tmp_path / "resumed" / "checkpoints" / "latest.pt", weights_only=True)["env_steps"] == 3840
    # no room for one more iteration, or less than one iteration in all
    proc = run_cli("train", *POINT, "train.max_env_steps=3840",
                   f"resume={tmp_path / 'resumed' / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'again'}", cwd=tmp_path)
    assert proc.returncode == 2 and "the checkpoint already has 3,840 env steps" in proc.stderr and no_traceback(proc)
    proc = run_cli("train", *POINT, "train.max_env_steps=500", f"hydra.run.dir={tmp_path / 'small'}", cwd=tmp_path)
    assert proc.returncode == 2 and "train.max_env_steps=500 is not allowed" in proc.stderr
    assert "960 env steps" in proc.stderr and no_traceback(proc)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["resumed", "run"]


@pytest.mark.parametrize("setting, allowed", [("train.max_minutes=0", "a number of minutes > 0"),
                                              ("train.max_minutes=-2", "a number of minutes > 0"),
                                              ("train.max_minutes=soon", "a number of minutes > 0"),
                                              ("train.max_env_steps=1.5", "an integer >= 1 or null"),
                                              ("threads=0", "auto (1 torch thread")])
def test_bad_budget_and_thread_settings_name_the_key(tmp_path, setting, allowed):
    for command in (["train", *POINT], SAFERL):
        proc = run_cli(*command, setting, cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        assert f"{setting} is not allowed" in proc.stderr or f"{setting.split('=')[0]}='" in proc.stderr
        assert allowed in proc.stderr and no_traceback(proc)
    assert not any(tmp_path.iterdir())


def test_eta_is_the_binding_budget():
    progress = TrainingProgress("[t]", 0, 100, live=False, stream=None, deadline=None)
    t0 = progress.t0
    assert progress.eta(2, t0 + 2.0) == (98.0, None)  # 1 s per iteration, 98 left
    # a time budget 8.5 s away ends the run first: at the end of the 9th iteration from now
    timed = TrainingProgress("[t]", 0, 100, live=False, deadline=t0 + 10.5, total_key="train.max_iterations")
    timed.t0 = t0
    assert timed.eta(2, t0 + 2.0) == (9.0, "train.max_minutes")
    # ... but not 5 iterations: they end it
    few = TrainingProgress("[t]", 0, 5, live=False, deadline=t0 + 10.5, total_key="train.max_env_steps")
    few.t0 = t0
    assert few.eta(2, t0 + 2.0) == (3.0, "train.max_env_steps")
    # a time budget alone: no total
    alone = TrainingProgress("[t]", 0, None, live=False, deadline=t0 + 10.5)
    alone.t0 = t0
    assert alone.eta(2, t0 + 2.0)[1] == "train.max_minutes"
    line = alone.summary_line(2, 100, 10.0, 2.0, 9.0, [], "train.max_minutes")
    assert line.startswith("[t] iteration 2 | 100 env steps") and "ETA 0:09 (train.max_minutes)" in line


# ----------------------------------------------------------------------------------------------
# non-finite values


@pytest.mark.parametrize("quantity, named", [("observation", "non-finite observation"),
                                             ("action", "non-finite action"), ("loss", "non-finite loss"),
                                             ("lambda", "non-finite lambda")])
def test_a_nan_mid_run_stops_with_one_line_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch, quantity, named):
    monkeypatch.setenv(INJECT_ENV, f"3:{quantity}")
    out = tmp_path / "run"
    proc = run_cli("train", *POINT, "train.max_iterations=6", "train.save_interval=1", f"hydra.run.dir={out}",
                   cwd=tmp_path)
    assert proc.returncode == 3, (proc.stdout[-2000:], proc.stderr[-2000:])
    assert no_traceback(proc)
    (message,) = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert f"{named}" in message and "(NaN)" in message and "of iteration 3" in message
    assert "the last good checkpoint, run/checkpoints/latest.pt (iteration 2), is kept" in message
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["latest.pt", "model_1.pt", "model_2.pt"]
    kept = load_checkpoint(out / "checkpoints" / "latest.pt")
    assert kept["iter"] == 2 and nonfinite_entries(kept) == []
    assert (out / "FAILED").is_file()
    # the kept checkpoint goes on
    monkeypatch.delenv(INJECT_ENV)
    proc = run_cli("train", *POINT, "train.max_iterations=3", f"resume={out / 'checkpoints' / 'latest.pt'}",
                   f"hydra.run.dir={tmp_path / 'resumed'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_a_policy_that_diverges_in_its_update_is_told_as_such(tmp_path):
    """The issue's case: a NaN std makes torch refuse to sample inside PPO's update; it is the divergence."""
    proc = run_cli(*SAFERL, "algo.ppo.learning_rate=1e10", "algo.ppo.schedule=fixed", "train.max_iterations=3",
                   f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert proc.returncode == 3, (proc.stdout[-2000:], proc.stderr[-2000:])
    assert no_traceback(proc)
    assert "non-finite policy network weights (NaN) in the update of iteration 1" in proc.stderr
    assert "nothing was written" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_nan_settings_are_refused_before_training(tmp_path):
    start = time.perf_counter()
    proc = run_cli(*SAFERL, "algo.reward_scale=nan", cwd=tmp_path)
    assert proc.returncode == 2 and no_traceback(proc)
    assert proc.stderr.strip() == ("safe-skills hrl: error: algo.reward_scale=nan is not allowed: expected a finite "
                                   "number (NaN and infinities are refused in every setting)")
    proc = run_cli("train", *POINT, "algo.epsilon=inf", cwd=tmp_path)
    assert proc.returncode == 2 and "algo.epsilon=inf is not allowed" in proc.stderr and no_traceback(proc)
    proc = run_cli("train", *POINT, "algo.lagrange.lr=-inf", "algo.discriminator.input_scale=nan", cwd=tmp_path)
    assert proc.returncode == 2 and "algo.lagrange.lr=-inf" in proc.stderr and "input_scale=nan" in proc.stderr
    assert time.perf_counter() - start < 60 and not any(tmp_path.iterdir())


def test_bad_nan_injection_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv(INJECT_ENV, "3:weights")
    proc = run_cli("train", *POINT, "train.max_iterations=1", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert proc.returncode == 2 and f"{INJECT_ENV}='3:weights' is not allowed" in proc.stderr and no_traceback(proc)


# ----------------------------------------------------------------------------------------------
# threads


def test_threads_auto_is_one_on_the_cpu_unless_the_environment_says_otherwise(tmp_path):
    code = ("import torch\nfrom safe_skills.commands.threads import apply_threads\n"
            "default = torch.get_num_threads()\n"
            "print(default, apply_threads('auto', 'cuda:0'), apply_threads('auto', 'cpu'), apply_threads(2, 'cpu'))\n")
    env = process_env()
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.pop(name, None)
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    default, on_cuda, on_cpu, two = map(int, done.stdout.split())
    assert (on_cuda, on_cpu, two) == (default, 1, 2), done.stderr
    env["OMP_NUM_THREADS"] = "2"
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.stdout.split()[2] == "2", done.stderr  # the user's OMP_NUM_THREADS stands


def test_the_train_line_says_the_thread_count(tmp_path):
    proc = run_cli("train", *POINT, "threads=2", "train.max_iterations=1", f"hydra.run.dir={tmp_path / 'run'}",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "device cpu (2 torch threads)" in proc.stdout
    assert torch.load(tmp_path / "run" / "checkpoints" / "latest.pt", weights_only=True)["run_config"]["threads"] == 2


# ----------------------------------------------------------------------------------------------
# out of device memory


def test_out_of_device_memory_mid_run_is_one_line_naming_the_last_good_checkpoint(tmp_path, monkeypatch):
    """torch's OutOfMemoryError (raised here at iteration 3's update, as a card shared by many runs raised it on
    2026-12-23) ends the run with one line, the advice, and the checkpoint that ``resume=`` goes on from."""
    import torch

    from safe_skills.runners.sasd_runner import SASDRunner

    real_update, calls = SASDRunner._checked_update, []

    def update_that_runs_out(self):
        calls.append(1)
        if len(calls) == 3:
            raise torch.OutOfMemoryError("CUDA out of memory. Tried to allocate 690.00 MiB. GPU 0 has a total "
                                         "capacity of 79.18 GiB of which 347.50 MiB is free. Process 1949 has 8.79 GiB")
        return real_update(self)

    monkeypatch.setattr(SASDRunner, "_checked_update", update_that_runs_out)
    out = tmp_path / "run"
    proc = run_cli("train", *POINT, "train.max_iterations=6", "train.save_interval=1", f"hydra.run.dir={out}",
                   cwd=tmp_path)
    assert proc.returncode == 1, (proc.stdout[-2000:], proc.stderr[-2000:])
    assert no_traceback(proc)
    (message,) = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert "out of device memory in iteration 3 (CUDA out of memory. Tried to allocate 690.00 MiB" in message
    assert "Process 1949" not in message and "run fewer processes side by side" in message
    assert "the last good checkpoint, run/checkpoints/latest.pt (iteration 2), is kept" in message
    assert load_checkpoint(out / "checkpoints" / "latest.pt")["iter"] == 2
