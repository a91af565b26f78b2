"""Per-world unsafe-state bookkeeping on the device: I(s) per step, per-episode masks and rates.

Any env that writes a per-world constraint bitmask (bit ``i`` = constraint ``names[i]`` violated) can use
:class:`EpisodeSafetyStats`: it turns the mask into I(s) and keeps the statistics of finished episodes,
without host synchronisation. :class:`~safe_skills.envs.safety.SafetyMonitor` adds the AMBIDEX constraint
kernels on top of it; the point-mass testbed writes its mask in its own step kernel.
"""

from __future__ import annotations

from typing import Any

import torch
import warp as wp


@wp.kernel
def _aggregate_kernel(
    mask: wp.array(dtype=wp.int32),
    unsafe: wp.array(dtype=wp.float32),
    episode_mask: wp.array(dtype=wp.int32),
):
    w = wp.tid()
    m = mask[w]
    episode_mask[w] = episode_mask[w] | m
    if m != 0:
        unsafe[w] = 1.0
    else:
        unsafe[w] = 0.0


@wp.kernel
def _end_episode_kernel(
    done: wp.array(dtype=wp.bool),
    num_bits: wp.int32,
    episode_mask: wp.array(dtype=wp.int32),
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


class EpisodeSafetyStats:
    """I(s) of every world and the violation statistics of finished episodes.

    Buffers (on the simulation device, shared zero-copy with torch):

    - ``mask``: per-world bitmask of the constraints violated during the current step (bit ``i`` belongs to
      ``names[i]``); the env ORs bits into it, at every physics substep if it wants a violation between two
      policy steps to count;
    - ``unsafe``: I(s) as float32 (1.0 when any bit is set);
    - ``episode_mask``: OR of ``mask`` over the running episode;
    - ``last_episode_mask``/``has_last_episode``: the finished episode of each world;
    - ``totals``: counts over all finished episodes since the last :meth:`reset_totals`.
    """

    def __init__(self, names: list[str], enabled_names: list[str], num_worlds: int, device: Any) -> None:
        if len(names) > 31:
            raise ValueError(f"at most 31 safety constraints fit the int32 mask, got {len(names)}")
        self.names = list(names)
        self.enabled_names = list(enabled_names)
        self.num_worlds = num_worlds
        self.device = wp.get_device(device)

        def zeros(dtype: Any, n: int = num_worlds) -> wp.array:
            return wp.zeros(n, dtype=dtype, device=self.device)

        self.mask = zeros(wp.int32)
        self.unsafe = zeros(wp.float32)
        self.episode_mask = zeros(wp.int32)
        self.last_episode_mask = zeros(wp.int32)
        self.has_last_episode = zeros(wp.int32)
        self.totals = zeros(wp.int32, 2 + len(self.names))
        self.torch = {
            name: wp.to_torch(getattr(self, name))
            for name in ("mask", "unsafe", "episode_mask", "last_episode_mask", "has_last_episode", "totals")
        }

    def begin_step(self) -> None:
        """Clear ``mask`` before the env ORs the bits of this step into it."""
        self.mask.zero_()

    def finish_step(self) -> None:
        """Turn ``mask`` into I(s) and fold it into the running episodes."""
        wp.launch(_aggregate_kernel, dim=self.num_worlds, inputs=[self.mask, self.unsafe, self.episode_mask],
                  device=self.device)

    def end_episodes(self, done: wp.array) -> None:
        """Close the episodes of the worlds where ``done`` (bool per world) is set."""
        wp.launch(
            _end_episode_kernel,
            dim=self.num_worlds,
            inputs=[done, len(self.names), self.episode_mask, self.last_episode_mask, self.has_last_episode,
                    self.totals],
            device=self.device,
        )

    def discard_episodes(self, worlds: torch.Tensor) -> None:
        """Forget the running episodes of ``worlds`` (bool per world) without counting them."""
        self.torch["episode_mask"].mul_((~worlds.to(torch.bool)).to(torch.int32))

    def clear_recent(self) -> None:
        """Forget each world's last finished episode: :meth:`recent_episode_stats` reads NaN until one finishes."""
        self.torch["last_episode_mask"].zero_()
        self.torch["has_last_episode"].zero_()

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
