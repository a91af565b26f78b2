"""PPO for omega's correction of the learned map's proposal (``algo.goal_map.use=residual``), kept near the map.

With ``residual`` omega acts a correction a and the skill held is z = normalise(z_map + a) (docs/hrl.md). Its
start, a ~ N(0, sigma_0^2) with sigma_0 = ``algo.goal_map.std``, is the map itself with exploration noise. On 128
worlds (768 high-level samples an update) PPO's updates walked omega's mean off the map and success fell from 0.41
to 0.14, a small or fixed learning rate only slowing it (docs/results.md). ``algo.goal_map.kl_coef`` adds to PPO's
loss, in the same mini-batches,

    kl_coef * E_s[ KL( N(mu(s), sigma^2) || N(0, sigma^2) ) ] = kl_coef * E_s[ sum_i mu_i(s)^2 / (2 sigma_i^2) ],

the divergence of omega from the map acting with omega's own exploration noise (sigma held fixed in the term, so
that PPO alone decides the noise): a correction is kept only where the advantages pay for it, the KL-regularised
objective of RL with a behaviour prior. 0 leaves PPO as it is; the term's value and omega's mean correction |mu|
are logged either way (``Loss/prior_kl``, ``Loss/correction_norm``).
"""

from __future__ import annotations

from typing import Any

import torch

from rsl_rl.algorithms import PPO
from safe_skills.algorithms.auxiliary_loss import AuxiliaryActorLoss


class PriorKLTerm(AuxiliaryActorLoss):
    """coef * mean KL(omega(.|s) || N(0, sigma^2)) in rsl-rl-lib's auxiliary-loss slot."""

    def __init__(self, coef: float) -> None:
        if not coef >= 0.0:
            raise ValueError(f"algo.goal_map.kl_coef must be a number >= 0, got {coef!r}")
        self.coef = float(coef)
        self._sums = torch.zeros(2)
        self._count = 0

    @staticmethod
    def kl(mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
        """(B,) KL(N(mean, std^2) || N(0, std^2)) = sum_i mean_i^2 / (2 std_i^2), the std held fixed (no gradient)."""
        return (mean.pow(2) / (2.0 * std.detach().pow(2))).sum(dim=-1)

    def compute_loss(self, actor: torch.nn.Module, batch: Any, original_batch_size: int) -> torch.Tensor:
        """coef * the batch's mean KL to the prior (its value and |mu| are kept for the iteration's log)."""
        mean = actor.output_mean[:original_batch_size]
        std = actor.output_std[:original_batch_size].expand_as(mean)
        kl = self.kl(mean, std).mean()
        with torch.no_grad():
            self._sums = self._sums.to(mean.device) + torch.stack([kl, mean.norm(dim=-1).mean()])
        self._count += 1
        return self.coef * kl

    def pop_stats(self) -> dict[str, float]:
        """Mean KL and mean |mu| over the mini-batches since the last call (one host read)."""
        if self._count == 0:
            return {}
        kl, norm = (self._sums / self._count).tolist()
        self._sums, self._count = torch.zeros(2), 0
        return {"prior_kl": kl, "correction_norm": norm}


class ResidualPPO(PPO):
    """rsl-rl-lib's PPO with :class:`PriorKLTerm` in its auxiliary-loss slot."""

    def __init__(self, actor, critic, storage, *, prior_kl_coef: float = 0.0, symmetry_cfg: dict | None = None,
                 **ppo: Any) -> None:
        """``prior_kl_coef``: ``algo.goal_map.kl_coef``; ``ppo``: PPO's own arguments."""
        if symmetry_cfg:
            raise ValueError("residual HRL uses PPO's auxiliary-loss slot for its KL to the map: symmetry_cfg must "
                             "be None")
        super().__init__(actor, critic, storage, **ppo)
        self.symmetry = PriorKLTerm(prior_kl_coef)

    def update(self) -> dict[str, float]:
        """PPO's update; the KL term's mean and omega's mean correction |mu| among the losses."""
        losses = super().update()
        losses.pop("symmetry", None)
        losses.update(self.symmetry.pop_stats())
        return losses
