"""rsl-rl-lib's OnPolicyRunner for SASD: atomic safe checkpoints, exact resume, clean stops, SASD scalars."""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import time
from typing import Callable
from pathlib import Path

import torch

from rsl_rl.runners import OnPolicyRunner
from safe_skills.runners.budget import ITERATIONS, MINUTES, TrainingBudget
from safe_skills.runners.checkpoints import (check_fingerprint, load_checkpoint, point_latest, prune_checkpoints,
                                             save_checkpoint)
from safe_skills.runners.device_memory import DeviceOutOfMemory, out_of_memory_message
from safe_skills.runners.finite_guard import FiniteGuard, NanInjection, NonFiniteError, nonfinite_entries
from safe_skills.runners.progress import Field, TrainingProgress, format_duration, format_number, hidden_output
from safe_skills.runners.run_logger import RunLogger
from safe_skills.runners.stop_signals import STOP, RunStopped


class BudgetReached(Exception):  # noqa: N818 - not an error: how the learning loop is left at a budget
    """Raised after the iteration at which a budget ran out (its checkpoint saved), to leave rsl-rl-lib's loop."""

    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


class SASDRunner(OnPolicyRunner):
    """Runs Algorithm 1 through rsl-rl-lib's learning loop.

    Iterations count from 1: after ``k`` finished iterations, the console says ``iteration k/N``,
    TensorBoard holds step ``k`` and the checkpoint is ``<run_dir>/checkpoints/model_<k>.pt``, written every
    ``save_interval`` iterations and at the end; ``latest.pt`` is the newest, and only the newest
    ``keep_checkpoints`` numbered files are kept (all when ``None``). A checkpoint holds the networks,
    optimisers, lambda, observation normalisers, the skill sampler and the number of finished iterations,
    a fingerprint of the settings that must match on resume, the resolved run config and the model
    settings (so `safe-skills eval` and `safe-skills hrl` can rebuild the skill policy).

    The run ends at the first of its ``budget``'s limits (:class:`TrainingBudget`: iterations, env steps,
    minutes), checked after each iteration, with the checkpoint of a normal end. A SIGINT or SIGTERM (see
    :mod:`~safe_skills.runners.stop_signals`) ends it after the current env step of the rollout or after the
    current update (under torchrun: at the end of the iteration, on every rank), with
    ``checkpoints/interrupted.pt``. A NaN or Inf in the rollout, the losses, lambda or the
    networks ends it with :class:`NonFiniteError` and writes nothing (:class:`FiniteGuard`).

    The console shows one progress line (see :class:`TrainingProgress`); rsl-rl-lib's own block per
    iteration and its model dumps only when ``verbose``.
    """

    tag = "[train]"
    episode_length_key = "env.episode_length"  # the key named while no episode has finished yet

    def __init__(self, env, train_cfg: dict, run_dir: Path, device: str, fingerprint: dict, skill_sampler=None,
                 run_config: dict | None = None, verbose: bool = False, summary_every: int | None = None,
                 keep_checkpoints: int | None = None, budget: TrainingBudget | None = None):
        self.run_dir = Path(run_dir)
        self.fingerprint = fingerprint
        self.run_config = run_config or {}
        self.train_cfg_for_models = {k: train_cfg[k] for k in ("actor", "critic", "obs_groups")}
        self.skill_sampler = skill_sampler
        self.verbose = bool(verbose)
        self.summary_every = summary_every
        self.keep_checkpoints = keep_checkpoints
        self.completed_iterations = 0
        self._total_iterations: int | None = 0
        self.budget = budget
        self._budget = budget  # the one the current learn() call goes by
        self.stopped_by: str | None = None  # the budget key reached at the last finished iteration
        self.env_steps_before = 0  # env steps of the iterations a resumed checkpoint had
        self._saved_iteration: int | None = None
        self._learning = False
        self.progress: TrainingProgress | None = None
        self.last_stats: dict[str, float] = {}
        self.last_checkpoint: Path | None = None
        self.interrupted_checkpoint: Path | None = None
        self.env_steps_this_run = 0
        self.resumed_from: str | None = None
        self.extra_payload: Callable[[], dict] = dict
        """More entries every checkpoint keeps (e.g. HRL's goal-to-skill map), called at each save."""
        with hidden_output(not self.verbose):  # the library prints observation sets and model dumps
            super().__init__(env, train_cfg, log_dir=str(self.run_dir), device=device)
        self.logger = RunLogger(
            log_dir=str(self.run_dir), cfg=self.cfg, env_cfg=self.env.cfg, num_envs=self.env.num_envs,
            is_distributed=self.is_distributed, gpu_world_size=self.gpu_world_size,
            gpu_global_rank=self.gpu_global_rank, device=self.device, verbose=self.verbose,
            on_iteration=self._after_iteration,
            between_steps=STOP.safe_point if self.is_distributed else STOP.raise_if_requested,
        )
        self.finite_guard = FiniteGuard(self.alg)
        self.nan_injection = NanInjection.from_environment(self.alg)
        self._algorithm_update = self.alg.update
        self.alg.update = self._checked_update  # rsl-rl-lib's loop calls alg.update(): the guard goes around it
        self.iteration_times: list[tuple[float, float]] = []  # (collect, learn) seconds per iteration
        # wall seconds per iteration, from one iteration's end to the next (logging and checkpoints included): what
        # the progress line's steps/s divides by. rsl-rl-lib's collect and learn times leave out what runs after the
        # update (logging, statistics, checkpoints): on the H200 of 2026-12-24, three runs sharing the card, their
        # sum was half the wall time of 300 iterations (Perf/iteration_overhead_seconds logs the rest)
        self.iteration_wall_seconds: list[float] = []
        self._iteration_clock = time.perf_counter()  # set again when learn() starts
        self.history: list[dict[str, float]] = []  # per finished iteration: env steps, safety rate, SASD/* stats

    # ------------------------------------------------------------------------------------------
    @property
    def env_steps_per_iteration(self) -> int:
        """Env (control) steps of one iteration over all worlds and ranks; an HRL action lasts
        ``steps_per_skill`` control steps."""
        return (self.cfg["num_steps_per_env"] * self.env.num_envs * getattr(self.env, "steps_per_skill", 1)
                * self.gpu_world_size)

    @property
    def total_iterations(self) -> int | None:
        """The iteration count the current (or last) :meth:`learn` call trains to at most (None: a time budget only)."""
        return self._total_iterations

    @property
    def total_env_steps(self) -> int:
        """Env steps of every finished iteration, a resumed checkpoint's included."""
        return self.env_steps_before + self.env_steps_this_run

    def learn(self, num_learning_iterations: int | None, init_at_random_ep_len: bool = True) -> None:
        """Train for ``num_learning_iterations`` more iterations (None: until the budget ends the run), or fewer
        when the budget's env steps or minutes run out first (a count given replaces its ``max_iterations``).
        A SIGINT or SIGTERM saves ``interrupted.pt``, then raises :class:`RunStopped`; a NaN or Inf raises
        :class:`NonFiniteError` saying which checkpoint is the last good one."""
        limits = [self.completed_iterations + num_learning_iterations] if num_learning_iterations is not None else []
        key = None
        self._budget = self.budget
        if self.budget is not None and num_learning_iterations is not None:  # the count asked for replaces it
            self._budget = dataclasses.replace(self.budget, max_iterations=None)
        if self._budget is not None:
            limit = self._budget.iteration_limit(self.completed_iterations, self.total_env_steps,
                                                 self.env_steps_per_iteration)
            if limit is not None:
                limits.append(limit[0])
                key = limit[1]
        deadline = self._budget.deadline if self._budget is not None else None
        if not limits and deadline is None:
            raise ValueError("learn(None) needs a budget that ends the run")
        self._total_iterations = min(limits) if limits else None
        self.stopped_by = None
        self.progress = TrainingProgress(self.tag, self.completed_iterations, self._total_iterations,
                                         self.summary_every, live=False if self.verbose else None,
                                         deadline=deadline, total_key=key)
        more = (self._total_iterations - self.completed_iterations if self._total_iterations is not None
                else 10**12)  # a time budget alone: rsl-rl-lib's loop runs until it is left
        self._learning = True
        self._set_policy_noise()
        self._iteration_clock = time.perf_counter()
        try:
            with STOP.deferred():
                super().learn(more, init_at_random_ep_len=init_at_random_ep_len)
        except BudgetReached:
            self.logger.stop_logging_writer()  # rsl-rl-lib's loop marked the writer aborted: it ended as planned
        except RunStopped as stop:
            self.progress.close()
            if self.is_main_rank and self.completed_iterations > 0 and not stop.forced:
                self.interrupted_checkpoint = self.save_named("interrupted.pt")
            raise
        except NonFiniteError as err:
            self.progress.close()
            raise NonFiniteError(f"{err}: the run stopped; {self._last_good_checkpoint()}") from None
        except torch.OutOfMemoryError as err:
            self.progress.close()
            where = f"in iteration {self.completed_iterations + 1}"
            raise DeviceOutOfMemory(f"{out_of_memory_message(err, where)}. The run stopped; "
                                    f"{self._last_good_checkpoint()}") from None
        finally:
            self._learning = False
            self.progress.close()

    def _set_policy_noise(self) -> None:
        """The Beta policy's noise schedule (``policy.noise_schedule``) at the coming iteration: a function of the
        completed iterations alone, so a resume goes on with the same noise."""
        set_progress = getattr(getattr(self.alg.actor, "distribution", None), "set_progress", None)
        if set_progress is not None:
            set_progress(self.completed_iterations)

    def _last_good_checkpoint(self) -> str:
        """Where the last good state is, for the message of a diverged run."""
        from safe_skills.paths import shown_path

        if self.last_checkpoint is not None:
            latest = self.last_checkpoint.with_name("latest.pt")
            return (f"the last good checkpoint, {shown_path(latest)} (iteration {self._saved_iteration}), is kept "
                    f"and nothing non-finite was written")
        if self.resumed_from is not None:
            return f"nothing was written; the last good checkpoint is the one resumed from, {self.resumed_from}"
        return (f"nothing was written (no checkpoint yet: one is written every train.save_interval = "
                f"{self.cfg['save_interval']} iterations)")

    def _checked_update(self) -> dict:
        """The algorithm's update between the checks of :class:`FiniteGuard` (and the tests' NaN injection)."""
        iteration = self.completed_iterations + 1
        if self.nan_injection is not None:
            self.nan_injection.before_update(iteration, self.alg)
        self.finite_guard.check_rollout(iteration)
        try:
            losses = self._algorithm_update()
        except (RuntimeError, ValueError) as err:  # torch failing on values that went NaN during the update
            self.finite_guard.check_networks(f"in the update of iteration {iteration} (torch stopped on them: "
                                             f"{str(err).splitlines()[0] if str(err) else type(err).__name__})")
            raise
        if self.nan_injection is not None:
            self.nan_injection.after_update(iteration, self.alg, losses)
        self.finite_guard.check_update(iteration, losses)
        return losses

    def _configure_multi_gpu(self) -> None:
        """rsl-rl-lib's multi-GPU set-up (NCCL, one GPU per rank); on the CPU, the same through gloo."""
        world_size = int(os.getenv("WORLD_SIZE", "1"))
        if world_size <= 1 or str(self.device).startswith("cuda"):
            super()._configure_multi_gpu()
            return
        self.gpu_world_size, self.is_distributed = world_size, True
        self.gpu_local_rank = int(os.getenv("LOCAL_RANK", "0"))
        self.gpu_global_rank = int(os.getenv("RANK", "0"))
        self.cfg["multi_gpu"] = {"global_rank": self.gpu_global_rank, "local_rank": self.gpu_local_rank,
                                 "world_size": world_size}
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(backend="gloo", rank=self.gpu_global_rank, world_size=world_size)

    @property
    def is_main_rank(self) -> bool:
        """True on the process that logs and writes checkpoints (rank 0, or the only one)."""
        return getattr(self, "gpu_global_rank", 0) == 0

    # ------------------------------------------------------------------------------------------
    # once per iteration (called by the logger)

    def _after_iteration(self, log: dict) -> None:
        """Count the iteration, log SASD's scalars, update the progress line, save on schedule; then stop when a
        signal came (:class:`RunStopped`) or a budget ran out (:class:`BudgetReached`)."""
        self.completed_iterations = log["it"] + 1
        self._set_policy_noise()
        self.iteration_times.append((log["collect_time"], log["learn_time"]))
        now = time.perf_counter()
        self.iteration_wall_seconds.append(now - self._iteration_clock)
        self._iteration_clock = now
        steps = self.env_steps_per_iteration
        self.env_steps_this_run += steps
        k = self.completed_iterations
        reached = self._budget.reached(k, self.total_env_steps, steps) if self._budget is not None else None
        signalled, out_of_time = self._on_any_rank([STOP.requested is not None, reached == MINUTES])
        if out_of_time and reached is None:  # another rank's clock passed the deadline first
            reached = MINUTES
        self.stopped_by = reached
        planned_end = self._total_iterations is not None and k >= self._total_iterations
        if self.is_main_rank:
            self._report_iteration(k, log, last=planned_end or reached is not None)
            if k % self.cfg["save_interval"] == 0 or planned_end or reached is not None:
                self.save_named(f"model_{k}.pt")
        STOP.safe_point()
        if signalled:
            STOP.raise_requested(signal.SIGTERM)
        if reached is not None and reached != ITERATIONS and self.is_main_rank:
            print(f"{self.tag} {self._budget.setting(reached)} reached after iteration {k} "
                  f"({self._budget_detail(reached)}): the run ends here", flush=True)
        if reached is not None and not planned_end:  # a time budget: rsl-rl-lib's loop would go on
            raise BudgetReached(reached)

    def _on_any_rank(self, flags: list[bool]) -> list[bool]:
        """Whether each flag is set on any rank: one all-reduce in a torchrun job, so that all ranks stop at the
        same iteration; the flags as they are in a single process."""
        if not self.is_distributed:
            return flags
        combined = torch.tensor([int(flag) for flag in flags], dtype=torch.int32, device=self.device)
        torch.distributed.all_reduce(combined, op=torch.distributed.ReduceOp.MAX)
        return [bool(value) for value in combined.tolist()]

    def _budget_detail(self, key: str) -> str:
        if key == MINUTES:
            return f"{format_duration(time.perf_counter() - self._budget.started_at)} since the command started"
        return (f"{self.total_env_steps:,} env steps; one more iteration of {self.env_steps_per_iteration:,} would "
                "pass it")

    def _report_iteration(self, k: int, log: dict, last: bool) -> None:
        """TensorBoard scalars, the history and the progress line of finished iteration ``k``."""
        steps = self.env_steps_per_iteration
        stats = dict(getattr(self.alg, "iteration_stats", {}))
        sps = steps / max(self.iteration_wall_seconds[-1], 1e-9)  # wall clock: what the run really takes
        writer = self.logger.writer
        if writer is not None:
            for key, value in stats.items():
                writer.add_scalar(key, value, k)
            writer.add_scalar("Perf/env_steps", self.total_env_steps, k)
            writer.add_scalar("Perf/env_steps_per_second", sps, k)
            writer.add_scalar("Perf/iteration_overhead_seconds",  # wall time outside rsl-rl-lib's two timers
                              self.iteration_wall_seconds[-1] - log["collect_time"] - log["learn_time"], k)
        self.last_stats = {**stats, **{key: float(v) for key, v in self.env_safety_stats().items()}}
        self.history.append({"iteration": k, "env_steps": self.total_env_steps, **self.last_stats})
        if self.progress is not None:
            self.progress.update(k, self.total_env_steps, sps, self.progress_fields(stats, short=True),
                                 self.progress_fields(stats, short=False), last=last)

    def progress_fields(self, stats: dict, short: bool) -> list[Field]:
        """(label, value) pairs shown after each iteration: safety rate, discovery reward and lambda on the
        live line (``short``); in the summary lines also every other entry of the algorithm's
        ``iteration_stats``."""
        fields = [self._safety_field(short),
                  ("discovery reward", format_number(stats.get("SASD/discovery_reward"))),
                  ("lambda", format_number(stats.get("SASD/lambda", 0.0), 3))]
        if not short:
            fields += self._other_stats(stats, {"SASD/discovery_reward", "SASD/lambda"})
        return fields

    def _safety_field(self, short: bool) -> Field:
        rate = self._recent_env_log("Safety/safety_rate")
        if math.isfinite(rate):
            return ("safety rate", f"{rate:.3f}")
        if short:
            return ("safety rate", "- (no episode finished yet)")
        length = getattr(self.env.unwrapped, "max_episode_length", "?")
        return ("safety rate", f"- (no episode finished yet: needs {self.episode_length_key} = {length} steps)")

    @staticmethod
    def _other_stats(stats: dict, shown: set[str]) -> list[Field]:
        return [(key.rsplit("/", 1)[-1], format_number(value, 3)) for key, value in stats.items() if key not in shown]

    def env_safety_stats(self) -> dict:
        """The env's safety rate and per-constraint rates over each world's last finished episode."""
        return self.env.unwrapped.safety.recent_episode_stats()

    def _recent_env_log(self, key: str) -> float:
        """The env's latest value of a logged metric (NaN before any episode has finished)."""
        stats = self.env_safety_stats()
        return float(stats[key]) if key in stats else float("nan")

    # ------------------------------------------------------------------------------------------
    def save(self, path: str | None = None, infos: dict | None = None) -> None:
        """rsl-rl-lib's loop calls this on its own schedule; checkpoints are written by :meth:`_after_iteration`
        instead (named by finished iterations). Outside training, writes ``model_<k>.pt`` now."""
        if self._learning or not self.is_main_rank or self._saved_iteration == self.completed_iterations:
            return
        self.save_named(f"model_{self.completed_iterations}.pt", infos)

    def save_named(self, name: str, infos: dict | None = None) -> Path:
        """Write ``checkpoints/<name>`` atomically, point ``latest.pt`` at it, prune old ones; returns the path."""
        payload = self.alg.save()
        payload["iter"] = self.completed_iterations
        payload["env_steps"] = self.total_env_steps
        payload["fingerprint"] = self.fingerprint
        payload["infos"] = infos or {}
        payload["run_config"] = self.run_config  # the resolved Hydra config: eval/hrl rebuild env and models
        payload["model_cfg"] = self.train_cfg_for_models
        if self.skill_sampler is not None:
            payload["skill_sampler"] = self.skill_sampler.state_dict()
        payload.update(self.extra_payload())
        path = self.run_dir / "checkpoints" / name
        poisoned = nonfinite_entries(payload)
        if poisoned:
            listed = ", ".join(poisoned[:3]) + (f" and {len(poisoned) - 3} more" if len(poisoned) > 3 else "")
            raise NonFiniteError(f"non-finite values in {listed} at iteration {self.completed_iterations} "
                                 f"({name} not written)")
        save_checkpoint(payload, path)
        point_latest(path)
        prune_checkpoints(path.parent, self.keep_checkpoints)
        self._saved_iteration = self.completed_iterations
        self.last_checkpoint = path
        return path

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location=None) -> dict:
        """Resume from ``path``: networks, optimisers, lambda, normalisers, sampler, iteration count."""
        payload = load_checkpoint(path, map_location=map_location or self.device)
        check_fingerprint(payload, self.fingerprint, path)
        self.alg.load(payload, load_cfg, strict)
        self.completed_iterations = int(payload["iter"])
        self.env_steps_before = int(payload.get("env_steps", self.completed_iterations * self.env_steps_per_iteration))
        self.env_steps_this_run = 0
        self.resumed_from = str(path)
        self.current_learning_iteration = self.completed_iterations
        self._saved_iteration = self.completed_iterations
        sampler_state = payload.get("skill_sampler")
        if self.skill_sampler is not None and sampler_state is not None:
            same_worlds = tuple(sampler_state["skills"].shape) == tuple(self.skill_sampler.skills.shape)
            if same_worlds:  # another world count (env.num_envs) starts from freshly drawn skills
                self.skill_sampler.load_state_dict(sampler_state)
        return payload.get("infos", {})

    def trained_state(self) -> dict[str, torch.Tensor]:
        """Every number of this rank's training state, as CPU tensors by dotted key: what the algorithm saves
        (networks, observation normalisers, optimiser states, lambda and its controller, the learning rate).
        Under torchrun it is the same on every rank."""
        return _tensors_of(self.alg.save())

    def save_rank_state(self, directory: Path) -> Path:
        """Write :meth:`trained_state` to ``directory/rank<k>.pt`` from every rank (rank 0 alone writes
        checkpoints), so that the ranks' states can be compared; returns the path."""
        path = Path(directory) / f"rank{self.gpu_global_rank}.pt"
        save_checkpoint({"iteration": self.completed_iterations, "world_size": self.gpu_world_size,
                         "state": self.trained_state()}, path)
        return path

    def elapsed_training_seconds(self) -> float:
        """Wall seconds of this process's iterations: collection, learning, logging and checkpoints."""
        return float(sum(self.iteration_wall_seconds))


def _tensors_of(tree, prefix: str = "") -> dict[str, torch.Tensor]:
    """The tensors and numbers of a nested dict or list (a state dict), flattened to dotted keys, on the CPU."""
    if isinstance(tree, dict):
        items = tree.items()
    elif isinstance(tree, (list, tuple)):
        items = enumerate(tree)
    elif isinstance(tree, torch.Tensor):
        return {prefix: tree.detach().cpu()}
    elif isinstance(tree, (int, float)):
        return {prefix: torch.tensor(tree)}
    else:
        return {}
    flat: dict[str, torch.Tensor] = {}
    for key, value in items:
        flat.update(_tensors_of(value, f"{prefix}.{key}" if prefix else str(key)))
    return flat
