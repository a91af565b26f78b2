"""What a training run prints: a live progress line on a terminal, short plain output otherwise, a clean log."""

from __future__ import annotations

import io
import math
import os
import pty
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from safe_skills.commands.console import ConsoleTee, _LineLog, console_log, strip_ansi
from safe_skills.runners.progress import TrainingProgress, format_duration, format_number
from cli_runner import process_env, run_cli

# the README's main job, with fewer worlds, steps and physics substeps so that 20 iterations take seconds
MAIN_JOB = ["train", "+experiment=sasd_eps005", "device=cpu", "env.num_envs=4", "env.decimation=2",
            "train.num_steps_per_env=4"]


def test_line_log_keeps_what_a_terminal_finally_shows(tmp_path):
    log = _LineLog(tmp_path / "cli.log")
    log.feed("\x1b[1mbold\x1b[0m title\n")
    log.feed("\r[bar] 10%")
    log.feed("\r[bar] 20% longer")
    log.feed("\r" + " " * 20 + "\r")
    log.feed("summary line\nlast, unfinished")
    log.close()
    assert (tmp_path / "cli.log").read_text() == "bold title\nsummary line\nlast, unfinished\n"


def test_console_tee_strips_ansi_for_a_pipe_and_copies_to_the_log(tmp_path):
    console = io.StringIO()
    log = _LineLog(tmp_path / "cli.log")
    tee = ConsoleTee(console, log)
    tee.write("\x1b[31mred\x1b[0m text\n")
    log.close()
    assert console.getvalue() == "red text\n" and not tee.isatty()
    assert (tmp_path / "cli.log").read_text() == "red text\n"
    with console_log(tmp_path / "again.log"):
        print("printed inside")
        print("to stderr", file=sys.stderr)
    assert (tmp_path / "again.log").read_text() == "printed inside\nto stderr\n"


def test_progress_prints_summaries_at_the_first_every_nth_and_last_iteration():
    out = io.StringIO()
    progress = TrainingProgress("[t]", 0, 20, summary_every=5, live=False, stream=out)
    for k in range(1, 21):
        progress.update(k, 10 * k, 123.4, [("lambda", "0.1")], [("lambda", "0.1"), ("extra", "2")])
    progress.close()
    lines = out.getvalue().splitlines()
    assert [line.split(" | ")[0] for line in lines] == [f"[t] iteration {k}/20" for k in (1, 5, 10, 15, 20)]
    assert lines[-1].endswith("| lambda 0.1 | extra 2") and "200 env steps" in lines[-1] and "\r" not in out.getvalue()
    # resumed at 10 of 30: the first line is iteration 11, about ten lines in all by default
    out = io.StringIO()
    progress = TrainingProgress("[t]", 10, 30, live=False, stream=out)
    for k in range(11, 31):
        progress.update(k, k, 1.0, [], [])
    assert out.getvalue().splitlines()[0].startswith("[t] iteration 11/30") and len(out.getvalue().splitlines()) == 11


def test_without_a_bar_a_quiet_minute_brings_a_line():
    out = io.StringIO()
    progress = TrainingProgress("[t]", 0, 1000, live=False, stream=out, heartbeat_seconds=0.0)
    for k in range(1, 4):
        progress.update(k, k, 1.0, [], [])
    assert len(out.getvalue().splitlines()) == 3  # with summary_every = 100, only the heartbeat prints 2 and 3


def test_live_line_is_rewritten_in_place_and_fits_the_terminal(monkeypatch):
    monkeypatch.setenv("COLUMNS", "72")
    out = io.StringIO()
    progress = TrainingProgress("[train]", 0, 3, summary_every=100, live=True, stream=out)
    fields = [("safety rate", "0.123"), ("discovery reward", "0.0456"), ("lambda", "0.789")]
    progress.update(1, 96, 450.0, fields, fields)
    progress.update(2, 192, 451.0, fields, fields)
    text = out.getvalue()
    bars = [part for part in text.split("\r") if part.strip() and "%" in part]
    assert bars and all(len(bar.rstrip()) <= 71 for bar in bars)
    assert "2/3 it" in bars[-1] and "ETA" in bars[-1]
    assert text.count("\n") == 1  # only the first iteration's summary line ended a line
    assert format_duration(3725) == "1:02:05" and format_duration(float("nan")) == "?"
    assert format_number(float("nan")) == "-" and format_number(0.5, 3) == "0.500"


def _events_values(run_dir: Path, tag: str) -> list[float]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return [s.value for s in events.Scalars(tag)]


def _events_steps(run_dir: Path, tag: str) -> list[int]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir))
    events.Reload()
    return [s.step for s in events.Scalars(tag)]


