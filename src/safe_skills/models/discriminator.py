"""Skill discriminators q(z|s, s') over a state encoder phi, one class per discovery objective, and their registry.

The paper's discriminator (LSD, Park et al.) is q(z|s, s') = N(phi(s') - phi(s), I) with phi 1-Lipschitz, so
its log-likelihood reward (Eq. 8) is r = (phi(s') - phi(s))^T z. Another objective is one subclass of
:class:`SkillDiscriminator` (its ``loss``, and ``reward`` if it differs) and one entry in :data:`OBJECTIVES`.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm


def mlp(in_dim: int, hidden: list[int], out_dim: int, activation: type[nn.Module] = nn.ReLU) -> list[nn.Module]:
    """Layers of a plain MLP (Linear, activation, ..., Linear)."""
    layers: list[nn.Module] = []
    dims = [in_dim, *hidden]
    for a, b in zip(dims[:-1], dims[1:]):
        layers += [nn.Linear(a, b), activation()]
    layers.append(nn.Linear(dims[-1], out_dim))
    return layers


class SkillDiscriminator(nn.Module):
    """phi(s) on the discriminator's input (the AMBIDEX box pose, the testbed's position) and Eqs. 6 and 8 on it.

    ``input_scale`` (one value, or one per input) multiplies the input before the encoder: it sets the metric in
    which a 1-Lipschitz phi measures travel, e.g. how many radians of the box's rotation a metre of its
    position is worth. It is a buffer, saved with the weights.
    """

    def __init__(self, input_dim: int, skill_dim: int, hidden_dims: list[int] | tuple[int, ...] = (256,) * 4,
                 input_scale: float | list[float] | tuple[float, ...] = 1.0) -> None:
        super().__init__()
        self.input_dim, self.skill_dim = input_dim, skill_dim
        scale = torch.as_tensor(input_scale, dtype=torch.float32).flatten()
        if scale.numel() == 1:
            scale = scale.expand(input_dim)
        if scale.numel() != input_dim:
            raise ValueError(f"input_scale has {scale.numel()} values; the discriminator's input has {input_dim}")
        self.register_buffer("input_scale", scale.clone())
        self.phi = nn.Sequential(*self.encoder_layers(mlp(input_dim, list(hidden_dims), skill_dim)))

    def encoder_layers(self, layers: list[nn.Module]) -> list[nn.Module]:
        """The encoder's layers as the objective wants them (unchanged here)."""
        return layers

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """phi(s) of the scaled input."""
        return self.phi(state * self.input_scale)

    def reward(self, state: torch.Tensor, next_state: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
        """r(s, s', z) = log q(z|s, s') + const = (phi(s') - phi(s))^T z (Eq. 8 with the LSD discriminator), (...,)."""
        return ((self(next_state) - self(state)) * skill).sum(-1)

    def loss(self, state: torch.Tensor, next_state: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
        """The discriminator's loss, minus Eq. 6 up to constants: -E[(phi(s') - phi(s))^T z]."""
        return -self.reward(state, next_state, skill).mean()


class LSDDiscriminator(SkillDiscriminator):
    """LSD (the paper's choice, IV): every layer spectrally normalised, so phi is 1-Lipschitz (ReLU is too) and the
    reward prefers skills that travel far in the state space rather than ones that are merely distinguishable."""

    def encoder_layers(self, layers: list[nn.Module]) -> list[nn.Module]:
        """Every Linear layer under spectral normalisation."""
        return [spectral_norm(layer) if isinstance(layer, nn.Linear) else layer for layer in layers]


class METRADiscriminator(SkillDiscriminator):
    """METRA (Park et al. 2024): free layers, and ||phi(s') - phi(s)||^2 <= 1 on the data through a learned
    multiplier (its log is ``log_dual``), which maximises objective + dual * min(slack, 1 - ||dphi||^2)."""

    def __init__(self, input_dim: int, skill_dim: int, hidden_dims: list[int] | tuple[int, ...] = (256,) * 4,
                 input_scale: float | list[float] | tuple[float, ...] = 1.0, slack: float = 1e-3) -> None:
        super().__init__(input_dim, skill_dim, hidden_dims, input_scale)
        self.slack = slack
        self.log_dual = nn.Parameter(torch.zeros(()))

    def loss(self, state: torch.Tensor, next_state: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
        """The encoder's loss (Eq. 6 plus the dual term) and the multiplier's loss, summed."""
        dphi = self(next_state) - self(state)
        objective = (dphi * skill).sum(-1)
        violation = torch.clamp(1.0 - dphi.pow(2).sum(-1), max=self.slack)
        encoder_loss = -(objective + self.log_dual.exp().detach() * violation).mean()
        dual_loss = (self.log_dual.exp() * violation.detach()).mean()
        return encoder_loss + dual_loss


OBJECTIVES: dict[str, type[SkillDiscriminator]] = {"lsd": LSDDiscriminator, "metra": METRADiscriminator}
"""Skill-discovery objectives by name (``algo.discriminator.objective``)."""


def build_discriminator(objective: str, input_dim: int, skill_dim: int, hidden_dims: list[int] | tuple[int, ...],
                        input_scale: float | list[float] | tuple[float, ...] = 1.0) -> SkillDiscriminator:
    """The discriminator of ``objective`` (a key of :data:`OBJECTIVES`), for training and for frozen skills alike
    (a frozen one gets its ``input_scale`` from the checkpoint's weights)."""
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown skill-discovery objective {objective!r}; known: {', '.join(OBJECTIVES)}")
    return OBJECTIVES[objective](input_dim, skill_dim, hidden_dims, input_scale)
