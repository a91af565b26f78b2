"""Building the Newton model of N worlds, each with the AMBIDEX robot, a table and a free box."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import warp as wp

import newton
from newton.solvers import SolverMuJoCo
from safe_skills.envs.ambidex_box_cfg import EnvCfg, SimCfg
from safe_skills.robots.ambidex import JOINT_NAMES, PAD_LINKS, RobotSpec


@dataclass
class SceneLayout:
    """Where things are inside one world of the finalised model (indices are per world)."""

    num_worlds: int
    coords_per_world: int
    dofs_per_world: int
    bodies_per_world: int
    robot_q_start: int
    robot_qd_start: int
    robot_dof_count: int
    box_q_start: int
    box_qd_start: int
    box_body: int
    pad_bodies: tuple[int, ...]
    robot_bodies: tuple[int, ...]
    box_rest_z: float


def _label_tail(label: str) -> str:
    """The last path element of a Newton label (``"ambidex/right_pad"`` -> ``"right_pad"``)."""
    return label.replace("\\", "/").split("/")[-1]


def urdf_source(urdf_path: str | Path, visual_shapes: bool) -> str:
    """What :func:`build_world` gives Newton's ``add_urdf``: the file's path, or without ``visual_shapes`` its XML
    with every link's ``<visual>`` elements removed (the physics never uses them). A URDF that still names a file
    (a collision mesh, whose path is relative to the URDF) is given by its path, visuals and all."""
    if visual_shapes:
        return str(urdf_path)
    root = ET.parse(urdf_path).getroot()
    removed = 0
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
            removed += 1
    if removed == 0 or any(element.get("filename") for element in root.iter()):
        return str(urdf_path)
    return ET.tostring(root, encoding="unicode")


def build_world(env_cfg: EnvCfg, sim_cfg: SimCfg, spec: RobotSpec) -> newton.ModelBuilder:
    """One world: robot (effort-controlled, gravity-compensated), table slab and a free cube."""
    builder = newton.ModelBuilder()
    SolverMuJoCo.register_custom_attributes(builder)
    builder.add_urdf(
        urdf_source(spec.urdf_path, sim_cfg.visual_shapes),
        floating=False,
        enable_self_collisions=False,
        collapse_fixed_joints=False,
    )
    # Pure torque control: no joint drive, the action becomes joint_f (see kernels.apply_actions).
    for dof in range(builder.joint_dof_count):
        builder.joint_target_ke[dof] = 0.0
        builder.joint_target_kd[dof] = 0.0
        builder.joint_target_mode[dof] = int(newton.JointTargetMode.EFFORT)
        builder.joint_armature[dof] = sim_cfg.joint_armature
        builder.joint_damping[dof] = sim_cfg.joint_damping
    robot_body_count = builder.body_count

    table = env_cfg.table
    table_cfg = newton.ModelBuilder.ShapeConfig(mu=table.friction)
    builder.add_shape_box(
        -1,
        xform=wp.transform(wp.vec3(table.center_x, 0.0, table.top_z - 0.5 * table.thickness), wp.quat_identity()),
        hx=0.5 * table.size_x,
        hy=0.5 * table.size_y,
        hz=0.5 * table.thickness,
        cfg=table_cfg,
        label="table",
    )
    box = env_cfg.box
    half = 0.5 * box.size
    box_body = builder.add_body(
        xform=wp.transform(wp.vec3(box.home_x, box.home_y, table.top_z + half), wp.quat_identity()), label="box"
    )
    box_cfg = newton.ModelBuilder.ShapeConfig(mu=box.friction, density=box.mass / box.size**3)
    builder.add_shape_box(box_body, hx=half, hy=half, hz=half, cfg=box_cfg, label="box_geom")
    if sim_cfg.gravity_compensation:
        _set_gravity_compensation(builder, range(robot_body_count))
    assert box_body == robot_body_count, "the box must be the last body of a world"
    return builder


def _set_gravity_compensation(builder: newton.ModelBuilder, bodies: range) -> None:
    """Set MuJoCo's body_gravcomp = 1 for the given bodies (the solver then cancels their weight)."""
    attr = builder.custom_attributes["mujoco:gravcomp"]
    values = dict(attr.values or {})  # BODY-frequency attributes store {body index: value}
    values.update({b: 1.0 for b in bodies})
    attr.values = values


def build_model(
    env_cfg: EnvCfg, sim_cfg: SimCfg, spec: RobotSpec, num_worlds: int, device: str
) -> tuple[newton.Model, SceneLayout]:
    """Replicate :func:`build_world` ``num_worlds`` times, add a ground plane and finalise on ``device``."""
    world = build_world(env_cfg, sim_cfg, spec)
    builder = newton.ModelBuilder()
    SolverMuJoCo.register_custom_attributes(builder)
    builder.replicate(world, num_worlds, spacing=(env_cfg.world_spacing, env_cfg.world_spacing, 0.0))
    builder.add_ground_plane()
    model = builder.finalize(device=device)
    return model, _layout(model, world, env_cfg, num_worlds)


def _layout(model: newton.Model, world: newton.ModelBuilder, env_cfg: EnvCfg, num_worlds: int) -> SceneLayout:
    """Find the robot's joints, pads and the box inside one world, checking the per-world layout."""
    if model.joint_coord_count % num_worlds or model.joint_dof_count % num_worlds:
        raise RuntimeError("joint coordinates are not evenly split over worlds")
    coords = model.joint_coord_count // num_worlds
    dofs = model.joint_dof_count // num_worlds
    bodies = world.body_count
    joint_names = [_label_tail(label) for label in world.joint_label]
    q_start = list(world.joint_q_start)
    qd_start = list(world.joint_qd_start)
    robot_q = [q_start[joint_names.index(name)] for name in JOINT_NAMES]
    robot_qd = [qd_start[joint_names.index(name)] for name in JOINT_NAMES]
    if robot_q != list(range(robot_q[0], robot_q[0] + len(JOINT_NAMES))) or robot_qd != list(
        range(robot_qd[0], robot_qd[0] + len(JOINT_NAMES))
    ):
        raise RuntimeError(f"robot joints are not contiguous in {JOINT_NAMES} order; got coords {robot_q}")
    body_names = [_label_tail(label) for label in world.body_label]
    box_body = body_names.index("box")
    box_joint = next(j for j, child in enumerate(world.joint_child) if child == box_body)
    pads = tuple(body_names.index(name) for name in PAD_LINKS)
    if bodies * num_worlds != model.body_count:
        raise RuntimeError("bodies are not evenly split over worlds")
    return SceneLayout(
        num_worlds=num_worlds,
        coords_per_world=coords,
        dofs_per_world=dofs,
        bodies_per_world=bodies,
        robot_q_start=robot_q[0],
        robot_qd_start=robot_qd[0],
        robot_dof_count=len(JOINT_NAMES),
        box_q_start=q_start[box_joint],
        box_qd_start=qd_start[box_joint],
        box_body=box_body,
        pad_bodies=pads,
        robot_bodies=tuple(range(box_body)),
        box_rest_z=env_cfg.table.top_z + 0.5 * env_cfg.box.size,
    )


def resolve_urdf(path: str | None) -> Path:
    """The URDF to load: ``path`` when given, else the packaged AMBIDEX model."""
    from safe_skills.robots.ambidex import default_urdf_path

    return Path(path).expanduser() if path else default_urdf_path()
