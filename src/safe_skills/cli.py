"""The ``safe-skills`` command line: ``safe-skills <command> [hydra overrides ...]``.

Exit codes:

- 0: done (also when a budget, ``train.max_env_steps`` or ``train.max_minutes``, ended the run: it is saved as at
  its end);
- 1: an error of the machine (disk full, ...);
- 2: a config, checkpoint or usage error (one message, no traceback, no run directory left behind); a NaN or
  infinite setting is one;
- 3: the run diverged: a NaN or Inf in an observation, action, reward, loss, lambda or the networks (one message
  naming it and the iteration; nothing non-finite is written, the last good checkpoint stays);
- 130: stopped by SIGINT (Ctrl-C), 143: stopped by SIGTERM: training saves ``checkpoints/interrupted.pt`` and
  prints the command that resumes from it. Both signals are handled whatever their inherited disposition (a
  job started with ``&`` by a script inherits SIGINT ignored).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

COMMANDS = {
    "rollout": "run the env with random torques; print violation rates, safety rate and env steps/s",
    "train": "train SASD (or the SD baseline) skills: safe-skills train +experiment=sasd_eps005",
    "hrl": "learn a task (orientation, position, pose) on frozen skills: task=orientation skills=PATH",
    "eval": "judge trained skills (safety per n and horizon, coverage, goal following, plots): checkpoint=PATH",
    "export": "the skill policy as one ONNX or TorchScript graph (state, skill) -> action: checkpoint=PATH",
}

USAGE = "usage: safe-skills <command> [key=value ...] [-m for a Hydra multirun]\n\ncommands:\n" + "\n".join(
    f"  {name:<10}{text}" for name, text in COMMANDS.items()
) + "\n\nExample: safe-skills rollout env.num_envs=64 rollout.steps=300 device=cpu\n" \
    "Hydra's own flags work after the command, e.g. 'safe-skills rollout --cfg job' prints the config."

EXIT_USAGE, EXIT_FAILED, EXIT_DIVERGED = 2, 1, 3

_state: dict = {"created_root": None, "sweep_dir": None}


def _user_errors() -> tuple[type[BaseException], ...]:
    from safe_skills.config_utils import ConfigError
    from safe_skills.runners.checkpoints import CheckpointError

    return ConfigError, CheckpointError, FileNotFoundError


def _fail(command: str, err: BaseException | str, code: int) -> None:
    print(f"safe-skills {command}: error: {err}", file=sys.stderr, flush=True)
    sys.exit(code)


def _task(command: str):
    """The Hydra task function of ``command``: runs it with a console log and turns errors into exit codes."""

    def task(cfg) -> None:
        from hydra.core.hydra_config import HydraConfig

        from safe_skills.commands.console import console_log, quiet_third_party_logging
        from safe_skills.commands.run_dir import discard_run_dir, holds_results
        import torch

        from safe_skills.runners.device_memory import DeviceOutOfMemory, out_of_memory_message
        from safe_skills.runners.finite_guard import NonFiniteError
        from safe_skills.runners.stop_signals import exit_code_of, stopped_by

        hydra_cfg = HydraConfig.get()
        run_dir = Path(hydra_cfg.runtime.output_dir)
        if str(hydra_cfg.mode) == "RunMode.MULTIRUN":
            from safe_skills.runners.budget import mark_command_start

            _state["sweep_dir"] = Path(hydra_cfg.sweep.dir)
            mark_command_start()  # train.max_minutes counts per job of a sweep
        fresh = not holds_results(run_dir)
        quiet_third_party_logging()
        code, message = 0, ""
        with console_log(run_dir / "cli.log"):
            try:
                module = importlib.import_module(f"safe_skills.commands.{command}")
                module.run(cfg, run_dir)
            except _user_errors() as err:
                code, message = EXIT_USAGE, str(err)
                print(f"safe-skills {command}: error: {err}", file=sys.stderr, flush=True)
            except NonFiniteError as err:
                code, message = EXIT_DIVERGED, str(err)
                print(f"safe-skills {command}: error: {err}", file=sys.stderr, flush=True)
            except DeviceOutOfMemory as err:
                code, message = EXIT_FAILED, str(err)
                print(f"safe-skills {command}: error: {err}", file=sys.stderr, flush=True)
            except KeyboardInterrupt as stop:
                code, message = exit_code_of(stop), f"interrupted ({stopped_by(stop)})"
                print(f"safe-skills {command}: interrupted ({stopped_by(stop)})", file=sys.stderr, flush=True)
            except OSError as err:
                code, message = EXIT_FAILED, str(err)
                print(f"safe-skills {command}: error: {err}", file=sys.stderr, flush=True)
            except torch.OutOfMemoryError as err:  # outside a training loop (the env's build, a map's fit)
                code, message = EXIT_FAILED, out_of_memory_message(err)
                print(f"safe-skills {command}: error: {message}", file=sys.stderr, flush=True)
            except Exception as err:  # a bug: keep the traceback, mark the directory
                discard_run_dir(run_dir, fresh, f"{type(err).__name__}: {err}", _state["created_root"])
                raise
        if code:
            interrupted = code > 128
            done = discard_run_dir(run_dir, fresh, message, _state["created_root"], mark=not interrupted)
            if done.startswith("kept,"):
                print(f"safe-skills {command}: run directory {run_dir} {done}", file=sys.stderr)
            sys.exit(code)

    return task


def _split_flags(args: list[str]) -> tuple[list[str], bool, bool]:
    """(overrides, multirun, other Hydra flags present) of the arguments after the command."""
    multirun = any(a in ("-m", "--multirun") for a in args)
    overrides = [a for a in args if not a.startswith("-")]
    other_flags = any(a.startswith("-") and a not in ("-m", "--multirun") for a in args)
    return overrides, multirun, other_flags


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``safe-skills`` console script."""
    from safe_skills.runners.budget import mark_command_start
    from safe_skills.runners.stop_signals import STOP

    mark_command_start()
    with STOP.handled():  # SIGINT and SIGTERM: a clean stop, whatever their inherited disposition
        _main(list(sys.argv[1:] if argv is None else argv))


