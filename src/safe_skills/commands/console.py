"""What a command shows on the console, and the copy of it kept in the run directory's ``cli.log``.

``console_log`` sends ``sys.stdout`` and ``sys.stderr`` to the console and to the log at once. The log holds
the lines the console ends up showing: a progress line rewritten in place with ``\\r`` is kept once, in its
last state, and ANSI colour codes are left out (also on the console when it is not a terminal).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import sys
import tempfile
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


def quiet_third_party_logging() -> None:
    """Keep libraries' INFO chatter (matplotlib's font cache, for one) off the console."""
    import logging

    for name in ("matplotlib", "PIL", "urllib3", "git"):
        logging.getLogger(name).setLevel(logging.WARNING)
