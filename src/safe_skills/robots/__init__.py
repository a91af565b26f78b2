"""Robot models used by safe_skills (the AMBIDEX-like dual-arm robot)."""

from safe_skills.robots.ambidex import (
    HOME_POSE,
    JOINT_NAMES,
    PAD_LINKS,
    RobotSpec,
    default_urdf_path,
    load_robot_spec,
)

__all__ = [
    "HOME_POSE",
    "JOINT_NAMES",
    "PAD_LINKS",
    "RobotSpec",
    "default_urdf_path",
    "load_robot_spec",
]
