"""``safe-skills hrl``: a downstream task on frozen skills (HRL), or the flat SafeRL baseline."""

from __future__ import annotations

import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from safe_skills.commands import report
from safe_skills.commands.common import (check_device, check_env_config, check_seed, env_name, make_env,
                                        resolve_device, resume_differences, seed_everything, warn_resume_changes)
from safe_skills.commands.threads import apply_threads, check_threads, threads_note
from safe_skills.config_utils import ConfigError, check_finite_config, require
from safe_skills.runners.budget import ENV_STEPS, ITERATIONS, TrainingBudget, check_budget_settings
from safe_skills.runners.checkpoints import (KEYS_ADDED_LATER, CheckpointError, flatten_config,
                                              with_keys_added_later)

ALGOS = ("hrl", "saferl")

SAFERL_TASK_KEYS = ("num_steps_per_env", "reward_scale", "policy", "value")
"""Keys of ``algo=saferl`` that belong to this command (the rollout length, the task reward's scale, the networks),
not to the SASD algorithm it runs."""

RESUME_SECTIONS = ("env", "sim", "safety", "task", "algo")
"""Settings that define the environment, the task or the learner: a resume must keep them."""

SKILL_CONTROL_KEYS = ("env.action", "env.decimation", "sim.physics_hz",  # AMBIDEX: the action law, the control rate
                      "env.control_dt", "env.substeps", "env.force_gain", "env.damping")  # the point mass's
"""Settings that say what a skill's action does: the downstream env takes them from the skills' checkpoint."""


def with_skill_control(cfg: DictConfig, run_config: dict) -> tuple[DictConfig, list[str]]:
    """``cfg`` with the :data:`SKILL_CONTROL_KEYS` of the skills' run config (those it has), and the list of
    ``key: this run's value -> the skills'`` that changed: skills trained under one action law are other skills under
    another, so the downstream env must apply their actions as their training did."""
    if (run_config.get("env") or {}).get("name") != OmegaConf.select(cfg, "env.name"):
        return cfg, []  # another scene: build() reports the mismatch of states and actions
    ours = [key for key in KEYS_ADDED_LATER if OmegaConf.select(cfg, key, default=None) is not None]
    theirs_flat = with_keys_added_later(flatten_config(run_config), ours)  # older skills: the law they ran
    leaves = [(key, value) for key, value in theirs_flat.items()
              if any(key == k or key.startswith(f"{k}.") for k in SKILL_CONTROL_KEYS)]
    cfg, changes = cfg.copy(), []
    with open_dict(cfg):
        for key, theirs in leaves:
            ours = OmegaConf.select(cfg, key, default=None)
            if ours != theirs:
                changes.append(f"{key}: {ours!r} -> {theirs!r}")
                OmegaConf.update(cfg, key, theirs, merge=False)
    return cfg, changes


def with_hold_within(cfg: DictConfig) -> DictConfig:
    """``cfg`` with ``task.hold_within`` decided: where it is null, the method's default
    (:data:`~safe_skills.tasks.goal_task.HRL_HOLD_WITHIN`, 1.0, for HRL on skills whose action law can hold the robot
    still, 0 for SafeRL and for raw-torque skills), so that the run's config, its checkpoints and a resume's
    comparison all name the value the run uses. An explicit hold that the method or the action law cannot do is a
    :class:`ConfigError`. Call it on a config that has the skills' action law (:func:`with_skill_control`)."""
    from safe_skills.envs.factory import env_can_hold
    from safe_skills.tasks.goal_task import HRL_HOLD_WITHIN
    from safe_skills.tasks.registry import task_settings

    hrl = cfg.algo.get("name") == "hrl"
    value = task_settings(cfg.task, env_name(cfg)).hold_within  # checked: null or a number in [0, 1]
    if value is not None and value > 0:
        if not hrl:
            raise ConfigError(f"task.hold_within={value} holds the robot at skill boundaries: only HRL has them "
                              f"(algo=hrl); the flat SafeRL policy acts every control step: set it to 0 (or null)")
        if not env_can_hold(cfg):
            raise ConfigError(f"task.hold_within={value}: env.action.type={OmegaConf.select(cfg, 'env.action.type')} "
                              f"(the skills' action law) has no action that holds the robot still: only the "
                              f"impedance law has; set task.hold_within=0")
        return cfg
    if value is None:
        cfg = cfg.copy()
        with open_dict(cfg):
            cfg.task.hold_within = HRL_HOLD_WITHIN if hrl and env_can_hold(cfg) else 0.0
    return cfg


