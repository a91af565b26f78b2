"""rsl-rl-lib's training logger, adapted: no host sync per step, 1-based iterations, its console block on request."""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from rsl_rl.utils.logger import Logger
from safe_skills.runners.finite_guard import finite_flags
from safe_skills.runners.progress import hidden_output


class RunLogger(Logger):
    """rsl-rl-lib's :class:`Logger` with three changes.

    - Finished episodes are summed on the device each step and reach the reward/length buffers once per
      iteration (the library reads them back to the host every step).
    - Iteration ``k`` is the ``k``-th finished one: TensorBoard steps, the console block and checkpoint
      names count from 1, so ``model_20.pt`` holds 20 iterations and sits at step 20.
    - The library's per-iteration console block (about 20 lines) and its git messages are printed only
      when ``verbose``; ``on_iteration`` is called with the log arguments after each iteration, and
      ``between_steps`` after each env step of the rollout (the runner stops there on a signal).
    - An env metric that is NaN at some steps of an iteration (the safety rate before any episode has
      finished) and finite at later ones is averaged over the finite ones; the library's mean would be NaN
      for the whole iteration in which the first episodes finish.
    """

    def __init__(self, *args, verbose: bool = False, on_iteration: Callable[[dict], None] | None = None,
                 between_steps: Callable[[], None] | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.verbose = verbose
        self.on_iteration = on_iteration
        self.between_steps = between_steps
        self._finished = torch.zeros(3, device=self.device)  # sum of returns, sum of lengths, episodes

    def init_logging_writer(self) -> None:
        """Open the TensorBoard writer and store the code state (its messages only when verbose)."""
        with hidden_output(not self.verbose):
            super().init_logging_writer()

    def process_env_step(self, rewards, dones, extras, intrinsic_rewards=None) -> None:
        """Per-step episode bookkeeping without host synchronisation."""
        if self.between_steps is not None:
            self.between_steps()
        if self.writer is None:
            return
        if "episode" in extras:
            self.ep_extras.append(extras["episode"])
        elif "log" in extras:
            self.ep_extras.append(extras["log"])
        self.cur_reward_sum += rewards
        self.cur_episode_length += 1
        done = dones > 0
        self._finished[0] += (self.cur_reward_sum * done).sum()
        self._finished[1] += (self.cur_episode_length * done).sum()
        self._finished[2] += done.sum()
        self.cur_reward_sum.masked_fill_(done, 0.0)
        self.cur_episode_length.masked_fill_(done, 0.0)

    def log(self, **kwargs) -> None:
        """Write the iteration's scalars at step ``it + 1``; print the library's block only when verbose."""
        returns, lengths, count = self._finished.tolist()
        if count > 0:
            self.rewbuffer.append(returns / count)
            self.lenbuffer.append(lengths / count)
        self._finished.zero_()
        self.ep_extras = _without_nan_before_finite(self.ep_extras)
        shifted = {**kwargs, "it": kwargs["it"] + 1, "start_it": kwargs["start_it"] + 1, "print_minimal": True}
        with hidden_output(not self.verbose):
            super().log(**shifted)
        if self.on_iteration is not None:
            self.on_iteration(kwargs)


def _without_nan_before_finite(step_logs: list[dict]) -> list[dict]:
    """The iteration's per-step ``extras["log"]`` dicts without the NaN entries of keys that are finite at
    another step of the iteration (a key that is NaN at every step stays: nothing to average yet). The tensors
    are read in one transfer per device (:func:`finite_flags`), not one host synchronisation per value and step
    (about 700 an iteration on AMBIDEX)."""
    entries = [(step, key, value) for step, log in enumerate(step_logs) for key, value in log.items()]
    finite = [True if torch.is_tensor(value) else math.isfinite(float(value)) for _, _, value in entries]
    tensors = [i for i, (_, _, value) in enumerate(entries) if torch.is_tensor(value)]
    for i, ok in zip(tensors, finite_flags([entries[i][2] for i in tensors])):
        finite[i] = ok
    finite_keys = {key for (_, key, _), ok in zip(entries, finite) if ok}
    kept: list[dict] = [{} for _ in step_logs]
    for (step, key, value), ok in zip(entries, finite):
        if ok or key not in finite_keys:
            kept[step][key] = value
    return kept
