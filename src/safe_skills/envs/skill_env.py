"""A VecEnv wrapper that conditions observations on the running skill z (for pi(a|s,z))."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from safe_skills.envs.wrapper import VecEnvWrapper
from safe_skills.skills.skill_sampler import SkillSampler


class SkillConditionedEnv(VecEnvWrapper):
    """Wraps an :class:`~safe_skills.envs.AmbidexBoxEnv` and appends the skill to the policy input.

    Observation groups: ``policy`` = [state, z] (for the actor and the value function), ``state`` (the
    env's own policy observation, for the safety critic), ``discovery`` (for the discriminator: the box
    pose in the AMBIDEX scene), ``skill`` (z) and the env's other groups. The obs at step t carries z_t, the skill that chooses a_t; after the step the sampler advances,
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
        """Step the env, then advance the skill sequence (a new z where n steps have passed or the episode ended)."""
        env_obs, rewards, dones, extras = self.env.step(actions)
        self._add_next_discovery(self.env, extras)
        self.skill_sampler.step(dones)
        self._obs = self._compose(env_obs)
        return self._obs, rewards, dones, extras
