"""Action distributions of the skill policy beyond rsl-rl-lib's: a Beta with a chosen initial spread and, optionally,
a noise schedule (its concentrations scaled up over training, its mean unchanged)."""

from __future__ import annotations

import math

import torch
from torch import nn

from rsl_rl.modules.distribution import BetaDistribution
from torch.distributions import Beta


def softplus_inverse(y: float) -> float:
    """x with softplus(x) = y (y > 0)."""
    return y + math.log(-math.expm1(-y))


class BetaPolicyDistribution(BetaDistribution):
    """rsl-rl-lib's Beta on [-1, 1] (bounded by construction), starting state-independent with std ``init_std``.

    rsl-rl-lib initialises the beta head at zero and leaves the alpha head random (an initial std of about 0.48
    with a state-dependent mean). Here both heads start with zero weights and the bias that gives
    alpha = beta = c, c = (1 / init_std^2 - 1) / 2: the initial policy has mean 0 (the home pose under the
    impedance action) and std ``init_std`` in every state, like a Gaussian policy's ``init_std``.

    The noise schedule (``policy.noise_schedule``, issue 20): both concentrations of the network's Beta are
    multiplied by k(i) = 1 + (final_scale - 1) min(i / iterations, 1) at training iteration i, which keeps the mean
    alpha / (alpha + beta) and divides the std by about sqrt(k). The rollout, its stored log-probabilities and the
    update of one iteration all see the same k; :meth:`set_progress` moves it between iterations.
    """

    def __init__(self, output_dim: int, init_std: float = 0.5, action_range: tuple[float, float] = (-1.0, 1.0),
                 final_scale: float = 1.0, schedule_iterations: int = 1):
        if not 0.0 < init_std < 1.0:
            raise ValueError(f"policy.init_std={init_std!r} is not allowed for a Beta policy: expected a value in (0, 1)")
        if not (math.isfinite(final_scale) and final_scale >= 1.0):
            raise ValueError(f"policy.noise_schedule.final_scale={final_scale!r} is not allowed: expected a finite "
                             f"value >= 1 (1: no schedule; 4: about half the std at the end)")
        if not (isinstance(schedule_iterations, int) and schedule_iterations >= 1):
            raise ValueError(f"policy.noise_schedule.iterations={schedule_iterations!r} is not allowed: expected an "
                             f"integer >= 1")
        super().__init__(output_dim, action_range=tuple(action_range))
        self.init_std = float(init_std)
        self.final_scale = float(final_scale)
        self.schedule_iterations = int(schedule_iterations)
        self.concentration_scale = 1.0

    def set_progress(self, iteration: int) -> float:
        """Set k for training iteration ``iteration`` (0 = the first) and return it."""
        frac = min(max(int(iteration), 0) / self.schedule_iterations, 1.0)
        self.concentration_scale = 1.0 + (self.final_scale - 1.0) * frac
        return self.concentration_scale

    def update(self, mlp_output: torch.Tensor) -> None:
        """rsl-rl-lib's Beta of the network's output, both concentrations times the schedule's k."""
        super().update(mlp_output)
        if self.concentration_scale != 1.0:
            self._alpha = self._alpha * self.concentration_scale
            self._beta = self._beta * self.concentration_scale
            self._distribution = Beta(self._alpha, self._beta)

    def init_mlp_weights(self, mlp: nn.Module) -> None:
        """Zero the output layer's weights; its bias gives alpha = beta = c (softplus(bias) + 1 = c)."""
        concentration = 0.5 * (1.0 / self.init_std**2 - 1.0)
        last = mlp[-2]  # the Linear before rsl-rl-lib's Unflatten to (2, output_dim)
        with torch.no_grad():
            last.weight.zero_()
            last.bias.fill_(softplus_inverse(max(concentration - 1.0, 1e-4)))
