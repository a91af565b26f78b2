"""When a training run ends: the first of its budgets reached (iterations, env steps, minutes).

``train.max_iterations`` and ``train.max_env_steps`` count the whole run, a resumed part included (a resume goes
on up to them); ``train.max_minutes`` counts the wall-clock time of this command, from its start (set-up
included; in a ``-m`` sweep, from the start of each job), so that a run under a scheduler's time limit knows
when to stop. Budgets are checked when an
iteration has finished: an env-step budget allows as many whole iterations as fit in it, never more; a time
budget ends the run with the first iteration that finishes after it (at least one iteration runs).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from safe_skills.config_utils import ConfigError, require

ITERATIONS, ENV_STEPS, MINUTES = "train.max_iterations", "train.max_env_steps", "train.max_minutes"

_command_start = [time.perf_counter()]


def mark_command_start() -> None:
    """Note that a command starts now (the CLI calls this first): ``train.max_minutes`` counts from here."""
    _command_start[0] = time.perf_counter()


def command_started_at() -> float:
    """``time.perf_counter()`` at the start of the current command."""
    return _command_start[0]


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_budget_settings(train) -> None:
    """Raise :class:`ConfigError` naming the key unless each budget of the ``train`` section is allowed
    (``max_minutes`` and ``max_env_steps`` may be absent: commands without them)."""
    its, steps, minutes = train.get("max_iterations"), train.get("max_env_steps"), train.get("max_minutes")
    require(its is None or (_is_int(its) and its >= 1), ITERATIONS, its, "an integer >= 1 or null")
    require(steps is None or (_is_int(steps) and steps >= 1), ENV_STEPS, steps, "an integer >= 1 or null")
    require(minutes is None or (isinstance(minutes, (int, float)) and not isinstance(minutes, bool)
                                and math.isfinite(minutes) and minutes > 0),
            MINUTES, minutes, "a number of minutes > 0 (e.g. 90 or 0.5) or null")


@dataclass(frozen=True)
class TrainingBudget:
    """The limits of a run; ``None`` is no limit of that kind (at least one of them is set)."""

    max_iterations: int | None = None
    max_env_steps: int | None = None
    max_minutes: float | None = None
    started_at: float = field(default_factory=command_started_at)

    @classmethod
    def from_config(cls, train, default_iterations: int) -> TrainingBudget:
        """The budget of a ``train`` config section: ``max_iterations`` null is ``default_iterations`` unless an
        env-step or time budget is set (then there is no iteration limit)."""
        check_budget_settings(train)
        its, steps, minutes = train.get("max_iterations"), train.get("max_env_steps"), train.get("max_minutes")
        if its is None and steps is None and minutes is None:
            its = default_iterations
        return cls(its, steps, None if minutes is None else float(minutes))

    @property
    def deadline(self) -> float | None:
        """``time.perf_counter()`` at which the time budget runs out (None without one)."""
        return None if self.max_minutes is None else self.started_at + 60.0 * self.max_minutes

    def setting(self, key: str) -> str:
        """``key=value`` as typed on the command line."""
        value = {ITERATIONS: self.max_iterations, ENV_STEPS: self.max_env_steps, MINUTES: self.max_minutes}[key]
        return f"{key}={value:g}" if key == MINUTES else f"{key}={value}"

    def iteration_limit(self, iterations_done: int, env_steps_done: int,
                        steps_per_iteration: int) -> tuple[int, str] | None:
        """The total iterations the run ends at, at most, and the key that sets it: ``train.max_iterations`` or
        the whole iterations that fit in ``train.max_env_steps`` (None with only a time budget)."""
        limits = []
        if self.max_iterations is not None:
            limits.append((self.max_iterations, ITERATIONS))
        if self.max_env_steps is not None:
            more = max(self.max_env_steps - env_steps_done, 0) // steps_per_iteration
            limits.append((iterations_done + more, ENV_STEPS))
        return min(limits) if limits else None

    def check_room(self, iterations_done: int, env_steps_done: int, steps_per_iteration: int,
                   iteration_size: str) -> None:
        """Raise :class:`ConfigError` unless one more iteration fits (``iteration_size`` says what one is made of)."""
        if self.max_iterations is not None and iterations_done >= self.max_iterations:
            raise ConfigError(f"{self.setting(ITERATIONS)} is not allowed: the checkpoint already has "
                              f"{iterations_done} iterations; raise {ITERATIONS} to continue")
        if self.max_env_steps is not None and self.max_env_steps - env_steps_done < steps_per_iteration:
            done = f"the checkpoint already has {env_steps_done:,} env steps, and " if env_steps_done else ""
            raise ConfigError(f"{self.setting(ENV_STEPS)} is not allowed: {done}expected room for at least one "
                              f"iteration's {steps_per_iteration:,} env steps ({iteration_size})")

    def reached(self, iterations_done: int, env_steps_done: int, steps_per_iteration: int,
                now: float | None = None) -> str | None:
        """After an iteration: the key of the budget that ends the run now, or None to go on."""
        limit = self.iteration_limit(iterations_done, env_steps_done, steps_per_iteration)
        if limit is not None and iterations_done >= limit[0]:
            return limit[1]
        deadline = self.deadline
        if deadline is not None and (time.perf_counter() if now is None else now) >= deadline:
            return MINUTES
        return None

    def plan(self, iterations_done: int, env_steps_done: int, steps_per_iteration: int,
             iteration_size: str = "") -> str:
        """What ends the run, for the line printed before training, e.g. ``20 iterations of 384 env steps``,
        ``... = 32 env steps of the train.max_env_steps budget of 40`` or ``... until train.max_minutes=2 runs out``
        (``iteration_size``, what an iteration is made of, in brackets after its size)."""
        limit = self.iteration_limit(iterations_done, env_steps_done, steps_per_iteration)
        size = f"{steps_per_iteration:,} env steps" + (f" ({iteration_size})" if iteration_size else "")
        text = f"iterations of {size}"
        if limit is not None:
            more = limit[0] - iterations_done
            text = f"{more} iteration{'s' if more != 1 else ''} of {size}"
            if self.max_env_steps is not None:
                text += f" = {more * steps_per_iteration:,} env steps"
            if limit[1] == ENV_STEPS:
                text += f" of the {ENV_STEPS} budget of {self.max_env_steps:,}"
        if self.deadline is not None:
            from safe_skills.runners.progress import format_duration

            left = format_duration(max(self.deadline - time.perf_counter(), 0.0))
            text += (f", or fewer if {self.setting(MINUTES)} runs out first ({left} left)" if limit is not None
                     else f" until {self.setting(MINUTES)} runs out ({left} left; at least one iteration)")
        return text