SWITCH_KEYS = {"max_switch_angle": (180.0, "limits"), "switch_blend_steps": (0, "blends")}
"""HRL's task keys on skill switches: the value that turns each off, and what it does to a switch."""


def check_switch_settings(cfg: DictConfig, ckpt) -> None:
    """Refuse ``task.switch_blend_steps`` >= n (``task.steps_per_skill``, else the skills' n_train), and a switch
    limit or blend on 1-D skills (no great circle); ``ckpt`` is the skills' :class:`SkillCheckpoint`."""
    from safe_skills.tasks.registry import task_settings

    task_cfg = task_settings(cfg.task, env_name(cfg))
    steps_per_skill, skill_dim = int(task_cfg.steps_per_skill or ckpt.steps_per_skill), ckpt.skill_dim
    blend = int(task_cfg.switch_blend_steps)
    require(0 <= blend < steps_per_skill, "task.switch_blend_steps", blend,
            f"an integer in [0, n) with n = {steps_per_skill} control steps per skill (0: off)")
    for key, (off, _) in SWITCH_KEYS.items():
        if skill_dim < 2 and float(getattr(task_cfg, key)) != off:
            raise ConfigError(f"task.{key}={getattr(task_cfg, key)} is not allowed with skills of {skill_dim} dimension: "
                              f"it acts on the great circle between skills (leave it at {off:g})")


def validate(cfg: DictConfig) -> list[str]:
    """Every check that needs no simulator (run before the run directory is made, and by :func:`run`).
    Returns the settings that differ from the resume checkpoint's where ``resume_allow_changes`` lets them."""
    from safe_skills.tasks.registry import task_settings

    check_finite_config(cfg)
    check_device(cfg.device)
    check_seed(cfg.seed)
    check_threads(cfg.threads)
    name = cfg.algo.get("name")
    require(name in ALGOS, "algo", name, f"one of {', '.join(ALGOS)} for `safe-skills hrl`")
    check_env_config(cfg)
    task_settings(cfg.task, env_name(cfg))
    num_steps = cfg.algo.num_steps_per_env
    require(isinstance(num_steps, int) and num_steps >= 1, "algo.num_steps_per_env", num_steps, "an integer >= 1")
    for key, (off, what) in SWITCH_KEYS.items():  # HRL's: SafeRL chooses no skills
        if name == "saferl" and float(cfg.task.get(key, off)) != off:
            raise ConfigError(f"task.{key}={cfg.task[key]} is not allowed with algo=saferl: it {what} HRL's skill "
                              f"switches, and SafeRL chooses no skills (leave it at {off:g})")
    if name == "saferl":
        from safe_skills.algorithms.settings import sasd_settings

        sasd_settings(OmegaConf.to_container(cfg.algo, resolve=True), extra_keys=SAFERL_TASK_KEYS)
    elif not cfg.skills:
        raise ConfigError("skills=null is not allowed with algo=hrl: pass skills=PATH, a checkpoint of "
                          "`safe-skills train` (or algo=saferl for the flat baseline, which needs none)")
    check_budget_settings(cfg.train)
    require(isinstance(cfg.train.save_interval, int) and cfg.train.save_interval >= 1, "train.save_interval",
            cfg.train.save_interval, "an integer >= 1")
    report.check_keep_checkpoints(cfg.train.keep_checkpoints)
    report.check_log_settings(cfg)
    if name == "hrl":
        from safe_skills.algorithms.goal_map_hrl import goal_map_settings
        from safe_skills.skills.skill_policy import read_skill_checkpoint

        goal_map_settings(cfg.algo.get("goal_map"))
        ckpt = read_skill_checkpoint(cfg.skills)
        cfg, _ = with_skill_control(cfg, ckpt.run_config)
        check_switch_settings(cfg, ckpt)
    cfg = with_hold_within(cfg)
    if not cfg.resume:
        return []
    return resume_differences(cfg, RESUME_SECTIONS, ("env.num_envs",), "the environment, the task or the learner")



def task_env_config(cfg: DictConfig, task_cfg) -> DictConfig:
    """``cfg`` with the task's horizon as the env's episode length (``task.episode_length``, when set)."""
    if task_cfg.episode_length is None:
        return cfg
    cfg = cfg.copy()
    with open_dict(cfg):
        cfg.env.episode_length = int(task_cfg.episode_length)
    return cfg


