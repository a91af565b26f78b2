"""Batched simulation environments."""

from safe_skills.envs.ambidex_box_cfg import EnvCfg, SimCfg

__all__ = ["AmbidexBoxEnv", "EnvCfg", "SafetyCfg", "SimCfg"]


def __getattr__(name: str):
    # Imported lazily: the env pulls in Newton and Warp, the safety settings Warp (their kernels).
    if name == "AmbidexBoxEnv":
        from safe_skills.envs.ambidex_box_env import AmbidexBoxEnv

        return AmbidexBoxEnv
    if name == "SafetyCfg":
        from safe_skills.envs.safety import SafetyCfg

        return SafetyCfg
    raise AttributeError(name)
