"""``safe-skills train``: SASD (Algorithm 1) or the SD baseline, on rsl-rl-lib's runner."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from safe_skills.commands import report
from safe_skills.commands.common import (check_device, check_env_config, check_seed, env_name, make_env,
                                        resolve_device, resume_differences, seed_everything, warn_resume_changes)
from safe_skills.commands.threads import apply_threads, check_threads, threads_note
from safe_skills.config_utils import check_finite_config, require
from safe_skills.runners.budget import ITERATIONS, TrainingBudget, check_budget_settings

RESUME_SECTIONS = ("env", "sim", "safety", "skill", "algo", "policy", "value")
"""Settings that define the environment, the objective or the networks: a resume must keep them."""

RESUME_FREE = ("env.num_envs",)
"""Within those, settings that change only the batch size (the ones that change only the speed are
:data:`~safe_skills.commands.common.SAME_RESULTS_KEYS`, free for every command)."""

RANK_STATE_ENV = "SAFE_SKILLS_RANK_STATE_DIR"
"""Set to a directory, every rank writes its trained state there at the end of a run (``rank<k>.pt``), so that
the ranks of a torchrun job can be checked for identical parameters (``tools/benchmark_scaling.py`` does)."""

SHORT_RUN_ENV_STEPS = 1_000_000
"""Below this many env steps a run is far too short to learn skills (the GPU default is about 98 M)."""


def build_train_cfg(cfg: DictConfig) -> dict:
    """The rsl-rl-lib train config (runner, actor, critic, algorithm) from the Hydra config."""
    from safe_skills.algorithms.settings import sasd_settings

    algo = OmegaConf.to_container(cfg.algo, resolve=True)
    name = algo.get("name", "sasd")
    require(name == "sasd", "algo", name, "sasd for `safe-skills train` (hrl and saferl belong to `safe-skills hrl`)")
    sasd_settings(algo)  # every algorithm key and value checked here, before anything is built
    train = cfg.train
    check_budget_settings(train)
    require(isinstance(train.num_steps_per_env, int) and train.num_steps_per_env >= 1, "train.num_steps_per_env",
            train.num_steps_per_env, "an integer >= 1")
    require(isinstance(train.save_interval, int) and train.save_interval >= 1, "train.save_interval",
            train.save_interval, "an integer >= 1")
    distribution = cfg.policy.get("distribution", "beta")
    require(distribution in ("beta", "gaussian"), "policy.distribution", distribution, "beta or gaussian")
    schedule = cfg.policy.get("noise_schedule") or {}
    final_scale, schedule_iterations = schedule.get("final_scale", 1.0), schedule.get("iterations", 1)
    require(isinstance(final_scale, (int, float)) and not isinstance(final_scale, bool) and math.isfinite(final_scale)
            and final_scale >= 1, "policy.noise_schedule.final_scale", final_scale,
            "a finite number >= 1 (1: no schedule; 4: about half the policy's std at the end; below 1 a Beta's "
            "concentrations would fall under 1, a U-shaped distribution)")
    require(isinstance(schedule_iterations, int) and not isinstance(schedule_iterations, bool)
            and schedule_iterations >= 1, "policy.noise_schedule.iterations", schedule_iterations, "an integer >= 1")
    if distribution == "beta":  # bounded to the env's [-1, 1] by construction (rsl-rl-lib's BetaDistribution)
        distribution_cfg = {"class_name": "safe_skills.models.distributions:BetaPolicyDistribution",
                            "init_std": float(cfg.policy.init_std)}
        if float(final_scale) != 1.0:  # older runs' model configs stay as they were
            distribution_cfg.update(final_scale=float(final_scale), schedule_iterations=int(schedule_iterations))
    else:
        require(float(final_scale) == 1.0, "policy.noise_schedule.final_scale", final_scale,
                "1 with policy.distribution=gaussian (the schedule scales a Beta's concentrations)")
        distribution_cfg = {"class_name": "GaussianDistribution", "init_std": float(cfg.policy.init_std),
                            "std_type": "scalar"}
    return {
        "num_steps_per_env": train.num_steps_per_env,
        "save_interval": train.save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "logger": "tensorboard",
        "check_for_nan": False,  # the env isolates and counts non-finite worlds itself, without host syncs
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(cfg.policy.hidden_dims),
            "activation": cfg.policy.activation,
            "obs_normalization": True,
            "distribution_cfg": distribution_cfg,
        },
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(cfg.value.hidden_dims),
            "activation": cfg.value.activation,
            "obs_normalization": True,
        },
        "algorithm": {"class_name": "safe_skills.algorithms.sasd:SASD", **algo},
    }


def check_continuation(cfg: DictConfig) -> tuple[float, int]:
    """``skill.continue_probability`` (p in [0, 1]) and ``skill.max_continued`` (an integer >= 1); p > 0 only on
    AMBIDEX. Returns them."""
    p = OmegaConf.select(cfg, "skill.continue_probability", default=0.0)
    k = OmegaConf.select(cfg, "skill.max_continued", default=4)
    require(isinstance(p, (int, float)) and not isinstance(p, bool) and math.isfinite(p) and 0.0 <= p <= 1.0,
            "skill.continue_probability", p, "a probability in [0, 1] (0: every episode from s_0)")
    require(isinstance(k, int) and not isinstance(k, bool) and k >= 1, "skill.max_continued", k, "an integer >= 1")
    if p > 0.0:
        require(env_name(cfg) == "ambidex_box", "skill.continue_probability", p,
                f"0 on env={env_name(cfg)} (episodes continue on env=ambidex_box only)")
    return float(p), int(k)


def validate(cfg: DictConfig) -> list[str]:
    """Every check that needs no simulator: values, the skill schedule, and a resume checkpoint's fit.

    Runs before the run directory is made (and again at the start of :func:`run`). Returns the settings
    that differ from the resume checkpoint's where ``resume_allow_changes`` lets them."""
    check_finite_config(cfg)
    check_device(cfg.device)
    check_seed(cfg.seed)
    check_threads(cfg.threads)
    build_train_cfg(cfg)
    report.check_log_settings(cfg)
    report.check_keep_checkpoints(cfg.train.keep_checkpoints)
    env_cfg = check_env_config(cfg)
    from safe_skills.skills import SkillSampler

    SkillSampler(1, cfg.skill.dim, cfg.skill.steps_per_skill, env_cfg.episode_length, "cpu",
                 min_steps_per_skill=OmegaConf.select(cfg, "skill.min_steps_per_skill", default=None))
    check_continuation(cfg)
    if not cfg.resume:
        return []
    return resume_differences(cfg, RESUME_SECTIONS, RESUME_FREE, "the environment or the objective")



