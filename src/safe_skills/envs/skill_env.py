"""A VecEnv wrapper that conditions observations on the running skill z (for pi(a|s,z))."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from safe_skills.envs.wrapper import VecEnvWrapper
from safe_skills.skills.skill_sampler import SkillSampler


class SkillConditionedEnv(VecEnvWrapper):
    """Wraps an :class:`~safe_skills.envs.AmbidexBoxEnv` and appends the skill to the policy input.

    Observation groups: ``policy`` = [state, z] (for the actor and the value function), ``state`` (the
    env's 46-value state, for the safety critic), ``box_pose`` (12, for the discriminator) and ``skill``
    (z). The obs at step t carries z_t, the skill that chooses a_t; after the step the sampler advances,
    so the returned obs carries z_{t+1}.
    """

    def __init__(self, env, skill_sampler: SkillSampler) -> None:
        super().__init__(env)
        self.skill_sampler = skill_sampler
        self.state_dim = env.get_observations()["policy"].shape[-1]
        self._obs = self._compose(env.get_observations())

    def _compose(self, env_obs: TensorDict) -> TensorDict:
        return self._conditioned_obs(env_obs, self.skill_sampler.skills)

    def get_observations(self) -> TensorDict:
        """The current observations, conditioned on the current skills."""
        return self._obs

    def reset(self, env_mask: torch.Tensor | None = None) -> TensorDict:
        """Reset worlds (all when ``None``) and draw fresh skills for them."""
        env_obs = self.env.reset(env_mask)
        self.skill_sampler.reset(None if env_mask is None else env_mask.to(torch.bool))
        self._obs = self._compose(env_obs)
        return self._obs

    def step(self, actions: torch.Tensor):
        """Step the env, then advance the skill sequence; ``extras["skill_switched"]`` marks new skills."""
        env_obs, rewards, dones, extras = self.env.step(actions)
        extras["skill_switched"] = self.skill_sampler.step(dones)
        self._obs = self._compose(env_obs)
        return self._obs, rewards, dones, extras
