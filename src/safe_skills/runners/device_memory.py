"""Running out of the accelerator's memory: one clear message instead of torch's traceback.

A card's memory is shared by every process on it, so a run that fits alone can fail beside others (nine downstream
runs on one 80 GB H100 did, 2026-12-23). The message says what failed, what holds the memory and which settings
lower it; a run stopped inside its training loop also names its last good checkpoint, from which ``resume=`` goes on.
"""

from __future__ import annotations

ADVICE = ("the card's memory is shared by every process on it (nvidia-smi lists them): run fewer processes side by "
          "side, or lower env.num_envs, or, for the learned goal-to-skill map, algo.goal_map.learned.steps and "
          "algo.goal_map.learned.batch_size")


class DeviceOutOfMemory(Exception):
    """The accelerator ran out of memory; the message is meant for the user as it is."""


def out_of_memory_message(err: BaseException, where: str = "") -> str:
    """One line: torch's first line (the size it asked for and what was free), where it happened, and the advice."""
    first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    first = first.split(" Including non-PyTorch memory")[0].split(" Process ")[0].rstrip(". ")
    return f"out of device memory{f' {where}' if where else ''} ({first}); {ADVICE}"