def default_max_iterations(device: str) -> int:
    """Iterations when ``train.max_iterations`` is null (and no env-step or time budget is set): 1000 on CUDA, a
    short 20 on the CPU."""
    return 1000 if str(device).startswith("cuda") else 20


def fingerprint(cfg: DictConfig, env, train_cfg: dict) -> dict:
    """Settings a checkpoint must share with the config it is resumed or evaluated under."""
    return {
        "format": "safe-skills/sasd-1",
        "env": str(cfg.env.get("name", "ambidex_box")),
        "state_dim": int(env.state_dim),
        "discovery_dim": int(env.get_observations()["discovery"].shape[-1]),
        "policy_distribution": str(cfg.policy.get("distribution", "beta")),
        "skill_dim": int(cfg.skill.dim),
        "num_actions": int(env.num_actions),
        "policy_hidden_dims": list(train_cfg["actor"]["hidden_dims"]),
        "value_hidden_dims": list(train_cfg["critic"]["hidden_dims"]),
        "discriminator_hidden_dims": list(cfg.algo.discriminator.hidden_dims),
        "discriminator_objective": str(cfg.algo.discriminator.objective),
        "safety_critic_hidden_dims": list(cfg.algo.safety_critic.hidden_dims),
        "safety_enabled": bool(cfg.algo.safety_enabled),
    }


def distributed_rank() -> tuple[int, int, int]:
    """(rank, local rank, world size) from torchrun's environment; (0, 0, 1) in a single process."""
    return int(os.getenv("RANK", "0")), int(os.getenv("LOCAL_RANK", "0")), int(os.getenv("WORLD_SIZE", "1"))


