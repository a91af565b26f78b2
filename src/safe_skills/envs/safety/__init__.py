"""Unsafe-state indicators I(s), computed per world in Warp kernels on the simulation device.

Importing this package registers the paper's five constraints, in bit order; a constraint of your own
registers itself the same way (docs/safety.md).
"""

from safe_skills.envs.safety.registry import CONSTRAINTS, Constraint, ConstraintCfg, register_constraint
from safe_skills.envs.safety.scene_view import SceneView

from safe_skills.envs.safety import joint_position  # noqa: F401  (the paper's five register in bit order: 0)
from safe_skills.envs.safety import joint_velocity  # noqa: F401  (1)
from safe_skills.envs.safety import contact_force  # noqa: F401  (2)
from safe_skills.envs.safety import hand_speed  # noqa: F401  (3)
from safe_skills.envs.safety import workspace  # noqa: F401  (4)
from safe_skills.envs.safety.config import SafetyCfg

__all__ = ["CONSTRAINTS", "Constraint", "ConstraintCfg", "SafetyCfg", "SafetyMonitor", "SceneView",
           "register_constraint"]


def __getattr__(name: str):
    # The monitor pulls in torch: imported on first use, so that checking a config needs no torch.
    if name == "SafetyMonitor":
        from safe_skills.envs.safety.monitor import SafetyMonitor

        return SafetyMonitor
    raise AttributeError(name)
