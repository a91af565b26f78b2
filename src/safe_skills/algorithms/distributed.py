"""What SASD's add-ons need beyond rsl-rl-lib's own multi-GPU sync: one place for mini-batches, gradient
averaging, broadcasting and means over torch.distributed ranks (a no-op in a single process)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import torch

from rsl_rl.utils.utils import reduce_gradients_in_buckets


class Ranks:
    """The processes of a torchrun job (``world_size`` 1: a single process, every call a no-op)."""

    def __init__(self, world_size: int = 1, bucket_mb: float = 25.0, device: str | torch.device = "cpu") -> None:
        self.world_size = int(world_size)
        self.bucket_mb = bucket_mb
        self.device = device

    @property
    def active(self) -> bool:
        """True under torchrun with more than one process."""
        return self.world_size > 1

    def average_gradients(self, params: Iterable[torch.nn.Parameter]) -> None:
        """Average the gradients of ``params`` over the ranks (after backward, before the optimiser step)."""
        if self.active:
            reduce_gradients_in_buckets(params, self.world_size, self.bucket_mb)

    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Rank 0's parameters and buffers of ``module`` to every rank."""
        if self.active:
            for tensor in module.state_dict().values():
                torch.distributed.broadcast(tensor, src=0)

    def broadcast_value(self, value: float) -> float:
        """Rank 0's ``value`` on every rank."""
        if not self.active:
            return value
        t = torch.tensor([value], dtype=torch.float64, device=self.device)
        torch.distributed.broadcast(t, src=0)
        return float(t.item())

    def mean(self, value: float) -> float:
        """The mean of ``value`` over the ranks."""
        if not self.active:
            return value
        t = torch.tensor([value], dtype=torch.float64, device=self.device)
        torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.SUM)
        return float(t.item()) / self.world_size


def mini_batches(n: int, num_mini_batches: int, epochs: int, device: str | torch.device) -> Iterator[torch.Tensor]:
    """Index tensors of ``num_mini_batches`` random mini-batches of ``range(n)``, for ``epochs`` passes."""
    size = max(1, n // num_mini_batches)
    for _ in range(epochs):
        perm = torch.randperm(n, device=device)
        for i in range(num_mini_batches):
            yield perm[i * size : (i + 1) * size]
