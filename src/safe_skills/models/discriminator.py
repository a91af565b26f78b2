"""The skill discriminator q_eta(z|s,s') = N(phi(s') - phi(s), I) with a 1-Lipschitz encoder phi (LSD)."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm

from safe_skills.config_utils import ConfigError


def mlp(in_dim: int, hidden: list[int], out_dim: int, activation: type[nn.Module] = nn.ReLU) -> list[nn.Linear | nn.Module]:
    """Layers of a plain MLP (Linear, activation, ..., Linear)."""
    layers: list[nn.Module] = []
    dims = [in_dim, *hidden]
    for a, b in zip(dims[:-1], dims[1:]):
        layers += [nn.Linear(a, b), activation()]
    layers.append(nn.Linear(dims[-1], out_dim))
    return layers


class SkillDiscriminator(nn.Module):
    """State encoder phi on the 12-value box pose and the LSD reward/loss built on it.

    ``constraint="spectral_norm"`` (the paper's LSD discriminator) normalises every layer spectrally, so
    phi is 1-Lipschitz (ReLU is 1-Lipschitz). ``constraint="metra_dual"`` instead leaves the layers free and
    enforces ||phi(s') - phi(s)|| <= 1 on the data through a learned multiplier (METRA).
    """

    def __init__(
        self,
        input_dim: int,
        skill_dim: int,
        hidden_dims: list[int] | tuple[int, ...] = (256, 256, 256, 256),
        constraint: str = "spectral_norm",
        metra_slack: float = 1e-3,
    ) -> None:
        super().__init__()
        if constraint not in ("spectral_norm", "metra_dual"):
            raise ConfigError(
                f"algo.discriminator.constraint={constraint!r} is not allowed: expected spectral_norm or metra_dual"
            )
        self.constraint = constraint
        self.input_dim, self.skill_dim = input_dim, skill_dim
        layers = mlp(input_dim, list(hidden_dims), skill_dim)
        if constraint == "spectral_norm":
            layers = [spectral_norm(layer) if isinstance(layer, nn.Linear) else layer for layer in layers]
        self.phi = nn.Sequential(*layers)
        self.metra_slack = metra_slack
        # log of the METRA multiplier (unused with spectral_norm)
        self.log_dual = nn.Parameter(torch.zeros(()), requires_grad=constraint == "metra_dual")

    def forward(self, box_pose: torch.Tensor) -> torch.Tensor:
        """phi(s)."""
        return self.phi(box_pose)

    def reward(self, box_pose: torch.Tensor, next_box_pose: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
        """r = (phi(s') - phi(s))^T z (Eq. 8 with the LSD discriminator), shape (...,)."""
        return ((self(next_box_pose) - self(box_pose)) * skill).sum(-1)

    def loss(self, box_pose: torch.Tensor, next_box_pose: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
        """Negative of Eq. 6 (up to constants): -E[(phi(s') - phi(s))^T z], plus METRA's dual term."""
        dphi = self(next_box_pose) - self(box_pose)
        objective = (dphi * skill).sum(-1)
        if self.constraint == "spectral_norm":
            return -objective.mean()
        # METRA: maximise objective + lambda * min(slack, 1 - ||dphi||^2); lambda learns the constraint.
        dual = self.log_dual.exp()
        violation = torch.clamp(1.0 - dphi.pow(2).sum(-1), max=self.metra_slack)
        encoder_loss = -(objective + dual.detach() * violation).mean()
        dual_loss = (self.log_dual.exp() * violation.detach()).mean()
        return encoder_loss + dual_loss
