"""Checkpoint files: written atomically, read with ``torch.load(weights_only=True)``, checked for fit.

A checkpoint of ``safe-skills train`` holds the networks (policy, value function, discriminator, safety
critic and its target, observation normalisers), their optimiser states (so that a resumed run goes on
exactly), lambda, the skill sampler, the number of finished iterations, a fingerprint of the network
shapes, the resolved run config and the model settings. ``model_<k>.pt`` holds ``k`` finished iterations;
``latest.pt`` is the newest of them (a hard link where the file system has them, so it takes no space).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import re
import tempfile
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import torch

CHECKPOINT_NAME = re.compile(r"^model_(\d+)\.pt$")


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, or was written for another configuration."""


def save_checkpoint(payload: dict, path: Path) -> None:
    """Write ``payload`` to ``path`` atomically: a crash mid-write leaves any previous file intact."""
    import torch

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


def point_latest(path: Path, latest_name: str = "latest.pt") -> Path:
    """Make ``latest.pt`` beside ``path`` the same file as ``path`` (hard link; a copy where links fail)."""
    path = Path(path)
    latest = path.with_name(latest_name)
    tmp = path.with_name(f".{latest_name}.{os.getpid()}.tmp")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    try:
        os.link(path, tmp)
    except OSError:  # no hard links here (some network or FAT file systems): copy
        import shutil

        shutil.copyfile(path, tmp)
    os.replace(tmp, latest)
    return latest


def prune_checkpoints(directory: Path, keep: int | None) -> list[Path]:
    """Delete all but the ``keep`` newest ``model_<k>.pt`` in ``directory`` (all kept when ``keep`` is None)."""
    if keep is None:
        return []
    numbered = sorted((int(m.group(1)), p) for p in Path(directory).glob("model_*.pt")
                      if (m := CHECKPOINT_NAME.match(p.name)))
    removed = [p for _, p in numbered[: max(len(numbered) - keep, 0)]]
    for p in removed:
        p.unlink()
    return removed


def checkpoint_in(path: str | Path) -> Path:
    """``path`` itself, or, for a run directory, its ``checkpoints/latest.pt`` (or ``latest.pt``) where it has one."""
    path = Path(path)
    if path.is_dir():
        for candidate in (path / "checkpoints" / "latest.pt", path / "latest.pt"):
            if candidate.is_file():
                return candidate
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device | None = None) -> dict:
    """Read a checkpoint with ``weights_only=True`` (no arbitrary unpickling); our own message otherwise."""
    import torch

    path = Path(path).expanduser()
    if path.is_dir():
        raise CheckpointError(f"checkpoint {path} is a directory; name a .pt file in it, e.g. "
                              f"{path / 'checkpoints' / 'latest.pt'}")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist (resume=/checkpoint=/skills= expect a .pt file)")
    try:
        with warnings.catch_warnings():  # garbage bytes read as a pickle header warn of an odd protocol first
            warnings.simplefilter("ignore", UserWarning)
            payload = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        if "Unsupported global" in str(err):
            raise CheckpointError(
                f"checkpoint {path} holds objects other than tensors and plain values; safe-skills reads "
                "checkpoints with torch.load(weights_only=True) and will not run the code a file like this can "
                "carry. Use a checkpoint written by safe-skills.") from err
        raise CheckpointError(_unreadable(path)) from err
    except Exception as err:  # noqa: BLE001 - any parser failure (IndexError, KeyError, ... on garbage) is ours
        raise CheckpointError(_unreadable(path)) from err
    if not isinstance(payload, dict) or "fingerprint" not in payload:
        raise CheckpointError(f"checkpoint {path} is not a safe-skills checkpoint (a PyTorch file, but with no "
                              "'fingerprint' entry)")
    return payload


def _unreadable(path: Path) -> str:
    size = path.stat().st_size
    return (f"checkpoint {path} cannot be read as a safe-skills checkpoint: it is not a complete PyTorch file "
            f"({size:,} bytes; truncated, corrupt, or another kind of file)")


def check_fingerprint(payload: dict, expected: dict, path: str | Path) -> None:
    """Raise :class:`CheckpointError` naming every setting where the checkpoint and the config differ."""
    found = payload["fingerprint"]
    diffs = [f"{k}: checkpoint {found.get(k)!r}, config {v!r}" for k, v in expected.items() if found.get(k) != v]
    if diffs:
        raise CheckpointError(f"checkpoint {path} was written for another configuration: " + "; ".join(diffs))


def flatten_config(tree: Any, prefix: str = "") -> dict[str, Any]:
    """A nested run config as ``{dotted.key: leaf}`` (lists are leaves; an empty section is one ``{}`` leaf)."""
    if isinstance(tree, Mapping):
        flat: dict[str, Any] = {}
        for key, value in tree.items():
            flat.update(flatten_config(value, f"{prefix}.{key}" if prefix else str(key)))
        if not tree and prefix:
            flat[prefix] = {}
        return flat
    return {prefix: tree}


KEYS_ADDED_LATER: dict[str, Any] = {"env.action.target_reference": "home", "env.action.smoothing": 1.0,
                                    "policy.noise_schedule.final_scale": 1.0, "policy.noise_schedule.iterations": 300,
                                    "task.hold_within": 0.0, "task.hold_check": "boundary",
                                    "task.max_switch_angle": 180.0, "task.switch_blend_steps": 0,
                                    "skill.continue_probability": 0.0, "skill.max_continued": 4,
                                    "skill.min_steps_per_skill": None}
"""Run-config keys added after some checkpoints were written, with the value those checkpoints ran under: where a
saved config lacks one that the present config has, it is read as this value."""


def with_keys_added_later(saved_flat: dict[str, Any], present: Iterable[str]) -> dict[str, Any]:
    """``saved_flat`` (a flattened run config) with :data:`KEYS_ADDED_LATER` filled in where ``present`` has them."""
    present = set(present)
    filled = dict(saved_flat)
    for key, value in KEYS_ADDED_LATER.items():
        if key in present and key not in filled:
            filled[key] = value
    return filled


def config_differences(saved: Mapping, current: Mapping, sections: Iterable[str],
                       ignored: Iterable[str] = ()) -> list[str]:
    """``key: checkpoint A, now B`` for every leaf of ``sections`` that differs between two run configs.

    A key missing on one side counts as a difference (but for :data:`KEYS_ADDED_LATER`); ``ignored`` keys (dotted)
    are left out.
    """
    ignored = set(ignored)
    diffs = []
    for section in sections:
        new = flatten_config(current.get(section, {}), section)
        old = with_keys_added_later(flatten_config(saved.get(section, {}), section), new)
        for key in sorted(set(old) | set(new)):
            if key in ignored or old.get(key, "<absent>") == new.get(key, "<absent>"):
                continue
            diffs.append(f"{key}: checkpoint {old.get(key, '<absent>')!r}, now {new.get(key, '<absent>')!r}")
    return diffs
