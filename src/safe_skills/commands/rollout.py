"""``safe-skills rollout``: run the env with the untrained policy's action noise; report safety and speed."""

from __future__ import annotations

import json
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from safe_skills.commands.common import check_device, check_env_config, check_seed, make_env, resolve_device, \
    seed_everything
from safe_skills.config_utils import require

NOISES = ("beta", "gaussian", "uniform", "zero")


class ActionNoise:
    """i.i.d. actions in [-1, 1]^A per step: what an untrained policy does before it learns anything.

    ``beta``: the initial skill policy's own distribution (a symmetric Beta with std ``std``, mean 0);
    ``gaussian``: N(0, std^2) clipped to [-1, 1]; ``uniform``: U(-scale, scale); ``zero``: no action.
    """

    def __init__(self, kind: str, std: float, scale: float, shape: tuple[int, int], device: str, seed: int) -> None:
        import torch

        self.kind, self.std, self.scale = kind, float(std), float(scale)
        self.generator = torch.Generator(device=device).manual_seed(int(seed))
        self.actions = torch.zeros(shape, device=device)
        if kind == "beta":
            c = torch.full(shape, 0.5 * (1.0 / self.std**2 - 1.0), device=device)
            self.beta = torch.distributions.Beta(c, c)

    def sample(self):
        """One step of actions (N, A)."""
        if self.kind == "gaussian":
            self.actions.normal_(0.0, self.std, generator=self.generator).clamp_(-1.0, 1.0)
        elif self.kind == "uniform":
            self.actions.uniform_(-self.scale, self.scale, generator=self.generator)
        elif self.kind == "beta":  # torch's Beta sampler draws from the global generator (seeded by `seed`)
            self.actions.copy_(self.beta.sample() * 2.0 - 1.0)
        return self.actions


def validate(cfg: DictConfig) -> None:
    """Every check that needs no simulator (run before the run directory is made, and by :func:`run`)."""
    check_device(cfg.device)
    check_seed(cfg.seed)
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
    t0 = time.perf_counter()
    print(f"[rollout] building {cfg.env.num_envs or 'default number of'} worlds on {device} ...", flush=True)
    env = make_env(cfg, device)
    what = {"beta": f"Beta action noise of std {r.std} (the untrained policy's)", "gaussian": f"Gaussian noise of std "
            f"{r.std}", "uniform": f"uniform actions in +-{scale}", "zero": "zero actions"}[r.noise]
    print(f"[rollout] {env.num_envs} worlds ready in {time.perf_counter() - t0:.1f} s; {steps} steps of {what} "
          "(the first step compiles kernels)", flush=True)
    import torch

    noise = ActionNoise(r.noise, r.std, scale, (env.num_envs, env.num_actions), env.device, int(cfg.seed))
    env.safety.reset_totals()
    report_every = max(1, steps // 10)
    timed_start, timed_steps = None, 0
    with torch.inference_mode():
        for step in range(steps):
            env.step(noise.sample())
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
        "noise": r.noise,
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
