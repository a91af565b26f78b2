"""VecEnv wrappers that turn the box scene into a downstream task, flat or over frozen skills.

``TaskConditionedEnv``   one control step per action, policy input [state, goal] (the SafeRL baseline).
``HierarchicalSkillEnv`` one action = a skill z held for n control steps of the frozen pi(a|s,z); the task
                         policy omega(z|s,g) sees [state, goal] and gets the sum of the n task rewards.

Both draw a fresh goal whenever a world resets and log, on the device, next to the env's safety statistics
(``extras["log"]``): per finished episode the success rate, final errors and mean reward per control step
(NaN until an episode has finished), and every step ``Task/step_reward``, the mean task reward per control
step of that step (for HRL, of the skill just executed).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from safe_skills.envs.wrapper import ConditionedEnv, VecEnvWrapper
from safe_skills.skills.skill_policy import FrozenSkills
from safe_skills.tasks.box_tasks import BoxTask


class _EpisodeOutcomes:
    """The outcome of each world's last finished episode, kept on the device (no host sync)."""

    def __init__(self, num_envs: int, device: torch.device) -> None:
        self.success = torch.zeros(num_envs, device=device)
        self.position_error = torch.zeros(num_envs, device=device)
        self.rotation_error = torch.zeros(num_envs, device=device)
        self.finished = torch.zeros(num_envs, device=device)
        self.reward_sum = torch.zeros(num_envs, device=device)
        self.steps = torch.zeros(num_envs, device=device)
        self.mean_reward = torch.zeros(num_envs, device=device)

    def accumulate(self, reward: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        if mask is None:
            self.reward_sum += reward
            self.steps += 1
        else:
            self.reward_sum += torch.where(mask, reward, torch.zeros_like(reward))
            self.steps += mask.float()

    def end(self, done: torch.Tensor, task: BoxTask, final_box_pose: torch.Tensor) -> None:
        d, theta = task.errors(final_box_pose)
        ok = task.success(final_box_pose).float()
        self.success = torch.where(done, ok, self.success)
        self.position_error = torch.where(done, d, self.position_error)
        self.rotation_error = torch.where(done, theta, self.rotation_error)
        self.mean_reward = torch.where(done, self.reward_sum / self.steps.clamp_min(1), self.mean_reward)
        self.finished = torch.where(done, torch.ones_like(self.finished), self.finished)
        self.reward_sum.masked_fill_(done, 0.0)
        self.steps.masked_fill_(done, 0.0)

    def log(self) -> dict[str, torch.Tensor]:
        count = self.finished.sum()
        mean = lambda x: (x * self.finished).sum() / count  # noqa: E731  (NaN until an episode finished)
        return {"Task/success_rate": mean(self.success), "Task/final_position_error": mean(self.position_error),
                "Task/final_rotation_error": mean(self.rotation_error),
                "Task/mean_reward_per_step": mean(self.mean_reward)}


class TaskConditionedEnv(ConditionedEnv):
    """The box scene with a task: reward = minus the distance to the episode's goal, each control step.

    Observation groups as :class:`~safe_skills.envs.wrapper.ConditionedEnv` makes them, with the goal as the
    condition: ``skill`` is the goal, the vector the policy is conditioned on, which is what SASD's safety
    critic update needs for a'. A reset draws new goals for the worlds reset.
    """

    def __init__(self, env, task: BoxTask, reward_scale: float = 1.0) -> None:
        super().__init__(env)
        self.task = task
        self.reward_scale = float(reward_scale)
        self.outcomes = _EpisodeOutcomes(self.num_envs, torch.device(self.device))
        self.task.resample(env.get_observations()["box_pose"])
        self._obs = self._compose(env.get_observations())

    def _condition(self) -> torch.Tensor:
        return self.task.goal_obs

    def _on_reset(self, env_obs: TensorDict, mask: torch.Tensor | None) -> None:
        self.task.resample(env_obs["box_pose"], mask)

    def step(self, actions: torch.Tensor):
        """One control step; the reward is -distance(s_{t+1}, g) before any reset."""
        env_obs, _, dones, extras = self.env.step(actions)
        self._with_next_discovery(extras)
        done = dones.to(torch.bool)
        reward = self.task.reward(extras["next_box_pose"])
        self.outcomes.accumulate(reward)
        self.outcomes.end(done, self.task, extras["next_box_pose"])
        self.task.resample(env_obs["box_pose"], done)
        extras["log"] = {**extras.get("log", {}), **self.outcomes.log(), "Task/step_reward": reward.mean()}
        self._obs = self._compose(env_obs)
        return self._obs, reward * self.reward_scale, dones, extras


class HierarchicalSkillEnv(VecEnvWrapper):
    """The task policy's env: an action is a skill, executed for n steps by the frozen skill policy.

    ``step(action)`` normalises the action onto the skill hypersphere, z = a / ||a||, runs n control steps
    with a_t = pi(s_t, z) and returns reward_scale times the sum of the n task rewards. A world whose
    episode ends during the n steps reports done for this high-level step; its reward stops there (with
    T a multiple of n only a fault ends an episode between skill boundaries).
    """

    def __init__(self, env, skills: FrozenSkills, task: BoxTask, steps_per_skill: int,
                 reward_scale: float = 1.0, stochastic_skills: bool = False) -> None:
        if steps_per_skill < 1 or steps_per_skill > env.max_episode_length:
            raise ValueError(f"steps_per_skill={steps_per_skill} must be in [1, T={env.max_episode_length}]")
        super().__init__(env, num_actions=skills.skill_dim,
                         max_episode_length=-(-env.max_episode_length // int(steps_per_skill)))
        self.skills, self.task = skills, task
        self.steps_per_skill = int(steps_per_skill)
        self.reward_scale = float(reward_scale)
        self.stochastic_skills = stochastic_skills
        dev = torch.device(self.device)
        self._episode_length = torch.zeros(self.num_envs, dtype=torch.long, device=dev)
        self.outcomes = _EpisodeOutcomes(self.num_envs, dev)
        self.task.resample(env.get_observations()["box_pose"])
        self._obs = self._compose(env.get_observations())

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """High-level steps (skills) taken in each world's running episode."""
        return self._episode_length

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self._episode_length = value

    def _compose(self, env_obs: TensorDict) -> TensorDict:
        """Only ``policy`` = [state, goal]."""
        state = env_obs["policy"]
        return TensorDict({"policy": torch.cat([state, self.task.goal_obs], dim=-1)},
                          batch_size=[self.num_envs], device=self.device)

    def _on_reset(self, env_obs: TensorDict, mask: torch.Tensor | None) -> None:
        self.task.resample(env_obs["box_pose"], mask)
        if mask is None:
            self.episode_length_buf.zero_()
        else:
            self.episode_length_buf.masked_fill_(mask, 0)

    def step(self, actions: torch.Tensor):
        """Hold z = a / ||a|| for n control steps of the frozen skill policy; sum the task rewards."""
        z = actions / actions.norm(dim=-1, keepdim=True).clamp_min(1e-8)
        dev = torch.device(self.device)
        total = torch.zeros(self.num_envs, device=dev)
        ended = torch.zeros(self.num_envs, dtype=torch.bool, device=dev)
        timed_out = torch.zeros(self.num_envs, dtype=torch.bool, device=dev)
        env_obs = self.env.get_observations()
        extras: dict = {}
        for _ in range(self.steps_per_skill):
            low_action = self.skills.act(env_obs["policy"], z, stochastic=self.stochastic_skills)
            env_obs, _, dones, extras = self.env.step(low_action)
            done = dones.to(torch.bool)
            reward = self.task.reward(extras["next_box_pose"])
            live = ~ended
            total += reward * live
            self.outcomes.accumulate(reward, live)
            first_end = done & live
            self.outcomes.end(first_end, self.task, extras["next_box_pose"])
            timed_out |= first_end & extras["time_outs"].to(torch.bool)
            ended |= done
            self.task.resample(env_obs["box_pose"], first_end)
        self.episode_length_buf += 1
        self.episode_length_buf.masked_fill_(ended, 0)
        self._obs = self._compose(env_obs)
        log = {**extras.get("log", {}), **self.outcomes.log(), "Task/step_reward": total.mean() / self.steps_per_skill}
        out_extras = {"time_outs": timed_out, "log": log}
        return self._obs, total * self.reward_scale, ended, out_extras
