"""Console progress of a training run: one live line on a terminal, a summary line every N iterations.

On a terminal, a progress bar (iteration, env steps, env steps/s, ETA and the run's own numbers) is
rewritten in place with ``\\r`` after every iteration; when the output is a file or a pipe, no bar is drawn.
Both print one plain summary line at the first iteration, every ``summary_every`` iterations and at the end;
without a bar, also whenever a minute has passed since the last line, so that a log file shows a long run
is alive. The ETA is that of the budget that ends the run first: the iterations left (``train.max_iterations``,
or those that fit in ``train.max_env_steps``) at the speed so far, or the time left of ``train.max_minutes``
(rounded up to whole iterations); with both, it names the one that binds.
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


MINUTES_KEY = "train.max_minutes"


class TrainingProgress:
    """Progress output of ``total`` iterations, starting after ``start`` already completed ones (resume).

    ``summary_every`` is the interval of the plain summary lines (``None``: about ten per run). ``live``
    draws the bar (``None``: only when the stream is a terminal); without it a line is also printed after
    ``heartbeat_seconds`` without one. ``deadline`` (a ``time.perf_counter()`` value) is when a time budget
    runs out; ``total`` may then be None (no iteration limit). ``total_key`` names the budget that sets
    ``total``, shown with the ETA when it competes with a deadline.
    """

    def __init__(self, tag: str, start: int, total: int | None, summary_every: int | None = None,
                 live: bool | None = None, stream: TextIO | None = None, heartbeat_seconds: float = 60.0,
                 deadline: float | None = None, total_key: str | None = None) -> None:
        if summary_every is not None and summary_every < 1:
            raise ValueError(f"summary_every must be >= 1, got {summary_every}")
        if total is None and deadline is None:
            raise ValueError("a run needs a total or a deadline")
        self.tag = tag
        self.start, self.total = int(start), (None if total is None else int(total))
        self.deadline, self.total_key = deadline, total_key
        self._summary_every = summary_every
        self._stream = stream
        self.live = self.stream.isatty() if live is None else bool(live)
        self.t0 = time.perf_counter()
        self.heartbeat_seconds = heartbeat_seconds
        self._last_line = self.t0
        self._bar_width = 0
        self.summary_lines = 0
        self._expected_iterations: float | None = None

    def eta(self, iteration: int, now: float) -> tuple[float, str | None]:
        """Seconds until the run ends and, where a deadline competes with an iteration limit, the budget key
        that ends it first."""
        done = iteration - self.start
        per_iteration = (now - self.t0) / done if done > 0 else float("nan")
        by_iterations = per_iteration * (self.total - iteration) if self.total is not None else float("inf")
        if self.deadline is None:
            return by_iterations, None
        left = max(self.deadline - now, 0.0)
        by_time = math.ceil(left / per_iteration) * per_iteration if per_iteration > 0 else float("nan")
        if by_time < by_iterations:
            return by_time, MINUTES_KEY
        return by_iterations, self.total_key

    @property
    def summary_every(self) -> int:
        """Iterations between summary lines: as given, else about a tenth of the run (of the iterations that fit
        in the time left, once the first iteration has shown their length)."""
        if self._summary_every is not None:
            return self._summary_every
        planned = self.total - self.start if self.total is not None else None
        if self._expected_iterations is not None:
            planned = min(planned, self._expected_iterations) if planned is not None else self._expected_iterations
        return max(1, int(planned // 10)) if planned is not None else 10

    @property
    def stream(self) -> TextIO:
        """Where the output goes (``sys.stdout`` at the time of writing, unless a stream was given)."""
        return self._stream or sys.stdout

    def update(self, iteration: int, env_steps: int, steps_per_second: float, bar_fields: list[Field],
               summary_fields: list[Field], last: bool = False) -> None:
        """Report the end of (1-based) ``iteration`` after ``env_steps`` env steps in all (``last``: the run ends
        with it, though not at ``total``: a budget ran out)."""
        now = time.perf_counter()
        elapsed = now - self.t0
        eta, binding = self.eta(iteration, now)
        if self._expected_iterations is None and self.deadline is not None and iteration > self.start:
            self._expected_iterations = (self.deadline - self.t0) / (elapsed / (iteration - self.start))
        last = last or (self.total is not None and iteration >= self.total)
        quiet_too_long = not self.live and now - self._last_line >= self.heartbeat_seconds
        if iteration == self.start + 1 or iteration % self.summary_every == 0 or last or quiet_too_long:
            self._last_line = now
            self.clear()
            self.stream.write(self.summary_line(iteration, env_steps, steps_per_second, elapsed, eta,
                                                summary_fields, binding) + "\n")
            self.summary_lines += 1
        if self.live and not last:
            self._draw(self.bar_line(iteration, env_steps, steps_per_second, eta, bar_fields, elapsed))
        self.stream.flush()

    def _of_total(self, iteration: int) -> str:
        return f"{iteration}/{self.total}" if self.total is not None else str(iteration)

    def summary_line(self, iteration: int, env_steps: int, steps_per_second: float, elapsed: float, eta: float,
                     fields: list[Field], binding: str | None = None) -> str:
        """One plain line: iteration, env steps, speed, time (the ETA with the budget that sets it, where two
        compete) and every field."""
        by = f" ({binding})" if binding else ""
        head = (f"{self.tag} iteration {self._of_total(iteration)} | {env_steps:,} env steps | "
                f"{steps_per_second:,.0f} steps/s | {format_duration(elapsed)} elapsed, ETA {format_duration(eta)}{by}")
        return " | ".join([head, *(f"{name} {value}" for name, value in fields)])

    def bar_line(self, iteration: int, env_steps: int, steps_per_second: float, eta: float,
                 fields: list[Field], elapsed: float | None = None) -> str:
        """The live line, fitted to the terminal width: the bar graphic, then trailing fields, give way first."""
        width = max(40, shutil.get_terminal_size((120, 24)).columns - 1)
        if self.deadline is None or elapsed is None or not math.isfinite(eta):
            fraction = iteration / max(self.total or 1, 1)
        else:  # the share of the time the run takes, at the speed so far
            fraction = elapsed / max(elapsed + eta, 1e-9)
        fraction = min(max(fraction, 0.0), 1.0)
        stats = [f"{self._of_total(iteration)} it", f"{env_steps:,} steps", f"{steps_per_second:,.0f} steps/s",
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
