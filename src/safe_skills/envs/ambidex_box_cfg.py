"""Typed configuration of the AMBIDEX box scene (the ``env`` and ``sim`` config groups; ``safety`` is
:class:`safe_skills.envs.safety.SafetyCfg`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from safe_skills.config_utils import require, require_finite


@dataclass
class TableCfg:
    """A static slab in every world; the box starts on its top surface."""

    center_x: float = 0.42
    size_x: float = 0.6
    size_y: float = 0.9
    thickness: float = 0.05
    top_z: float = 0.70
    friction: float = 1.0

    def __post_init__(self) -> None:
        for name in ("size_x", "size_y", "thickness"):
            value = getattr(self, name)
            require(value > 0.0, f"env.table.{name}", value, "a positive length in metres")
        require_finite("env.table.top_z", self.top_z)


@dataclass
class BoxCfg:
    """The free cube that the robot manipulates."""

    size: float = 0.2
    mass: float = 0.6
    friction: float = 1.0
    home_x: float = 0.42
    home_y: float = 0.0

    def __post_init__(self) -> None:
        require(0.02 <= self.size <= 0.5, "env.box.size", self.size, "an edge length in [0.02, 0.5] m")
        require(0.01 <= self.mass <= 20.0, "env.box.mass", self.mass, "a mass in [0.01, 20] kg")
        require(0.0 <= self.friction <= 3.0, "env.box.friction", self.friction, "a friction in [0, 3]")


@dataclass
class ResetCfg:
    """Randomisation of the initial state s_0 ~ p(s_0).

    The defaults keep the hand pads at least 1 cm clear of the box (docs/env.md measures it): the box yaw is a
    multiple of pi/2 (the cube looks the same) plus at most ``box_yaw_noise``, and its y noise is small, since
    the pads face it along y.
    """

    joint_noise: float = 0.02
    """Half-width (rad) of the uniform noise added to each joint of the home pose."""
    box_x_noise: float = 0.04
    """Half-width (m) of the uniform noise on the box's x around its home position."""
    box_y_noise: float = 0.01
    """Half-width (m) of the uniform noise on the box's y (towards a pad)."""
    box_yaw_quarter_turns: bool = True
    """Start the box at a uniformly drawn multiple of pi/2 of yaw (plus the noise below)."""
    box_yaw_noise: float = 0.08
    """Half-width (rad) of the uniform yaw noise."""

    def __post_init__(self) -> None:
        require(0.0 <= self.joint_noise <= 0.5, "env.reset.joint_noise", self.joint_noise, "radians in [0, 0.5]")
        require(0.0 <= self.box_x_noise <= 0.2, "env.reset.box_x_noise", self.box_x_noise, "metres in [0, 0.2]")
        require(0.0 <= self.box_y_noise <= 0.2, "env.reset.box_y_noise", self.box_y_noise, "metres in [0, 0.2]")
        require(0.0 <= self.box_yaw_noise <= math.pi, "env.reset.box_yaw_noise", self.box_yaw_noise,
                "radians in [0, pi]")


TARGET_REFERENCES = ("home", "current")


@dataclass
class ActionCfg:
    """How an action a in [-1, 1]^14 becomes joint torques (``env.action.type``).

    ``impedance`` (default): a moves each joint's equilibrium, q* = clip(q_ref + a * target_range * half_range,
    lower, upper), set once per control step, and the torque tau = clamp(Kp (q* - q) - Kd qd, -effort, effort)
    is evaluated at every physics step; Kp = I_j (2 pi stiffness_hz)^2 and Kd = 2 damping_ratio I_j (2 pi stiffness_hz) from each
    joint's effective inertia I_j at the home pose (armature included), or the given ``stiffness``. The
    clamped torque is what the robot applies and what contacts feel: force control through a joint
    impedance law, as on a torque-controlled arm. ``target_reference`` picks q_ref: ``home`` (default) makes an
    action an absolute posture, so a held action settles at one; ``current`` (the joint's position at the start of
    the control step) makes it a step from where the joint is, so a held action keeps the joint moving at a steady
    speed (about Kp delta / (Kd + joint damping + Kp dt / 2) for a step delta; docs/env.md) until a limit or a
    contact stops it.

    ``torque``: tau = a * effort, held over the policy step (the scene's original action space).
    """

    type: str = "impedance"
    stiffness_hz: float = 1.5
    """Natural frequency of each joint's impedance (Hz)."""
    damping_ratio: float = 1.0
    """1 = critically damped."""
    stiffness: list[float] | None = None
    """14 stiffnesses (N m / rad) instead of the inertia-based ones."""
    target_range: float = 1.0
    """a = +-1 moves the equilibrium by this fraction of the joint's half-range from q_ref (then clipped)."""
    target_reference: str = "home"
    """q_ref of the impedance law: ``home`` (absolute postures) or ``current`` (steps from the present position)."""
    smoothing: float = 1.0
    """alpha of a first-order filter on the commanded action, a_f <- a_f + alpha (a - a_f) once per control step,
    the action law then acting on a_f (a_f starts at 0 at every reset). 1 = no filter. Below 1 the policy's sampling
    noise is averaged over about 1 / alpha steps while a held action still settles where it did."""

    def __post_init__(self) -> None:
        require(self.type in ("impedance", "torque"), "env.action.type", self.type, "impedance or torque")
        require(0.05 <= self.stiffness_hz <= 50.0, "env.action.stiffness_hz", self.stiffness_hz, "a rate in [0.05, 50] Hz")
        require(0.0 <= self.damping_ratio <= 10.0, "env.action.damping_ratio", self.damping_ratio, "a value in [0, 10]")
        require(self.target_reference in TARGET_REFERENCES, "env.action.target_reference", self.target_reference,
                " or ".join(TARGET_REFERENCES))
        require(0.0 < self.smoothing <= 1.0, "env.action.smoothing", self.smoothing,
                "a filter rate in (0, 1] (1: no filter)")
        require(0.0 < self.target_range <= 2.0, "env.action.target_range", self.target_range, "a value in (0, 2]")
        if self.stiffness is not None:
            require(len(self.stiffness) == 14 and all(k > 0 for k in self.stiffness), "env.action.stiffness",
                    self.stiffness, "14 positive values (N m / rad), or null")

    @property
    def can_hold(self) -> bool:
        """Whether this law has an action that holds the robot still (HRL's ``task.hold_within``): the impedance
        law does (its equilibrium set to the joint positions), raw torque does not."""
        return self.type == "impedance"


