"""Unsafe-state indicators I(s), computed per world in Warp kernels on the simulation device."""

from safe_skills.envs.safety.constraints import (
    CONSTRAINTS,
    SafetyConstraint,
    SceneView,
    register_constraint,
)
from safe_skills.envs.safety.monitor import SafetyMonitor

__all__ = ["CONSTRAINTS", "SafetyConstraint", "SafetyMonitor", "SceneView", "register_constraint"]
