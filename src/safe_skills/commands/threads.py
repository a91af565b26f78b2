"""CPU threads of a command's torch (``threads``): one per process on the CPU unless told otherwise.

On the CPU device the physics runs in Warp's CPU kernels, one core per process whatever torch does, and the
networks are small (a few 256-512 wide layers on a batch of worlds x steps): torch's default of one thread
per core buys little there, and when two runs share the cores its spinning OpenMP threads take them from the
other run's physics (issue 21: two AMBIDEX runs of 32 worlds side by side on 2 cores ran at 19-40 env steps/s
each with torch's default; ``tools/cpu_compare.sh``, with ``OMP_NUM_THREADS=1``, gets 410-515 per run at 128
worlds; ``tools/threads_compare.sh`` measures it). So ``auto`` is 1 thread on the CPU device. On CUDA the
networks run on the GPU and torch's CPU threads sit idle: ``auto`` leaves torch's default there. An
``OMP_NUM_THREADS`` (or ``MKL_NUM_THREADS``) in the environment is the user's choice and ``auto`` keeps it;
``threads=N`` sets N in any case.
"""

from __future__ import annotations

import os

from safe_skills.config_utils import require

THREAD_ENV_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


def check_threads(value) -> None:
    """Raise :class:`~safe_skills.config_utils.ConfigError` unless ``threads`` is ``auto`` or an integer >= 1."""
    require(value == "auto" or (isinstance(value, int) and not isinstance(value, bool) and value >= 1), "threads",
            value, "auto (1 torch thread on the CPU device, torch's default on CUDA) or an integer >= 1")


def apply_threads(value, device: str) -> int:
    """Set torch's CPU threads for ``threads=value`` on ``device`` (call it before the env and the networks are
    built); returns the number in effect."""
    import torch

    check_threads(value)
    if value == "auto":
        user_set = any(os.environ.get(name, "").strip() for name in THREAD_ENV_VARS)
        if user_set or not str(device).startswith("cpu"):
            return torch.get_num_threads()
        value = 1
    if torch.get_num_threads() != value:
        torch.set_num_threads(int(value))
    return torch.get_num_threads()


def threads_note(count: int) -> str:
    """``1 torch thread`` / ``4 torch threads``, for the line a command prints before it starts."""
    return f"{count} torch thread{'s' if count != 1 else ''}"
