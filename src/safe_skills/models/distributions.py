"""Action distributions of the skill policy beyond rsl-rl-lib's: a Beta with a chosen initial spread."""

from __future__ import annotations

import math

import torch
from torch import nn

from rsl_rl.modules.distribution import BetaDistribution


def softplus_inverse(y: float) -> float:
    """x with softplus(x) = y (y > 0)."""
    return y + math.log(-math.expm1(-y))


class BetaPolicyDistribution(BetaDistribution):
    """rsl-rl-lib's Beta on [-1, 1] (bounded by construction), starting state-independent with std ``init_std``.

    rsl-rl-lib initialises the beta head at zero and leaves the alpha head random (an initial std of about 0.48
    with a state-dependent mean). Here both heads start with zero weights and the bias that gives
    alpha = beta = c, c = (1 / init_std^2 - 1) / 2: the initial policy has mean 0 (the home pose under the
    impedance action) and std ``init_std`` in every state, like a Gaussian policy's ``init_std``.
    """

    def __init__(self, output_dim: int, init_std: float = 0.5, action_range: tuple[float, float] = (-1.0, 1.0)):
        if not 0.0 < init_std < 1.0:
            raise ValueError(f"policy.init_std={init_std!r} is not allowed for a Beta policy: expected a value in (0, 1)")
        super().__init__(output_dim, action_range=tuple(action_range))
        self.init_std = float(init_std)

    def init_mlp_weights(self, mlp: nn.Module) -> None:
        """Zero the output layer's weights; its bias gives alpha = beta = c (softplus(bias) + 1 = c)."""
        concentration = 0.5 * (1.0 / self.init_std**2 - 1.0)
        last = mlp[-2]  # the Linear before rsl-rl-lib's Unflatten to (2, output_dim)
        with torch.no_grad():
            last.weight.zero_()
            last.bias.fill_(softplus_inverse(max(concentration - 1.0, 1e-4)))