@dataclass
class EnvCfg:
    """The batched environment: how many worlds, how long an episode, which robot."""

    name: str = "ambidex_box"
    num_envs: int | None = None
    """Parallel worlds; ``None`` picks 4096 on CUDA and 16 on the CPU."""
    episode_length: int = 75
    """Horizon T in policy steps (3 s at the default 25 Hz; the paper's T_train = 300 steps at 100 Hz)."""
    decimation: int = 8
    """Physics steps per policy step: the policy acts at sim.physics_hz / decimation (25 Hz by default)."""
    urdf: str | None = None
    """Robot URDF; ``None`` uses the packaged ``robots/ambidex_urdf/ambidex.urdf``."""
    home_pose: list[float] | None = None
    """14 joint positions (right_j1..7, left_j1..7); ``None`` uses the robot module's HOME_POSE."""
    world_spacing: float = 0.0
    """Distance between world origins (for viewing only; MuJoCo worlds never collide with each other)."""
    table: TableCfg = field(default_factory=TableCfg)
    box: BoxCfg = field(default_factory=BoxCfg)
    reset: ResetCfg = field(default_factory=ResetCfg)
    action: ActionCfg = field(default_factory=ActionCfg)

    def __post_init__(self) -> None:
        require(self.name == "ambidex_box", "env.name", self.name, "'ambidex_box' for this config")
        if self.num_envs is not None:
            require(1 <= self.num_envs <= 262144, "env.num_envs", self.num_envs, "an integer in [1, 262144]")
        require(1 <= self.episode_length <= 100000, "env.episode_length", self.episode_length, "an integer >= 1")
        require(1 <= self.decimation <= 100, "env.decimation", self.decimation, "an integer in [1, 100]")
        require(self.world_spacing >= 0.0, "env.world_spacing", self.world_spacing, "a distance >= 0")
        if self.home_pose is not None:
            require(len(self.home_pose) == 14, "env.home_pose", self.home_pose, "a list of 14 joint positions")


@dataclass
class SimCfg:
    """Physics: Newton's SolverMuJoCo on the mujoco-warp backend."""

    physics_hz: float = 200.0
    """Rate of the physics solver (dt = 1 / physics_hz); the safety indicators are checked at every physics step."""
    iterations: int = 20
    ls_iterations: int = 10
    solver: str = "newton"
    integrator: str = "implicitfast"
    cone: str = "pyramidal"
    njmax: int = 160
    """Constraint rows per world (contacts, limits)."""
    nconmax: int = 48
    """Contacts per world."""
    joint_armature: float = 0.01
    """Rotor inertia (kg m^2) added to every robot joint; stabilises light, fast links."""
    joint_damping: float = 0.2
    """Viscous joint damping (N m s / rad)."""
    motor_speed_limit: bool = True
    """Torque falls linearly to zero at each joint's published top speed (a DC motor's torque-speed line)."""
    gravity_compensation: bool = True
    """Compensate the robot's weight (MuJoCo body_gravcomp), as a torque-controlled arm's firmware does."""
    cuda_graph: bool = True
    """Capture the env step in a CUDA graph (CUDA only)."""
    visual_shapes: bool = False
    """Keep the URDF's visual-only shapes in the model. Nothing here draws them (the physics skips them and the
    animations draw the bodies), and they are 20 of a world's 42 shapes: without them the model of 16,384 worlds
    builds in 5.1-5.5 s instead of 7.3-7.7 (2-core CPU, docs/benchmarks.md). True for a viewer that draws them; a URDF
    whose collision shapes are mesh files keeps them."""

    def __post_init__(self) -> None:
        require(10.0 <= self.physics_hz <= 10000.0, "sim.physics_hz", self.physics_hz, "a rate in [10, 10000] Hz")
        require(1 <= self.iterations <= 1000, "sim.iterations", self.iterations, "an integer in [1, 1000]")
        require(1 <= self.ls_iterations <= 1000, "sim.ls_iterations", self.ls_iterations, "an integer in [1, 1000]")
        require(self.solver in ("newton", "cg"), "sim.solver", self.solver, "'newton' or 'cg'")
        require(
            self.integrator in ("euler", "implicitfast", "implicit"),
            "sim.integrator",
            self.integrator,
            "'euler', 'implicitfast' or 'implicit'",
        )
        require(self.cone in ("pyramidal", "elliptic"), "sim.cone", self.cone, "'pyramidal' or 'elliptic'")
        require(self.njmax >= 8, "sim.njmax", self.njmax, "an integer >= 8")
        require(self.nconmax >= 1, "sim.nconmax", self.nconmax, "an integer >= 1")
        require(self.joint_armature >= 0.0, "sim.joint_armature", self.joint_armature, "a value >= 0")
        require(self.joint_damping >= 0.0, "sim.joint_damping", self.joint_damping, "a value >= 0")