def _main(argv: list[str]) -> None:
    from safe_skills.runners.stop_signals import exit_code_of

    if not argv or argv[0] in ("-h", "--help", "help"):
        print(USAGE)
        sys.exit(0 if argv else EXIT_USAGE)
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        print(f"safe-skills: unknown command {command!r}; allowed: {', '.join(COMMANDS)}\n\n{USAGE}", file=sys.stderr)
        sys.exit(EXIT_USAGE)
    try:
        import hydra

        from safe_skills.commands import preflight, run_dir
        from safe_skills.paths import config_dir
    except KeyboardInterrupt as stop:
        _fail(command, "interrupted", exit_code_of(stop))

    run_dir.register_resolvers()
    _state.update(created_root=None, sweep_dir=None)  # per call: main() may run more than once in a process
    run_dir.SWEPT_KEYS.clear()
    overrides, multirun, other_flags = _split_flags(rest)
    if not other_flags:  # --cfg, --help, --info ...: Hydra answers them itself and runs nothing
        try:
            if multirun:
                run_dir.SWEPT_KEYS.update(preflight.swept_keys(overrides))
            checked = preflight.run(command, overrides, multirun)
        except _user_errors() as err:
            _fail(command, err, EXIT_USAGE)
        except KeyboardInterrupt as stop:
            _fail(command, "interrupted", exit_code_of(stop))
        _state["created_root"] = checked.created_root
    sys.argv = [f"safe-skills {command}", *rest]
    try:
        hydra.main(config_path=str(config_dir()), config_name=command, version_base="1.3")(_task(command))()
    except KeyboardInterrupt as stop:  # outside the task (Hydra composing or launching)
        _fail(command, "interrupted", exit_code_of(stop))
    except SystemExit as stop:
        if multirun and stop.code:
            _drop_empty_sweep()
        raise
    if multirun and command == "train" and _state["sweep_dir"] is not None:
        print(f"\nnext: compare the runs of this sweep:\n  safe-skills eval sweep={_state['sweep_dir']}")


def _drop_empty_sweep() -> None:
    """Remove a sweep directory whose jobs all failed (only Hydra's multirun.yaml is left in it)."""
    sweep = _state["sweep_dir"]
    if sweep is None or not Path(sweep).is_dir():
        return
    if all(p.name == "multirun.yaml" for p in Path(sweep).iterdir()):
        from safe_skills.commands.run_dir import discard_run_dir

        discard_run_dir(Path(sweep), True, "", _state["created_root"])


if __name__ == "__main__":
    main()
