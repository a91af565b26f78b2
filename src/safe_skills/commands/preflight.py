"""Checks made before Hydra starts a command: the config composes, every key is known, the values are
allowed and the run directory can be made. They build no simulator and import no Newton (Warp only where
the safety constraints' settings are checked: their kernels are declared, not compiled), so they answer in
seconds, and a command they stop leaves no run directory behind.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from safe_skills.commands.run_dir import check_can_create
from safe_skills.config_utils import ConfigError
from safe_skills.paths import config_dir


@dataclass
class Preflight:
    """What the checks found: the composed config, the directory the run will write and what must be made."""

    cfg: DictConfig | None
    run_dir: Path | None
    created_root: Path | None


def parse_overrides(overrides: Sequence[str]):
    """Hydra's parsed form of command-line overrides (raises Hydra's own error on bad syntax)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return OverridesParser.create().parse_overrides(list(overrides))


def swept_keys(overrides: Sequence[str]) -> set[str]:
    """Keys given several values (``a=1,2``, ``range(...)``, ``choice(...)``) on a ``-m`` command line."""
    return {o.key_or_group for o in parse_overrides(overrides) if o.is_sweep_override()}


def _is_group(key: str) -> bool:
    return (config_dir() / key).is_dir()


def run(command: str, overrides: Sequence[str], multirun: bool) -> Preflight:
    """Compose ``command``'s config from ``overrides`` and check it; raise :class:`ConfigError` on a problem.

    In a multirun, swept values are left to each job (which checks its own config the same way) and only
    the sweep directory is checked here.
    """
    from hydra import compose, initialize_config_dir

    parsed = parse_overrides(overrides)
    fixed = [o.input_line for o in parsed if not (multirun and o.is_sweep_override())]
    groups = [o.input_line for o in parsed if not (multirun and o.is_sweep_override()) and _is_group(o.key_or_group)]
    try:
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3", job_name="cli"):
            full = compose(command, overrides=fixed, return_hydra_config=True)
            reference = compose(command, overrides=groups)
    except Exception as err:  # Hydra's composition errors: a misspelt key or group option
        raise ConfigError(_hydra_message(err)) from err
    key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    run_dir = Path(str(OmegaConf.select(full, key)))
    cfg = OmegaConf.create(OmegaConf.to_container(full, resolve=False))
    del cfg["hydra"]
    add_user_constraints(cfg, reference)
    check_known_keys(cfg, reference)
    # under torchrun every rank makes the same directory at once: a probe by one could remove another's
    created_root = check_can_create(run_dir, key) if int(os.environ.get("WORLD_SIZE", "1")) <= 1 else None
    if not multirun:
        module = importlib.import_module(f"safe_skills.commands.{command}")
        module.validate(cfg)
    return Preflight(cfg, run_dir, created_root)


def _hydra_message(err: Exception) -> str:
    text = str(err).strip()
    if err.__cause__ is not None and str(err.__cause__).strip() not in text:
        text += "\n" + str(err.__cause__).strip()
    return text


def _added_keys(cfg: DictConfig, reference: DictConfig, prefix: str = "") -> Iterator[tuple[str, DictConfig]]:
    """(dotted key, reference mapping it is missing from) for every key of ``cfg`` that ``reference`` lacks.
    A mapping that is empty in the reference is open: any key may go in."""
    for key in cfg:
        path = f"{prefix}.{key}" if prefix else str(key)
        if key not in reference:
            yield path, reference
            continue
        value, ref = cfg[key], reference[key]
        if isinstance(value, DictConfig) and isinstance(ref, DictConfig) and len(ref) > 0:
            yield from _added_keys(value, ref, path)


def add_user_constraints(cfg: DictConfig, reference: DictConfig) -> None:
    """Import the modules named in ``safety.modules`` and give ``reference`` the default settings of the
    constraints they register, so that ``+safety.<name>.<key>=...`` of such a constraint is a known key."""
    modules = OmegaConf.select(cfg, "safety.modules")
    if not modules or "safety" not in reference:
        return
    from safe_skills.envs.safety import CONSTRAINTS
    from safe_skills.envs.safety.registry import import_constraint_modules

    import_constraint_modules(modules)
    with open_dict(reference):
        for name, constraint in CONSTRAINTS.items():
            if name not in reference.safety:
                reference.safety[name] = OmegaConf.create(dataclasses.asdict(constraint.config_type()))


def check_known_keys(cfg: DictConfig, reference: DictConfig) -> None:
    """Refuse keys added with ``+key=value`` that the packaged config does not have, naming the allowed ones.

    The reference is the packaged config with the same group choices (``+experiment=...``, ``algo=...``);
    under ``algo.ppo`` the keyword arguments of rsl-rl-lib's PPO are allowed too.
    """
    problems = []
    for path, parent in _added_keys(cfg, reference):
        allowed = sorted(str(k) for k in parent)
        if path.rsplit(".", 1)[0] == "algo.ppo":
            extra = _ppo_arguments()
            if path.rsplit(".", 1)[1] in extra:
                continue
            allowed = sorted(set(allowed) | extra)
        where = path.rsplit(".", 1)[0] if "." in path else "the top level"
        problems.append(f"unknown key {path} (added with +{path}=...); allowed keys of {where}: {', '.join(allowed)}")
    if problems:
        raise ConfigError("\n".join(problems))


def _ppo_arguments() -> set[str]:
    from rsl_rl.algorithms import PPO

    skip = {"self", "actor", "critic", "storage", "device", "multi_gpu_cfg", "kwargs"}
    return {name for name in inspect.signature(PPO.__init__).parameters if name not in skip}
