"""Running ``safe-skills`` from the tests: in this process (the default) or in a fresh one.

In-process calls share the imports (torch, Warp, Newton and mujoco-warp take about 7 s to import on two
cores) and the loaded Warp kernels, so a short training costs seconds. They run ``safe_skills.cli.main``
exactly as the console script does: same argument parsing, preflight, Hydra, exit codes and messages; what it
prints is captured as a subprocess's would be. What a call adds to the process is taken back afterwards: the
working directory, ``sys.argv`` and ``sys.path``, the SIGINT and SIGTERM handlers, Hydra's global state, the
constraints that a user module registered, the modules imported from ``python_path`` and torch's thread count
(``threads`` sets it). A test starts a fresh process (with :func:`process_env`) only where the process itself
is what it checks: a signal, a terminal, or which modules get imported.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path, python_path: tuple[Path, ...] = ()) -> subprocess.CompletedProcess:
    """``safe-skills ARGS`` run in this process with ``cwd`` as working directory and ``python_path`` in front
    of ``sys.path``; stdout, stderr and the exit code come back as from :func:`subprocess.run`."""
    import torch
    from hydra.core.global_hydra import GlobalHydra

    from safe_skills import cli
    from safe_skills.envs.safety.registry import CONSTRAINTS

    out, err = io.StringIO(), io.StringIO()
    saved_cwd, saved_argv, saved_path = os.getcwd(), list(sys.argv), list(sys.path)
    saved_sigint, registered, modules = signal.getsignal(signal.SIGINT), dict(CONSTRAINTS), set(sys.modules)
    saved_sigterm, saved_threads = signal.getsignal(signal.SIGTERM), torch.get_num_threads()
    GlobalHydra.instance().clear()
    code = 0
    os.chdir(cwd)
    sys.path[:0] = [str(p) for p in python_path]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                cli.main(list(args))
            except SystemExit as stop:
                code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
                if isinstance(stop.code, str):
                    print(stop.code, file=sys.stderr)
            except BaseException:  # what the interpreter would print for an uncaught exception
                traceback.print_exc()
                code = 1
    finally:
        os.chdir(saved_cwd)
        sys.argv, sys.path[:] = saved_argv, saved_path
        signal.signal(signal.SIGINT, saved_sigint)
        signal.signal(signal.SIGTERM, saved_sigterm)
        torch.set_num_threads(saved_threads)
        GlobalHydra.instance().clear()
        CONSTRAINTS.clear()
        CONSTRAINTS.update(registered)
        roots = [str(Path(p).resolve()) for p in python_path]
        for name in set(sys.modules) - modules:
            if any(str(getattr(sys.modules[name], "__file__", None) or "").startswith(r) for r in roots):
                del sys.modules[name]
    return subprocess.CompletedProcess(["safe-skills", *args], code, out.getvalue(), err.getvalue())


def process_env(python_path: tuple[Path, ...] = (), **extra: str) -> dict[str, str]:
    """The environment of a fresh ``python -m safe_skills``: this checkout's ``src`` first on PYTHONPATH."""
    env = dict(os.environ, **extra)
    entries = [str(ROOT / "src"), *map(str, python_path), *env.get("PYTHONPATH", "").split(os.pathsep)]
    env["PYTHONPATH"] = os.pathsep.join(e for e in entries if e)
    return env


def start_cli(*args: str, cwd: Path, sigint_ignored: bool = False, **env: str) -> subprocess.Popen:
    """``python -m safe_skills ARGS`` in a fresh process; ``sigint_ignored``: with SIGINT ignored from the start,
    as a non-interactive shell starts a job with ``&``."""
    environment = process_env(PYTHONUNBUFFERED="1", **env)
    ignore = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if sigint_ignored else None
    return subprocess.Popen([sys.executable, "-m", "safe_skills", *args], cwd=cwd, env=environment, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=ignore)


def read_until(proc: subprocess.Popen, marker: str, timeout: float = 300.0) -> str:
    """Read the child's stdout line by line until ``marker`` shows (or fail after ``timeout`` s)."""
    seen, deadline = "", time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen += line
        if marker in line:
            return seen
    proc.kill()
    import pytest

    pytest.fail(f"{marker!r} never appeared:\n{seen}\n{proc.stderr.read()}")
