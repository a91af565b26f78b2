"""``safe-skills hrl``: a downstream task on frozen skills (HRL), or the flat SafeRL baseline."""

from __future__ import annotations

import math
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from safe_skills.commands.common import make_env, resolve_device, seed_everything
from safe_skills.config_utils import ConfigError, from_mapping, require
from safe_skills.runners.checkpoints import CheckpointError
from safe_skills.runners.sasd_runner import SASDRunner
from safe_skills.tasks.box_tasks import BoxTask, TaskCfg

ALGOS = ("hrl", "saferl")


class TaskRunner(SASDRunner):
    """The SASD runner (atomic checkpoints, resume, Ctrl-C save) with a task-centred progress line."""

    def _progress_line(self, it: int, steps: int, sps: float, stats: dict) -> str:
        log = self.env.outcomes.log()
        safety = self._recent_env_log("Safety/safety_rate")
        line = (f"[hrl] iteration {it + 1}/{self._total_iterations} | {steps * (it + 1):,} env steps | "
                f"{sps:,.0f} steps/s | task reward/step {float(log['Task/mean_reward_per_step']):.4f} | "
                f"success {float(log['Task/success_rate']):.3f} | safety rate {safety:.3f}")
        if "SASD/lambda" in stats:
            line += f" | lambda {stats['SASD/lambda']:.3f} | Q_safe {stats['SASD/mean_q_safe']:.3f}"
        return line


def _mlp_cfg(section: dict, stochastic: bool) -> dict:
    cfg = {"class_name": "MLPModel", "hidden_dims": list(section["hidden_dims"]),
           "activation": section["activation"], "obs_normalization": True}
    if stochastic:
        cfg["distribution_cfg"] = {"class_name": "GaussianDistribution", "init_std": float(section["init_std"]),
                                   "std_type": "scalar"}
    return cfg


def build(cfg: DictConfig, run_dir: Path):
    """Env, task and runner of ``cfg`` (``algo.name`` hrl or saferl); returns (runner, env, skills or None)."""
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.tasks.task_env import HierarchicalSkillEnv, TaskConditionedEnv

    algo = OmegaConf.to_container(cfg.algo, resolve=True)
    name = algo.pop("name", None)
    require(name in ALGOS, "algo", name, f"one of {', '.join(ALGOS)} for `safe-skills hrl`")
    task_cfg = from_mapping(TaskCfg, cfg.task, "task")
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device)
    skills = ckpt = None
    if name == "hrl":
        if not cfg.skills:
            raise ConfigError("skills=null is not allowed with algo=hrl: pass skills=PATH, a checkpoint of "
                              "`safe-skills train` (or algo=saferl for the flat baseline, which needs none)")
        ckpt = read_skill_checkpoint(cfg.skills)
    base_env = make_env(cfg, device)
    task = BoxTask(task_cfg, base_env.num_envs, device, seed=int(cfg.seed))
    num_steps = int(algo.pop("num_steps_per_env"))
    require(num_steps >= 1, "algo.num_steps_per_env", num_steps, "an integer >= 1")
    policy, value, ppo = algo.pop("policy"), algo.pop("value"), algo.pop("ppo")
    if name == "hrl":
        fp = ckpt.fingerprint
        state_dim = base_env.get_observations()["policy"].shape[-1]
        if int(fp["state_dim"]) != state_dim or int(fp["num_actions"]) != base_env.num_actions:
            raise CheckpointError(
                f"skills={cfg.skills} were trained on states of {fp['state_dim']} values and {fp['num_actions']} "
                f"actions; this scene has {state_dim} and {base_env.num_actions}")
        n = int(algo.pop("steps_per_skill") or ckpt.steps_per_skill)
        require(1 <= n <= base_env.max_episode_length, "algo.steps_per_skill", n,
                f"an integer in [1, env.episode_length = {base_env.max_episode_length}]")
        skills = FrozenSkills(ckpt, device)
        env = HierarchicalSkillEnv(base_env, skills, task, n, reward_scale=float(algo.pop("reward_scale")),
                                   stochastic_skills=bool(algo.pop("stochastic_skills")))
        algorithm = {"class_name": "PPO", **ppo}
        identity = {"skills_fingerprint": dict(fp), "steps_per_skill": n}
    else:
        eps = algo.get("epsilon")
        require(isinstance(eps, (int, float)) and 0.0 < eps < 1.0, "algo.epsilon", eps, "a probability in (0, 1)")
        scale = float(algo.pop("reward_scale"))
        env = TaskConditionedEnv(base_env, task, reward_scale=scale)
        algorithm = {"class_name": "safe_skills.algorithms.sasd:SASD", "safety_enabled": True,
                     "skill_discovery": False, **ppo, **algo}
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
    print(f"[hrl] task {task_cfg.name}: {what}; {base_env.num_envs} worlds on {device}; run directory {run_dir}",
          flush=True)
    runner = TaskRunner(env, train_cfg, run_dir, device, fingerprint, run_config=OmegaConf.to_container(cfg, resolve=True))
    return runner, env, skills


def iterations_for(cfg: DictConfig, runner, device: str) -> int:
    """Total iterations: from ``train.max_env_steps`` when set, else ``train.max_iterations`` (or its default)."""
    env = runner.env
    per_iteration = runner.cfg["num_steps_per_env"] * env.num_envs * getattr(env, "steps_per_skill", 1)
    if cfg.train.max_env_steps is not None:
        budget = cfg.train.max_env_steps
        require(isinstance(budget, int) and budget >= 1, "train.max_env_steps", budget, "an integer >= 1 or null")
        return max(1, math.ceil(budget / per_iteration))
    its = cfg.train.max_iterations
    require(its is None or (isinstance(its, int) and its >= 1), "train.max_iterations", its, "an integer >= 1 or null")
    return its or (300 if str(device).startswith("cuda") else 10)


def run(cfg: DictConfig, run_dir: Path) -> None:
    """Train the task policy to the iteration budget; resume if asked."""
    runner, env, _ = build(cfg, run_dir)
    if cfg.resume:
        runner.load(str(cfg.resume))
        print(f"[hrl] resumed from {cfg.resume} after {runner.completed_iterations} iterations", flush=True)
    total = iterations_for(cfg, runner, runner.device)
    remaining = total - runner.completed_iterations
    if remaining <= 0:
        raise ConfigError(f"train.max_iterations={total} is not allowed: the checkpoint already has "
                          f"{runner.completed_iterations} iterations; raise it to continue")
    runner.learn(remaining, init_at_random_ep_len=False)
    print(f"[hrl] done: {runner.completed_iterations} iterations; checkpoints in {run_dir / 'checkpoints'}")
