"""The point-mass testbed: a small env where the right answer of safe skill discovery is known."""

from safe_skills.envs.pointmass.cfg import PointMassCfg, PointMassSafetyCfg, RegionCfg, SpeedCfg

__all__ = ["PointMassCfg", "PointMassEnv", "PointMassSafetyCfg", "RegionCfg", "SpeedCfg"]


def __getattr__(name: str):
    # Import the env lazily: it pulls in Warp.
    if name == "PointMassEnv":
        from safe_skills.envs.pointmass.env import PointMassEnv

        return PointMassEnv
    raise AttributeError(name)
