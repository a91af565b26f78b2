"""The part every VecEnv wrapper of the box scene shares: sizes, device and the episode counters."""

from __future__ import annotations

import torch
from tensordict import TensorDict


class VecEnvWrapper:
    """Forwards ``num_envs``, ``num_actions``, ``max_episode_length``, ``device``, ``cfg`` and the episode
    step counters to the wrapped env; ``unwrapped`` is the innermost :class:`AmbidexBoxEnv`."""

    def __init__(self, env) -> None:
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.max_episode_length
        self.device = env.device
        self.cfg = getattr(env, "cfg", {})
        self.discovery_group = env.unwrapped.discovery_group

    def _conditioned_obs(self, env_obs: TensorDict, condition: torch.Tensor) -> TensorDict:
        """Groups ``policy`` = [state, condition], ``state``, ``skill`` = the condition (a skill z, or a task's
        goal), ``discovery`` (what the skill discriminator sees: the env's ``discovery_group``) and the env's
        other groups. Fresh tensors: rsl-rl-lib stores the observation given to act() only after the next
        step, and the skill sampler and the task update their buffers in place."""
        state = env_obs["policy"]
        groups = {key: env_obs[key] for key in env_obs.keys() if key != "policy"}
        groups.update({"policy": torch.cat([state, condition], dim=-1), "state": state,
                       "discovery": env_obs[self.discovery_group], "skill": condition.clone()})
        return TensorDict(groups, batch_size=[self.num_envs], device=self.device)

    @staticmethod
    def _add_next_discovery(env, extras: dict) -> dict:
        """``extras["next_discovery"]``: the discriminator's view of s_{t+1} before any reset."""
        extras["next_discovery"] = extras[f"next_{env.unwrapped.discovery_group}"]
        return extras

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """The wrapped env's episode step counters."""
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length_buf = value

    @property
    def unwrapped(self):
        """The innermost env."""
        return self.env.unwrapped
