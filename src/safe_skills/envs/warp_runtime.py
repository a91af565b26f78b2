"""Warp's start in this library: a quiet ``wp.init()`` and whether the simulator's kernels are compiled yet.

Used by the env factory (:mod:`safe_skills.envs.factory`) and by the commands; it imports Warp only when called.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from pathlib import Path


def _notice_marker() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "safe-skills" / "warp-no-cuda-driver-notice-shown"


def init_warp(verbose: bool = False) -> None:
    """Initialise Warp quietly: its greeting only when ``verbose``, its "no CUDA driver" warning once per user.

    Warp's native library prints that warning on every start of a CPU-only machine; it is shown the first
    time (and whenever ``verbose``), with a word that it will not be repeated.
    """
    import warp as wp

    if getattr(wp._src.context, "runtime", None) is not None:
        return
    wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING
    if verbose:  # the env module quiets Warp on import unless this is set
        os.environ.setdefault("SAFE_SKILLS_WARP_VERBOSE", "1")
    sys.stdout.flush()
    sys.stderr.flush()
    saved_fd = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved_fd, 2)
            os.close(saved_fd)
        captured.seek(0)
        text = captured.read().decode(errors="replace")
    lines = text.splitlines()
    driver = [line for line in lines if "CUDA driver" in line]
    for line in lines:
        if line not in driver:
            print(line, file=sys.stderr)
    if not driver:
        return
    marker = _notice_marker()
    if verbose or not marker.exists():
        print(f"{driver[0]}\n(Warp runs on the CPU; this warning is shown once per user, log.verbose=true shows it "
              "every time)", file=sys.stderr)
        with contextlib.suppress(OSError):
            marker.parent.mkdir(parents=True, exist_ok=True)
            marker.touch()


def warp_kernels_cached(device: str) -> bool:
    """Whether Warp's kernel cache already holds the simulator's compiled kernels for ``device`` (cpu or cuda)."""
    import warp as wp

    init_warp()
    cache = wp.config.kernel_cache_dir
    if not cache or not os.path.isdir(cache):
        return False
    suffixes = (".o",) if device == "cpu" else (".cubin", ".ptx")
    for entry in os.scandir(cache):
        if entry.is_dir() and entry.name.startswith("wp_mujoco_warp._src.solver"):
            if any(name.endswith(suffixes) for name in os.listdir(entry.path)):
                return True
    return False
