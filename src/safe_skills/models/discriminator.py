"""Skill discriminators q(z|s, s') over a state encoder phi, one class per discovery objective, and their registry.

The paper's discriminator (LSD, Park et al.) is q(z|s, s') = N(phi(s') - phi(s), I) with phi 1-Lipschitz, so
its log-likelihood reward (Eq. 8) is r = (phi(s') - phi(s))^T z. Another objective is one subclass of
:class:`SkillDiscriminator` (its ``loss``, and ``reward`` if it differs) and one entry in :data:`OBJECTIVES`.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm

BOX_POSE_DIM = 12
"""The AMBIDEX discovery input: the box's x, y, z, then its rotation matrix row by row (R[i, k] at 3 + 3 i + k)."""
ROTATION_START = 3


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
    position is worth. ``heading_scale`` > 0 (the AMBIDEX box pose only: position, then its rotation matrix row by
    row) appends the box's heading in the table plane, (cos yaw, sin yaw) from its rotation's first column, times
    ``heading_scale``: a turn on the table then moves phi's input without tipping the box doing so (a tip moves the
    rotation matrix as far as a turn does, the heading hardly). Both are buffers, saved with the weights (the
    heading's only when on).
    """

    def __init__(self, input_dim: int, skill_dim: int, hidden_dims: list[int] | tuple[int, ...] = (256,) * 4,
                 input_scale: float | list[float] | tuple[float, ...] = 1.0, heading_scale: float = 0.0) -> None:
        super().__init__()
        self.input_dim, self.skill_dim = input_dim, skill_dim
        scale = torch.as_tensor(input_scale, dtype=torch.float32).flatten()
        if scale.numel() == 1:
            scale = scale.expand(input_dim)
        if scale.numel() != input_dim:
            raise ValueError(f"input_scale has {scale.numel()} values; the discriminator's input has {input_dim}")
        self.register_buffer("input_scale", scale.clone())
        if heading_scale < 0 or (heading_scale > 0 and input_dim != BOX_POSE_DIM):
            raise ValueError(f"heading_scale {heading_scale}: expected 0, or > 0 on the box pose ({BOX_POSE_DIM} "
                             f"inputs; this input has {input_dim})")
        # a buffer only when on, so that checkpoints without a heading load as before (None is not saved)
        self.register_buffer("heading_scale", torch.tensor(float(heading_scale)) if heading_scale > 0 else None)
        encoder_in = input_dim + (2 if heading_scale > 0 else 0)
        self.phi = nn.Sequential(*self.encoder_layers(mlp(encoder_in, list(hidden_dims), skill_dim)))

    def encoder_layers(self, layers: list[nn.Module]) -> list[nn.Module]:
        """The encoder's layers as the objective wants them (unchanged here)."""
        return layers

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """phi(s) of the scaled input (and the scaled heading, when ``heading_scale`` > 0)."""
        scaled = state * self.input_scale
        if self.heading_scale is not None:  # the heading: the first column's (R00, R10), normalised
            first_column = state[..., ROTATION_START : ROTATION_START + 4 : 3]  # a view: no index tensor per call
            heading = first_column / first_column.norm(dim=-1, keepdim=True).clamp_min(1e-6)
            scaled = torch.cat([scaled, heading * self.heading_scale], dim=-1)
        return self.phi(scaled)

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
                 input_scale: float | list[float] | tuple[float, ...] = 1.0, heading_scale: float = 0.0,
                 slack: float = 1e-3) -> None:
        super().__init__(input_dim, skill_dim, hidden_dims, input_scale, heading_scale)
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
                        input_scale: float | list[float] | tuple[float, ...] = 1.0,
                        heading_scale: float = 0.0) -> SkillDiscriminator:
    """The discriminator of ``objective`` (a key of :data:`OBJECTIVES`), for training and for frozen skills alike
    (a frozen one gets its ``input_scale`` from the checkpoint's weights, and must be built with its
    ``heading_scale``, which sets the encoder's input width)."""
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown skill-discovery objective {objective!r}; known: {', '.join(OBJECTIVES)}")
    return OBJECTIVES[objective](input_dim, skill_dim, hidden_dims, input_scale, heading_scale)
