"""The skill-discovery add-on of PPO: a discriminator with its own optimiser and the intrinsic reward.

Like rsl-rl-lib's RND extension, it owns its module and optimiser; PPO (:class:`~safe_skills.algorithms.sasd.SASD`)
only holds it and calls :meth:`SkillDiscovery.update` (Algorithm 1, line 10) and
:meth:`SkillDiscovery.intrinsic_reward` (line 11) once per rollout.
"""

from __future__ import annotations

import torch

from safe_skills.algorithms.distributed import Ranks, mini_batches
from safe_skills.algorithms.settings import DiscriminatorSettings
from safe_skills.config_utils import ConfigError
from safe_skills.models.discriminator import BOX_POSE_DIM, build_discriminator


class SkillDiscovery:
    """q(z|s, s') over phi of the ``discovery`` observation group, trained on each rollout (Eqs. 6 and 8)."""

    def __init__(self, settings: DiscriminatorSettings, input_dim: int, skill_dim: int,
                 device: str | torch.device, ranks: Ranks) -> None:
        self.settings = settings
        self.device = device
        self.ranks = ranks
        scale = settings.input_scale
        if isinstance(scale, list) and len(scale) not in (1, input_dim):
            raise ConfigError(f"algo.discriminator.input_scale={scale} is not allowed: expected one number or "
                              f"{input_dim}, one per value of the discovery input")
        if settings.heading_scale > 0 and input_dim != BOX_POSE_DIM:
            raise ConfigError(f"algo.discriminator.heading_scale={settings.heading_scale} is not allowed here: the "
                              f"heading is the AMBIDEX box's ({BOX_POSE_DIM} discovery inputs; this env has "
                              f"{input_dim}); use 0")
        self.discriminator = build_discriminator(settings.objective, input_dim, skill_dim, settings.hidden_dims,
                                                 scale, settings.heading_scale).to(device)
        self.optimizer = torch.optim.Adam(self.discriminator.parameters(), lr=settings.learning_rate)

    def update(self, state: torch.Tensor, next_state: torch.Tensor, skill: torch.Tensor) -> float:
        """Algorithm 1, line 10: maximise Eq. 6 on the rollout's transitions (T, N, ...); returns the mean loss."""
        data = (state.flatten(0, 1), next_state.flatten(0, 1), skill.flatten(0, 1))
        s = self.settings
        total, count = torch.zeros((), device=self.device), 0  # summed on the device: one host sync per update
        for idx in mini_batches(data[0].shape[0], s.num_mini_batches, s.num_epochs, self.device):
            loss = self.discriminator.loss(*(d[idx] for d in data))
            self.optimizer.zero_grad()
            loss.backward()
            self.ranks.average_gradients(self.discriminator.parameters())
            self.optimizer.step()
            total, count = total + loss.detach(), count + 1
        return total.item() / max(count, 1)

    @torch.no_grad()
    def intrinsic_reward(self, state: torch.Tensor, next_state: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
        """Algorithm 1, line 11: r(s_t, s_{t+1}, z_t) of Eq. 8 with the updated discriminator."""
        return self.discriminator.reward(state, next_state, skill)

    def broadcast(self) -> None:
        """Rank 0's discriminator to every rank."""
        self.ranks.broadcast_module(self.discriminator)

    def state_dict(self) -> dict:
        """The discriminator and its optimiser."""
        return {"discriminator_state_dict": self.discriminator.state_dict(),
                "discriminator_optimizer_state_dict": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict, strict: bool = True) -> None:
        """Restore :meth:`state_dict`."""
        self.discriminator.load_state_dict(state["discriminator_state_dict"], strict=strict)
        self.optimizer.load_state_dict(state["discriminator_optimizer_state_dict"])
