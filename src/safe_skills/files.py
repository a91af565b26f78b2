"""Result files written whole or not at all: a stop (Ctrl-C, SIGTERM) or an error half-way through writing one
leaves the previous file, or none, never half of one."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """A temporary path beside ``path``, with its suffix (writers that choose the format by it still work), to
    write within the block; it becomes ``path`` when the block ends and is removed when the block fails."""
    path = Path(path)
    partial = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
    try:
        yield partial
        os.replace(partial, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            partial.unlink()


def write_text_atomically(path: Path | str, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all; returns ``path``."""
    with atomic_path(path) as partial:
        partial.write_text(text)
    return Path(path)
