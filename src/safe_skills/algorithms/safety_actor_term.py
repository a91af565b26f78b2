"""The safety critic inside the actor's loss (Eq. 10's lambda * E[Q_safe(s, a~pi)]), and the action bound.

rsl-rl-lib's PPO adds one auxiliary loss inside its mini-batch loop, the one of its symmetry extension
(:class:`~safe_skills.algorithms.auxiliary_loss.AuxiliaryActorLoss`). :class:`SafetyActorTerm`
implements that interface, so the term is optimised jointly with the clipped surrogate, in the same
mini-batches and optimiser steps, without re-implementing ``PPO.update``.
"""

from __future__ import annotations

from typing import Any

import torch

from safe_skills.algorithms.auxiliary_loss import AuxiliaryActorLoss
from safe_skills.models.safety_critic import SafetyCritic

CRITIC_ACTOR_TERMS = ("q", "logit")
"""Actor terms that differentiate the critic through a reparameterised action (see :class:`SafetyActorTerm`)."""


def reparameterised_action(actor: torch.nn.Module, batch_size: int) -> torch.Tensor:
    """a~ = mu + sigma xi (Gaussian) or a reparameterised Beta sample, for the actor's last forward pass."""
    distribution = actor.distribution._distribution
    if isinstance(distribution, torch.distributions.Beta):
        scale, offset = actor.distribution._range_scale, actor.distribution._range_offset
        return distribution.rsample()[:batch_size] * scale + offset
    mean, std = actor.output_mean[:batch_size], actor.output_std[:batch_size]
    return mean + std * torch.randn_like(mean)


class SafetyActorTerm(AuxiliaryActorLoss):
    """weight * E[Q_safe(s, a~)] (or its logit) with a~ from pi_theta(.|s, z) (Eq. 10), plus a bound loss.

    ``actor_term`` picks what the actor minimises: ``"q"`` is Eq. 10 as written, E[tanh(u(s, a~))];
    ``"logit"`` is E[u(s, a~)], the pre-tanh value. Both push every action the same way (tanh is
    increasing), but where the critic has learnt that nearly everything fails (Q_safe -> 1) the gradient
    of "q" is scaled by 1 - Q^2 ~ 0. ``active=False`` leaves only the bound loss (the cost-advantage actor
    term and SD). ``weight`` is set by the algorithm every update: lambda, or lambda / (1 + lambda).

    ``bound_coef`` adds bound_coef * E[sum_i max(|mu_i| - 1, 0)^2] for a Gaussian policy: the env clamps
    actions to [-1, 1], so nothing else stops the Gaussian's mean from drifting beyond the bound, where the
    clamped action no longer depends on it. A Beta policy is bounded by construction and needs none.
    """

    def __init__(self, safety_critic: SafetyCritic, active: bool, actor_term: str = "logit",
                 bound_coef: float = 0.0) -> None:
        if active and actor_term not in CRITIC_ACTOR_TERMS:
            raise ValueError(f"a critic actor term must be one of {CRITIC_ACTOR_TERMS}, got {actor_term!r}")
        if not bound_coef >= 0.0:
            raise ValueError(f"algo.action_bound_coef must be >= 0, got {bound_coef!r}")
        self.safety_critic = safety_critic
        self.active = active
        self.actor_term = actor_term
        self.bound_coef = float(bound_coef)
        self.weight = 0.0
        self.bound_loss_sum: torch.Tensor | None = None  # summed over mini-batches, read once per update
        self.bound_loss_count = 0

    def compute_loss(self, actor: torch.nn.Module, batch: Any, original_batch_size: int) -> torch.Tensor:
        """weight * mean Q_safe(s, a~) (or its logit), plus the bound loss on a Gaussian's mean."""
        mean = actor.output_mean[:original_batch_size]
        loss = torch.zeros((), device=mean.device)
        if self.bound_coef > 0.0 and not isinstance(actor.distribution._distribution, torch.distributions.Beta):
            bound = (mean.abs() - 1.0).clamp(min=0.0).pow(2).sum(dim=-1).mean()
            detached = bound.detach()
            self.bound_loss_sum = detached if self.bound_loss_sum is None else self.bound_loss_sum + detached
            self.bound_loss_count += 1
            loss = loss + self.bound_coef * bound
        if self.active and self.weight > 0.0:
            action = reparameterised_action(actor, original_batch_size)
            state = batch.observations["state"][:original_batch_size]
            critic = self.safety_critic.logit if self.actor_term == "logit" else self.safety_critic
            loss = loss + self.weight * critic(state, action).mean()
        return loss

    def pop_bound_loss(self) -> float:
        """Mean bound loss over the mini-batches since the last call (0 when off)."""
        value = 0.0 if self.bound_loss_sum is None else self.bound_loss_sum.item() / self.bound_loss_count
        self.bound_loss_sum, self.bound_loss_count = None, 0
        return value
