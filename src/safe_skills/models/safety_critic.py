"""The safety critic Q_safe(s, a): a discounted probability of future failure, with a target network."""

from __future__ import annotations

import copy

import torch
from torch import nn

from safe_skills.models.discriminator import mlp


class SafetyCritic(nn.Module):
    """Q_safe(s, a) = tanh(MLP([s, a])) on the state without the skill (paper IV-D: 4 x 512, tanh output).

    ``target`` is the delayed copy Qbar_safe used in the Bellman target (Eq. 4), updated by Polyak averaging.
    """

    def __init__(self, state_dim: int, action_dim: int, hidden_dims: list[int] | tuple[int, ...] = (512,) * 4):
        super().__init__()
        self.state_dim, self.action_dim = state_dim, action_dim
        self.net = nn.Sequential(*mlp(state_dim + action_dim, list(hidden_dims), 1, nn.ELU))
        self.target = copy.deepcopy(self.net)
        for p in self.target.parameters():
            p.requires_grad_(False)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q_safe(s, a), shape (...,); actions are clamped to the env's range [-1, 1] first."""
        return torch.tanh(self.logit(state, action))

    def logit(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The pre-tanh value u(s, a), Q_safe = tanh(u): it rises with Q_safe but its gradient does not vanish at 1.

        Actions are clamped to [-1, 1], as the env applies them, so beyond the bound the gradient in a is zero;
        the actor's bound loss (``SafetyLagrangianTerm.bound_coef``) keeps the policy mean inside.
        """
        return self.net(torch.cat([state, action.clamp(-1.0, 1.0)], dim=-1)).squeeze(-1)

    @torch.no_grad()
    def target_value(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Qbar_safe(s, a) from the delayed target network, clipped to [0, 1].

        Q_safe is a (discounted) probability; tanh also allows negative values, and a negative bootstrap
        would make the next target negative too, a loop that drove the mean critic to -0.47 on the
        point-mass testbed while the policy was failing in 5 % of its episodes.
        """
        u = self.target(torch.cat([state, action.clamp(-1.0, 1.0)], dim=-1)).squeeze(-1)
        return torch.tanh(u).clamp(min=0.0)

    @torch.no_grad()
    def update_target(self, tau: float) -> None:
        """Qbar <- (1 - tau) Qbar + tau Q."""
        for p_target, p in zip(self.target.parameters(), self.net.parameters()):
            p_target.lerp_(p, tau)