def _mlp_cfg(section: dict, stochastic: bool) -> dict:
    cfg = {"class_name": "MLPModel", "hidden_dims": list(section["hidden_dims"]),
           "activation": section["activation"], "obs_normalization": True}
    if stochastic:
        cfg["distribution_cfg"] = {"class_name": "GaussianDistribution", "init_std": float(section["init_std"]),
                                   "std_type": "scalar"}
    return cfg


def build(cfg: DictConfig, run_dir: Path):
    """Env, task and runner of ``cfg`` (``algo.name`` hrl or saferl); returns (runner, env, skills or None)."""
    from safe_skills.runners.task_runner import TaskRunner
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.tasks.registry import make_task, task_settings
    from safe_skills.tasks.task_env import HierarchicalSkillEnv, TaskConditionedEnv

    skills = ckpt = None
    if cfg.algo.get("name") == "hrl":
        ckpt = read_skill_checkpoint(cfg.skills)
        cfg, control_changes = with_skill_control(cfg, ckpt.run_config)
        if control_changes:
            print("[hrl] the skills' action law, from their checkpoint: " + "; ".join(control_changes), flush=True)
        check_switch_settings(cfg, ckpt)
    cfg = with_hold_within(cfg)
    algo = OmegaConf.to_container(cfg.algo, resolve=True)
    name = algo.pop("name", None)
    task_cfg = task_settings(cfg.task, env_name(cfg))
    seed_everything(cfg.seed)
    verbose = bool(OmegaConf.select(cfg, "log.verbose", default=False))
    device = resolve_device(cfg.device, verbose)
    threads = apply_threads(cfg.threads, device)  # before the env and the networks exist
    base_env = make_env(task_env_config(cfg, task_cfg), device)
    task = make_task(task_cfg, base_env.num_envs, device, seed=int(cfg.seed))
    num_steps = int(algo.pop("num_steps_per_env"))
    policy, value = algo.pop("policy"), algo.pop("value")
    if name == "hrl":
        fp = ckpt.fingerprint
        state_dim = base_env.get_observations()["policy"].shape[-1]
        if int(fp["state_dim"]) != state_dim or int(fp["num_actions"]) != base_env.num_actions:
            raise CheckpointError(
                f"skills={cfg.skills} were trained on states of {fp['state_dim']} values and {fp['num_actions']} "
                f"actions; this scene has {state_dim} and {base_env.num_actions}")
        n = int(task_cfg.steps_per_skill or ckpt.steps_per_skill)
        require(1 <= n <= base_env.max_episode_length, "task.steps_per_skill", n,
                f"an integer in [1, env.episode_length = {base_env.max_episode_length}]")
        skills = FrozenSkills(ckpt, device)
        from safe_skills.algorithms.goal_map_hrl import goal_map_settings

        map_cfg, _ = goal_map_settings(algo.pop("goal_map", None))  # the map is fitted by run(), before PPO
        goal_map = map_cfg.use
        env = HierarchicalSkillEnv(base_env, skills, task, n, reward_scale=float(algo.pop("reward_scale")),
                                   stochastic_skills=bool(algo.pop("stochastic_skills")),
                                   proposals=goal_map == "residual", hold_within=float(task_cfg.hold_within),
                                   hold_check=task_cfg.hold_check,
                                   max_switch_angle=float(task_cfg.max_switch_angle),
                                   switch_blend_steps=int(task_cfg.switch_blend_steps))
        algorithm = {"class_name": "PPO", **algo.pop("ppo")}
        if goal_map == "residual":  # PPO with the KL of omega to the map (algo.goal_map.kl_coef)
            algorithm.update({"class_name": "safe_skills.algorithms.residual_ppo:ResidualPPO",
                              "prior_kl_coef": map_cfg.kl_coef})
        # with residual, omega's input and output mean other things: no resume across the two (None: as before it)
        identity = {"skills_fingerprint": dict(fp), "steps_per_skill": n,
                    "goal_map": "residual" if goal_map == "residual" else None}
    else:
        scale = float(algo.pop("reward_scale"))
        env = TaskConditionedEnv(base_env, task, reward_scale=scale)
        algorithm = {"class_name": "safe_skills.algorithms.sasd:SASD", **algo}  # SASD's settings, skill_discovery off
        identity = {"state_dim": int(env.state_dim)}
    train_cfg = {
        "num_steps_per_env": num_steps, "save_interval": int(cfg.train.save_interval),
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "logger": "tensorboard", "check_for_nan": False,
        "actor": _mlp_cfg(policy, True), "critic": _mlp_cfg(value, False), "algorithm": algorithm,
    }
    fingerprint = {"format": "safe-skills/hrl-1", "algo": name, "task": task_cfg.name, "goal_dim": task.goal_dim,
                   "policy_hidden_dims": list(policy["hidden_dims"]), "value_hidden_dims": list(value["hidden_dims"]),
                   **identity}
    what = f"HRL on skills {cfg.skills}" if name == "hrl" else "SafeRL (flat policy, safety critic + lambda)"
    horizon = base_env.max_episode_length
    source = "task.episode_length" if task_cfg.episode_length is not None else "env.episode_length"
    skills_per_episode = f" = {horizon / n:g} skills of n = {n}" if name == "hrl" else ""
    if name == "hrl" and task_cfg.hold_within > 0:
        where = "at skill boundaries" if task_cfg.hold_check == "boundary" else "from the control step"
        skills_per_episode += (f", holding the robot's posture {where} within {task_cfg.hold_within:g} "
                               f"of the tolerance (task.hold_within, task.hold_check)")
    elif name == "hrl":
        why = "task.hold_within=0" if getattr(base_env.unwrapped, "can_hold", False) else "raw torque has no hold action"
        skills_per_episode += f", no hold at the goal ({why})"
    if name == "hrl" and float(task_cfg.max_switch_angle) < 180.0:
        skills_per_episode += (f", each skill within {float(task_cfg.max_switch_angle):g} degrees of the one before "
                               f"(task.max_switch_angle)")
    if name == "hrl" and int(task_cfg.switch_blend_steps) > 0:
        skills_per_episode += (f", each switch blended over {int(task_cfg.switch_blend_steps) + 1} control steps "
                               f"(task.switch_blend_steps)")
    if name == "hrl" and horizon % n:
        print(f"[hrl] note: T = {horizon} is not a multiple of n = {n}: each episode's last skill runs "
              f"{horizon % n} of its {n} control steps and the rest run into the next episode (choose "
              f"task.episode_length or task.steps_per_skill so that n divides T)", flush=True)
    print(f"[hrl] task {task_cfg.name}: {what}; {base_env.num_envs} worlds on {device} ({threads_note(threads)}); "
          f"episodes of T = {horizon} "
          f"control steps ({source}){skills_per_episode}; reward {task_cfg.reward}, goal observation "
          f"{task_cfg.goal_observation}; run directory {report.shown_path(run_dir)}", flush=True)
    runner = TaskRunner(
        env, train_cfg, run_dir, device, fingerprint, run_config=OmegaConf.to_container(cfg, resolve=True),
        verbose=verbose, summary_every=OmegaConf.select(cfg, "log.summary_every", default=None),
        keep_checkpoints=OmegaConf.select(cfg, "train.keep_checkpoints", default=None),
        budget=TrainingBudget.from_config(cfg.train, default_max_iterations(device)))
    return runner, env, skills


