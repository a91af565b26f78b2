"""Where the packaged Hydra configs live (inside the wheel, or at the root of a source checkout)."""

from __future__ import annotations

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
