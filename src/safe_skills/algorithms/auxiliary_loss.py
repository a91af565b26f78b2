"""The interface of rsl-rl-lib's one auxiliary actor loss inside PPO's mini-batch loop (its symmetry extension).

``PPO.update`` calls ``augment_batch`` before the forward pass and adds ``mirror_loss_coeff * compute_loss(...)``
to the loss when ``use_mirror_loss`` is set. The safety term of Eq. 10 (:class:`SafetyActorTerm`) and residual HRL's
KL to the map (:class:`PriorKLTerm`) sit in that slot, optimised jointly with the clipped surrogate.
"""

from __future__ import annotations

from typing import Any

import torch


class AuxiliaryActorLoss:
    """An extra actor loss for PPO's symmetry slot: no augmentation, added with weight 1."""

    use_mirror_loss = True
    mirror_loss_coeff = 1.0

    def augment_batch(self, batch: Any, original_batch_size: int) -> None:
        """No augmentation (part of the auxiliary-loss interface)."""

    def compute_loss(self, actor: torch.nn.Module, batch: Any, original_batch_size: int) -> torch.Tensor:
        """The loss on the actor's last forward pass over ``batch`` (its first ``original_batch_size`` rows)."""
        raise NotImplementedError
