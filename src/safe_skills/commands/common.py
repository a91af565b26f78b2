"""Helpers shared by the sub-commands: device selection, seeding and building the env from a config."""

from __future__ import annotations

import random

import numpy as np
import torch
from omegaconf import DictConfig

from safe_skills.config_utils import ConfigError, from_mapping
from safe_skills.envs.ambidex_box_cfg import EnvCfg, SafetyCfg, SimCfg


def resolve_device(device: str) -> str:
    """Map ``auto`` to ``cuda`` when a GPU is usable (else ``cpu``) and validate explicit choices."""
    import warp as wp

    device = str(device)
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


def seed_everything(seed: int) -> None:
    """Seed Python, numpy and torch (the env seeds its own Warp random streams)."""
    if not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed={seed!r} is not allowed: expected an integer >= 0")
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def env_configs(cfg: DictConfig) -> tuple[EnvCfg, SimCfg, SafetyCfg]:
    """The typed env, sim and safety configs of a composed Hydra config."""
    return (
        from_mapping(EnvCfg, cfg.env, "env"),
        from_mapping(SimCfg, cfg.sim, "sim"),
        from_mapping(SafetyCfg, cfg.safety, "safety"),
    )


ENV_NAMES = ("ambidex_box", "pointmass")


def env_name(cfg: DictConfig) -> str:
    """Which scene ``cfg.env`` describes (``env.name``): the AMBIDEX box scene or the point-mass testbed."""
    name = cfg.env.get("name", "ambidex_box")
    if name not in ENV_NAMES:
        raise ConfigError(f"env.name={name!r} is not allowed: expected one of {', '.join(ENV_NAMES)}")
    return name


def make_env(cfg: DictConfig, device: str, seed: int | None = None):
    """Build the env described by ``cfg`` on ``device`` (seed: ``cfg.seed`` unless given): an
    :class:`~safe_skills.envs.AmbidexBoxEnv`, or the point-mass testbed for ``env=pointmass``."""
    seed = int(cfg.seed if seed is None else seed)
    if env_name(cfg) == "pointmass":
        from safe_skills.envs.pointmass import PointMassCfg
        from safe_skills.envs.pointmass.env import PointMassEnv

        return PointMassEnv(from_mapping(PointMassCfg, cfg.env, "env"), device=device, seed=seed)
    from safe_skills.envs.ambidex_box_env import AmbidexBoxEnv

    env_cfg, sim_cfg, safety_cfg = env_configs(cfg)
    return AmbidexBoxEnv(env_cfg, sim_cfg, safety_cfg, device=device, seed=seed)