def use_goal_map(cfg: DictConfig, runner, env, run_dir: Path) -> None:
    """``algo.goal_map``: fit the learned goal-to-skill map on the skills, then omega imitates it (``imitate``) or
    corrects its proposals (``residual``; the map is saved in the checkpoints, and taken from ``resume=``'s). The env
    steps it took count as the run's; what it did is written to ``goal_map.json`` in the run directory."""
    import json

    from safe_skills.algorithms.goal_map_hrl import (GoalMapPrior, close_pre_ppo_episodes, fit_goal_map,
                                                     goal_map_settings, imitate_goal_map, start_residual,
                                                     task_goal_view)
    from safe_skills.runners.checkpoints import load_checkpoint

    map_cfg, learned = goal_map_settings(cfg.algo.goal_map)
    say = lambda line: print(f"[hrl] goal-to-skill map: {line}", flush=True)  # noqa: E731
    runner.value_warmup_until = map_cfg.value_warmup  # iterations counted from the run's start, resumed or not

    def propose_with(prior: GoalMapPrior) -> None:  # residual: the map proposes, and every checkpoint keeps it
        env.set_skill_prior(prior)
        runner.extra_payload = lambda: {"goal_map": prior.state_dict()}

    if cfg.resume:
        if map_cfg.use == "residual":
            state = load_checkpoint(str(cfg.resume), map_location=env.device).get("goal_map")
            if state is None:
                raise CheckpointError(f"resume={cfg.resume} has no goal-to-skill map (algo.goal_map.use=residual)")
            view = task_goal_view(env.task, env.device, learned.rotation_weight)
            propose_with(GoalMapPrior.from_state(state, view, env.steps_per_skill, env.device,
                                                 seed=int(cfg.seed) + runner.completed_iterations))
            say("the map of the checkpoint proposes the skills omega corrects")
        return
    what = (f"omega imitates it for {map_cfg.rounds} DAgger round(s), then PPO" if map_cfg.use == "imitate" else
            "it proposes a skill at every high-level step and omega learns a correction, z = normalise(z_map + a)")
    kl = f", the KL to the map x {map_cfg.kl_coef:g} in PPO's loss" if map_cfg.use == "residual" else ""
    print(f"[hrl] the learned goal-to-skill map (algo.goal_map.use={map_cfg.use}): {what}; omega's std "
          f"{map_cfg.std:g}{kl}", flush=True)
    prior, report = fit_goal_map(env, map_cfg, learned, seed=int(cfg.seed), log=say)
    report = {"use": map_cfg.use, "map": report}
    if map_cfg.use == "imitate":
        report["imitation"] = imitate_goal_map(env, runner.alg.actor, prior, map_cfg, seed=int(cfg.seed),
                                               critic=runner.alg.critic, log=say)
    else:
        propose_with(prior)
        start_residual(runner.alg.actor, map_cfg.std)
    report["env_steps"] = report["map"]["env_steps"] + report.get("imitation", {}).get("env_steps", 0)
    report["safety_rate_before_ppo"] = close_pre_ppo_episodes(env.env.safety)
    runner.env_steps_before += report["env_steps"]
    (run_dir / "goal_map.json").write_text(json.dumps(report, indent=1) + "\n")
    warmup = (f", its first {map_cfg.value_warmup} iteration(s) fitting the value function only"
              if map_cfg.value_warmup else "")
    before = report["safety_rate_before_ppo"]
    before = "" if before is None else f"; safe in {before:.3f} of their last episodes (not logged as PPO's)"
    say(f"ready, {report['env_steps']:,} env steps (counted in the budget){before}; PPO starts{warmup}")


