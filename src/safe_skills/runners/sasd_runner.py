"""rsl-rl-lib's OnPolicyRunner for SASD: atomic safe checkpoints, exact resume, Ctrl-C saving, SASD scalars."""

from __future__ import annotations

import os
import time
from pathlib import Path

import torch

from rsl_rl.runners import OnPolicyRunner
from safe_skills.runners.checkpoints import check_fingerprint, load_checkpoint, save_checkpoint


class SASDRunner(OnPolicyRunner):
    """Runs Algorithm 1 through rsl-rl-lib's learning loop.

    Checkpoints go to ``<run_dir>/checkpoints/model_<iteration>.pt`` and ``latest.pt``; each holds the
    networks, optimisers, lambda, observation normalisers, the skill sampler and the number of finished
    iterations, a fingerprint of the settings that must match on resume, the resolved run config and the
    model settings (so `safe-skills eval` and `safe-skills hrl` can rebuild the skill policy).
    """

    def __init__(self, env, train_cfg: dict, run_dir: Path, device: str, fingerprint: dict, skill_sampler=None,
                 run_config: dict | None = None):
        self.run_dir = Path(run_dir)
        self.fingerprint = fingerprint
        self.run_config = run_config or {}
        self.train_cfg_for_models = {k: train_cfg[k] for k in ("actor", "critic", "obs_groups")}
        self.skill_sampler = skill_sampler
        self.completed_iterations = 0
        self._total_iterations = 0
        super().__init__(env, train_cfg, log_dir=str(self.run_dir), device=device)
        self._rsl_log = self.logger.log
        self.logger.log = self._log_iteration  # type: ignore[method-assign]
        self.logger.process_env_step = self._process_env_step  # type: ignore[method-assign]
        self.iteration_times: list[tuple[float, float]] = []  # (collect, learn) seconds per iteration
        self.history: list[dict[str, float]] = []  # per finished iteration: env steps, safety rate, SASD/* stats
        dev = torch.device(device)
        self._finished = torch.zeros(3, device=dev)  # sum of returns, sum of lengths, episodes: this iteration

    # ------------------------------------------------------------------------------------------
    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = True) -> None:
        """Train for ``num_learning_iterations`` more iterations; Ctrl-C saves a checkpoint, then re-raises."""
        self._total_iterations = self.completed_iterations + num_learning_iterations
        self._t_start = time.perf_counter()
        self._steps_start = 0
        try:
            super().learn(num_learning_iterations, init_at_random_ep_len=init_at_random_ep_len)
        except KeyboardInterrupt:
            if self.is_main_rank:
                path = self.save_named("interrupted.pt")
                print(f"\n[train] interrupted: saved {path} after {self.completed_iterations} iterations", flush=True)
            raise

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

    def _process_env_step(self, rewards, dones, extras, intrinsic_rewards=None) -> None:
        """rsl-rl-lib's per-step episode bookkeeping without host synchronisation.

        The library's logger reads finished episodes back to the host every step; here they are summed on
        the device and handed to its reward/length buffers once per iteration, as one mean each.
        """
        lg = self.logger
        if lg.writer is None:
            return
        if "log" in extras:
            lg.ep_extras.append(extras["log"])
        lg.cur_reward_sum += rewards
        lg.cur_episode_length += 1
        done = dones > 0
        self._finished[0] += (lg.cur_reward_sum * done).sum()
        self._finished[1] += (lg.cur_episode_length * done).sum()
        self._finished[2] += done.sum()
        lg.cur_reward_sum.masked_fill_(done, 0.0)
        lg.cur_episode_length.masked_fill_(done, 0.0)

    def _log_iteration(self, **kwargs) -> None:
        it = kwargs["it"]
        self.completed_iterations = it + 1
        self.iteration_times.append((kwargs["collect_time"], kwargs["learn_time"]))
        if not self.is_main_rank:
            return
        returns, lengths, count = self._finished.tolist()
        if count > 0:
            self.logger.rewbuffer.append(returns / count)
            self.logger.lenbuffer.append(lengths / count)
        self._finished.zero_()
        kwargs["print_minimal"] = True
        self._rsl_log(**kwargs)
        stats = dict(getattr(self.alg, "iteration_stats", {}))
        writer = self.logger.writer
        if writer is not None:
            for key, value in stats.items():
                writer.add_scalar(key, value, it)
        # env (control) steps: an HRL action lasts ``steps_per_skill`` control steps
        steps = self.cfg["num_steps_per_env"] * self.env.num_envs * getattr(self.env, "steps_per_skill", 1)
        sps = steps / max(kwargs["collect_time"] + kwargs["learn_time"], 1e-9)
        if writer is not None:
            writer.add_scalar("Perf/env_steps", steps * (it + 1), it)
            writer.add_scalar("Perf/env_steps_per_second", sps, it)
        self.history.append({"iteration": it + 1, "env_steps": steps * (it + 1),
                             "safety_rate": self._recent_env_log("Safety/safety_rate"), **stats})
        print(self._progress_line(it, steps, sps, stats), flush=True)

    def _progress_line(self, it: int, steps: int, sps: float, stats: dict) -> str:
        """The console line of one finished iteration."""
        safety = self._recent_env_log("Safety/safety_rate")
        return (
            f"[train] iteration {it + 1}/{self._total_iterations} | {steps * (it + 1):,} env steps | "
            f"{sps:,.0f} steps/s | discovery reward {stats.get('SASD/discovery_reward', float('nan')):.4f} | "
            f"safety rate {safety:.3f} | lambda {stats.get('SASD/lambda', 0.0):.3f} | "
            f"Q_safe {stats.get('SASD/mean_q_safe', float('nan')):.3f}"
        )

    def _recent_env_log(self, key: str) -> float:
        """The env's latest value of a logged metric (NaN before any episode has finished)."""
        unwrapped = self.env.unwrapped
        stats = unwrapped.safety.recent_episode_stats()
        return float(stats[key]) if key in stats else float("nan")

    # ------------------------------------------------------------------------------------------
    def save(self, path: str, infos: dict | None = None) -> None:
        """Called by the learning loop with ``<log_dir>/model_<it>.pt``: write it under checkpoints/ (rank 0)."""
        if self.is_main_rank:
            self.save_named(Path(path).name, infos)

    def save_named(self, name: str, infos: dict | None = None) -> Path:
        """Write ``checkpoints/<name>`` and ``checkpoints/latest.pt`` atomically; returns the path."""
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
        save_checkpoint(payload, path.with_name("latest.pt"))
        return path

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location=None) -> dict:
        """Resume from ``path``: networks, optimisers, lambda, normalisers, sampler, iteration count."""
        payload = load_checkpoint(path, map_location=map_location or self.device)
        check_fingerprint(payload, self.fingerprint, path)
        self.alg.load(payload, load_cfg, strict)
        self.completed_iterations = int(payload["iter"])
        self.current_learning_iteration = self.completed_iterations
        if self.skill_sampler is not None and "skill_sampler" in payload:
            self.skill_sampler.load_state_dict(payload["skill_sampler"])
        return payload.get("infos", {})
