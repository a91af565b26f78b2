"""The learned goal-to-skill map in HRL: omega's teacher (``algo.goal_map.use=imitate``) or its prior (``residual``).

PPO from a random omega(z|s,g) has to find which skill carries the box toward a goal from the rewards alone. The
learned goal-to-skill map (:mod:`safe_skills.skills.goal_to_skill`) finds such skills by planning with a forward
model of the frozen skills' outcomes, fitted on what they do in the simulator. Both uses first record the skills'
outcomes and fit the map, as ``safe-skills eval`` does, with the task's own goals to practise; then

- ``imitate``: the map teaches omega before PPO starts, by DAgger: for ``rounds`` rounds of ``steps`` control steps
  in every world, at each high-level step the map labels the state with the skill it would choose; the first round
  acts with the map, later ones with omega's mean (the states omega itself leads to); after each round omega's mean
  is regressed onto every label so far; omega's std is set to ``std`` and PPO goes on;
- ``residual``: at every high-level step the map proposes a skill z_map; omega sees it beside [state, goal] and its
  action a corrects it, z = normalise(z_map + a); omega starts with a = 0 (its mean head zeroed) and std ``std``,
  so PPO starts from the map's own success and learns where to depart from it. The map is part of the policy: it is
  saved in the run's checkpoints and restored on resume.

PPO trains on the task reward alone (no safety term) in both. Every control step the map's recording, its practice
and the DAgger rounds take counts in the run's env steps, so curves and budgets stay comparable with runs from
scratch.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Callable

import torch
from omegaconf import DictConfig, OmegaConf

from safe_skills.config_utils import ConfigError, from_mapping, require
from safe_skills.evaluation.skill_outcomes import (BOX_FEATURES, POINT_FEATURES, GoalFeatures, PracticeGoals,
                                                   box_goal_scale, learn_goal_to_skill)
from safe_skills.skills.goal_to_skill import GoalSkillSelector, GoalToSkillCfg, SkillOutcomeModel
from safe_skills.tasks.box_tasks import BoxTask
from safe_skills.tasks.goal_task import GoalTask


USES = ("none", "imitate", "residual")


@dataclass
class GoalMapCfg:
    """Settings of ``algo.goal_map`` (the map's own under ``learned``, as ``eval.goal.learned``)."""

    use: str = "none"
    """``none``: PPO from a random omega (the paper's); ``imitate``: DAgger from the map first; ``residual``: omega
    corrects the map's proposal at every high-level step."""
    rounds: int = 3
    """imitate: DAgger rounds; the first acts with the map, the later ones with omega's mean."""
    steps: int | None = None
    """Control steps per world recorded for the map, and per DAgger round (null: the task's horizon T)."""
    epochs: int = 40
    """imitate: passes over all labels after each round."""
    batch_size: int = 512
    learning_rate: float = 1e-3
    std: float = 0.3
    """omega's action std when PPO starts (imitate: its mean has about unit norm; residual: a correction of a unit
    proposal)."""
    replan_every: int | None = None
    """Control steps the map holds a skill while it practises (null: the task's n, as omega)."""
    value_warmup: int = 10
    """PPO's first this many iterations update the value function only, omega frozen (its start is worth keeping
    until the critic can tell better from worse)."""
    kl_coef: float = 1.0
    """residual: PPO's loss adds kl_coef x KL(omega(.|s) || the map with omega's noise) = kl_coef x |mu / sigma|^2 / 2,
    which keeps omega's correction near the map unless the advantages pay for it
    (:mod:`safe_skills.algorithms.residual_ppo`); 0: PPO as it is."""

    def __post_init__(self) -> None:
        key = "algo.goal_map"
        require(self.use in USES, f"{key}.use", self.use, ", ".join(USES))
        require(self.rounds >= 1, f"{key}.rounds", self.rounds, "an integer >= 1")
        require(self.steps is None or self.steps >= 1, f"{key}.steps", self.steps, "an integer >= 1 or null")
        require(self.epochs >= 1, f"{key}.epochs", self.epochs, "an integer >= 1")
        require(self.batch_size >= 1, f"{key}.batch_size", self.batch_size, "an integer >= 1")
        require(self.learning_rate > 0, f"{key}.learning_rate", self.learning_rate, "a number > 0")
        require(self.std > 0, f"{key}.std", self.std, "a number > 0")
        require(self.replan_every is None or self.replan_every >= 1, f"{key}.replan_every", self.replan_every,
                "an integer >= 1 or null")
        require(self.value_warmup >= 0, f"{key}.value_warmup", self.value_warmup, "an integer >= 0")
        require(math.isfinite(self.kl_coef) and self.kl_coef >= 0, f"{key}.kl_coef", self.kl_coef, "a number >= 0")


def goal_map_settings(mapping: Any) -> tuple[GoalMapCfg, GoalToSkillCfg]:
    """The checked ``algo.goal_map`` section and its ``learned`` map settings."""
    if isinstance(mapping, DictConfig):
        mapping = OmegaConf.to_container(mapping, resolve=True)
    section = dict(mapping or {})
    learned = dict(section.pop("learned", None) or {})
    if "practice_replan_every" in learned:
        raise ConfigError("algo.goal_map.learned.practice_replan_every is not used here: set "
                          "algo.goal_map.replan_every (null: the task's n)")
    cfg = from_mapping(GoalMapCfg, section, "algo.goal_map")
    try:
        map_cfg = from_mapping(GoalToSkillCfg, learned, "algo.goal_map.learned")
    except ConfigError as err:  # GoalToSkillCfg's own checks name eval's section, where it is read too
        raise ConfigError(str(err).replace("eval.goal.learned", "algo.goal_map.learned")) from None
    return cfg, map_cfg


@dataclass
class TaskGoalView:
    """What the map needs of a task: the features it plans on, their units and the goals' features."""

    features: GoalFeatures
    scale: torch.Tensor
    """(F,) the unit of each feature's error in the map's cost (0: the feature does not count)."""
    goal_features: Callable[[GoalTask], torch.Tensor]
    """(N, F) the features of a task's present goals."""


def task_goal_view(task: GoalTask, device: torch.device | str, rotation_weight: float = 1.0) -> TaskGoalView:
    """The map's view of ``task``: a box task plans on the box's x, y and yaw (position: x, y in units of the
    position tolerance; orientation: the yaw in units of the rotation tolerance; pose: both, the yaw's unit
    divided by ``rotation_weight``), the testbed's reach on the point's x, y in units of its tolerance."""
    cfg = task.cfg
    if isinstance(task, BoxTask):
        scale = box_goal_scale(task.name, cfg.position_tolerance, cfg.rotation_tolerance, rotation_weight, device)
        return TaskGoalView(BOX_FEATURES, scale, lambda t: BOX_FEATURES.read(t.goal))
    if task.name == "reach":
        tol = float(cfg.tolerance)
        return TaskGoalView(POINT_FEATURES, torch.tensor([tol, tol], device=device),
                            lambda t: POINT_FEATURES.read(t.goal))
    raise ConfigError(f"algo.goal_map is not available for task={task.name}")


class GoalMapPrior:
    """The map as a proposer of skills for a hierarchical env: at each high-level step, the skill the map would choose
    for every world's state and present goal, to be held ``hold`` control steps."""

    def __init__(self, selector: GoalSkillSelector, view: TaskGoalView, hold: int) -> None:
        self.selector, self.view, self.hold = selector, view, int(hold)
        self.skill_dim = selector.skill_dim
        self._angular = view.features.angular_mask(selector.device)

    @torch.no_grad()
    def propose(self, env_obs, task: GoalTask, in_use: torch.Tensor | None = None) -> torch.Tensor:
        """(N, d) the map's skill for the scene's observation ``env_obs`` and ``task``'s goals (``in_use``, the skill
        each world holds now, is one of the candidates)."""
        return self.selector.choose(env_obs["policy"], self.view.features.read(env_obs[self.view.features.group]),
                                    self.view.goal_features(task), self.view.scale, self._angular, in_use=in_use,
                                    hold=self.hold)

    def state_dict(self) -> dict:
        """The forward model's weights and shape and the selector's settings: what a checkpoint keeps."""
        model, sel = self.selector.model, self.selector
        return {**model.to_state(), "candidates": sel.num_candidates, "plan_depth": sel.plan_depth,
                "later_candidates": sel.later_candidates, "path_cost": sel.path_cost,
                "settle_within": sel.settle_within}

    @classmethod
    def from_state(cls, state: dict, view: TaskGoalView, hold: int, device: torch.device | str,
                   seed: int = 0) -> GoalMapPrior:
        """The prior :meth:`state_dict` describes, on ``device``."""
        model = SkillOutcomeModel.from_state(state, device)
        selector = GoalSkillSelector(model, int(state["skill_dim"]), int(state["candidates"]), device, seed=seed,
                                     plan_depth=int(state["plan_depth"]),
                                     later_candidates=int(state["later_candidates"]), path_cost=str(state["path_cost"]),
                                     settle_within=float(state.get("settle_within", 0.0)))
        return cls(selector, view, hold)


def _practice_goals(task: GoalTask, view: TaskGoalView, seed: int) -> PracticeGoals:
    """Goals drawn as ``task`` draws them (other draws), for the map's practice round(s)."""
    twin = type(task)(task.cfg, task.num_envs, task.device, seed=seed)

    def draw(obs) -> torch.Tensor:
        twin.resample(obs[view.features.group])
        return view.goal_features(twin)

    return PracticeGoals(draw, view.scale)


def fit_goal_map(env, cfg: GoalMapCfg, map_cfg: GoalToSkillCfg, *, seed: int,
                 log: Callable[[str], None] | None = None) -> tuple[GoalMapPrior, dict]:
    """Record the frozen skills of the hierarchical ``env`` in its scene and fit the map, practising on the task's
    goals; returns the map as a prior and a report (its fit, the env steps it took). The env is reset after."""
    t0 = time.perf_counter()
    base, n = env.env, env.steps_per_skill
    view = task_goal_view(env.task, env.device, map_cfg.rotation_weight)
    map_cfg = replace(map_cfg, practice_replan_every=int(cfg.replan_every or n))
    record_steps = int(map_cfg.steps or cfg.steps or base.max_episode_length)
    selector, fit = learn_goal_to_skill(base, env.skills, view.features, map_cfg, steps=record_steps, seed=seed + 31,
                                        practice=_practice_goals(env.task, view, seed + 7919), log=log)
    env.reset()
    used = record_steps * (1 + map_cfg.practice_rounds) * env.num_envs
    return GoalMapPrior(selector, view, n), {"env_steps": used, "seconds": round(time.perf_counter() - t0, 1),
                                             "record_steps_per_world": record_steps, **fit.as_dict()}


def close_pre_ppo_episodes(safety) -> float | None:
    """The safety rate over each world's last episode finished before PPO (the map's recording and practice, the
    DAgger rounds: not omega's), then forgotten (``safety`` is the env's ``EpisodeSafetyStats``), so that the run's
    logged ``Safety/safety_rate`` is over omega's own episodes from its first iteration (NaN until they finish).
    None when no episode finished."""
    rate = float(safety.recent_episode_stats()["Safety/safety_rate"])
    safety.clear_recent()
    return rate if math.isfinite(rate) else None


def _finished_success(env) -> tuple[float, int]:
    """Success rate over the episodes that finished since the outcomes were last cleared, and their count."""
    finished = env.outcomes.finished
    count = int(finished.sum())
    return (float((env.outcomes.success * finished).sum()) / count if count else float("nan")), count


def fit_policy_mean(actor, observations: torch.Tensor, labels: torch.Tensor, cfg: GoalMapCfg,
                    seed: int) -> float:
    """Regress omega's mean (rsl-rl-lib's MLPModel ``actor``, observation group ``policy``) onto the map's skills
    ``labels`` (M, d) at ``observations`` (M, O), through its input normaliser as it stands. Returns the mean cosine
    between omega's mean and the labels after the fit."""
    from tensordict import TensorDict

    gen = torch.Generator(device="cpu").manual_seed(int(seed) + 777)
    optimiser = torch.optim.Adam(actor.mlp.parameters(), lr=cfg.learning_rate)
    m = observations.shape[0]
    for _ in range(cfg.epochs):
        order = torch.randperm(m, generator=gen).to(observations.device)
        for start in range(0, m, cfg.batch_size):
            idx = order[start: start + cfg.batch_size]
            mean = actor.mlp(actor.obs_normalizer(observations[idx]))
            loss = (mean - labels[idx]).pow(2).sum(-1).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    with torch.no_grad():
        mean = actor(TensorDict({"policy": observations}, batch_size=[m]))
        return float(torch.nn.functional.cosine_similarity(mean, labels, dim=-1).mean())


def set_policy_std(actor, std: float) -> None:
    """omega's Gaussian std to ``std`` in every action dimension (scalar or log parametrisation)."""
    dist = actor.distribution
    with torch.no_grad():
        if getattr(dist, "std_type", "scalar") == "log":
            dist.log_std_param.fill_(float(torch.log(torch.tensor(std))))
        else:
            dist.std_param.fill_(std)


def start_residual(actor, std: float) -> None:
    """omega's mean head zeroed (its first corrections are 0: it acts as the map does) and its std ``std``."""
    last = [layer for layer in actor.mlp if isinstance(layer, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
    set_policy_std(actor, std)


@torch.no_grad()
def _dagger_round(env, actor, prior: GoalMapPrior, high_steps: int, *, act_with_map: bool
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """``high_steps`` skills in every world of the hierarchical ``env``; returns omega's observations and the map's
    labels (high_steps * N rows). Acts with the map's skills or omega's mean."""
    obs_rows, labels = [], []
    obs = env.get_observations()
    for _ in range(high_steps):
        label = prior.propose(env.env.get_observations(), env.task)
        obs_rows.append(obs["policy"].clone())
        labels.append(label)
        obs, _, _, _ = env.step(label if act_with_map else actor(obs))
    return torch.cat(obs_rows), torch.cat(labels)


def imitate_goal_map(env, actor, prior: GoalMapPrior, cfg: GoalMapCfg, *, seed: int, critic=None,
                     log: Callable[[str], None] | None = None) -> dict:
    """Start ``actor`` (omega) from the map by DAgger (module docstring); ``critic``'s input normaliser, when given,
    sees the same observations. Returns each round's success and fit, and the env steps the rounds took; the env is
    reset at the end, its episode outcomes cleared."""
    from tensordict import TensorDict

    say = log or (lambda line: None)
    t0 = time.perf_counter()
    n, num = env.steps_per_skill, env.num_envs
    high_steps = max(1, -(-int(cfg.steps or env.env.max_episode_length) // n))
    observations, labels, rounds = [], [], []
    for r in range(cfg.rounds):
        env.outcomes.clear()
        who = "the map" if r == 0 else "omega's mean"
        say(f"imitation round {r + 1}/{cfg.rounds}: {high_steps} skills of n = {n} per world, acting with {who} "
            f"({time.perf_counter() - t0:.0f} s in)")
        obs, lab = _dagger_round(env, actor, prior, high_steps, act_with_map=r == 0)
        success, episodes = _finished_success(env)
        observations.append(obs)
        labels.append(lab)
        seen = TensorDict({"policy": obs}, batch_size=[obs.shape[0]])
        for model in (actor, critic) if critic is not None else (actor,):
            model.update_normalization(seen)
        cosine = fit_policy_mean(actor, torch.cat(observations), torch.cat(labels), cfg, seed + r)
        rounds.append({"acting": "map" if r == 0 else "policy", "success": success, "episodes": episodes,
                       "labels": int(sum(o.shape[0] for o in observations)), "fit_cosine": round(cosine, 3)})
        say(f"imitation round {r + 1}/{cfg.rounds}: success of {who} {success:.3f} over {episodes} episodes; "
            f"omega's mean fitted to {rounds[-1]['labels']:,} labels, mean cosine {cosine:.3f}")
    set_policy_std(actor, cfg.std)
    env.reset()
    env.outcomes.clear()
    return {"env_steps": cfg.rounds * high_steps * n * num, "seconds": round(time.perf_counter() - t0, 1),
            "rounds": rounds}