def default_max_iterations(device: str) -> int:
    """Iterations when ``train.max_iterations`` is null (and no env-step or time budget is set): 300 on CUDA,
    10 on the CPU."""
    return 300 if str(device).startswith("cuda") else 10


def run(cfg: DictConfig, run_dir: Path) -> None:
    """Train the task policy until the first budget runs out (``train.max_iterations``, ``train.max_env_steps``,
    ``train.max_minutes``); resume if asked."""
    warn_resume_changes("[hrl]", validate(cfg))
    t0 = time.perf_counter()
    runner = None
    budget = cfg.train.max_env_steps
    of_budget = f" of the {ENV_STEPS} budget of {budget:,}" if budget is not None else ""
    try:
        runner, env, _ = build(cfg, run_dir)
        if cfg.resume:
            runner.load(str(cfg.resume))
            print(f"[hrl] resumed from {cfg.resume} after {runner.completed_iterations} iterations", flush=True)
        if cfg.algo.get("name") == "hrl" and (cfg.algo.get("goal_map") or {}).get("use", "none") != "none":
            use_goal_map(cfg, runner, env, run_dir)
        per_iteration = runner.env_steps_per_iteration
        runner.budget.check_room(runner.completed_iterations, runner.total_env_steps, per_iteration,
                                 f"algo.num_steps_per_env {runner.cfg['num_steps_per_env']} x {runner.env.num_envs} "
                                 f"worlds x {getattr(runner.env, 'steps_per_skill', 1)} control steps per action")
        plan = runner.budget.plan(runner.completed_iterations, runner.total_env_steps, per_iteration)
        print(f"[hrl] {plan}; ready in {time.perf_counter() - t0:.0f} s", flush=True)
        runner.learn(None, init_at_random_ep_len=False)
    except KeyboardInterrupt as stop:
        report.interrupted("[hrl]", runner, "hrl", stop)
        raise
    if runner.is_main_rank:
        note = f"{runner.total_env_steps:,} env steps done{of_budget}" if budget is not None else None
        latest = run_dir / "checkpoints" / "latest.pt"
        resume = report.go_on_command("hrl", latest, runner.stopped_by or ITERATIONS, runner)
        report.finished("[hrl]", runner, run_dir, short_run_hint=note,
                        next_commands=[f"tensorboard --logdir {report.shown_path(run_dir)}", f"{resume}   # go on"])
