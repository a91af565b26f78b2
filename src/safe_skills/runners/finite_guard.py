"""Stopping a run that diverged: a NaN or Inf in an observation, an action, a reward, a loss, lambda or the networks.

Checked once per iteration on what is at hand, with no host synchronisation inside the env step: before the
update, the rollout's observations, actions and rewards (one reduction on the device, read once); after it, the
losses (the Python floats the update returns), lambda, and the policy and value networks (one more reduction).
A checkpoint is written only when every number in it is finite (:func:`nonfinite_entries`), so the last one on
disk is always a good one.

For the tests, ``SAFE_SKILLS_TEST_INJECT_NAN=<iteration>:<quantity>`` (quantity ``observation``, ``action``,
``loss`` or ``lambda``) makes that quantity NaN at that iteration (:class:`NanInjection`); it is for tests only.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import torch

from safe_skills.config_utils import ConfigError

INJECT_ENV = "SAFE_SKILLS_TEST_INJECT_NAN"
INJECTABLE = ("observation", "action", "loss", "lambda")
NOT_STATE = ("run_config", "fingerprint", "model_cfg", "infos")
"""Checkpoint entries that are settings, not trained state (checked where the config is read)."""


class NonFiniteError(Exception):
    """A NaN or Inf stopped the run; the message names the quantity and the iteration (CLI exit code 3)."""


def nonfinite_kind(values: torch.Tensor) -> str:
    """``NaN``, ``Inf`` or ``NaN and Inf``: what makes ``values`` non-finite."""
    has_nan, has_inf = bool(torch.isnan(values).any()), bool(torch.isinf(values).any())
    return "NaN and Inf" if has_nan and has_inf else "NaN" if has_nan else "Inf"


def _float_kind(value: float) -> str:
    return "NaN" if math.isnan(value) else "Inf"


def _finite_flags(groups: list[list[torch.Tensor]], device) -> list[bool]:
    """Whether every tensor of each group is finite: one reduction per tensor on its device, one read for all
    (combined over the ranks of a torchrun job, so that every rank stops at the same iteration)."""
    flags = torch.stack([torch.stack([torch.isfinite(t).all() for t in group]).all() if group
                         else torch.ones((), dtype=torch.bool, device=device) for group in groups])
    if torch.distributed.is_available() and torch.distributed.is_initialized() \
            and torch.distributed.get_world_size() > 1:
        as_int = flags.to(torch.int32)
        torch.distributed.all_reduce(as_int, op=torch.distributed.ReduceOp.MIN)
        flags = as_int.bool()
    return flags.tolist()


class FiniteGuard:
    """The per-iteration checks of one algorithm (rsl-rl-lib's PPO, or SASD with its safety add-on)."""

    def __init__(self, alg) -> None:
        self.alg = alg

    def check_rollout(self, iteration: int) -> None:
        """Raise :class:`NonFiniteError` when the rollout's observations, actions or rewards hold a NaN or Inf."""
        storage = self.alg.storage
        named = [(f"observation '{key}'", value) for key, value in storage.observations.items()]
        named += [("action", storage.actions), ("reward", storage.rewards)]
        self._check(named, f"in the rollout of iteration {iteration}")

    def check_update(self, iteration: int, losses: Mapping[str, object]) -> None:
        """Raise :class:`NonFiniteError` when a loss, lambda or a network weight is NaN or Inf after the update."""
        where = f"in the update of iteration {iteration}"
        for name, value in losses.items():
            if isinstance(value, float) and not math.isfinite(value):
                raise NonFiniteError(f"non-finite loss '{name}' ({_float_kind(value)}) {where}")
        lam = lagrange_multiplier(self.alg)
        if lam is not None and not math.isfinite(lam.value):
            raise NonFiniteError(f"non-finite lambda ({_float_kind(lam.value)}) {where}")
        self.check_networks(where)

    def check_networks(self, where: str) -> None:
        """Raise :class:`NonFiniteError` when a weight of the policy or value network is NaN or Inf. Also called
        when the update itself failed: torch refuses to sample from a policy whose std went NaN ("normal expects
        all elements of std >= 0.0"), and that failure is the divergence, told as such."""
        named = [("policy network weights", list(self.alg.actor.parameters())),
                 ("value network weights", list(self.alg.critic.parameters()))]
        self._check(named, where)

    def _check(self, named: list[tuple[str, torch.Tensor | list[torch.Tensor]]], where: str) -> None:
        groups = [value if isinstance(value, list) else [value] for _, value in named]
        flags = _finite_flags(groups, self.alg.device)
        for (name, _), group, ok in zip(named, groups, flags):
            if not ok:
                bad = [t for t in group if not bool(torch.isfinite(t).all())]
                kind = nonfinite_kind(bad[0]) if bad else "NaN or Inf on another rank"
                raise NonFiniteError(f"non-finite {name} ({kind}) {where}")


def lagrange_multiplier(alg):
    """SASD's multiplier lambda (its ``value`` is a float), or None for an algorithm without one (HRL's PPO)."""
    safety = getattr(alg, "safety", None)
    return getattr(safety, "multiplier", None)


def nonfinite_entries(payload: Mapping, skip: Iterable[str] = NOT_STATE) -> list[str]:
    """The dotted names of the checkpoint entries (tensors or floats, at any depth) holding a NaN or Inf."""
    tensors: list[tuple[str, torch.Tensor]] = []
    bad: list[str] = []

    def walk(value, name: str) -> None:
        if isinstance(value, torch.Tensor):
            if value.is_floating_point() or value.is_complex():
                tensors.append((name, value))
        elif isinstance(value, float):
            if not math.isfinite(value):
                bad.append(name)
        elif isinstance(value, Mapping):
            for key, item in value.items():
                walk(item, f"{name}.{key}" if name else str(key))
        elif isinstance(value, (list, tuple)):
            for i, item in enumerate(value):
                walk(item, f"{name}[{i}]")

    skip = set(skip)
    for key, value in payload.items():
        if key not in skip:
            walk(value, str(key))
    flags = finite_flags([tensor for _, tensor in tensors])
    return bad + [name for (name, _), ok in zip(tensors, flags) if not ok]


def finite_flags(tensors: Sequence[torch.Tensor]) -> list[bool]:
    """Whether each tensor is finite everywhere, read in one transfer per device: one host synchronisation per
    device, not one per tensor (each a wait for the card, which a card shared by several runs makes long)."""
    by_device: dict[torch.device, list[int]] = {}
    for i, tensor in enumerate(tensors):
        by_device.setdefault(tensor.device, []).append(i)
    flags = [True] * len(tensors)
    for indices in by_device.values():
        read = torch.stack([torch.isfinite(tensors[i]).all() for i in indices]).tolist()
        for i, ok in zip(indices, read):
            flags[i] = bool(ok)
    return flags


@dataclass(frozen=True)
class NanInjection:
    """For tests only: make ``quantity`` NaN at ``iteration`` (from ``SAFE_SKILLS_TEST_INJECT_NAN``)."""

    iteration: int
    quantity: str

    @classmethod
    def from_environment(cls, alg) -> NanInjection | None:
        """The injection asked for by ``SAFE_SKILLS_TEST_INJECT_NAN`` (None when unset); a bad value is a
        :class:`ConfigError`."""
        text = os.environ.get(INJECT_ENV, "").strip()
        if not text:
            return None
        iteration, _, quantity = text.partition(":")
        allowed = f"<iteration>:<quantity>, an iteration >= 1 and one of {', '.join(INJECTABLE)} (for tests only)"
        if not (iteration.isdigit() and int(iteration) >= 1 and quantity in INJECTABLE):
            raise ConfigError(f"{INJECT_ENV}={text!r} is not allowed: expected {allowed}")
        if quantity == "lambda" and lagrange_multiplier(alg) is None:
            raise ConfigError(f"{INJECT_ENV}={text!r} is not allowed: this algorithm has no lambda (algo=sasd or "
                              "algo=saferl have one)")
        return cls(int(iteration), quantity)

    def before_update(self, iteration: int, alg) -> None:
        """Observation or action: one value of the rollout just collected becomes NaN."""
        if iteration != self.iteration:
            return
        storage = alg.storage
        if self.quantity == "observation":
            key = next(iter(storage.observations.keys()))
            storage.observations[key][-1, 0, 0] = float("nan")
        elif self.quantity == "action":
            storage.actions[-1, 0, 0] = float("nan")

    def after_update(self, iteration: int, alg, losses: dict) -> None:
        """Loss: the first of the update's losses becomes NaN; lambda: the multiplier itself."""
        if iteration != self.iteration:
            return
        if self.quantity == "loss":
            losses[next(iter(losses))] = float("nan")
        elif self.quantity == "lambda":
            lagrange_multiplier(alg).value = float("nan")
