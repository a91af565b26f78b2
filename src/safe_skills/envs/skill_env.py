"""A VecEnv wrapper that conditions observations on the running skill z (for pi(a|s,z))."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from safe_skills.envs.wrapper import ConditionedEnv
from safe_skills.skills.skill_sampler import SkillSampler


class SkillConditionedEnv(ConditionedEnv):
    """Wraps an :class:`~safe_skills.envs.AmbidexBoxEnv` and appends the skill to the policy input.

    Observation groups as :class:`~safe_skills.envs.wrapper.ConditionedEnv` makes them, with the skill z as
    the condition (``discovery`` is the box pose in the AMBIDEX scene). The obs at step t carries z_t, the
    skill that chooses a_t; after the step the sampler advances, so the returned obs carries z_{t+1}.
    """

    def __init__(self, env, skill_sampler: SkillSampler) -> None:
        super().__init__(env)
        self.skill_sampler = skill_sampler
        self._obs = self._compose(env.get_observations())

    def _condition(self, env_obs: TensorDict) -> torch.Tensor:
        return self.skill_sampler.skills

    def _on_reset(self, env_obs: TensorDict, mask: torch.Tensor | None) -> None:
        self.skill_sampler.reset(mask)

    def step(self, actions: torch.Tensor):
        """Step the env, then advance the skill sequence (a new z where n steps have passed or the episode ended)."""
        env_obs, rewards, dones, extras = self.env.step(actions)
        self._with_next_discovery(extras)
        self.skill_sampler.step(dones)
        self._obs = self._compose(env_obs)
        return self._obs, rewards, dones, extras
