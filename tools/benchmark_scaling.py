#!/usr/bin/env python3
"""Data-parallel scaling of SASD training: env steps per second with K ranks (GPUs) against one.

For each K of ``--ranks`` it runs ``torchrun --standalone --nproc_per_node=K -m safe_skills train`` with
``--worlds`` worlds on every rank for ``--iterations`` iterations, each run in its own directory, then

- reads rank 0's per-iteration times (``Perf/collection_time`` + ``Perf/learning_time``) and env steps
  (``Perf/env_steps``, all ranks together) from the run's TensorBoard events and keeps the iterations after
  the first ``--warmup`` ones: start-up, the model build, kernel compiles and CUDA-graph captures are left out;
- checks that the ranks ended with identical parameters: with ``SAFE_SKILLS_RANK_STATE_DIR`` set, every rank
  writes its whole training state at the end (networks, normalisers, optimiser states, lambda, learning rate),
  and the tool compares rank 0's with each other rank's.

It prints a Markdown table (K, worlds per rank, total env steps/s, speed-up over K = 1, efficiency = speed-up / K,
identical parameters) and, with ``--out``, appends one JSON line per K (card, date, command, numbers).

    python tools/benchmark_scaling.py --ranks 1 2 --worlds 16384 --device cuda --out scaling.jsonl
    OMP_NUM_THREADS=1 python tools/benchmark_scaling.py --ranks 1 2 --worlds 16 --iterations 4 --device cpu

``--device cuda`` puts each rank on its own GPU (``cuda:LOCAL_RANK``, NCCL); ``--device cpu`` runs the same code
over gloo (a dry run: it shows the command works, not how GPUs scale). Hydra overrides after the options go to
every run (e.g. ``sim.cuda_graph=false``).
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import json
import math
import os
import platform
import re
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOLERANCE = 1e-6
"""Largest absolute difference between two ranks' values that still counts as identical (that of
tests/test_distributed.py)."""
TAIL_LINES = 40


class ScalingError(RuntimeError):
    """The measurement cannot run or a run failed; the message says why (and shows the failing rank's log).
    ``rows`` holds the measurements of the runs that ended before it."""

    rows: list[dict] = []


def launcher() -> list[str]:
    """``python -m torch.distributed.run`` (torchrun) of this interpreter, or :class:`ScalingError` without it."""
    try:
        found = importlib.util.find_spec("torch.distributed.run") is not None
    except ModuleNotFoundError:
        found = False
    if not found:
        raise ScalingError(f"torchrun (torch.distributed.run) is not available to {sys.executable}: install torch "
                           "in the environment that runs this tool")
    return [sys.executable, "-m", "torch.distributed.run"]


def check_ranks(ranks: list[int], device: str) -> None:
    """Raise :class:`ScalingError` unless every K is >= 1 and, on CUDA, at most the number of visible GPUs."""
    low = [k for k in ranks if k < 1]
    if low:
        raise ScalingError(f"--ranks {low[0]} is not allowed: expected whole numbers >= 1 (e.g. --ranks 1 2)")
    if device != "cuda":
        return
    import torch

    count = torch.cuda.device_count()
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    shown = f" (CUDA_VISIBLE_DEVICES={visible})" if visible is not None else ""
    if count == 0:
        raise ScalingError(f"--device cuda is not allowed here: no CUDA device is visible{shown}; use --device cpu "
                           "for a dry run over gloo")
    too_many = [k for k in ranks if k > count]
    if too_many:
        raise ScalingError(f"--ranks {too_many[0]} is not allowed: one rank per GPU and this machine shows {count} "
                           f"CUDA device{'s' if count != 1 else ''}{shown}; allowed: 1 to {count}")


def train_command(ranks: int, worlds: int, iterations: int, device: str, directory: Path, experiment: str,
                  overrides: list[str]) -> list[str]:
    """The torchrun command of one measurement: K ranks of ``worlds`` worlds each, into ``directory``."""
    return [*launcher(), "--standalone", f"--nproc_per_node={ranks}", "--log-dir", str(directory / "logs"),
            "--redirects", "3", "--tee", "3", "-m", "safe_skills", "train", f"+experiment={experiment}",
            f"env.num_envs={worlds}", f"train.max_iterations={iterations}", f"train.save_interval={iterations}",
            "train.keep_checkpoints=1", "log.summary_every=1", f"device={device}",
            f"hydra.run.dir={directory / 'run'}", *overrides]


def shown_command(command: list[str]) -> str:
    """``command`` as one would type it: ``torchrun`` for this interpreter's ``-m torch.distributed.run``."""
    head = len(launcher())
    return shlex.join(["torchrun", *command[head:]])


def _child_environment(state_dir: Path) -> dict[str, str]:
    """This environment with this checkout's ``src`` first on PYTHONPATH, the rank-state hook set, and one
    OpenMP thread per rank unless OMP_NUM_THREADS is set (torchrun's own default for K > 1, kept for K = 1)."""
    from safe_skills.commands.train import RANK_STATE_ENV

    env = dict(os.environ, PYTHONUNBUFFERED="1", **{RANK_STATE_ENV: str(state_dir)})
    env.setdefault("OMP_NUM_THREADS", "1")
    env["PYTHONPATH"] = os.pathsep.join(p for p in [str(ROOT / "src"), env.get("PYTHONPATH", "")] if p)
    return env


def _tail(path: Path, lines: int = TAIL_LINES) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-lines:]) if path.is_file() else ""


