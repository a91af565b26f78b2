"""Checkpoint files: written atomically, read with ``torch.load(weights_only=True)``, checked for fit."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, or was written for another configuration."""


def save_checkpoint(payload: dict, path: Path) -> None:
    """Write ``payload`` to ``path`` atomically: a crash mid-write leaves any previous file intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path: str | Path, map_location: str | torch.device | None = None) -> dict:
    """Read a checkpoint with ``weights_only=True`` (no arbitrary unpickling); clear errors otherwise."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist (resume=/checkpoint= expects a .pt file)")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # truncated, not a torch file, or holding non-tensor objects
        raise CheckpointError(f"checkpoint {path} cannot be read as a safe-skills checkpoint: {err}") from err
    if not isinstance(payload, dict) or "fingerprint" not in payload:
        raise CheckpointError(f"checkpoint {path} is not a safe-skills checkpoint (no 'fingerprint' entry)")
    return payload


def check_fingerprint(payload: dict, expected: dict, path: str | Path) -> None:
    """Raise :class:`CheckpointError` naming every setting where the checkpoint and the config differ."""
    found = payload["fingerprint"]
    diffs = [f"{k}: checkpoint {found.get(k)!r}, config {v!r}" for k, v in expected.items() if found.get(k) != v]
    if diffs:
        raise CheckpointError(f"checkpoint {path} was written for another configuration: " + "; ".join(diffs))
