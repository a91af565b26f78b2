"""Helpers shared by the sub-commands: device selection, seeding and building the env from a config."""

from __future__ import annotations

import random
import re
from typing import TYPE_CHECKING

from omegaconf import DictConfig

from safe_skills.config_utils import ConfigError, from_mapping, require
from safe_skills.envs.ambidex_box_cfg import EnvCfg, SimCfg

if TYPE_CHECKING:
    from safe_skills.envs.safety import SafetyCfg

DEVICE_PATTERN = re.compile(r"^(auto|cpu|cuda|cuda:\d+)$")


def check_device(device: str) -> None:
    """Raise :class:`ConfigError` unless ``device`` is auto, cpu, cuda or cuda:N (no GPU is probed)."""
    require(bool(DEVICE_PATTERN.match(str(device))), "device", str(device), "auto, cpu, cuda or cuda:N")


def resolve_device(device: str, verbose: bool = False) -> str:
    """Map ``auto`` to ``cuda`` when a GPU is usable (else ``cpu``) and validate explicit choices."""
    import torch
    import warp as wp

    from safe_skills.commands.console import init_warp

    device = str(device)
    check_device(device)
    init_warp(verbose)
    cuda_ok = torch.cuda.is_available() and wp.get_cuda_device_count() > 0
    if device == "auto":
        return "cuda:0" if cuda_ok else "cpu"
    if device == "cpu":
        return device
    if device == "cuda" or device.startswith("cuda:"):
        if not cuda_ok:
            raise ConfigError(f"device={device!r} is not allowed here: no CUDA GPU is visible; use device=cpu")
        return "cuda:0" if device == "cuda" else device
    raise ConfigError(f"device={device!r} is not allowed: expected auto, cpu, cuda or cuda:N")


def check_seed(seed: int) -> None:
    """Raise :class:`ConfigError` unless ``seed`` is an integer >= 0."""
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"seed={seed!r} is not allowed: expected an integer >= 0")


def seed_everything(seed: int) -> None:
    """Seed Python, numpy and torch (the env seeds its own Warp random streams)."""
    import numpy as np
    import torch

    check_seed(seed)
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def env_configs(cfg: DictConfig) -> tuple[EnvCfg, SimCfg, SafetyCfg]:
    """The typed env, sim and safety configs of a composed Hydra config (the modules named in
    ``safety.modules`` are imported first: their constraints are configured there too)."""
    from safe_skills.envs.safety import SafetyCfg

    return (
        from_mapping(EnvCfg, cfg.env, "env"),
        from_mapping(SimCfg, cfg.sim, "sim"),
        SafetyCfg.from_mapping(cfg.safety),
    )


ENV_NAMES = ("ambidex_box", "pointmass")


def check_env_config(cfg: DictConfig):
    """The typed env config of ``cfg`` (AMBIDEX: ``EnvCfg``, with ``sim`` and ``safety`` checked too; the point-mass
    testbed: ``PointMassCfg``), built without a simulator: a bad value fails here with its key named."""
    if env_name(cfg) == "pointmass":
        from safe_skills.envs.pointmass import PointMassCfg

        return from_mapping(PointMassCfg, cfg.env, "env")
    return env_configs(cfg)[0]


def env_name(cfg: DictConfig) -> str:
    """Which scene ``cfg.env`` describes (``env.name``): the AMBIDEX box scene or the point-mass testbed."""
    name = cfg.env.get("name", "ambidex_box")
    if name not in ENV_NAMES:
        raise ConfigError(f"env.name={name!r} is not allowed: expected one of {', '.join(ENV_NAMES)}")
    return name


def make_env(cfg: DictConfig, device: str, seed: int | None = None):
    """Build the env described by ``cfg`` on ``device`` (seed: ``cfg.seed`` unless given): an
    :class:`~safe_skills.envs.AmbidexBoxEnv`, or the point-mass testbed for ``env=pointmass``. Says so first
    when Warp will compile the simulator's kernels (a cold kernel cache)."""
    seed = int(cfg.seed if seed is None else seed)
    name = env_name(cfg)
    from safe_skills.commands.console import warp_kernels_cached

    if not warp_kernels_cached("cpu" if str(device) == "cpu" else "cuda"):
        where = "about a minute on a CPU" if str(device) == "cpu" else "a minute or two"
        print(f"compiling Warp kernels (first run only, {where}) ...", flush=True)
    if name == "pointmass":
        from safe_skills.envs.pointmass import PointMassCfg
        from safe_skills.envs.pointmass.env import PointMassEnv

        return PointMassEnv(from_mapping(PointMassCfg, cfg.env, "env"), device=device, seed=seed)
    from safe_skills.envs.ambidex_box_env import AmbidexBoxEnv

    env_cfg, sim_cfg, safety_cfg = env_configs(cfg)
    return AmbidexBoxEnv(env_cfg, sim_cfg, safety_cfg, device=device, seed=seed)


def resume_differences(cfg: DictConfig, sections: tuple[str, ...], free: tuple[str, ...], changes: str) -> list[str]:
    """Settings in ``sections`` (less ``free``) where ``cfg`` differs from its ``resume`` checkpoint's run config.

    Raises :class:`~safe_skills.runners.checkpoints.CheckpointError` listing them unless
    ``resume_allow_changes``; then returns them for a warning. ``changes`` says what they would change."""
    from omegaconf import OmegaConf

    from safe_skills.runners.checkpoints import CheckpointError, config_differences, load_checkpoint

    payload = load_checkpoint(cfg.resume, map_location="cpu")
    saved = payload.get("run_config") or {}
    diffs = config_differences(saved, OmegaConf.to_container(cfg, resolve=True), sections, free)
    if diffs and not cfg.resume_allow_changes:
        listing = "\n  ".join(diffs)
        raise CheckpointError(
            f"resume={cfg.resume} was trained with other settings; resuming would change {changes}:\n  {listing}\n"
            "use the checkpoint's values (they are in its run's .hydra/config.yaml), or pass "
            "resume_allow_changes=true to resume with these changes")
    return diffs


def warn_resume_changes(tag: str, changes: list[str]) -> None:
    """Print the settings a resume goes on with although they differ from the checkpoint's."""
    if changes:
        print(f"{tag} warning: resuming with settings that differ from the checkpoint's:\n  " + "\n  ".join(changes),
              flush=True)