def failure_report(directory: Path, code: int) -> str:
    """What went wrong in a failed launch: the first failing rank (torchrun's "Root Cause") and its log tail,
    else the end of the whole output."""
    launch_log = directory / "launch.log"
    text = launch_log.read_text(errors="replace") if launch_log.is_file() else ""
    cause = re.search(r"Root Cause.*?rank\s*:\s*(\d+) \(local_rank: (\d+)\)\s*exitcode\s*:\s*(-?\d+)", text, re.S)
    if cause:
        rank, local_rank, rank_code = cause.groups()
        tails = []
        for name in ("stderr.log", "stdout.log"):
            for log in sorted(directory.glob(f"logs/*/attempt_*/{local_rank}/{name}")):
                if log.stat().st_size:
                    tails.append(f"--- {log} (last {TAIL_LINES} lines) ---\n{_tail(log)}")
        shown = "\n".join(tails) or f"--- {launch_log} (last {TAIL_LINES} lines) ---\n{_tail(launch_log)}"
        return f"rank {rank} failed (exit code {rank_code}); the launch exited with {code}\n{shown}"
    return f"the launch exited with {code}\n--- {launch_log} (last {TAIL_LINES} lines) ---\n{_tail(launch_log)}"


def launch(command: list[str], directory: Path, timeout: float | None) -> float:
    """Run ``command`` with its output in ``directory/launch.log``; the wall seconds, or :class:`ScalingError`
    (with the failing rank's log tail) when it fails or runs past ``timeout`` seconds."""
    state_dir = directory / "state"
    state_dir.mkdir(parents=True)
    t0 = time.perf_counter()
    with open(directory / "launch.log", "w") as log:
        log.write("$ " + " ".join(command) + "\n")
        log.flush()
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=_child_environment(state_dir),
                                start_new_session=True)  # its own process group: a timeout stops every rank
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            _stop_group(proc)
            raise ScalingError(f"the run in {directory} passed --timeout {timeout:g} s and was stopped\n"
                               f"--- {directory / 'launch.log'} (last {TAIL_LINES} lines) ---\n"
                               f"{_tail(directory / 'launch.log')}") from None
    if code != 0:
        raise ScalingError(failure_report(directory, code))
    return time.perf_counter() - t0


def _stop_group(proc: subprocess.Popen) -> None:
    """SIGTERM to the launch's process group (torchrun and its ranks), SIGKILL after 30 s."""
    for sig, wait in ((signal.SIGTERM, 30), (signal.SIGKILL, 10)):
        try:
            os.killpg(proc.pid, sig)
            proc.wait(timeout=wait)
            return
        except ProcessLookupError:
            return
        except subprocess.TimeoutExpired:
            continue


