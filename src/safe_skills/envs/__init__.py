"""Batched simulation environments."""

from safe_skills.envs.ambidex_box_cfg import EnvCfg, SafetyCfg, SimCfg

__all__ = ["AmbidexBoxEnv", "EnvCfg", "SafetyCfg", "SimCfg"]


def __getattr__(name: str):
    # Import the env lazily: it pulls in Newton and Warp.
    if name == "AmbidexBoxEnv":
        from safe_skills.envs.ambidex_box_env import AmbidexBoxEnv

        return AmbidexBoxEnv
    raise AttributeError(name)
