"""The dual variable lambda >= 0 of Eq. 10, by projected gradient ascent or a PID controller."""

from __future__ import annotations

DUAL_ERRORS = ("absolute", "relative")


class LagrangeMultiplier:
    """lambda <- max(0, lambda + lr * (E[Q_safe] - epsilon)) each iteration (Algorithm 1, line 14).

    With ``pid=True`` lambda follows Stooke et al.'s PID Lagrangian instead, which damps oscillation:
    lambda = max(0, kp * e + ki * I + kd * max(0, e - e_prev)), e = E[Q_safe] - epsilon, I = max(0, I + e).
    ``enabled=False`` keeps lambda at 0 (the SD baseline).

    ``error="relative"`` replaces e by clip((E[Q_safe] - epsilon) / epsilon, -1, 1) in either law. The absolute error
    lies in [-epsilon, 1 - epsilon]: lambda can rise up to (1 - epsilon) / epsilon times faster than it can fall (19 times
    at epsilon 0.05), so a burst of early failures leaves a lambda that takes hundreds of iterations to come down.
    The relative error bounds both directions by the same rate and makes ``lr`` and the gains mean the same at every
    epsilon.
    """

    def __init__(
        self,
        epsilon: float,
        init: float = 1.0,
        lr: float = 0.5,
        enabled: bool = True,
        pid: bool = False,
        kp: float = 0.5,
        ki: float = 0.05,
        kd: float = 0.0,
        max_value: float = 100.0,
        error: str = "absolute",
    ) -> None:
        """The values are checked once, by :class:`~safe_skills.algorithms.settings.LagrangeSettings` and
        :class:`~safe_skills.algorithms.settings.SASDSettings`; ``error`` is checked here too, since an unknown one
        would otherwise act as ``absolute`` without a word."""
        self.epsilon = float(epsilon)
        self.lr = float(lr)
        self.enabled = bool(enabled)
        self.pid = bool(pid)
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.max_value = float(max_value)
        if error not in DUAL_ERRORS:
            raise ValueError(f"error must be one of {DUAL_ERRORS}, got {error!r}")
        self.relative = error == "relative"
        self.value = float(init) if enabled else 0.0
        self.integral = 0.0
        self.previous_error = 0.0

    def update(self, mean_q_safe: float) -> float:
        """One dual step with the current estimate E[Q_safe]; returns the new lambda."""
        if not self.enabled:
            return 0.0
        error = float(mean_q_safe) - self.epsilon
        if self.relative:
            error = min(max(error / self.epsilon, -1.0), 1.0)
        if self.pid:
            self.integral = max(0.0, self.integral + error)
            derivative = max(0.0, error - self.previous_error)
            self.value = self.kp * error + self.ki * self.integral + self.kd * derivative
        else:
            self.value = self.value + self.lr * error
        self.value = min(max(0.0, self.value), self.max_value)  # projection onto lambda >= 0
        self.previous_error = error
        return self.value

    def state_dict(self) -> dict:
        """Everything needed to resume."""
        return {"value": self.value, "integral": self.integral, "previous_error": self.previous_error}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`."""
        self.value = float(state["value"])
        self.integral = float(state["integral"])
        self.previous_error = float(state["previous_error"])
