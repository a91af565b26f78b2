"""Where a command writes: run directory names, a check that they can be made, and clean-up after a failure.

- ``${sweep_subdir:...}`` names the job directories of a multirun from the swept values only, path-safe:
  ``0_epsilon-0.01`` (no ``=`` or ``,``, so the paths can be passed back as overrides).
- ``${eval_dir:...}`` puts ``safe-skills eval checkpoint=RUN/checkpoints/latest.pt`` into ``RUN/eval/<time>``
  and ``safe-skills eval sweep=DIR`` into ``DIR/eval/<time>``; ``${export_dir:...}`` puts ``safe-skills export``
  into ``RUN/export`` (or the directory of its ``output``).
- A command that fails leaves no directory behind unless it wrote results (a checkpoint, eval.json, ...);
  then the directory stays, with a ``FAILED`` file saying why.
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterable
from pathlib import Path

from safe_skills.config_utils import ConfigError

SWEPT_KEYS: set[str] = set()
"""Keys swept by the current ``-m`` command line (set by the CLI); they alone name the job directories."""

HYDRA_ONLY = {".hydra", "cli.log"}
"""What a run directory holds before the command itself has written anything."""

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def path_safe(text: str, max_length: int = 80) -> str:
    """``text`` reduced to letters, digits and ``. _ -`` (other runs become ``_``), at most ``max_length`` long."""
    return _UNSAFE.sub("_", str(text)).strip("_")[:max_length] or "run"


def sweep_subdir(job_num: int, overrides: Iterable[str]) -> str:
    """A job directory name ``<num>_<key>-<value>_...`` from the swept overrides of the job (the last part
    of each key: ``algo.epsilon=0.01`` gives ``epsilon-0.01``); just ``<num>`` when nothing is swept."""
    parts = []
    for override in overrides:
        key, sep, value = str(override).partition("=")
        key = key.lstrip("+~")
        if not sep or key.startswith("hydra.") or (SWEPT_KEYS and key not in SWEPT_KEYS):
            continue
        parts.append(f"{key.rsplit('.', 1)[-1].rsplit('/', 1)[-1]}-{value}")
    return path_safe("_".join([str(job_num), *parts]))


def run_of_checkpoint(checkpoint: str) -> Path:
    """The run directory a checkpoint belongs to: ``RUN`` for ``RUN/checkpoints/x.pt`` or the run directory
    itself, else the checkpoint's own directory."""
    path = Path(checkpoint)
    return path if path.is_dir() else path.parent.parent if path.parent.name == "checkpoints" else path.parent


def eval_dir(checkpoint: str | None, sweep: str | None, stamp: str) -> str:
    """The default output directory of ``safe-skills eval``: beside the run (or sweep) it judges."""
    if sweep:
        return str(Path(sweep) / "eval" / stamp)
    if checkpoint and not any(c in str(checkpoint) for c in "*?["):
        return str(run_of_checkpoint(checkpoint) / "eval" / stamp)
    return str(Path("runs") / "eval" / stamp)


def export_dir(checkpoint: str | None, output: str | None) -> str:
    """The directory of ``safe-skills export``: the one ``output`` goes to, else ``RUN/export`` beside the run."""
    if output:
        return str(Path(output).expanduser().parent)
    if checkpoint:
        return str(run_of_checkpoint(checkpoint) / "export")
    return str(Path("runs") / "export")


def register_resolvers() -> None:
    """Make ``${sweep_subdir:...}``, ``${eval_dir:...}`` and ``${export_dir:...}`` known to OmegaConf (once)."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("sweep_subdir"):
        OmegaConf.register_new_resolver("sweep_subdir", lambda num, overrides: sweep_subdir(num, overrides))
    if not OmegaConf.has_resolver("eval_dir"):
        OmegaConf.register_new_resolver("eval_dir", eval_dir)
    if not OmegaConf.has_resolver("export_dir"):
        OmegaConf.register_new_resolver("export_dir", export_dir)


def check_can_create(path: Path, key: str) -> Path | None:
    """Raise :class:`ConfigError` naming ``key`` unless directory ``path`` exists writable or can be made.

    Probes by making it (and removing what was made). Returns the topmost directory that did not exist
    yet (``None`` when ``path`` exists), for :func:`discard_run_dir`.
    """
    path = Path(path)
    hint = f"pass {key}=DIR with a directory you can write"
    if path.exists():
        if not path.is_dir():
            raise ConfigError(f"{key}={path} is not allowed: it is a file, not a directory; {hint}")
        probe = path / ".safe-skills-write-test"
        try:
            probe.touch()
            probe.unlink()
        except OSError as err:
            raise ConfigError(f"{key}={path} is not allowed: the directory is not writable ({err.strerror}); "
                              f"{hint}") from err
        return None
    missing = []
    parent = path
    while not parent.exists():
        missing.append(parent)
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise ConfigError(f"{key}={path} is not allowed: {parent} is a file, so no directory can be made in it; "
                          f"{hint}")
    try:
        path.mkdir(parents=True)
    except FileExistsError:  # made meanwhile by someone else: it exists, and it is not ours to remove
        return None
    except OSError as err:
        raise ConfigError(f"{key}={path} is not allowed: the directory cannot be made ({err.strerror}); "
                          f"{hint}") from err
    for made in missing:
        made.rmdir()
    return missing[-1]


def holds_results(run_dir: Path) -> bool:
    """Whether a run directory holds anything besides Hydra's config and the console log."""
    return Path(run_dir).is_dir() and any(p.name not in HYDRA_ONLY for p in Path(run_dir).iterdir())


def discard_run_dir(run_dir: Path, fresh: bool, reason: str, created_root: Path | None = None,
                    mark: bool = True) -> str:
    """After a failure: remove ``run_dir`` when it was ``fresh`` (made by this command) and holds no results,
    with the parents made for it up to ``created_root``; else keep it, with a ``FAILED`` file saying why when
    ``mark``. Returns what was done."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return "removed"
    if fresh and not _has_outputs(run_dir):
        shutil.rmtree(run_dir, ignore_errors=True)
        if created_root is not None:
            root = Path(created_root).resolve()
            parent = run_dir.resolve().parent
            while (parent == root or root in parent.parents) and parent.is_dir() and not any(parent.iterdir()):
                parent.rmdir()
                if parent == root:
                    break
                parent = parent.parent
        return "removed"
    if not mark:
        return "kept"
    (run_dir / "FAILED").write_text(reason.rstrip() + "\n")
    return f"kept, marked failed ({run_dir / 'FAILED'})"


def _has_outputs(run_dir: Path) -> bool:
    """Checkpoints or result files: what a failed run must not lose."""
    for p in run_dir.rglob("*"):
        if p.is_file() and (p.suffix in (".pt", ".json", ".png", ".gif", ".md")):
            return True
    return False
