"""What SASD keeps of each rollout step beyond rsl-rl-lib's RolloutStorage (Algorithm 1, line 8)."""

from __future__ import annotations

import torch


class TransitionExtras:
    """Per step t and world: s_{t+1} before any reset (its state and its discriminator input), I(s_t), I(s_{t+1}).

    rsl-rl-lib's storage holds s_t, a_t, the reward and done; the env's ``extras`` hold the rest, which is read
    here once per step (``record``) and used by the add-ons in ``update``.
    """

    def __init__(self, steps: int, num_envs: int, state_dim: int, discovery_dim: int | None,
                 device: str | torch.device) -> None:
        self.next_discovery = torch.zeros(steps, num_envs, discovery_dim, device=device) if discovery_dim else None
        self.next_state = torch.zeros(steps, num_envs, state_dim, device=device)
        self.unsafe = torch.zeros(steps, num_envs, device=device)  # I(s_t) of the stored state
        self.next_unsafe = torch.zeros(steps, num_envs, device=device)  # I(s_{t+1}); a fault counts as unsafe
        self.time_outs = torch.zeros(steps, num_envs, device=device)
        self._unsafe_now = torch.zeros(num_envs, device=device)

    def record(self, t: int, dones: torch.Tensor, extras: dict) -> None:
        """Keep step ``t`` of the env's ``extras`` (before rsl-rl-lib stores the transition)."""
        done = dones.to(self.next_state.device).float()
        time_out = extras["time_outs"].to(self.next_state.device).float()
        if self.next_discovery is not None:
            self.next_discovery[t] = extras["next_discovery"]
        self.next_state[t] = extras["next_state"]
        self.next_unsafe[t] = torch.maximum(extras["unsafe"], done * (1.0 - time_out))  # a fault is a failure
        self.unsafe[t] = self._unsafe_now
        self.time_outs[t] = time_out
        self._unsafe_now = extras["unsafe"] * (1.0 - done)  # a reset state counts as safe
