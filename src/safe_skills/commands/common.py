"""Helpers shared by the sub-commands: device selection, seeding, resume checks; the env is built by
:mod:`safe_skills.envs.factory` (its names are imported here for the commands)."""

from __future__ import annotations

import random
import re

from omegaconf import DictConfig

from safe_skills.config_utils import ConfigError, require
from safe_skills.envs.factory import ENV_NAMES, check_env_config, env_configs, env_name, make_env

__all__ = ["ENV_NAMES", "check_device", "check_env_config", "check_seed", "env_configs", "env_name", "make_env",
           "resolve_device", "resume_differences", "seed_everything", "warn_resume_changes"]

DEVICE_PATTERN = re.compile(r"^(auto|cpu|cuda|cuda:\d+)$")


def check_device(device: str) -> None:
    """Raise :class:`ConfigError` unless ``device`` is auto, cpu, cuda or cuda:N (no GPU is probed)."""
    require(bool(DEVICE_PATTERN.match(str(device))), "device", str(device), "auto, cpu, cuda or cuda:N")


def resolve_device(device: str, verbose: bool = False) -> str:
    """Map ``auto`` to ``cuda`` when a GPU is usable (else ``cpu``) and validate explicit choices."""
    import torch
    import warp as wp

    from safe_skills.envs.warp_runtime import init_warp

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


SAME_RESULTS_KEYS = ("sim.cuda_graph", "sim.visual_shapes")
"""Settings that change how a step is run or built, never its result (a CUDA graph replays the same launches; the
physics skips visual-only shapes): a resume may change them freely, and a checkpoint written before one existed
resumes without it."""


def resume_differences(cfg: DictConfig, sections: tuple[str, ...], free: tuple[str, ...], changes: str) -> list[str]:
    """Settings in ``sections`` (less ``free`` and :data:`SAME_RESULTS_KEYS`) where ``cfg`` differs from its
    ``resume`` checkpoint's run config.

    Raises :class:`~safe_skills.runners.checkpoints.CheckpointError` listing them unless
    ``resume_allow_changes``; then returns them for a warning. ``changes`` says what they would change."""
    from omegaconf import OmegaConf

    from safe_skills.runners.checkpoints import CheckpointError, config_differences, load_checkpoint

    payload = load_checkpoint(cfg.resume, map_location="cpu")
    saved = payload.get("run_config") or {}
    diffs = config_differences(saved, OmegaConf.to_container(cfg, resolve=True), sections,
                               (*free, *SAME_RESULTS_KEYS))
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
