"""Is the safety critic right? Its predicted failure probability Q_safe(s, a) against the measured one.

Q_safe(s_t, a_t) estimates Eq. 3's discounted probability of failure, E[gamma^k] with k the number of steps
from s_t to the first unsafe state (0 if s_t is unsafe, no term if none comes). Here the same quantity is
*measured*: worlds start from the training resets, run the training composition (skills from the prior,
switched every n_train steps) for T_train steps, where the critic is read at every safe state, and then go
on for ``extra_steps`` more steps so that a failure after T_train still counts, as the critic's bootstrap
at the time-out assumes. The measured return of a state is gamma^(f - t), f the first unsafe step, 0 if
none; the truncation can miss at most gamma^extra_steps of it.

A reliability curve bins the predictions and compares each bin's mean prediction with its mean measured
return: on the diagonal the critic is calibrated, above it it is pessimistic (lambda then pushes harder
than the real risk asks), below it optimistic. The constraint of Eq. 9 bounds E[Q_safe]; its measured
counterpart is the mean measured return over the same states.
"""

from __future__ import annotations

import torch

from safe_skills.models.safety_critic import SafetyCritic
from safe_skills.skills.skill_policy import FrozenSkills, SkillCheckpoint
from safe_skills.skills.skill_sampler import SkillSampler

BIN_EDGES = (0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
"""Reliability bins of Q_safe: narrow near 0, where almost all training states are."""


def load_safety_critic(ckpt: SkillCheckpoint, device: str | torch.device) -> SafetyCritic | None:
    """The checkpoint's safety critic Q_safe (None if the checkpoint was slimmed without it)."""
    state = ckpt.payload.get("safety_critic_state_dict")
    if state is None:
        return None
    fp = ckpt.fingerprint
    hidden = list(ckpt.run_config.get("algo", {}).get("safety_critic", {}).get("hidden_dims", [512] * 4))
    critic = SafetyCritic(int(fp["state_dim"]), int(fp["num_actions"]), hidden)
    critic.load_state_dict(state)
    return critic.to(device).eval().requires_grad_(False)


@torch.no_grad()
def measure_calibration(env, skills: FrozenSkills, critic: SafetyCritic, *, steps_per_skill: int, t_train: int,
                        gamma: float, extra_steps: int, seed: int, stochastic: bool) -> dict:
    """Predicted Q_safe(s_t, a_t) and the measured discounted failure return of every safe state of the first
    ``t_train`` steps of a rollout of the training composition (see the module's docstring).

    ``env`` must run ``t_train + extra_steps`` steps without a time-out. Returns the reliability bins and
    the summary numbers (all plain floats and lists).
    """
    n, dev = env.num_envs, torch.device(env.device)
    horizon = t_train + extra_steps
    if env.max_episode_length <= horizon:
        raise ValueError(f"the env's episode length ({env.max_episode_length}) must exceed {horizon} steps")
    sampler = SkillSampler(n, skills.skill_dim, steps_per_skill, horizon, dev, seed=seed)
    torch.manual_seed(seed)  # the sampled actions draw from torch's generator
    obs = env.reset()
    never = horizon + 1
    predicted = torch.zeros(t_train, n, device=dev)
    first_unsafe = torch.full((n,), never, dtype=torch.long, device=dev)  # f: 1-based step of the first unsafe state
    for t in range(horizon):
        state = obs["policy"]
        actions = skills.act(state, sampler.skills, stochastic=stochastic)
        if t < t_train:
            predicted[t] = critic(state, actions)
        obs, _, dones, extras = env.step(actions)
        unsafe = (extras["unsafe"] > 0) | dones.to(torch.bool)  # a fault (the only early end) counts as unsafe
        first_unsafe = torch.where(unsafe & (first_unsafe == never), t + 1, first_unsafe)
        sampler.step(dones)
    measured, safe_state = measured_returns(first_unsafe, t_train, horizon, gamma)
    failed = first_unsafe <= horizon
    raw, m = predicted[safe_state], measured[safe_state]
    q = raw.clamp(0.0, 1.0)  # a probability (tanh allows slightly negative values; the critic's bootstrap clips them too)
    return {
        "stochastic": stochastic, "num_worlds": n, "t_train": t_train, "extra_steps": extra_steps, "gamma": gamma,
        "num_states": int(q.numel()),
        "mean_predicted": float(q.mean()), "mean_measured": float(m.mean()),
        "mean_q_safe_unclipped": float(raw.mean()),  # what the dual step of Algorithm 1, line 14 averages
        "episode_failure_rate_at_t_train": float((first_unsafe <= t_train).float().mean()),
        "episode_failure_rate_at_horizon": float(failed.float().mean()),
        "expected_calibration_error": _ece(q, m),
        "truncation_bound": float(gamma ** extra_steps),
        "bins": reliability_bins(q, m),
    }


def measured_returns(first_unsafe: torch.Tensor, t_train: int, horizon: int, gamma: float
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """The measured discounted failure return of the state s_t of every world, t = 0..t_train-1, and which of
    those states are safe (the only ones the critic is judged on), both (t_train, N).

    ``first_unsafe`` (N,): the 1-based step of each world's first unsafe state (s_f unsafe), > ``horizon`` if
    none was seen. The return of a safe s_t is gamma^(f - t) (Eq. 3: the failure f - t steps later), 0 if none.
    """
    steps = torch.arange(t_train, device=first_unsafe.device).unsqueeze(1)  # (T, 1)
    f = first_unsafe.unsqueeze(0)
    safe_state = steps < f  # s_t itself is safe (an unsafe state's value is 1 by definition)
    measured = torch.where(f <= horizon, torch.pow(gamma, (f - steps).float()), torch.zeros((), device=f.device))
    return measured, safe_state


def reliability_bins(predicted: torch.Tensor, measured: torch.Tensor, edges: tuple[float, ...] = BIN_EDGES
                     ) -> list[dict]:
    """Per bin of the prediction: its range, the number of states, the mean prediction and the mean measurement."""
    bins = []
    index = torch.bucketize(predicted.clamp(0.0, 1.0), torch.tensor(edges[1:-1], device=predicted.device), right=True)
    for b in range(len(edges) - 1):
        mask = index == b
        count = int(mask.sum())
        bins.append({"low": edges[b], "high": edges[b + 1], "count": count,
                     "mean_predicted": float(predicted[mask].mean()) if count else None,
                     "mean_measured": float(measured[mask].mean()) if count else None})
    return bins


def _ece(predicted: torch.Tensor, measured: torch.Tensor) -> float:
    """Expected calibration error: the count-weighted mean |mean prediction - mean measurement| over the bins."""
    total = max(int(predicted.numel()), 1)
    return sum(b["count"] / total * abs(b["mean_predicted"] - b["mean_measured"])
               for b in reliability_bins(predicted, measured) if b["count"])


def calibration_line(result: dict, label: str) -> str:
    """One console line: E[Q_safe] against the measured return, the episode failure rate and the ECE."""
    how = "sampled actions" if result["stochastic"] else "mean actions"
    return (f"[eval] calibration ({how}): E[Q_safe] {result['mean_predicted']:.4f} predicted, "
            f"{result['mean_measured']:.4f} measured over {result['num_states']:,} states; episodes failing by "
            f"T_train {result['episode_failure_rate_at_t_train']:.3f}; ECE {result['expected_calibration_error']:.4f}"
            f" ({label})")