def iteration_timing(run_dir: Path, warmup: int) -> dict:
    """Env steps (all ranks) and seconds of the iterations after the first ``warmup``, from rank 0's TensorBoard
    events: the time of an iteration is its rollout plus its update, as the runner logs them."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from plot_training_curves import read_scalars

    scalars = read_scalars(run_dir)
    needed = ("Perf/env_steps", "Perf/collection_time", "Perf/learning_time")
    if not set(needed) <= set(scalars):
        raise ScalingError(f"no per-iteration timing in {run_dir}: its TensorBoard events lack "
                           f"{', '.join(sorted(set(needed) - set(scalars)))}")
    steps, collect, learn = ({int(k): float(v) for k, v in zip(*scalars[tag])} for tag in needed)
    timed = [k for k in sorted(steps) if k > warmup]
    if not timed:
        raise ScalingError(f"no iteration after the {warmup} of the warm-up in {run_dir} ({len(steps)} logged): "
                           "raise --iterations above --warmup")
    env_steps = int(round(steps[timed[-1]] - steps.get(timed[0] - 1, 0.0)))
    seconds = sum(collect[k] + learn[k] for k in timed)
    return {"timed_iterations": len(timed), "timed_env_steps": env_steps, "timed_seconds": seconds,
            "env_steps_per_s": env_steps / seconds}


def compare_rank_states(state_dir: Path, ranks: int) -> dict:
    """Compare the state each rank wrote at the end with rank 0's: ``identical`` (every value within
    :data:`TOLERANCE`), ``bitwise``, the largest difference and where it is."""
    import torch

    paths = [state_dir / f"rank{r}.pt" for r in range(ranks)]
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise ScalingError(f"{', '.join(missing)} missing in {state_dir}: every rank writes its state at the end "
                           "of a run when SAFE_SKILLS_RANK_STATE_DIR is set (is safe_skills older than this tool?)")
    reference = torch.load(paths[0], weights_only=True)["state"]
    worst, where, bitwise = 0.0, None, True
    for path in paths[1:]:
        other = torch.load(path, weights_only=True)["state"]
        if other.keys() != reference.keys():
            different = sorted(set(other) ^ set(reference))
            return {"identical": False, "bitwise": False, "max_abs_diff": math.inf,
                    "where": f"{path.name}: entries differ ({', '.join(different[:3])})", "entries": len(reference)}
        for key, value in reference.items():
            theirs = other[key]
            if torch.equal(value, theirs):
                continue
            bitwise = False
            diff = (float((value.double() - theirs.double()).abs().max()) if value.shape == theirs.shape
                    else math.inf)
            diff = diff if math.isfinite(diff) else math.inf
            if diff >= worst:
                worst, where = diff, f"{path.name}: {key}"
    return {"identical": worst <= TOLERANCE, "bitwise": bitwise, "max_abs_diff": worst, "where": where,
            "entries": len(reference)}


def _commit() -> str | None:
    """The checkout's commit (with ``+changes`` when its tracked files differ from it), None outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD"], cwd=ROOT).returncode != 0
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+changes" if dirty else "")


def card(device: str) -> str:
    """The GPU's name (CUDA) or the CPU's model and core count."""
    if device == "cuda":
        import torch

        return torch.cuda.get_device_name(0)
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        found = re.search(r"^model name\s*:\s*(.+)$", cpuinfo.read_text(errors="replace"), re.M)
        model = found.group(1).strip() if found else model
    return f"CPU: {model}, {os.cpu_count()} cores"


def measure_scaling(ranks: list[int], worlds: int, iterations: int, warmup: int, device: str, work_dir: Path,
                    experiment: str = "sasd_eps005", overrides: list[str] | None = None,
                    timeout: float | None = None, say: Callable[[str], None] = print) -> list[dict]:
    """One training run per K of ``ranks`` in ``work_dir/ranks_<K>``; a row of numbers per K (speed-up and
    efficiency against the K = 1 run, when it is among them)."""
    if worlds < 1 or warmup < 0:
        raise ScalingError(f"--worlds {worlds} --warmup {warmup} is not allowed: expected worlds >= 1, warmup >= 0")
    if iterations <= warmup:
        raise ScalingError(f"--iterations {iterations} is not allowed: it must exceed --warmup {warmup} (the "
                           "iterations after the warm-up are timed)")
    check_ranks(ranks, device)
    directories = {k: Path(work_dir) / f"ranks_{k}" for k in ranks}
    used = [d for d in directories.values() if d.exists() and any(d.iterdir())]
    if used:
        raise ScalingError(f"{used[0]} is not empty: give another --work-dir (a run directory is never reused)")
    import torch

    rows, date = [], datetime.date.today().isoformat()
    setting = {"device": device, "card": card(device), "date": date, "commit": _commit(), "torch": torch.__version__}
    for k in ranks:
        directory = directories[k]
        command = train_command(k, worlds, iterations, device, directory, experiment, overrides or [])
        say(f"[scaling] K={k}, {worlds:,} worlds per rank, {iterations} iterations: output in "
            f"{directory / 'launch.log'}")
        try:
            wall = launch(command, directory, timeout)
            row = {"ranks": k, "worlds_per_rank": worlds, "iterations": iterations, "warmup": warmup, **setting,
                   "command": shown_command(command), "wall_s": round(wall, 1),
                   **iteration_timing(directory / "run", warmup)}
            row["parameters"] = compare_rank_states(directory / "state", k) if k > 1 else None
        except ScalingError as err:
            err.rows = _with_speedups(rows)
            raise
        timed = row["timed_iterations"]
        say(f"[scaling] K={k}: {row['env_steps_per_s']:,.0f} env steps/s over {timed} "
            f"iteration{'s' if timed != 1 else ''} after the warm-up ({wall:.0f} s in all)")
        rows.append(row)
    return _with_speedups(rows)


