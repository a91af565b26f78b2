"""Building the env a composed config describes: the AMBIDEX box scene or the point-mass testbed.

The commands, the evaluation code and the export all build their envs here, from a Hydra config's ``env``,
``sim`` and ``safety`` sections (a command's own config, or the run config a checkpoint carries).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from omegaconf import DictConfig

from safe_skills.config_utils import ConfigError, from_mapping
from safe_skills.envs.ambidex_box_cfg import EnvCfg, SimCfg

if TYPE_CHECKING:
    from safe_skills.envs.safety import SafetyCfg

ENV_NAMES = ("ambidex_box", "pointmass")


def env_configs(cfg: DictConfig) -> tuple[EnvCfg, SimCfg, SafetyCfg]:
    """The typed env, sim and safety configs of a composed Hydra config (the modules named in
    ``safety.modules`` are imported first: their constraints are configured there too)."""
    from safe_skills.envs.safety import SafetyCfg

    return (
        from_mapping(EnvCfg, cfg.env, "env"),
        from_mapping(SimCfg, cfg.sim, "sim"),
        SafetyCfg.from_mapping(cfg.safety),
    )


def check_env_config(cfg: DictConfig):
    """The typed env config of ``cfg`` (AMBIDEX: ``EnvCfg``, with ``sim`` and ``safety`` checked too; the point-mass
    testbed: ``PointMassCfg``), built without a simulator: a bad value fails here with its key named."""
    if env_name(cfg) == "pointmass":
        from safe_skills.envs.pointmass import PointMassCfg

        return from_mapping(PointMassCfg, cfg.env, "env")
    return env_configs(cfg)[0]


def env_can_hold(cfg: DictConfig) -> bool:
    """Whether the env ``cfg`` describes has an action that holds the robot still (HRL's ``task.hold_within``),
    decided without a simulator as the envs' ``can_hold`` decides it: the point mass always (a PD law on its
    position), AMBIDEX with the joint-impedance law (its equilibrium set to the joint positions), not raw torque."""
    if env_name(cfg) == "pointmass":
        return True
    return check_env_config(cfg).action.can_hold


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
    from safe_skills.envs.warp_runtime import warp_kernels_cached

    seed = int(cfg.seed if seed is None else seed)
    name = env_name(cfg)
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
