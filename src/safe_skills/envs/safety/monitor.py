"""The safety monitor: runs the enabled constraint kernels and keeps per-episode accumulators on device."""

from __future__ import annotations

from typing import Any

import torch
import warp as wp

from safe_skills.config_utils import ConfigError, from_mapping
from safe_skills.envs.ambidex_box_cfg import SafetyCfg
from safe_skills.envs.safety.constraints import CONSTRAINTS, SafetyConstraint, SceneView


@wp.kernel
def _aggregate_kernel(
    mask: wp.array(dtype=wp.int32),
    unsafe: wp.array(dtype=wp.float32),
    episode_mask: wp.array(dtype=wp.int32),
    episode_unsafe_steps: wp.array(dtype=wp.int32),
):
    w = wp.tid()
    m = mask[w]
    episode_mask[w] = episode_mask[w] | m
    if m != 0:
        unsafe[w] = 1.0
        episode_unsafe_steps[w] = episode_unsafe_steps[w] + 1
    else:
        unsafe[w] = 0.0


@wp.kernel
def _end_episode_kernel(
    done: wp.array(dtype=wp.bool),
    num_bits: wp.int32,
    episode_mask: wp.array(dtype=wp.int32),
    episode_unsafe_steps: wp.array(dtype=wp.int32),
    last_episode_mask: wp.array(dtype=wp.int32),
    has_last_episode: wp.array(dtype=wp.int32),
    totals: wp.array(dtype=wp.int32),
):
    # totals: [episodes, unsafe episodes, episodes violating bit 0, bit 1, ...]
    w = wp.tid()
    if done[w]:
        m = episode_mask[w]
        last_episode_mask[w] = m
        has_last_episode[w] = 1
        wp.atomic_add(totals, 0, 1)
        if m != 0:
            wp.atomic_add(totals, 1, 1)
        for b in range(num_bits):
            if (m >> b) & 1:
                wp.atomic_add(totals, 2 + b, 1)
        episode_mask[w] = 0
        episode_unsafe_steps[w] = 0


class SafetyMonitor:
    """Evaluates the indicator I(s) of every world and accumulates per-episode violation statistics.

    Buffers (all on the simulation device, shared zero-copy with torch):

    - ``mask``: per-world bitmask of the constraints violated by the current state (bit ``i`` belongs to
      ``names[i]``);
    - ``unsafe``: I(s) as float32 (1.0 when any enabled constraint is violated);
    - ``episode_mask``: OR of ``mask`` over the running episode;
    - ``last_episode_mask``/``has_last_episode``: the finished episode of each world;
    - ``totals``: counts over all finished episodes since the last :meth:`reset_totals`.
    """

    def __init__(self, cfg: SafetyCfg, num_worlds: int, device: Any) -> None:
        self.cfg = cfg
        self.num_worlds = num_worlds
        self.device = wp.get_device(device)
        self.names: list[str] = list(CONSTRAINTS)
        self.constraints: list[SafetyConstraint] = []
        unknown = sorted(set(cfg.extra) - set(CONSTRAINTS))
        if unknown:
            raise ConfigError(
                f"safety.extra names unregistered constraint(s) {unknown}; registered: {sorted(CONSTRAINTS)}"
            )
        for bit, (name, cls) in enumerate(CONSTRAINTS.items()):
            if hasattr(cfg, name) and name != "extra":
                ccfg = getattr(cfg, name)
            elif name in cfg.extra:
                ccfg = from_mapping(cls.config_type, cfg.extra[name], f"safety.extra.{name}")
            else:
                continue  # registered but not configured: off
            if getattr(ccfg, "enabled", True):
                self.constraints.append(cls(ccfg, bit))
        self.enabled_names = [c.name for c in self.constraints]

        def zeros(dtype: Any, n: int = num_worlds) -> wp.array:
            return wp.zeros(n, dtype=dtype, device=self.device)

        self.mask = zeros(wp.int32)
        self.unsafe = zeros(wp.float32)
        self.episode_mask = zeros(wp.int32)
        self.episode_unsafe_steps = zeros(wp.int32)
        self.last_episode_mask = zeros(wp.int32)
        self.has_last_episode = zeros(wp.int32)
        self.totals = zeros(wp.int32, 2 + len(self.names))
        self.torch = {
            name: wp.to_torch(getattr(self, name))
            for name in ("mask", "unsafe", "episode_mask", "last_episode_mask", "has_last_episode", "totals")
        }

    def evaluate(self, scene: SceneView) -> None:
        """Compute ``mask`` and ``unsafe`` for the current state and fold them into the episode accumulators."""
        self.mask.zero_()
        for constraint in self.constraints:
            constraint.launch(scene, self.num_worlds, self.mask, self.device)
        wp.launch(
            _aggregate_kernel,
            dim=self.num_worlds,
            inputs=[self.mask, self.unsafe, self.episode_mask, self.episode_unsafe_steps],
            device=self.device,
        )

    def end_episodes(self, done: wp.array) -> None:
        """Close the episodes of the worlds where ``done`` (bool per world) is set."""
        wp.launch(
            _end_episode_kernel,
            dim=self.num_worlds,
            inputs=[
                done,
                len(self.names),
                self.episode_mask,
                self.episode_unsafe_steps,
                self.last_episode_mask,
                self.has_last_episode,
                self.totals,
            ],
            device=self.device,
        )

    def discard_episodes(self, worlds: torch.Tensor) -> None:
        """Forget the running episodes of ``worlds`` (bool per world) without counting them."""
        keep = (~worlds.to(torch.bool)).to(torch.int32)
        wp.to_torch(self.episode_mask).mul_(keep)
        wp.to_torch(self.episode_unsafe_steps).mul_(keep)

    def reset_totals(self) -> None:
        """Zero the counts over finished episodes (for example at the start of a rollout)."""
        self.totals.zero_()

    def recent_episode_stats(self) -> dict[str, torch.Tensor]:
        """Safety rate and per-constraint violation rates over each world's last finished episode.

        Returns 0-d device tensors (no host synchronisation); NaN before any episode has finished.
        """
        last = self.torch["last_episode_mask"]
        valid = self.torch["has_last_episode"].float()
        count = valid.sum()
        stats = {"Safety/safety_rate": ((last == 0).float() * valid).sum() / count}
        for bit, name in enumerate(self.names):
            if name in self.enabled_names:
                stats[f"Safety/violation_rate/{name}"] = (((last >> bit) & 1).float() * valid).sum() / count
        return stats

    def totals_summary(self) -> dict[str, float]:
        """Rates over all episodes finished since :meth:`reset_totals` (reads the device once)."""
        totals = self.totals.numpy()
        episodes = int(totals[0])
        summary: dict[str, float] = {"episodes": float(episodes)}
        denom = max(episodes, 1)
        summary["safety_rate"] = (episodes - int(totals[1])) / denom if episodes else float("nan")
        for bit, name in enumerate(self.names):
            if name in self.enabled_names:
                summary[f"violation_rate/{name}"] = int(totals[2 + bit]) / denom if episodes else float("nan")
        return summary