def _with_speedups(rows: list[dict]) -> list[dict]:
    """``rows`` with the speed-up over the K = 1 row and the efficiency (speed-up / K); None without that row."""
    base = next((r["env_steps_per_s"] for r in rows if r["ranks"] == 1), None)
    for row in rows:
        row["speedup"] = row["env_steps_per_s"] / base if base else None
        row["efficiency"] = row["speedup"] / row["ranks"] if base else None
    return rows


def _identical_cell(parameters: dict | None) -> str:
    if parameters is None:
        return "- (one rank)"
    if parameters["bitwise"]:
        return "yes (bitwise)"
    verdict = "yes" if parameters["identical"] else "no"
    return f"{verdict} (max difference {parameters['max_abs_diff']:.1e}, {parameters['where']})"


def markdown_table(rows: list[dict]) -> str:
    """The measurement as a Markdown table, one row per K."""
    lines = ["| ranks (K) | worlds per rank | total env steps/s | speed-up vs K=1 | efficiency | identical "
             "parameters |", "|---|---|---|---|---|---|"]
    for r in rows:
        speedup = f"{r['speedup']:.2f}x" if r["speedup"] is not None else "-"
        efficiency = f"{r['efficiency']:.0%}" if r["efficiency"] is not None else "-"
        lines.append(f"| {r['ranks']} | {r['worlds_per_rank']:,} | {r['env_steps_per_s']:,.0f} | {speedup} | "
                     f"{efficiency} | {_identical_cell(r['parameters'])} |")
    return "\n".join(lines)


def _write_rows(rows: list[dict], out: Path | None) -> None:
    """Append one JSON line per row to ``out`` (nothing without it), with the tool's own command line."""
    if out is None:
        return
    with open(out, "a") as f:
        for row in rows:
            f.write(json.dumps({**row, "tool_command": shlex.join(["python", *sys.argv])}) + "\n")


def main(argv: list[str] | None = None) -> int:
    """The command line; 0 when every run ended and the ranks agreed, 1 when they did not, 2 on an error."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ranks", type=int, nargs="+", default=[1, 2], help="numbers of ranks (GPUs) to run")
    parser.add_argument("--worlds", type=int, default=16384, help="worlds per rank (env.num_envs)")
    parser.add_argument("--iterations", type=int, default=12, help="training iterations of each run")
    parser.add_argument("--warmup", type=int, default=2, help="first iterations left out of the timing")
    parser.add_argument("--device", choices=("cuda", "cpu"), default="cuda",
                        help="cuda: one GPU per rank, NCCL; cpu: gloo (a dry run)")
    parser.add_argument("--experiment", default="sasd_eps005", help="the +experiment= of every run")
    parser.add_argument("--work-dir", type=Path, default=None,
                        help="where the runs go (default runs/scaling/<date>_<time>)")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds one run may take")
    parser.add_argument("--out", type=Path, default=None, help="append one JSON line per K to this file")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for every run, e.g. sim.cuda_graph=false")
    args = parser.parse_args(argv)
    work_dir = args.work_dir or Path("runs/scaling") / datetime.datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    sys.path.insert(0, str(ROOT / "src"))  # this checkout's safe_skills (the rank-state hook's name)
    try:
        rows = measure_scaling(args.ranks, args.worlds, args.iterations, args.warmup, args.device, work_dir,
                               args.experiment, args.overrides, args.timeout)
    except ScalingError as err:
        if err.rows:  # what ended before the failure is kept
            print(markdown_table(err.rows))
            _write_rows(err.rows, args.out)
        print(f"benchmark_scaling: error: {err}", file=sys.stderr)
        return 2
    print(markdown_table(rows))
    _write_rows(rows, args.out)
    agreed = all(r["parameters"] is None or r["parameters"]["identical"] for r in rows)
    if not agreed:
        print("benchmark_scaling: the ranks ended with different parameters (see the table)", file=sys.stderr)
    return 0 if agreed else 1


if __name__ == "__main__":
    sys.exit(main())
