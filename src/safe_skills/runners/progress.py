"""Console progress of a training run: one live line on a terminal, a summary line every N iterations.

On a terminal, a progress bar (iteration, env steps, env steps/s, ETA and the run's own numbers) is
rewritten in place with ``\\r`` after every iteration; when the output is a file or a pipe, no bar is drawn.
Both print one plain summary line at the first iteration, every ``summary_every`` iterations and at the end;
without a bar, also whenever a minute has passed since the last line, so that a log file shows a long run
is alive.
"""

from __future__ import annotations

import contextlib
import io
import math
import shutil
import sys
import time
from collections.abc import Iterator
from typing import TextIO

Field = tuple[str, str]


@contextlib.contextmanager
def hidden_output(hide: bool = True) -> Iterator[io.StringIO]:
    """Hold back what is printed to ``sys.stdout`` within the block (when ``hide``); yields the held text."""
    held = io.StringIO()
    if not hide:
        yield held
        return
    with contextlib.redirect_stdout(held):
        yield held


def format_duration(seconds: float) -> str:
    """``seconds`` as H:MM:SS (or M:SS under an hour); ``?`` when unknown."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def format_number(value: float | None, digits: int = 4) -> str:
    """A short, fixed-precision rendering of a statistic (``-`` when missing or NaN)."""
    if value is None:
        return "-"
    value = float(value)
    if math.isnan(value):
        return "-"
    if not math.isfinite(value):
        return str(value)
    if value != 0.0 and (abs(value) >= 1e5 or abs(value) < 10 ** (-digits)):
        return f"{value:.{max(digits - 1, 1)}e}"
    return f"{value:.{digits}f}"


class TrainingProgress:
    """Progress output of ``total`` iterations, starting after ``start`` already completed ones (resume).

    ``summary_every`` is the interval of the plain summary lines (``None``: about ten per run). ``live``
    draws the bar (``None``: only when the stream is a terminal); without it a line is also printed after
    ``heartbeat_seconds`` without one.
    """

    def __init__(self, tag: str, start: int, total: int, summary_every: int | None = None,
                 live: bool | None = None, stream: TextIO | None = None, heartbeat_seconds: float = 60.0) -> None:
        if summary_every is not None and summary_every < 1:
            raise ValueError(f"summary_every must be >= 1, got {summary_every}")
        self.tag = tag
        self.start, self.total = int(start), int(total)
        self.summary_every = summary_every or max(1, (self.total - self.start) // 10)
        self._stream = stream
        self.live = self.stream.isatty() if live is None else bool(live)
        self.t0 = time.perf_counter()
        self.heartbeat_seconds = heartbeat_seconds
        self._last_line = self.t0
        self._bar_width = 0
        self.summary_lines = 0

    @property
    def stream(self) -> TextIO:
        """Where the output goes (``sys.stdout`` at the time of writing, unless a stream was given)."""
        return self._stream or sys.stdout

    def update(self, iteration: int, env_steps: int, steps_per_second: float, bar_fields: list[Field],
               summary_fields: list[Field]) -> None:
        """Report the end of (1-based) ``iteration`` after ``env_steps`` env steps in all."""
        done = iteration - self.start
        now = time.perf_counter()
        elapsed = now - self.t0
        eta = elapsed / done * (self.total - iteration) if done > 0 else float("nan")
        quiet_too_long = not self.live and now - self._last_line >= self.heartbeat_seconds
        if (iteration == self.start + 1 or iteration % self.summary_every == 0 or iteration >= self.total
                or quiet_too_long):
            self._last_line = now
            self.clear()
            self.stream.write(self.summary_line(iteration, env_steps, steps_per_second, elapsed, eta,
                                                summary_fields) + "\n")
            self.summary_lines += 1
        if self.live and iteration < self.total:
            self._draw(self.bar_line(iteration, env_steps, steps_per_second, eta, bar_fields))
        self.stream.flush()

    def summary_line(self, iteration: int, env_steps: int, steps_per_second: float, elapsed: float, eta: float,
                     fields: list[Field]) -> str:
        """One plain line: iteration, env steps, speed, time and every field."""
        head = (f"{self.tag} iteration {iteration}/{self.total} | {env_steps:,} env steps | "
                f"{steps_per_second:,.0f} steps/s | {format_duration(elapsed)} elapsed, ETA {format_duration(eta)}")
        return " | ".join([head, *(f"{name} {value}" for name, value in fields)])

    def bar_line(self, iteration: int, env_steps: int, steps_per_second: float, eta: float,
                 fields: list[Field]) -> str:
        """The live line, fitted to the terminal width: the bar graphic, then trailing fields, give way first."""
        width = max(40, shutil.get_terminal_size((120, 24)).columns - 1)
        fraction = min(max(iteration / max(self.total, 1), 0.0), 1.0)
        stats = [f"{iteration}/{self.total} it", f"{env_steps:,} steps", f"{steps_per_second:,.0f} steps/s",
                 f"ETA {format_duration(eta)}", *(f"{name} {value}" for name, value in fields)]
        fill = "#" if self._ascii_only() else "\u2588"
        for bar_cells in (20, 10, 0):
            for keep in range(len(stats), 3, -1):
                bar = f"|{fill * round(fraction * bar_cells)}{' ' * (bar_cells - round(fraction * bar_cells))}| " \
                    if bar_cells else ""
                line = f"{self.tag} {fraction:4.0%} {bar}" + " | ".join(stats[:keep])
                if len(line) <= width:
                    return line
        return line[:width]

    def clear(self) -> None:
        """Remove the live line (before other output, and at the end)."""
        if self._bar_width:
            self.stream.write("\r" + " " * self._bar_width + "\r")
            self._bar_width = 0

    def close(self) -> None:
        """End the progress output: the live line goes away, summary lines stay."""
        self.clear()
        self.stream.flush()

    def _draw(self, line: str) -> None:
        pad = max(self._bar_width - len(line), 0)
        self.stream.write("\r" + line + " " * pad)
        self._bar_width = len(line)

    def _ascii_only(self) -> bool:
        encoding = (getattr(self.stream, "encoding", None) or "ascii").lower()
        return "utf" not in encoding
