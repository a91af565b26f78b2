"""rsl-rl-lib's OnPolicyRunner for SASD: atomic safe checkpoints, exact resume, Ctrl-C saving, SASD scalars."""

from __future__ import annotations

import math
import os
from pathlib import Path

import torch

from rsl_rl.runners import OnPolicyRunner
from safe_skills.runners.checkpoints import (check_fingerprint, load_checkpoint, point_latest, prune_checkpoints,
                                             save_checkpoint)
from safe_skills.runners.progress import Field, TrainingProgress, format_number, hidden_output
from safe_skills.runners.run_logger import RunLogger


class SASDRunner(OnPolicyRunner):
    """Runs Algorithm 1 through rsl-rl-lib's learning loop.

    Iterations count from 1: after ``k`` finished iterations, the console says ``iteration k/N``,
    TensorBoard holds step ``k`` and the checkpoint is ``<run_dir>/checkpoints/model_<k>.pt``, written every
    ``save_interval`` iterations and at the end; ``latest.pt`` is the newest, and only the newest
    ``keep_checkpoints`` numbered files are kept (all when ``None``). A checkpoint holds the networks,
    optimisers, lambda, observation normalisers, the skill sampler and the number of finished iterations,
    a fingerprint of the settings that must match on resume, the resolved run config and the model
    settings (so `safe-skills eval` and `safe-skills hrl` can rebuild the skill policy).

    The console shows one progress line (see :class:`TrainingProgress`); rsl-rl-lib's own block per
    iteration and its model dumps only when ``verbose``.
    """

    tag = "[train]"

    def __init__(self, env, train_cfg: dict, run_dir: Path, device: str, fingerprint: dict, skill_sampler=None,
                 run_config: dict | None = None, verbose: bool = False, summary_every: int | None = None,
                 keep_checkpoints: int | None = None):
        self.run_dir = Path(run_dir)
        self.fingerprint = fingerprint
        self.run_config = run_config or {}
        self.train_cfg_for_models = {k: train_cfg[k] for k in ("actor", "critic", "obs_groups")}
        self.skill_sampler = skill_sampler
        self.verbose = bool(verbose)
        self.summary_every = summary_every
        self.keep_checkpoints = keep_checkpoints
        self.completed_iterations = 0
        self._total_iterations = 0
        self._saved_iteration: int | None = None
        self._learning = False
        self.progress: TrainingProgress | None = None
        self.last_stats: dict[str, float] = {}
        self.last_checkpoint: Path | None = None
        self.interrupted_checkpoint: Path | None = None
        self.env_steps_this_run = 0
        with hidden_output(not self.verbose):  # the library prints observation sets and model dumps
            super().__init__(env, train_cfg, log_dir=str(self.run_dir), device=device)
        self.logger = RunLogger(
            log_dir=str(self.run_dir), cfg=self.cfg, env_cfg=self.env.cfg, num_envs=self.env.num_envs,
            is_distributed=self.is_distributed, gpu_world_size=self.gpu_world_size,
            gpu_global_rank=self.gpu_global_rank, device=self.device, verbose=self.verbose,
            on_iteration=self._after_iteration,
        )
        self.iteration_times: list[tuple[float, float]] = []  # (collect, learn) seconds per iteration
        self.history: list[dict[str, float]] = []  # per finished iteration: env steps, safety rate, SASD/* stats

    # ------------------------------------------------------------------------------------------
    @property
    def env_steps_per_iteration(self) -> int:
        """Env (control) steps of one iteration over all worlds and ranks; an HRL action lasts
        ``steps_per_skill`` control steps."""
        return (self.cfg["num_steps_per_env"] * self.env.num_envs * getattr(self.env, "steps_per_skill", 1)
                * self.gpu_world_size)

    @property
    def total_iterations(self) -> int:
        """The iteration count the current (or last) :meth:`learn` call trains to."""
        return self._total_iterations

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = True) -> None:
        """Train for ``num_learning_iterations`` more iterations; Ctrl-C saves ``interrupted.pt``, then re-raises."""
        self._total_iterations = self.completed_iterations + num_learning_iterations
        self.progress = TrainingProgress(self.tag, self.completed_iterations, self._total_iterations,
                                         self.summary_every, live=False if self.verbose else None)
        self._learning = True
        try:
            super().learn(num_learning_iterations, init_at_random_ep_len=init_at_random_ep_len)
        except KeyboardInterrupt:
            self.progress.close()
            if self.is_main_rank and self.completed_iterations > 0:
                self.interrupted_checkpoint = self.save_named("interrupted.pt")
            raise
        finally:
            self._learning = False
            self.progress.close()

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
        """Count the iteration, log SASD's scalars, update the progress line, save on schedule."""
        self.completed_iterations = log["it"] + 1
        self.iteration_times.append((log["collect_time"], log["learn_time"]))
        steps = self.env_steps_per_iteration
        self.env_steps_this_run += steps
        if not self.is_main_rank:
            return
        k = self.completed_iterations
        stats = dict(getattr(self.alg, "iteration_stats", {}))
        sps = steps / max(log["collect_time"] + log["learn_time"], 1e-9)
        writer = self.logger.writer
        if writer is not None:
            for key, value in stats.items():
                writer.add_scalar(key, value, k)
            writer.add_scalar("Perf/env_steps", steps * k, k)
            writer.add_scalar("Perf/env_steps_per_second", sps, k)
        self.last_stats = {**stats, **{key: float(v) for key, v in self.env_safety_stats().items()}}
        self.history.append({"iteration": k, "env_steps": steps * k, **self.last_stats})
        if self.progress is not None:
            self.progress.update(k, steps * k, sps, self.progress_fields(stats, short=True),
                                 self.progress_fields(stats, short=False))
        if k % self.cfg["save_interval"] == 0 or k >= self._total_iterations:
            self.save_named(f"model_{k}.pt")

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
        return ("safety rate", f"- (no episode finished yet: needs env.episode_length = {length} steps)")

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
        payload["fingerprint"] = self.fingerprint
        payload["infos"] = infos or {}
        payload["run_config"] = self.run_config  # the resolved Hydra config: eval/hrl rebuild env and models
        payload["model_cfg"] = self.train_cfg_for_models
        if self.skill_sampler is not None:
            payload["skill_sampler"] = self.skill_sampler.state_dict()
        path = self.run_dir / "checkpoints" / name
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
        self.current_learning_iteration = self.completed_iterations
        self._saved_iteration = self.completed_iterations
        sampler_state = payload.get("skill_sampler")
        if self.skill_sampler is not None and sampler_state is not None:
            same_worlds = tuple(sampler_state["skills"].shape) == tuple(self.skill_sampler.skills.shape)
            if same_worlds:  # another world count (env.num_envs) starts from freshly drawn skills
                self.skill_sampler.load_state_dict(sampler_state)
        return payload.get("infos", {})

    def elapsed_training_seconds(self) -> float:
        """Seconds spent in collection and learning during this process."""
        return float(sum(c + u for c, u in self.iteration_times))

