"""The env under an untrained policy's action noise: safety statistics over the finished episodes, and speed.

torch is imported where it is used: checking a ``rollout`` config reads :data:`NOISES` and needs no torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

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

    def sample(self) -> torch.Tensor:
        """One step of actions (N, A)."""
        if self.kind == "gaussian":
            self.actions.normal_(0.0, self.std, generator=self.generator).clamp_(-1.0, 1.0)
        elif self.kind == "uniform":
            self.actions.uniform_(-self.scale, self.scale, generator=self.generator)
        elif self.kind == "beta":  # torch's Beta sampler draws from the global generator (seeded by `seed`)
            self.actions.copy_(self.beta.sample() * 2.0 - 1.0)
        return self.actions


def noise_rollout(env, noise: ActionNoise, steps: int, tag: str = "[rollout]") -> dict:
    """Run ``steps`` policy steps of ``noise`` from the env's current state, printing progress ten times.

    Returns the episodes finished, the safety rate and each enabled constraint's violation rate over them
    (``env.safety.totals_summary()``), the env steps per second after the first step (which compiles kernels
    and captures the graph) and the faults.
    """
    import torch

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
                print(f"{tag} step {step + 1}/{steps}", flush=True)
    elapsed = env.benchmark_clock() - timed_start if timed_start is not None else float("nan")
    summary = env.safety.totals_summary()
    return {
        "episodes_finished": int(summary.pop("episodes")),
        "safety_rate": summary.pop("safety_rate"),
        "violation_rates": {k.split("/", 1)[1]: v for k, v in summary.items()},
        "env_steps_per_second": timed_steps * env.num_envs / elapsed if timed_steps and elapsed > 0 else float("nan"),
        "faults": env.fault_totals(),
    }
