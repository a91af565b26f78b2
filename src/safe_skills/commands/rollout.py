"""``safe-skills rollout``: run the env with uniformly random torques and report safety and speed."""

from __future__ import annotations

import json
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from safe_skills.commands.common import (check_device, check_seed, env_configs, make_env, resolve_device,
                                        seed_everything)
from safe_skills.config_utils import require


def validate(cfg: DictConfig) -> None:
    """Every check that needs no simulator (run before the run directory is made, and by :func:`run`)."""
    check_device(cfg.device)
    check_seed(cfg.seed)
    steps = cfg.rollout.steps
    require(isinstance(steps, int) and steps >= 1, "rollout.steps", steps, "an integer >= 1")
    scale = cfg.rollout.action_scale
    require(isinstance(scale, (int, float)) and 0.0 <= scale <= 1.0, "rollout.action_scale", scale, "a value in [0, 1]")
    env_configs(cfg)


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Roll out ``rollout.steps`` control steps of random actions; print and return the statistics."""
    validate(cfg)
    steps = cfg.rollout.steps
    scale = cfg.rollout.action_scale
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device, bool(cfg.log.verbose))
    t0 = time.perf_counter()
    print(f"[rollout] building {cfg.env.num_envs or 'default number of'} worlds on {device} ...", flush=True)
    env = make_env(cfg, device)
    print(f"[rollout] {env.num_envs} worlds ready in {time.perf_counter() - t0:.1f} s; "
          f"{steps} steps of random torques (first step compiles kernels)", flush=True)
    import torch

    generator = torch.Generator(device=env.device).manual_seed(int(cfg.seed))
    actions = torch.empty(env.num_envs, env.num_actions, device=env.device)
    env.safety.reset_totals()
    report_every = max(1, steps // 10)
    timed_start, timed_steps = None, 0
    with torch.inference_mode():
        for step in range(steps):
            actions.uniform_(-scale, scale, generator=generator)
            env.step(actions)
            if step == 0:
                timed_start = env.benchmark_clock()  # exclude compilation and graph capture
            else:
                timed_steps += 1
            if (step + 1) % report_every == 0 or step + 1 == steps:
                print(f"[rollout] step {step + 1}/{steps}", flush=True)
    elapsed = env.benchmark_clock() - timed_start if timed_start is not None else float("nan")
    sps = timed_steps * env.num_envs / elapsed if timed_steps and elapsed > 0 else float("nan")
    summary = env.safety.totals_summary()
    result = {
        "num_envs": env.num_envs,
        "steps": steps,
        "device": device,
        "episodes_finished": int(summary.pop("episodes")),
        "safety_rate": summary.pop("safety_rate"),
        "violation_rates": {k.split("/", 1)[1]: v for k, v in summary.items()},
        "env_steps_per_second": sps,
        "faults": env.fault_totals(),
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    _print_table(result)
    (run_dir / "rollout.json").write_text(json.dumps(result, indent=2))
    print(f"[rollout] wrote {run_dir / 'rollout.json'}")
    return result


def _print_table(result: dict) -> None:
    print(f"\nepisodes finished: {result['episodes_finished']} over {result['num_envs']} worlds")
    if result["episodes_finished"] == 0:
        print("(no episode reached its end: run at least env.episode_length steps for episode statistics)")
    print(f"{'constraint':<20}{'violation rate':>16}")
    for name, rate in result["violation_rates"].items():
        print(f"{name:<20}{rate:>16.3f}")
    print(f"{'safety rate':<20}{result['safety_rate']:>16.3f}")
    print(f"{'env steps/s':<20}{result['env_steps_per_second']:>16.1f}")
    faults = result["faults"]
    print(f"faults: {faults['nonfinite_worlds']} non-finite, {faults['overflow_worlds']} overflowed worlds reset; "
          f"{faults['nonfinite_actions']} non-finite action entries zeroed")
