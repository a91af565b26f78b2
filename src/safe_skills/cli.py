"""The ``safe-skills`` command line: ``safe-skills <command> [hydra overrides ...]``."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

COMMANDS = {
    "rollout": "run the env with random torques; print violation rates, safety rate and env steps/s",
    "train": "train SASD (or the SD baseline) skills: safe-skills train +experiment=sasd_eps005",
    "hrl": "learn a task (orientation, position, pose) on frozen skills: task=orientation skills=PATH",
    "eval": "judge trained skills (safety per n and horizon, coverage, goal following, plots): checkpoint=PATH",
}

USAGE = "usage: safe-skills <command> [key=value ...] [-m for a Hydra multirun]\n\ncommands:\n" + "\n".join(
    f"  {name:<10}{text}" for name, text in COMMANDS.items()
) + "\n\nExample: safe-skills rollout env.num_envs=64 rollout.steps=300 device=cpu\n" \
    "Hydra's own flags work after the command, e.g. 'safe-skills rollout --cfg job' prints the config."


def _task(command: str):
    """The Hydra task function of ``command``: runs it and turns config errors into a clean exit."""

    def task(cfg) -> None:
        from hydra.core.hydra_config import HydraConfig

        from safe_skills.config_utils import ConfigError
        from safe_skills.runners.checkpoints import CheckpointError

        module = importlib.import_module(f"safe_skills.commands.{command}")
        run_dir = Path(HydraConfig.get().runtime.output_dir)
        try:
            module.run(cfg, run_dir)
        except (ConfigError, FileNotFoundError, CheckpointError) as err:
            print(f"safe-skills {command}: error: {err}", file=sys.stderr)
            sys.exit(2)

    return task


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``safe-skills`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(USAGE)
        sys.exit(0 if argv else 2)
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        print(f"safe-skills: unknown command {command!r}; allowed: {', '.join(COMMANDS)}\n\n{USAGE}", file=sys.stderr)
        sys.exit(2)
    import hydra

    from safe_skills.paths import config_dir

    sys.argv = [f"safe-skills {command}", *rest]
    hydra.main(config_path=str(config_dir()), config_name=command, version_base="1.3")(_task(command))()


if __name__ == "__main__":
    main()
