"""``safe-skills rollout``: run the env with the untrained policy's action noise; report safety and speed."""

from __future__ import annotations

import json
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from safe_skills.commands.common import check_device, check_env_config, check_seed, make_env, resolve_device, \
    seed_everything
from safe_skills.commands.threads import apply_threads, check_threads
from safe_skills.config_utils import check_finite_config, require
from safe_skills.files import write_text_atomically
from safe_skills.evaluation.noise_rollout import NOISES, ActionNoise, noise_rollout
from safe_skills.evaluation.tables import print_rollout_table


def validate(cfg: DictConfig) -> None:
    """Every check that needs no simulator (run before the run directory is made, and by :func:`run`)."""
    check_finite_config(cfg)
    check_device(cfg.device)
    check_seed(cfg.seed)
    check_threads(cfg.threads)
    r = cfg.rollout
    require(isinstance(r.steps, int) and r.steps >= 1, "rollout.steps", r.steps, "an integer >= 1")
    require(r.noise in NOISES, "rollout.noise", r.noise, " or ".join(NOISES))
    require(isinstance(r.std, (int, float)) and 0.0 < r.std < 1.0, "rollout.std", r.std, "a std in (0, 1)")
    require(isinstance(r.action_scale, (int, float)) and 0.0 <= r.action_scale <= 1.0, "rollout.action_scale",
            r.action_scale, "a value in [0, 1]")
    check_env_config(cfg)


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Roll out ``rollout.steps`` policy steps of action noise; print and return the statistics."""
    validate(cfg)
    r = cfg.rollout
    steps, scale = r.steps, r.action_scale
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device, bool(cfg.log.verbose))
    apply_threads(cfg.threads, device)
    t0 = time.perf_counter()
    print(f"[rollout] building {cfg.env.num_envs or 'default number of'} worlds on {device} ...", flush=True)
    env = make_env(cfg, device)
    what = {"beta": f"Beta action noise of std {r.std} (the untrained policy's)", "gaussian": f"Gaussian noise of std "
            f"{r.std}", "uniform": f"uniform actions in +-{scale}", "zero": "zero actions"}[r.noise]
    print(f"[rollout] {env.num_envs} worlds ready in {time.perf_counter() - t0:.1f} s; {steps} steps of {what} "
          "(the first step compiles kernels)", flush=True)
    noise = ActionNoise(r.noise, r.std, scale, (env.num_envs, env.num_actions), env.device, int(cfg.seed))
    stats = noise_rollout(env, noise, steps)
    result = {"num_envs": env.num_envs, "steps": steps, "device": device, "noise": r.noise, **stats,
              "config": OmegaConf.to_container(cfg, resolve=True)}
    print_rollout_table(result)
    write_text_atomically(run_dir / "rollout.json", json.dumps(result, indent=2))
    print(f"[rollout] wrote {run_dir / 'rollout.json'}")
    return result
