"""VecEnv wrappers of the box scene: rsl-rl-lib's ``VecEnv`` around another one.

:class:`VecEnvWrapper` forwards sizes, device, config and the episode step counters and resets the wrapped
env; :class:`ConditionedEnv` appends what the policy is conditioned on (a skill z, a task's goal) to the
state. Subclasses say what they redraw when worlds reset and implement ``step``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from rsl_rl.env import VecEnv


class VecEnvWrapper(VecEnv):
    """An rsl-rl-lib VecEnv around ``env``; ``unwrapped`` is the innermost env.

    ``num_envs``, ``device`` and ``cfg`` are the wrapped env's; so are ``num_actions``, ``max_episode_length``
    and ``episode_length_buf`` unless the wrapper acts on another time scale or action space (then it
    passes its own and overrides ``episode_length_buf``). ``reset`` resets the wrapped env, then calls
    :meth:`_on_reset` and :meth:`_compose`.
    """

    def __init__(self, env: VecEnv, num_actions: int | None = None, max_episode_length: int | None = None) -> None:
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions if num_actions is None else num_actions
        self.max_episode_length = env.max_episode_length if max_episode_length is None else max_episode_length
        self.device = env.device
        self.cfg = env.cfg
        self.discovery_group = env.unwrapped.discovery_group
        self._obs: TensorDict | None = None

    @property
    def unwrapped(self) -> VecEnv:
        """The innermost env."""
        return self.env.unwrapped

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """The wrapped env's episode step counters."""
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length_buf = value

    def get_observations(self) -> TensorDict:
        """The current observations (those of the last ``reset`` or ``step``)."""
        return self._obs

    def reset(self, env_mask: torch.Tensor | None = None) -> TensorDict:
        """Reset worlds (all when ``None``) and redraw what the wrapper holds for them."""
        env_obs = self.env.reset(env_mask)
        self._on_reset(env_obs, None if env_mask is None else env_mask.to(torch.bool))
        self._obs = self._compose(env_obs)
        return self._obs

    def _on_reset(self, env_obs: TensorDict, mask: torch.Tensor | None) -> None:
        """Redraw the wrapper's per-world state for the worlds in ``mask`` (all when ``None``)."""
        raise NotImplementedError

    def _compose(self, env_obs: TensorDict) -> TensorDict:
        """The wrapper's observation from the wrapped env's."""
        raise NotImplementedError


class ConditionedEnv(VecEnvWrapper):
    """A wrapper whose policy input is [state, condition], the condition (a skill z, a task's goal) per world.

    Observation groups: ``policy`` = [state, condition], ``state`` (the env's own policy observation, for the
    safety critic), ``discovery`` (what the skill discriminator sees: the env's ``discovery_group``),
    ``skill`` (the condition) and the env's other groups. Fresh tensors: rsl-rl-lib stores the observation
    given to act() only after the next step, and the skill sampler and the task update their buffers in
    place.
    """

    def __init__(self, env: VecEnv) -> None:
        super().__init__(env)
        self.state_dim = env.get_observations()["policy"].shape[-1]

    def _condition(self, env_obs: TensorDict) -> torch.Tensor:
        """The current condition of every world, (N, condition size), given the wrapped env's observation."""
        raise NotImplementedError

    def _compose(self, env_obs: TensorDict) -> TensorDict:
        state, condition = env_obs["policy"], self._condition(env_obs)
        groups = {key: env_obs[key] for key in env_obs.keys() if key != "policy"}
        groups.update({"policy": torch.cat([state, condition], dim=-1), "state": state,
                       "discovery": env_obs[self.discovery_group], "skill": condition.clone()})
        return TensorDict(groups, batch_size=[self.num_envs], device=self.device)

    def _with_next_discovery(self, extras: dict) -> dict:
        """``extras["next_discovery"]``: the discriminator's view of s_{t+1} before any reset."""
        extras["next_discovery"] = extras[f"next_{self.discovery_group}"]
        return extras
