"""SIGINT (Ctrl-C) and SIGTERM: a command stops cleanly, and a training run at a point where its state is whole.

The CLI installs one handler for both signals in the main thread, whatever their inherited disposition (a
process started with ``&`` by a non-interactive shell inherits SIGINT as ignored, and Python then never raises
KeyboardInterrupt; SIGTERM, what schedulers, ``docker stop`` and systemd send, would end the process at once).

Outside a training loop the handler raises :class:`RunStopped` at once, as Python's own Ctrl-C handler raises
KeyboardInterrupt. Inside one (:meth:`StopSignals.deferred`) it only notes the signal: the runner calls
:meth:`StopSignals.raise_if_requested` between env steps of the rollout and after each finished iteration, so
that the state it then saves (``interrupted.pt``) is the one after the last whole update, never one half-way
through it. Until the loop's first call of it (the first env step, which may compile Warp kernels for a
minute or capture CUDA graphs) nothing has changed yet, and a signal still stops at once. A second signal
during the wait stops at once, without saving. In a torchrun job the ranks stop together at an iteration
boundary (the runner combines their flags there), never one in its rollout while another waits in an update.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import NoReturn

HANDLED = (signal.SIGINT, signal.SIGTERM)


def signal_name(signum: int) -> str:
    """``SIGINT`` or ``SIGTERM`` (the name of any other signal number)."""
    return signal.Signals(signum).name


class RunStopped(KeyboardInterrupt):
    """A command stopped by a signal. ``forced``: by a second one, without waiting for a safe point."""

    def __init__(self, signum: int = signal.SIGINT, forced: bool = False) -> None:
        super().__init__(signal_name(signum))
        self.signum = int(signum)
        self.forced = bool(forced)

    @property
    def exit_code(self) -> int:
        """The shell's code for a process ended by this signal: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


def exit_code_of(stop: KeyboardInterrupt) -> int:
    """The exit code of a command ended by ``stop`` (a plain KeyboardInterrupt counts as SIGINT)."""
    return stop.exit_code if isinstance(stop, RunStopped) else 128 + signal.SIGINT


def stopped_by(stop: KeyboardInterrupt) -> str:
    """The signal's name for messages: ``SIGINT`` (a plain KeyboardInterrupt too) or ``SIGTERM``."""
    return signal_name(stop.signum) if isinstance(stop, RunStopped) else "SIGINT"


class StopSignals:
    """The process's SIGINT/SIGTERM handler and the signal it noted while a training loop runs."""

    def __init__(self) -> None:
        self.requested: int | None = None
        self._deferring = 0
        self._armed = False  # inside a training loop that has reached its first safe point

    def handler(self, signum: int, frame) -> None:  # noqa: ARG002 - the signal module's signature
        """Note the signal inside a training loop (the first one); otherwise raise :class:`RunStopped`."""
        if self._deferring and self._armed and self.requested is None:
            self.requested = signum
            _tell(f"\nsafe-skills: {signal_name(signum)} received: stopping after the current env step or update, "
                  "with the finished iterations saved; send it again to stop at once, without saving\n")
            return
        raise RunStopped(signum, forced=self._deferring > 0 and self.requested is not None)

    @contextlib.contextmanager
    def handled(self) -> Iterator[None]:
        """Within the block, SIGINT and SIGTERM go to :meth:`handler` (the previous handlers come back after).
        Does nothing outside the main thread, where Python allows no signal handlers."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = {signum: signal.getsignal(signum) for signum in HANDLED}
        self.requested = None
        for signum in HANDLED:
            signal.signal(signum, self.handler)
        try:
            yield
        finally:
            for signum, old in previous.items():
                signal.signal(signum, old if old is not None else signal.SIG_DFL)
            self.requested = None

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Within the block, once :meth:`raise_if_requested` has been called, a (first) signal is only noted, for
        it to act on."""
        self._deferring += 1
        self._armed = False
        try:
            yield
        finally:
            self._deferring -= 1
            self._armed = False

    def safe_point(self) -> None:
        """The training loop is at a point where its state is whole: from now on a signal may wait for the next."""
        self._armed = self._deferring > 0

    def raise_if_requested(self) -> None:
        """A safe point of the training loop: raise :class:`RunStopped` when a signal was noted."""
        self.safe_point()
        if self.requested is not None:
            self.raise_requested(self.requested)

    def raise_requested(self, default: int) -> NoReturn:
        """Raise :class:`RunStopped` for the signal noted here, else for ``default`` (one noted by another rank)."""
        signum, self.requested = self.requested or default, None
        raise RunStopped(signum)


def _tell(text: str) -> None:
    """Write to the console's stderr with one system call: a signal handler must not re-enter Python's buffered
    streams (a print interrupted by the signal would raise)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        os.write((sys.__stderr__ or sys.stderr).fileno(), text.encode())


STOP = StopSignals()
"""The one handler of this process (installed by the CLI, consulted by the runners)."""
