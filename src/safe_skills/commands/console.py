"""What a command shows on the console, and the copy of it kept in the run directory's ``cli.log``.

``console_log`` sends ``sys.stdout`` and ``sys.stderr`` to the console and to the log at once. The log holds
the lines the console ends up showing: a progress line rewritten in place with ``\\r`` is kept once, in its
last state, and ANSI colour codes are left out (also on the console when it is not a terminal). Warp's quiet
start lives below the commands, in :mod:`safe_skills.envs.warp_runtime`.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def strip_ansi(text: str) -> str:
    """``text`` without ANSI escape sequences (colours, bold, cursor moves)."""
    return ANSI_ESCAPE.sub("", text)


class _LineLog:
    """A log file fed with console text: keeps each line as a terminal would finally show it."""

    def __init__(self, path: Path) -> None:
        self.file = open(path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close()
        self.line = ""
        self.column = 0

    def feed(self, text: str) -> None:
        """Add console text: ``\\r`` moves back to the start of the line, later text overwrites, ``\\n`` ends it."""
        for i, piece in enumerate(strip_ansi(text).split("\n")):
            if i > 0:
                self.file.write(self.line.rstrip() + "\n")
                self.line, self.column = "", 0
            for j, part in enumerate(piece.split("\r")):
                if j > 0:
                    self.column = 0
                self.line = self.line[: self.column] + part + self.line[self.column + len(part):]
                self.column += len(part)
        self.file.flush()

    def close(self) -> None:
        """Write an unfinished last line, then close the file."""
        if self.line.strip():
            self.file.write(self.line.rstrip() + "\n")
        self.file.close()


class ConsoleTee(io.TextIOBase):
    """A text stream writing to a console stream and to a shared :class:`_LineLog`."""

    def __init__(self, console: TextIO, log: _LineLog) -> None:
        super().__init__()
        self.console = console
        self.log = log
        self.plain = not _isatty(console)

    def write(self, text: str) -> int:
        """Show ``text`` (without ANSI codes unless the console is a terminal) and log it."""
        self.console.write(strip_ansi(text) if self.plain else text)
        self.log.feed(text)
        return len(text)

    def flush(self) -> None:
        """Flush the console stream."""
        self.console.flush()

    def isatty(self) -> bool:
        """Whether the console is a terminal (progress output asks this)."""
        return not self.plain

    def fileno(self) -> int:
        """The console's file descriptor (for libraries that write to it directly)."""
        return self.console.fileno()

    @property
    def encoding(self) -> str:  # type: ignore[override]
        """The console's encoding."""
        return getattr(self.console, "encoding", None) or "utf-8"


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


@contextlib.contextmanager
def console_log(path: Path) -> Iterator[None]:
    """Within the block, everything printed also goes to ``path`` (appended), as the console shows it."""
    log = _LineLog(Path(path))
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = ConsoleTee(saved[0], log), ConsoleTee(saved[1], log)
    try:
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        sys.stdout, sys.stderr = saved
        log.close()


def quiet_third_party_logging() -> None:
    """Keep libraries' INFO chatter (matplotlib's font cache, for one) off the console."""
    import logging

    for name in ("matplotlib", "PIL", "urllib3", "git"):
        logging.getLogger(name).setLevel(logging.WARNING)
