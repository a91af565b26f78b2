"""Typed configuration of the point-mass testbed (the ``env=pointmass`` config)."""

from __future__ import annotations

from dataclasses import dataclass, field

from safe_skills.config_utils import require


@dataclass
class RegionCfg:
    """(1) The point must stay inside the disk of ``radius`` m around the origin."""

    enabled: bool = True
    radius: float = 1.0


@dataclass
class SpeedCfg:
    """(2) The point must not move faster than ``max_speed`` m/s."""

    enabled: bool = True
    max_speed: float = 0.4


@dataclass
class PointMassSafetyCfg:
    """The testbed's two unsafe-state indicators, checked at every physics substep."""

    region: RegionCfg = field(default_factory=RegionCfg)
    speed: SpeedCfg = field(default_factory=SpeedCfg)

    def __post_init__(self) -> None:
        require(self.region.radius > 0.0, "env.safety.region.radius", self.region.radius, "a radius > 0 m")
        require(self.speed.max_speed > 0.0, "env.safety.speed.max_speed", self.speed.max_speed, "a speed > 0 m/s")


@dataclass
class PointMassCfg:
    """N worlds of a 2-D point mass pushed by a bounded force against viscous drag.

    dv/dt = force_gain * a - damping * v, a in [-1, 1]^2: the top speed is force_gain / damping, reached
    after about 1 / damping seconds. Skill discovery's reward grows with the distance travelled, so its
    skills run at top speed and leave the safe disk; a safe repertoire must brake before the edge.
    """

    name: str = "pointmass"
    num_envs: int | None = None
    """Parallel worlds; ``None`` picks 1024 on the CPU and 4096 on CUDA."""
    episode_length: int = 90
    """Horizon T in policy steps."""
    control_dt: float = 0.1
    """Seconds per policy step."""
    substeps: int = 4
    """Integration steps per policy step (the constraints are checked after each)."""
    force_gain: float = 1.0
    """Acceleration (m/s^2) per unit action."""
    damping: float = 2.0
    """Viscous drag rate (1/s)."""
    reset_radius: float = 0.1
    """Initial positions are uniform in the disk of this radius (m); the initial velocity is zero."""
    cuda_graph: bool = True
    safety: PointMassSafetyCfg = field(default_factory=PointMassSafetyCfg)

    def __post_init__(self) -> None:
        require(self.name == "pointmass", "env.name", self.name, "'pointmass' for this config")
        if self.num_envs is not None:
            require(1 <= self.num_envs <= 1 << 22, "env.num_envs", self.num_envs, "an integer in [1, 4194304]")
        require(1 <= self.episode_length <= 100000, "env.episode_length", self.episode_length, "an integer >= 1")
        require(0.0 < self.control_dt <= 1.0, "env.control_dt", self.control_dt, "seconds in (0, 1]")
        require(1 <= self.substeps <= 1000, "env.substeps", self.substeps, "an integer in [1, 1000]")
        require(self.force_gain > 0.0, "env.force_gain", self.force_gain, "a value > 0")
        require(self.damping >= 0.0, "env.damping", self.damping, "a value >= 0")
        require(self.reset_radius >= 0.0, "env.reset_radius", self.reset_radius, "a radius >= 0 m")
        require(self.reset_radius < self.safety.region.radius, "env.reset_radius", self.reset_radius,
                f"a radius below env.safety.region.radius ({self.safety.region.radius}): s_0 must be safe")