def build_runner(cfg: DictConfig, run_dir: Path):
    """Env, skill sampler and runner of ``cfg``. Under torchrun each rank simulates its own worlds (seed + rank)
    on its own GPU (``cuda:LOCAL_RANK``); rank 0 logs and writes checkpoints."""
    from safe_skills.envs.skill_env import SkillConditionedEnv
    from safe_skills.runners import SASDRunner
    from safe_skills.skills import SkillSampler

    rank, local_rank, world_size = distributed_rank()
    verbose = bool(OmegaConf.select(cfg, "log.verbose", default=False))
    device = resolve_device(cfg.device, verbose)
    if world_size > 1 and device.startswith("cuda"):
        device = f"cuda:{local_rank}"
    threads = apply_threads(cfg.threads, device)  # before the env and the networks exist
    seed = int(cfg.seed) + rank
    seed_everything(seed)
    train_cfg = build_train_cfg(cfg)
    base_env = make_env(cfg, device, seed=seed)
    probability, max_continued = check_continuation(cfg)
    if probability > 0.0:
        base_env.continue_episodes(probability, max_continued)
    sampler = SkillSampler(base_env.num_envs, cfg.skill.dim, cfg.skill.steps_per_skill,
                           base_env.max_episode_length, device, seed=seed,
                           min_steps_per_skill=OmegaConf.select(cfg, "skill.min_steps_per_skill", default=None))
    env = SkillConditionedEnv(base_env, sampler)
    mode = "SASD (epsilon = %g)" % cfg.algo.epsilon if cfg.algo.safety_enabled else "SD (no safety term)"
    where = f" (rank {rank} of {world_size})" if world_size > 1 else ""
    print(f"[train] {mode} on {base_env.num_envs} worlds, device {device} ({threads_note(threads)}){where}, run "
          f"directory {report.shown_path(run_dir)}", flush=True)
    runner = SASDRunner(env, train_cfg, run_dir, device, fingerprint(cfg, env, train_cfg), skill_sampler=sampler,
                        run_config=OmegaConf.to_container(cfg, resolve=True), verbose=verbose,
                        summary_every=OmegaConf.select(cfg, "log.summary_every", default=None),
                        keep_checkpoints=OmegaConf.select(cfg, "train.keep_checkpoints", default=None),
                        budget=TrainingBudget.from_config(cfg.train, default_max_iterations(device)))
    return runner


def run(cfg: DictConfig, run_dir: Path) -> None:
    """Build env, skill sampler and runner; resume if asked; train until the first budget runs out
    (``train.max_iterations``, ``train.max_env_steps``, ``train.max_minutes``)."""
    warn_resume_changes("[train]", validate(cfg))
    t0 = time.perf_counter()
    runner = None
    try:
        runner = build_runner(cfg, run_dir)
        if cfg.resume:
            runner.load(str(cfg.resume))
            print(f"[train] resumed from {cfg.resume} after {runner.completed_iterations} iterations "
                  f"(lambda = {runner.alg.safety.multiplier.value:.4f})", flush=True)
        steps, worlds = runner.cfg["num_steps_per_env"], runner.env.num_envs
        per_iteration = runner.env_steps_per_iteration
        runner.budget.check_room(runner.completed_iterations, runner.total_env_steps, per_iteration,
                                 f"train.num_steps_per_env {steps} x {worlds} worlds")
        plan = runner.budget.plan(runner.completed_iterations, runner.total_env_steps, per_iteration,
                                  f"{steps} steps x {worlds} worlds")
        print(f"[train] {plan}; ready in {time.perf_counter() - t0:.0f} s", flush=True)
        runner.learn(None)
        if os.getenv(RANK_STATE_ENV):
            runner.save_rank_state(Path(os.environ[RANK_STATE_ENV]))
    except KeyboardInterrupt as stop:
        report.interrupted("[train]", runner, "train", stop)
        raise
    if runner.is_main_rank:
        latest = run_dir / "checkpoints" / "latest.pt"
        next_commands = None
        if runner.stopped_by not in (None, ITERATIONS):  # a budget other than the iterations ended it
            next_commands = [f"safe-skills eval checkpoint={report.shown_path(latest)}",
                             f"tensorboard --logdir {report.shown_path(run_dir)}",
                             f"{report.go_on_command('train', latest, runner.stopped_by, runner)}   # go on"]
        report.finished("[train]", runner, run_dir, short_run_hint=_short_run_hint(runner), next_commands=next_commands)


def _short_run_hint(runner) -> str | None:
    """What to say when the run was far too short to learn anything (a CPU smoke run)."""
    steps = runner.total_env_steps
    if steps >= SHORT_RUN_ENV_STEPS:
        return None
    safety = runner.last_stats.get("Safety/safety_rate", float("nan"))
    said = (" (no episode has finished yet)" if safety != safety
            else " (a safety rate of 0 here says nothing about SASD)" if safety == 0 else "")
    return (f"{steps:,} env steps is far too short to learn skills{said}: this checks that training runs. "
            "The paper-scale run is about 4096 worlds x 1000 iterations (about 98 M env steps) on a GPU: "
            "safe-skills train +experiment=sasd_eps005 device=cuda (see docs/sasd.md)")
