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

    def _conditioned_obs(self, env_obs: TensorDict, condition: torch.Tensor) -> TensorDict:
        """Groups ``policy`` = [state, condition], ``state``, ``box_pose`` and ``skill`` = the condition (a skill
        z, or a task's goal). Fresh tensors: rsl-rl-lib stores the observation given to act() only after the
        next step, and the skill sampler and the task update their buffers in place."""
        state = env_obs["policy"]
        return TensorDict(
            {"policy": torch.cat([state, condition], dim=-1), "state": state, "box_pose": env_obs["box_pose"],
             "skill": condition.clone()},
            batch_size=[self.num_envs], device=self.device,
        )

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
