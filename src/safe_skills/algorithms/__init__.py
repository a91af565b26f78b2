"""Learning algorithms: SASD, an extension of rsl-rl-lib's PPO."""

from safe_skills.algorithms.lagrange import LagrangeMultiplier
from safe_skills.algorithms.sasd import SASD

__all__ = ["SASD", "LagrangeMultiplier"]
