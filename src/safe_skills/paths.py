"""Where the packaged Hydra configs live (inside the wheel, or at the root of a source checkout)."""

from __future__ import annotations

import shlex
from pathlib import Path


def config_dir() -> Path:
    """The directory holding the Hydra config tree (``conf/`` of the repository)."""
    packaged = Path(__file__).resolve().parent / "conf"
    if packaged.is_dir():
        return packaged
    checkout = Path(__file__).resolve().parents[2] / "conf"
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(f"no Hydra config directory found at {packaged} or {checkout}")


def shown_path(path: Path | str) -> str:
    """``path`` as a user would type it: relative to the current directory when inside it, quoted if needed."""
    path = Path(path)
    try:
        text = str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        text = str(path)
    return shlex.quote(text)
