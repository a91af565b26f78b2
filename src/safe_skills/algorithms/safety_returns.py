"""The discounted probability of failure along a rollout: lambda-returns of Eq. 3 and cost advantages.

Eq. 3/4 define Q_safe(s, a) = I(s) + (1 - I(s)) gamma E[Q_safe(s', a')]: a return whose "reward" is I(s)
and which ends (absorbs, value 1) at the first unsafe state. Along a stored rollout this module computes
its TD(lambda) return (lambda = 0 is Eq. 4's one-step target, lambda = 1 the Monte-Carlo outcome) from
the critic's values of the next states, and the cost advantage A_c(s_t, a_t) = G_t - V_c(s_t) that a
PPO-Lagrangian actor term uses.
"""

from __future__ import annotations

import torch


def safety_lambda_returns(
    unsafe: torch.Tensor,
    next_unsafe: torch.Tensor,
    dones: torch.Tensor,
    next_values: torch.Tensor,
    gamma: float,
    lam: float,
) -> torch.Tensor:
    """TD(lambda) returns of Eq. 3 for every stored step, shape (T, N) like the inputs.

    Args:
        unsafe: I(s_t) of the stored state (a reset state counts as safe).
        next_unsafe: I(s_{t+1}) of the state the action led to, before any reset (1 also for a fault).
        dones: the episode ended at t (time-out or fault); the return then bootstraps from ``next_values``.
        next_values: the critic's estimate of Q_safe at s_{t+1} (with the next action), used where the
            return does not continue along the rollout: at episode ends, at the last stored step, and with
            weight 1 - lam at every step.
    """
    steps = unsafe.shape[0]
    returns = torch.empty_like(next_values)
    following = next_values[-1]  # G_{t+1}; only read where the return continues
    for t in reversed(range(steps)):
        continues = (1.0 - dones[t]) if t < steps - 1 else torch.zeros_like(dones[t])
        tail = next_values[t] * (1.0 - lam * continues) + lam * continues * following
        next_return = next_unsafe[t] + (1.0 - next_unsafe[t]) * tail  # an unsafe s_{t+1} is worth 1
        returns[t] = unsafe[t] + (1.0 - unsafe[t]) * gamma * next_return
        following = returns[t]
    return returns


def cost_advantages(returns: torch.Tensor, values: torch.Tensor, unsafe: torch.Tensor) -> torch.Tensor:
    """A_c(s_t, a_t) = G_t - V_c(s_t); zero at unsafe states, whose value (1) no action changes."""
    return (returns - values) * (1.0 - unsafe)
