"""VecEnv wrappers that turn a scene into a downstream task, flat or over frozen skills.

``TaskConditionedEnv``   one control step per action, policy input [state, goal] (the SafeRL baseline).
``HierarchicalSkillEnv`` one action = a skill z held for n control steps of the frozen pi(a|s,z); the task
                         policy omega(z|s,g) sees [state, goal] and gets the sum of the n task rewards.

A task reads the scene through the env's discovery group (the box pose, the point's position). Both wrappers
draw a fresh goal whenever a world resets and log, on the device, next to the env's safety statistics
(``extras["log"]``): per finished episode the success rate, the final errors and the mean of the paper's reward
per control step, minus the distance to the goal (NaN until an episode has finished), and for tasks with a position
goal the success per compass sector of the goal's offset from where the episode started
(``Task/success_by_bearing/+x`` ... ``/+x-y``: which directions the skills carry the box); and every step
``Task/step_reward``, minus the mean distance after that step (for HRL, the mean over the skill just run).
These are the paper's measure whatever ``task.reward`` trains on.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict

from safe_skills.envs.wrapper import ConditionedEnv, VecEnvWrapper
from safe_skills.evaluation.metrics import COMPASS_SECTORS, compass_sectors
from safe_skills.skills.skill_policy import FrozenSkills
from safe_skills.tasks.goal_task import HOLD_CHECKS, GoalTask


class _EpisodeOutcomes:
    """The outcome of each world's last finished episode, kept on the device (no host sync)."""

    def __init__(self, num_envs: int, device: torch.device, error_names: tuple[str, ...]) -> None:
        zeros = lambda: torch.zeros(num_envs, device=device)  # noqa: E731
        self.success, self.finished, self.mean_reward = zeros(), zeros(), zeros()
        self.errors = {name: zeros() for name in error_names}
        self.reward_sum, self.steps = zeros(), zeros()
        self.bearing: torch.Tensor | None = None
        """(N,) compass sector of the running episode's goal offset (tasks with a position goal), and
        ``finished_bearing`` that of each world's last finished episode."""
        self.finished_bearing = torch.zeros(num_envs, dtype=torch.long, device=device)

    def start(self, offset: torch.Tensor | None, mask: torch.Tensor | None = None) -> None:
        """Note the goal offsets (N, 2) of episodes starting now (where ``mask``; all when None)."""
        if offset is None:
            return
        sector = compass_sectors(offset)
        self.bearing = sector if self.bearing is None or mask is None else torch.where(mask, sector, self.bearing)

    def accumulate(self, distance: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Add one control step's paper reward, -distance (only where ``mask``)."""
        if mask is None:
            self.reward_sum -= distance
            self.steps += 1
        else:
            self.reward_sum -= torch.where(mask, distance, torch.zeros_like(distance))
            self.steps += mask.float()

    def end(self, done: torch.Tensor, task: GoalTask, final_scene: torch.Tensor) -> None:
        """Record the episodes that end in ``done`` with their final scene."""
        for name, value in task.errors(final_scene).items():
            self.errors[name] = torch.where(done, value, self.errors[name])
        self.success = torch.where(done, task.success(final_scene).float(), self.success)
        if self.bearing is not None:
            self.finished_bearing = torch.where(done, self.bearing, self.finished_bearing)
        self.mean_reward = torch.where(done, self.reward_sum / self.steps.clamp_min(1), self.mean_reward)
        self.finished = torch.where(done, torch.ones_like(self.finished), self.finished)
        self.reward_sum.masked_fill_(done, 0.0)
        self.steps.masked_fill_(done, 0.0)

    def clear(self) -> None:
        """Forget every finished and running episode (the next ones are counted from the present step)."""
        for value in (self.success, self.finished, self.mean_reward, self.reward_sum, self.steps,
                      *self.errors.values()):
            value.zero_()

    def log(self) -> dict[str, torch.Tensor]:
        """Means over the worlds' last finished episodes (NaN until one has finished)."""
        count = self.finished.sum()
        mean = lambda x: (x * self.finished).sum() / count  # noqa: E731
        out = {"Task/success_rate": mean(self.success), "Task/mean_reward_per_step": mean(self.mean_reward)}
        out.update({f"Task/final_{name}": mean(value) for name, value in self.errors.items()})
        if self.bearing is not None:  # per sector: NaN until an episode toward it has finished
            for i, sector in enumerate(COMPASS_SECTORS):
                here = self.finished * (self.finished_bearing == i).float()
                out[f"Task/success_by_bearing/{sector}"] = (self.success * here).sum() / here.sum()
        return out


class _TaskState:
    """A task on a wrapped env: its goals, each world's distance to its goal, and the episode outcomes."""

    def __init__(self, env, task: GoalTask) -> None:
        self.task = task
        self.group = env.unwrapped.discovery_group
        scene = env.get_observations()[self.group]
        names = tuple(task.errors(scene).keys())
        self.outcomes = _EpisodeOutcomes(env.num_envs, torch.device(env.device), names)
        task.resample(scene)
        self.outcomes.start(task.planar_offset(scene))
        self.distance = task.distance(scene)
        """d(s_t, g) of every world's current state: the ``progress`` reward's starting point."""

    def redraw(self, scene: torch.Tensor, mask: torch.Tensor | None) -> None:
        """New goals where ``mask`` (all when ``None``), and the distance from ``scene`` to them."""
        self.task.resample(scene, mask)
        self.outcomes.start(self.task.planar_offset(scene), mask)
        d = self.task.distance(scene)
        self.distance = d if mask is None else torch.where(mask, d, self.distance)

    def after_step(self, next_scene: torch.Tensor, done: torch.Tensor, scene: torch.Tensor,
                   live: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Score one control step: (training reward, distance after it). ``next_scene`` is s_{t+1} before any
        reset, ``scene`` the observation after it; episodes ending in ``done`` are recorded and redrawn. Only
        ``live`` worlds (all when ``None``) count for the outcomes."""
        d_after = self.task.distance(next_scene)
        reward = self.task.reward(self.distance, d_after)
        self.outcomes.accumulate(d_after, live)
        ended = done if live is None else done & live
        self.outcomes.end(ended, self.task, next_scene)
        self.distance = d_after
        self.redraw(scene, done)  # every reset world starts its next episode with a new goal
        return reward, d_after


class TaskConditionedEnv(ConditionedEnv):
    """The scene with a task: each control step's reward comes from the distance to the episode's goal.

    Observation groups as :class:`~safe_skills.envs.wrapper.ConditionedEnv` makes them, with the goal's
    observation as the condition: ``skill`` is the goal view, the vector the policy is conditioned on, which
    is what SASD's safety critic update needs for a'. A reset draws new goals for the worlds reset.
    """

    def __init__(self, env, task: GoalTask, reward_scale: float = 1.0) -> None:
        super().__init__(env)
        self.task = task
        self.reward_scale = float(reward_scale)
        self._state = _TaskState(env, task)
        self.outcomes = self._state.outcomes
        self._obs = self._compose(env.get_observations())

    def _condition(self, env_obs: TensorDict) -> torch.Tensor:
        return self.task.observe(env_obs[self._state.group])

    def _on_reset(self, env_obs: TensorDict, mask: torch.Tensor | None) -> None:
        self._state.redraw(env_obs[self._state.group], mask)

    def step(self, actions: torch.Tensor):
        """One control step; the reward is built from d(s_{t+1}, g) before any reset."""
        env_obs, _, dones, extras = self.env.step(actions)
        self._with_next_discovery(extras)
        group = self._state.group
        reward, distance = self._state.after_step(extras[f"next_{group}"], dones.to(torch.bool), env_obs[group])
        extras["log"] = {**extras.get("log", {}), **self.outcomes.log(), "Task/step_reward": -distance.mean()}
        self._obs = self._compose(env_obs)
        return self._obs, reward * self.reward_scale, dones, extras


def _unit_tangent(z_from: torch.Tensor, z_to: torch.Tensor, cos: torch.Tensor) -> torch.Tensor:
    """(N, d) unit vectors orthogonal to ``z_from``, on the great circle from it toward ``z_to`` (for ``z_to`` =
    -``z_from``, toward the axis least aligned with ``z_from``)."""
    toward = z_to - cos * z_from
    axis = torch.nn.functional.one_hot(z_from.abs().argmin(-1), z_from.shape[-1]).to(z_from.dtype)
    toward = torch.where(toward.norm(dim=-1, keepdim=True) < 1e-3, axis, toward)  # (nearly) antipodal: any axis
    toward = toward - (toward * z_from).sum(-1, keepdim=True) * z_from  # orthogonal to z_from, once more exactly
    return toward / toward.norm(dim=-1, keepdim=True).clamp_min(1e-8)


def turn_at_most(z_from: torch.Tensor, z_to: torch.Tensor, max_angle: float, free: torch.Tensor) -> torch.Tensor:
    """(N, d) unit skills: ``z_to`` where it lies within ``max_angle`` (rad) of ``z_from`` or where ``free``; else the
    unit vector ``max_angle`` from ``z_from`` on the great circle toward ``z_to`` (for ``z_to = -z_from``, toward the
    axis least aligned with ``z_from``)."""
    if z_from.shape[-1] < 2:
        raise ValueError("a limit on the switch angle needs skills of at least 2 dimensions")
    cos = (z_from * z_to).sum(-1, keepdim=True).clamp(-1.0, 1.0)
    too_far = (cos < math.cos(max_angle)) & ~free.unsqueeze(-1)
    turned = math.cos(max_angle) * z_from + math.sin(max_angle) * _unit_tangent(z_from, z_to, cos)
    turned = turned / turned.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    return torch.where(too_far, turned, z_to)


def along_great_circle(z_from: torch.Tensor, z_to: torch.Tensor, fraction: float) -> torch.Tensor:
    """(N, d) unit skills ``fraction`` of the way from ``z_from`` to ``z_to`` on the great circle through them
    (0: ``z_from``, 1: ``z_to``; for ``z_to = -z_from`` through the axis least aligned with ``z_from``)."""
    if z_from.shape[-1] < 2:
        raise ValueError("a blend between skills needs skills of at least 2 dimensions")
    cos = (z_from * z_to).sum(-1, keepdim=True).clamp(-1.0, 1.0)
    sin = (z_to - cos * z_from).norm(dim=-1, keepdim=True)
    angle = torch.atan2(sin, cos) * float(fraction)  # exact at 0 and pi, where acos(cos) is not in float32
    blended = torch.cos(angle) * z_from + torch.sin(angle) * _unit_tangent(z_from, z_to, cos)
    return blended / blended.norm(dim=-1, keepdim=True).clamp_min(1e-8)


class HierarchicalSkillEnv(VecEnvWrapper):
    """The task policy's env: an action is a skill, executed for n steps by the frozen skill policy.

    ``step(action)`` normalises the action onto the skill hypersphere, z = a / ||a||, runs n control steps
    with a_t = pi(s_t, z) and returns reward_scale times the sum of the n task rewards. A world whose
    episode ends during the n steps reports done for this high-level step; its reward stops there (with
    T a multiple of n only a fault ends an episode between skill boundaries).

    With ``proposals`` the policy's observation ends with a proposed skill z_p (d values) and an action corrects it,
    z = normalise(z_p + a): the proposals come from :attr:`skill_prior` (an object with ``propose(env_obs, task,
    in_use)``, e.g. the learned goal-to-skill map), zero until one is set.

    With ``hold_within`` > 0, a world whose scene is within that fraction of the task's tolerance at the start of a
    high-level step runs no skill during it: the env holds it where it is at the first such boundary (the env's
    ``hold_anchor``, e.g. AMBIDEX's posture, and at every control step ``hold_actions(anchor)``: there the posture
    target, on the point mass a PD law on the anchor's position), and keeps that hold over the next boundaries for
    as long as it stays within. With ``hold_check`` ``step`` a world is also held from the control step its scene
    comes within, in the middle of a skill (``boundary``: only at skill boundaries). The share of held worlds is
    logged as ``Task/held_share``.

    With ``max_switch_angle`` < 180 a chosen skill farther than that from the skill in use is turned toward it to
    that angle (:func:`turn_at_most`); with ``switch_blend_steps`` m > 0 the first m control steps of a new skill run
    on skills along the great circle from the one in use to it, (k + 1) / (m + 1) of the way at step k, so the arm's
    equilibrium is not stepped at once. A world's first skill of an episode that began at a skill boundary, and its
    first after a hold that lasted to a boundary, are free of both.
    """

    def __init__(self, env, skills: FrozenSkills, task: GoalTask, steps_per_skill: int,
                 reward_scale: float = 1.0, stochastic_skills: bool = False, proposals: bool = False,
                 hold_within: float = 0.0, hold_check: str = "boundary", max_switch_angle: float = 180.0,
                 switch_blend_steps: int = 0) -> None:
        if not (0.0 < max_switch_angle <= 180.0):
            raise ValueError(f"max_switch_angle={max_switch_angle!r}: expected degrees in (0, 180] (180: off)")
        if max_switch_angle < 180.0 and skills.skill_dim < 2:
            raise ValueError(f"task.max_switch_angle={max_switch_angle:g} needs skills of at least 2 dimensions "
                             f"(these have {skills.skill_dim}): leave it at 180")
        if not (isinstance(switch_blend_steps, int) and not isinstance(switch_blend_steps, bool)
                and 0 <= switch_blend_steps < steps_per_skill):
            raise ValueError(f"task.switch_blend_steps={switch_blend_steps!r}: expected an integer in [0, n) with n = "
                             f"{steps_per_skill} (task.steps_per_skill; 0: off), so the chosen skill runs at last")
        if switch_blend_steps > 0 and skills.skill_dim < 2:
            raise ValueError(f"task.switch_blend_steps={switch_blend_steps} needs skills of at least 2 dimensions "
                             f"(these have {skills.skill_dim}): leave it at 0")
        if steps_per_skill < 1 or steps_per_skill > env.max_episode_length:
            raise ValueError(f"steps_per_skill={steps_per_skill} must be in [1, T={env.max_episode_length}]")
        if not (0.0 <= hold_within <= 1.0):
            raise ValueError(f"hold_within={hold_within!r}: expected a fraction of the tolerance in [0, 1]")
        if hold_within > 0 and not getattr(env.unwrapped, "can_hold", False):
            raise ValueError("task.hold_within > 0 needs an env with an action that holds the robot still "
                             "(AMBIDEX with env.action.type=impedance, or the point mass); this env has none")
        if hold_check not in HOLD_CHECKS:
            raise ValueError(f"hold_check={hold_check!r}: expected one of {', '.join(HOLD_CHECKS)}")
        super().__init__(env, num_actions=skills.skill_dim,
                         max_episode_length=-(-env.max_episode_length // int(steps_per_skill)))
        self.skills, self.task = skills, task
        self.steps_per_skill = int(steps_per_skill)
        self.reward_scale = float(reward_scale)
        self.stochastic_skills = stochastic_skills
        dev = torch.device(self.device)
        self._episode_length = torch.zeros(self.num_envs, dtype=torch.long, device=dev)
        self._state = _TaskState(env, task)
        self.outcomes = self._state.outcomes
        self.proposals = bool(proposals)
        self.skill_prior = None
        self._proposal = torch.zeros(self.num_envs, skills.skill_dim, device=dev)
        self._in_use: torch.Tensor | None = None
        self.hold_within = float(hold_within)
        self.hold_every_step = hold_check == "step"
        self._hold_anchor: torch.Tensor | None = None
        """What each held world's hold keeps (the env's ``hold_anchor`` when the hold began)."""
        self._was_held = torch.zeros(self.num_envs, dtype=torch.bool, device=dev)
        self.max_switch_angle = float(max_switch_angle)
        self.switch_blend_steps = int(switch_blend_steps)
        self._switch_free = torch.ones(self.num_envs, dtype=torch.bool, device=dev)
        """Worlds whose next skill may be any (a new episode, or a robot held still): no turn limit, no blend."""
        self._obs = self._compose(env.get_observations())

    def set_skill_prior(self, prior) -> None:
        """Propose skills with ``prior`` from now on (``proposals`` must be on); the observation is recomposed."""
        if not self.proposals:
            raise ValueError("this env was built without proposals: its policy would not see them")
        self.skill_prior = prior
        self._obs = self._compose(self.env.get_observations())

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """High-level steps (skills) taken in each world's running episode."""
        return self._episode_length

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self._episode_length = value

    def _compose(self, env_obs: TensorDict) -> TensorDict:
        """Only ``policy`` = [state, goal view] (and the proposed skill, with ``proposals``)."""
        goal = self.task.observe(env_obs[self._state.group])
        parts = [env_obs["policy"], goal]
        if self.proposals:
            if self.skill_prior is not None:
                self._proposal = self.skill_prior.propose(env_obs, self.task, self._in_use)
            parts.append(self._proposal)
        return TensorDict({"policy": torch.cat(parts, dim=-1)}, batch_size=[self.num_envs], device=self.device)

    def _on_reset(self, env_obs: TensorDict, mask: torch.Tensor | None) -> None:
        self._state.redraw(env_obs[self._state.group], mask)
        if mask is None:
            self.episode_length_buf.zero_()
            self._was_held.zero_()
            self._switch_free.fill_(True)
        else:
            self.episode_length_buf.masked_fill_(mask, 0)
            self._was_held.masked_fill_(mask, False)
            self._switch_free |= mask

    def _holds(self, scene: torch.Tensor) -> torch.Tensor:
        """(N,) bool, the worlds that hold during this high-level step (within ``hold_within`` of their goal); a hold
        that starts now is anchored where the world is, one that goes on keeps its anchor."""
        held = self.task.success(scene, self.hold_within)
        now = self.env.unwrapped.hold_anchor()
        anchor = now if self._hold_anchor is None else self._hold_anchor
        self._hold_anchor = torch.where((held & ~self._was_held).unsqueeze(-1), now, anchor)
        return held

    def step(self, actions: torch.Tensor):
        """Hold z = a / ||a|| (with proposals: normalise(z_p + a)) for n control steps of the frozen skill policy;
        sum the task rewards."""
        if self.proposals:
            actions = self._proposal + actions
        z = actions / actions.norm(dim=-1, keepdim=True).clamp_min(1e-8)
        if self.max_switch_angle < 180.0 and self._in_use is not None:
            z = turn_at_most(self._in_use, z, math.radians(self.max_switch_angle), free=self._switch_free)
        blend_from = self._in_use if self.switch_blend_steps > 0 else None
        blend_free = self._switch_free.unsqueeze(-1)
        self._in_use = z
        dev = torch.device(self.device)
        total = torch.zeros(self.num_envs, device=dev)
        distance_sum = torch.zeros(self.num_envs, device=dev)
        ended = torch.zeros(self.num_envs, dtype=torch.bool, device=dev)
        timed_out = torch.zeros(self.num_envs, dtype=torch.bool, device=dev)
        env_obs = self.env.get_observations()
        group = self._state.group
        held = self._holds(env_obs[group]) if self.hold_within > 0 else None
        extras: dict = {}
        still_at_end = torch.zeros(self.num_envs, dtype=torch.bool, device=dev)
        for k in range(self.steps_per_skill):
            z_k = z
            if blend_from is not None and k < self.switch_blend_steps:  # on the way from the skill in use to z
                fraction = (k + 1) / (self.switch_blend_steps + 1)
                z_k = torch.where(blend_free, z, along_great_circle(blend_from, z, fraction))
            low_action = self.skills.act(env_obs["policy"], z_k, stochastic=self.stochastic_skills)
            if held is not None:
                hold = self.env.unwrapped.hold_actions(self._hold_anchor)
                low_action = torch.where((held & ~ended).unsqueeze(-1), hold, low_action)
            env_obs, _, dones, extras = self.env.step(low_action)
            done = dones.to(torch.bool)
            if k == self.steps_per_skill - 1:  # the robot is still, or a fresh episode begins: the next skill is free
                still_at_end = done | ((held & ~ended) if held is not None else still_at_end)
            live = ~ended
            reward, distance = self._state.after_step(extras[f"next_{group}"], done, env_obs[group], live)
            total += reward * live
            distance_sum += distance
            timed_out |= done & live & extras["time_outs"].to(torch.bool)
            ended |= done
            if held is not None and self.hold_every_step:  # held from the control step the goal is reached
                reached = self.task.success(env_obs[group], self.hold_within) & ~held & ~ended
                self._hold_anchor = torch.where(reached.unsqueeze(-1), self.env.unwrapped.hold_anchor(),
                                                self._hold_anchor)
                held = held | reached
        self.episode_length_buf += 1
        self.episode_length_buf.masked_fill_(ended, 0)
        if held is not None:
            self._was_held = held & ~ended
        # free: a new episode from the next step on, or a robot held during this step's last control step (a world
        # whose episode ended earlier in this step has the rest of this skill in its new one: still limited)
        self._switch_free = still_at_end
        self._obs = self._compose(env_obs)
        log = {**extras.get("log", {}), **self.outcomes.log(),
               "Task/step_reward": -distance_sum.mean() / self.steps_per_skill}
        if held is not None:
            log["Task/held_share"] = held.float().mean()
        out_extras = {"time_outs": timed_out, "log": log}
        return self._obs, total * self.reward_scale, ended, out_extras