def test_main_job_in_a_pipe_prints_few_plain_lines_and_counts_from_one(tmp_path):
    out = tmp_path / "run"
    proc = run_cli(*MAIN_JOB, "train.save_interval=5", "train.keep_checkpoints=2", f"hydra.run.dir={out}",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = proc.stdout + proc.stderr
    lines = text.splitlines()
    assert len(lines) <= 40, text
    assert "\r" not in text and "\x1b[" not in text and "Traceback" not in text
    assert "Learning iteration" not in text and "Actor Model" not in text  # rsl-rl-lib's block and dumps
    assert "[train] iteration 20/20" in text and "[train] iteration 0/" not in text
    assert "no episode finished yet" in text or "safety rate 0" in text
    assert "far too short to learn" in text
    latest = out / "checkpoints" / "latest.pt"
    assert "next steps:" in text and "safe-skills eval checkpoint=run/checkpoints/latest.pt" in text
    assert "tensorboard --logdir run" in text
    # one numbering: checkpoint names, their content and TensorBoard steps all count finished iterations
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["latest.pt", "model_15.pt", "model_20.pt"]
    assert os.path.samefile(latest, out / "checkpoints" / "model_20.pt")
    assert torch.load(out / "checkpoints" / "model_15.pt", weights_only=True)["iter"] == 15
    assert _events_steps(out, "SASD/lambda") == list(range(1, 21))
    # TensorBoard's safety rate: NaN until episodes finish, finite from that iteration on, the printed one last
    rates = _events_values(out, "Safety/safety_rate")
    first = next(k for k, rate in enumerate(rates) if math.isfinite(rate))
    assert all(math.isfinite(rate) for rate in rates[first:]), rates
    (done,) = [line for line in lines if line.startswith("[train] done:")]
    assert f"safety rate {rates[-1]:.3f}" in done, (done, rates[-1])
    assert _events_steps(out, "Loss/surrogate") == list(range(1, 21))
    # cli.log holds what the console showed, stderr included
    log_lines = (out / "cli.log").read_text().splitlines()
    stderr_lines = proc.stderr.splitlines()
    assert [line for line in log_lines if line not in stderr_lines] == proc.stdout.splitlines()
    assert [line for line in stderr_lines if line not in log_lines] == [], log_lines


def test_main_job_on_a_terminal_has_one_live_progress_line(tmp_path):
    out = tmp_path / "run"
    primary, secondary = pty.openpty()
    env = process_env(COLUMNS="100")
    proc = subprocess.Popen([sys.executable, "-m", "safe_skills", *MAIN_JOB, "train.max_iterations=8",
                             f"hydra.run.dir={out}"], cwd=tmp_path,
                            env=env, stdin=subprocess.DEVNULL, stdout=secondary, stderr=secondary)
    os.close(secondary)
    chunks, deadline = [], time.monotonic() + 600
    while time.monotonic() < deadline:
        try:
            chunk = os.read(primary, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(primary)
    assert proc.wait(timeout=60) == 0
    screen = b"".join(chunks).decode(errors="replace").replace("\r\n", "\n")
    rows = screen.split("\n")
    assert len(rows) <= 40, screen
    assert re.search(r"\r\[train\] +\d+% \|", screen), screen  # the bar, redrawn in place
    assert "ETA" in screen and "next steps:" in screen and "Traceback" not in screen
    log = (out / "cli.log").read_text()
    assert "\r" not in log and "\x1b[" not in log and "%|" not in log.replace(" ", "")
    assert "[train] iteration 8/8" in log and "next steps:" in log
    assert strip_ansi(log) == log


def test_log_verbose_shows_rsl_rl_lib_block_and_model_dumps(tmp_path):
    proc = run_cli(*MAIN_JOB, "train.max_iterations=1", "log.verbose=true", f"hydra.run.dir={tmp_path / 'v'}",
                   cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Actor Model" in proc.stdout and "Learning iteration 1/1" in proc.stdout
    assert "\x1b[" not in proc.stdout  # not a terminal: no ANSI codes


@pytest.mark.parametrize("value", ["0", "many"])
def test_bad_log_settings_name_the_key(tmp_path, value):
    proc = run_cli(*MAIN_JOB, f"log.summary_every={value}", cwd=tmp_path)
    assert proc.returncode == 2 and "log.summary_every" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "runs").exists()


def test_steps_per_second_counts_the_wall_clock_not_only_rsl_rl_lib_s_collect_and_learn_times(tmp_path, monkeypatch):
    """On a GPU the work a rollout queues can finish outside rsl-rl-lib's collect and learn timers (they take no CUDA
    synchronisation): the 2026-12-24 H200 runs printed 68,000 steps/s for 300 iterations that took twice the time
    those figures imply. Here 0.5 s of logging per iteration, outside those timers, must show in the printed
    throughput and in the done line's duration."""
    from safe_skills.runners.sasd_runner import SASDRunner

    real_report = SASDRunner._report_iteration

    def slow_report(self, k, log, last):
        time.sleep(0.5)
        return real_report(self, k, log, last)

    monkeypatch.setattr(SASDRunner, "_report_iteration", slow_report)
    proc = run_cli("train", "env=pointmass", "+experiment=sasd_eps005", "env.num_envs=8", "device=cpu",
                   "train.max_iterations=4", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    done = re.search(r"done: 4 iterations \(([\d,]+) env steps in this run, (\d+):(\d\d), ([\d,]+) steps/s\)",
                     proc.stdout)
    assert done, proc.stdout[-2000:]
    steps, seconds, sps = (int(done[1].replace(",", "")), 60 * int(done[2]) + int(done[3]),
                           int(done[4].replace(",", "")))
    # the first iteration's sleep comes after its timer ends, the other three inside the wall clock between ends
    assert seconds >= 1, done[0]
    assert sps <= steps / 1.5, f"{sps} steps/s for {steps} steps and at least 1.5 s of logging: {done[0]}"
    last = re.search(r"iteration 4/4 \| [\d,]+ env steps \| ([\d,]+) steps/s", proc.stdout)
    assert last, proc.stdout[-2000:]
    per_iteration = steps // 4  # the last iteration's wall time holds the third sleep: at least 0.5 s
    assert int(last[1].replace(",", "")) <= per_iteration / 0.5, last[0]
