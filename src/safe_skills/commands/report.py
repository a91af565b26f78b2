"""What a training command says at its end: the result, where it is, and the commands to run next."""

from __future__ import annotations

import shlex
from pathlib import Path

from omegaconf import DictConfig

from safe_skills.config_utils import require
from safe_skills.paths import shown_path  # noqa: F401  (re-exported: the commands import it from here)
from safe_skills.runners.progress import format_duration

CHECKPOINT_CONTENTS = "networks and their optimiser states for resume, {lam}normalisers, run config"
"""What a checkpoint holds; ``{lam}`` is "lambda, " where the algorithm has one (SASD, SD, SafeRL; not HRL)."""


def check_log_settings(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` for a ``log.*`` value that is not allowed."""
    verbose = cfg.log.verbose
    require(isinstance(verbose, bool), "log.verbose", verbose, "true or false")
    every = cfg.log.get("summary_every")
    require(every is None or (isinstance(every, int) and not isinstance(every, bool) and every >= 1),
            "log.summary_every", every, "an integer >= 1 or null")


def check_keep_checkpoints(keep) -> None:
    """Raise :class:`ConfigError` unless ``train.keep_checkpoints`` is null or an integer >= 1."""
    require(keep is None or (isinstance(keep, int) and not isinstance(keep, bool) and keep >= 1),
            "train.keep_checkpoints", keep, "an integer >= 1 (the newest model_<k>.pt kept) or null (keep all)")


def command_overrides(drop: tuple[str, ...]) -> list[str]:
    """The overrides this command was started with (from Hydra), without the keys in ``drop``."""
    try:
        from hydra.core.hydra_config import HydraConfig

        overrides = list(HydraConfig.get().overrides.task)
    except (ImportError, ValueError):
        return []
    return [o for o in overrides if o.split("=", 1)[0].lstrip("+~") not in drop]


def interrupted(tag: str, runner, command: str, stop: KeyboardInterrupt | None = None) -> None:
    """After a SIGINT (Ctrl-C) or SIGTERM: where ``interrupted.pt`` went and the command that resumes from it
    (``runner`` is None when the signal came before it was built)."""
    from safe_skills.runners.stop_signals import stopped_by

    if runner is not None and not runner.is_main_rank:
        return
    signal_name = stopped_by(stop) if stop is not None else "SIGINT"
    path = runner.interrupted_checkpoint if runner is not None else None
    if path is None:
        done = runner.completed_iterations if runner is not None else 0
        if not done:
            print(f"\n{tag} interrupted ({signal_name}) before the first iteration finished; nothing was saved",
                  flush=True)
            return
        last = runner.last_checkpoint or (Path(runner.resumed_from) if runner.resumed_from else None)
        kept = f"; the last checkpoint is {shown_path(last)}" if last is not None else ""
        print(f"\n{tag} stopped at once ({signal_name} again) after {done} iterations; interrupted.pt was not "
              f"written{kept}", flush=True)
        return
    line = go_on_command(command, path)
    of_total = f" of {runner.total_iterations}" if runner.total_iterations is not None else ""
    print(f"\n{tag} interrupted ({signal_name}) after {runner.completed_iterations}{of_total} iterations; "
          f"saved {shown_path(path)}\n{tag} to go on from there: {line}", flush=True)


def go_on_command(command: str, checkpoint: Path, stopped_by: str | None = None, runner=None) -> str:
    """The command line that resumes ``checkpoint`` with this command's overrides; after a run that ended at
    ``train.max_iterations`` or ``train.max_env_steps`` (``stopped_by``), with that budget doubled."""
    from safe_skills.runners.budget import ENV_STEPS, ITERATIONS

    drop, extra = ["resume", "hydra.run.dir"], []
    if stopped_by == ITERATIONS and runner is not None:
        drop.append(ITERATIONS)
        extra.append(f"{ITERATIONS}={2 * runner.completed_iterations}")
    elif stopped_by == ENV_STEPS and runner is not None:
        drop.append(ENV_STEPS)
        extra.append(f"{ENV_STEPS}={2 * runner.total_env_steps}")
    again = command_overrides(tuple(drop))
    return " ".join(["safe-skills", command, *map(shlex.quote, again), f"resume={shown_path(checkpoint)}", *extra])


def finished(tag: str, runner, run_dir: Path, short_run_hint: str | None = None,
             next_commands: list[str] | None = None) -> None:
    """The end of a training run: totals, the main statistics, the checkpoint, and what to run next."""
    stats = runner.last_stats
    steps = runner.env_steps_this_run
    seconds = runner.elapsed_training_seconds()
    fields = " | ".join(f"{name} {value}" for name, value in runner.progress_fields(stats, short=True))
    k = runner.completed_iterations
    print(f"{tag} done: {k} iteration{'s' if k != 1 else ''} ({steps:,} env steps in this run, "
          f"{format_duration(seconds)}, {steps / max(seconds, 1e-9):,.0f} steps/s) | {fields}")
    if short_run_hint:
        print(f"{tag} note: {short_run_hint}")
    latest = run_dir / "checkpoints" / "latest.pt"
    if latest.is_file():
        size = latest.stat().st_size / 1e6
        lam = "lambda, " if hasattr(getattr(runner, "alg", None), "safety") else ""
        print(f"{tag} checkpoint: {shown_path(latest)} ({size:.0f} MB: {CHECKPOINT_CONTENTS.format(lam=lam)})")
    commands = next_commands if next_commands is not None else [
        f"safe-skills eval checkpoint={shown_path(latest)}",
        f"tensorboard --logdir {shown_path(run_dir)}",
    ]
    print("next steps:\n" + "\n".join(f"  {c}" for c in commands), flush=True)

