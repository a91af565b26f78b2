"""Checks of the AMBIDEX-like URDF (robots/ambidex_urdf/ambidex.urdf) and safe_skills.robots."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

yourdfpy = pytest.importorskip("yourdfpy")

from safe_skills.robots import (  # noqa: E402
    HOME_POSE,
    JOINT_NAMES,
    PAD_LINKS,
    default_urdf_path,
    load_robot_spec,
)

# Right-arm table of shared/reference/ambidex.md ([S]); efforts are the documented estimates.
RIGHT_TABLE = {
    # joint: (lower, upper, velocity, effort, axis)
    "j1": (-3.142, 1.134, 8.71, 50.0, (0, 1, 0)),
    "j2": (-3.316, 0.035, 8.71, 50.0, (1, 0, 0)),
    "j3": (-1.658, 2.967, 13.07, 25.0, (0, 0, 1)),
    "j4": (-2.967, 0.087, 10.30, 30.0, (0, 1, 0)),
    "j5": (-1.571, 1.571, 20.58, 8.0, (0, 0, 1)),
    "j6": (-1.571, 1.571, 20.58, 8.0, (0, 1, 0)),
    "j7": (-5.236, 5.236, 28.52, 4.0, (1, 0, 0)),
}
MIRROR_SIGN = {"j1": 1, "j2": -1, "j3": -1, "j4": 1, "j5": -1, "j6": 1, "j7": -1}
ARM_MASS = 2.63

# Scene of the task: table top z = 0.70, 0.6 x 0.9 x 0.05 slab centred at x = 0.42; 0.2 m box at
# (0.42, 0, 0.80).
TABLE_LO, TABLE_HI = np.array([0.12, -0.45, 0.65]), np.array([0.72, 0.45, 0.70])
BOX_LO, BOX_HI = np.array([0.32, -0.10, 0.70]), np.array([0.52, 0.10, 0.90])


@pytest.fixture(scope="module")
def urdf_path() -> Path:
    path = default_urdf_path()
    assert path.is_file(), f"URDF missing at {path}; run tools/make_ambidex_urdf.py"
    return path


@pytest.fixture(scope="module")
def urdf(urdf_path):
    return yourdfpy.URDF.load(str(urdf_path), build_scene_graph=True, load_meshes=False)


def expected_limits(name: str) -> tuple[float, float, float, float]:
    side, suffix = name.split("_")
    lo, hi, vel, eff, _ = RIGHT_TABLE[suffix]
    if side == "left" and MIRROR_SIGN[suffix] < 0:
        lo, hi = -hi, -lo
    return lo, hi, vel, eff


def fk_all(urdf, q) -> dict[str, np.ndarray]:
    urdf.update_cfg({n: float(v) for n, v in zip(JOINT_NAMES, q)})
    return {link: np.array(urdf.get_transform(link)) for link in urdf.link_map}


def random_configs(n: int, seed: int = 0) -> np.ndarray:
    spec = load_robot_spec()
    rng = np.random.default_rng(seed)
    return rng.uniform(spec.lower, spec.upper, size=(n, len(JOINT_NAMES)))


# ------------------------------------------------------------------------------------------ joints
def test_joints_names_types_limits(urdf):
    movable = [j for j in urdf.robot.joints if j.type != "fixed"]
    assert sorted(j.name for j in movable) == sorted(JOINT_NAMES)
    assert all(j.type == "revolute" for j in movable)
    by_name = {j.name: j for j in movable}
    for name in JOINT_NAMES:
        lo, hi, vel, eff = expected_limits(name)
        lim = by_name[name].limit
        assert lim.lower == pytest.approx(lo, abs=1e-3), name
        assert lim.upper == pytest.approx(hi, abs=1e-3), name
        assert lim.velocity == pytest.approx(vel, abs=1e-6), name
        assert lim.effort == pytest.approx(eff, abs=1e-6), name
        axis = RIGHT_TABLE[name.split("_")[1]][4]
        np.testing.assert_allclose(by_name[name].axis, axis, atol=1e-9, err_msg=name)


def test_robot_spec(urdf_path):
    spec = load_robot_spec(urdf_path)
    assert spec.joint_names == JOINT_NAMES and len(JOINT_NAMES) == 14
    assert spec.pad_links == PAD_LINKS
    for arr in (spec.lower, spec.upper, spec.velocity_limit, spec.effort_limit):
        assert arr.shape == (14,) and arr.dtype == np.float64
    expected = np.array([expected_limits(n) for n in JOINT_NAMES])
    np.testing.assert_allclose(spec.lower, expected[:, 0], atol=1e-3)
    np.testing.assert_allclose(spec.upper, expected[:, 1], atol=1e-3)
    np.testing.assert_allclose(spec.velocity_limit, expected[:, 2])
    np.testing.assert_allclose(spec.effort_limit, expected[:, 3])
    assert "torso" in spec.link_names and set(PAD_LINKS) <= set(spec.link_names)
    assert spec.urdf_path == urdf_path


def test_load_robot_spec_missing_file(tmp_path):
    missing = tmp_path / "nope" / "robot.urdf"
    with pytest.raises(FileNotFoundError, match=str(missing).replace("\\", "\\\\")):
        load_robot_spec(missing)


def test_load_robot_spec_corrupt_file(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("this is <<< not a urdf \x00 at all")
    with pytest.raises(ValueError, match="bad.urdf"):
        load_robot_spec(bad)


def test_load_robot_spec_joint_removed(tmp_path, urdf_path):
    tree = ET.parse(urdf_path)
    root = tree.getroot()
    joint = next(j for j in root.findall("joint") if j.get("name") == "left_j5")
    root.remove(joint)
    out = tmp_path / "missing_joint.urdf"
    tree.write(out)
    with pytest.raises(ValueError, match="left_j5"):
        load_robot_spec(out)


def test_load_robot_spec_bad_limits(tmp_path, urdf_path):
    tree = ET.parse(urdf_path)
    joint = next(j for j in tree.getroot().findall("joint") if j.get("name") == "right_j2")
    joint.find("limit").set("effort", "0")
    out = tmp_path / "bad_limit.urdf"
    tree.write(out)
    with pytest.raises(ValueError, match="right_j2"):
        load_robot_spec(out)


# ---------------------------------------------------------------------------------- mass, inertia
def test_masses_and_inertias(urdf):
    for side in ("right", "left"):
        arm = [link for link in urdf.robot.links if link.name.startswith(side + "_")]
        assert sum(float(link.inertial.mass) for link in arm) == pytest.approx(ARM_MASS, abs=1e-9)
    for link in urdf.robot.links:
        assert link.inertial is not None and link.inertial.mass > 0, link.name
        inertia = np.asarray(link.inertial.inertia, dtype=float)
        np.testing.assert_allclose(inertia, inertia.T)
        p = np.sort(np.linalg.eigvalsh(inertia))
        assert p[0] > 0, link.name
        assert p[0] + p[1] >= p[2] * (1 - 1e-9), link.name


def test_primitive_shapes_only_visual_equals_collision(urdf):
    for link in urdf.robot.links:
        for g in (*link.collisions, *link.visuals):
            kinds = [k for k in ("box", "cylinder", "sphere") if getattr(g.geometry, k) is not None]
            assert len(kinds) == 1 and g.geometry.mesh is None, link.name
        assert len(link.collisions) == len(link.visuals), link.name
        for c, v in zip(link.collisions, link.visuals):
            np.testing.assert_allclose(c.origin, v.origin)
            for k in ("box", "cylinder", "sphere"):
                assert repr(getattr(c.geometry, k)) == repr(getattr(v.geometry, k)), link.name


# --------------------------------------------------------------------------------- kinematics
def test_zero_pose_arm_points_down(urdf):
    poses = fk_all(urdf, np.zeros(14))
    for side, y in (("right", -0.21), ("left", 0.21)):
        np.testing.assert_allclose(poses[f"{side}_link1"][:3, 3], [0, y, 1.0], atol=1e-9)
        pad = poses[f"{side}_pad"][:3, 3]
        assert pad[0] == pytest.approx(0.0, abs=1e-9)
        assert pad[2] == pytest.approx(1.0 - 0.34 - 0.25 - 0.16, abs=1e-9)  # reach 0.75 m down


def test_negative_pitch_moves_forward(urdf):
    for joint, link in (("j1", "link4"), ("j4", "link6")):
        for side in ("right", "left"):
            q = np.zeros(14)
            base = fk_all(urdf, q)[f"{side}_{link}"][0, 3]
            q[JOINT_NAMES.index(f"{side}_{joint}")] = -0.5
            assert fk_all(urdf, q)[f"{side}_{link}"][0, 3] > base + 0.05


def test_left_arm_mirrors_right(urdf):
    mirror = np.diag([1.0, -1.0, 1.0])
    signs = np.array([MIRROR_SIGN[f"j{i}"] for i in range(1, 8)])
    for q in random_configs(4, seed=1):
        q[7:] = signs * q[:7]
        poses = fk_all(urdf, q)
        for suffix in [f"link{i}" for i in range(1, 8)] + ["pad"]:
            pr, pl = poses[f"right_{suffix}"], poses[f"left_{suffix}"]
            np.testing.assert_allclose(mirror @ pr[:3, 3], pl[:3, 3], atol=1e-9)
        # pad normals (+z) mirror too
        np.testing.assert_allclose(mirror @ poses["right_pad"][:3, 2], poses["left_pad"][:3, 2], atol=1e-9)


def test_newton_matches_yourdfpy(urdf_path, urdf):
    newton = pytest.importorskip("newton")
    builder = newton.ModelBuilder()
    # collapse_fixed_joints=False (the default) keeps the pad links as their own bodies
    builder.add_urdf(str(urdf_path), floating=False, collapse_fixed_joints=False)
    model = builder.finalize(device="cpu")
    assert model.joint_dof_count == 14

    # Newton labels entities "<robot name>/<URDF name>" (model.body_label, model.joint_label)
    joint_index = {label.split("/")[-1]: i for i, label in enumerate(model.joint_label)}
    body_index = {label.split("/")[-1]: i for i, label in enumerate(model.body_label)}
    q_start = model.joint_q_start.numpy()
    q_slots = [int(q_start[joint_index[name]]) for name in JOINT_NAMES]
    assert sorted(q_slots) == list(range(14))

    state = model.state()
    for q in random_configs(5, seed=2):
        joint_q = np.zeros(model.joint_coord_count, dtype=np.float32)
        joint_q[q_slots] = q
        model.joint_q.assign(joint_q)
        newton.eval_fk(model, model.joint_q, model.joint_qd, state)
        body_q = state.body_q.numpy()
        poses = fk_all(urdf, q)
        for link in (*PAD_LINKS, "right_link4", "left_link4"):
            p_newton = body_q[body_index[link], :3]
            np.testing.assert_allclose(p_newton, poses[link][:3, 3], atol=1e-4, err_msg=link)
            qx, qy, qz, qw = body_q[body_index[link], 3:]
            rot = np.array([
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
            ])
            np.testing.assert_allclose(rot, poses[link][:3, :3], atol=1e-4, err_msg=link)


# ---------------------------------------------------------------------------------- home pose
def _aabb_distance(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    c, h = (lo + hi) / 2, (hi - lo) / 2
    d = np.abs(points - c) - h
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(-1), 0.0)


def _min_distance(geometry, pose: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Distance from a primitive (in world pose) to an AABB: exact for spheres, from a 5 mm
    sampling of the axis (capsule, conservative) for cylinders and of the volume for boxes."""
    if geometry.sphere is not None:
        pts, rad = np.zeros((1, 3)), geometry.sphere.radius
    elif geometry.cylinder is not None:
        h = geometry.cylinder.length
        z = np.linspace(-h / 2, h / 2, int(np.ceil(h / 0.005)) + 1)
        pts, rad = np.column_stack([0 * z, 0 * z, z]), geometry.cylinder.radius
    else:
        axes = [np.linspace(-s / 2, s / 2, int(np.ceil(s / 0.005)) + 1) for s in geometry.box.size]
        pts, rad = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3), 0.0
    world = pts @ pose[:3, :3].T + pose[:3, 3]
    return float(_aabb_distance(world, lo, hi).min() - rad)


def test_home_pose_pads(urdf):
    assert len(HOME_POSE) == 14
    poses = fk_all(urdf, np.array(HOME_POSE))
    for pad, y_sign in (("right_pad", -1.0), ("left_pad", 1.0)):
        t = poses[pad]
        x, y, z = t[:3, 3]
        assert z == pytest.approx(0.80, abs=0.01), pad
        assert x == pytest.approx(0.42, abs=0.02), pad
        assert y == pytest.approx(y_sign * 0.135, abs=0.01), pad
        normal = t[:3, 2]  # pad frame +z is the outward face normal
        inward = np.array([0.0, -y_sign, 0.0])
        assert np.degrees(np.arccos(np.clip(normal @ inward, -1, 1))) < 10.0, pad
        # the contact face (pad frame origin) is 2-3.5 cm outside the box face
        assert 0.02 <= abs(y) - 0.10 <= 0.035, pad


def test_home_pose_within_80_percent_of_range_and_mirrored():
    spec = load_robot_spec()
    q = np.array(HOME_POSE)
    frac = np.abs(2 * (q - (spec.lower + spec.upper) / 2) / (spec.upper - spec.lower))
    assert frac.max() <= 0.8, dict(zip(JOINT_NAMES, frac.round(3)))
    signs = np.array([MIRROR_SIGN[f"j{i}"] for i in range(1, 8)])
    np.testing.assert_allclose(q[7:], signs * q[:7], atol=1e-12)


def test_home_pose_clear_of_table_and_box(urdf):
    poses = fk_all(urdf, np.array(HOME_POSE))
    for link in urdf.robot.links:
        for c in link.collisions:
            pose = poses[link.name] @ (c.origin if c.origin is not None else np.eye(4))
            d_table = _min_distance(c.geometry, pose, TABLE_LO, TABLE_HI)
            d_box = _min_distance(c.geometry, pose, BOX_LO, BOX_HI)
            assert d_table > 0.01, (link.name, d_table)
            assert d_box > 0.015, (link.name, d_box)


def _surface_points(geometry, pose: np.ndarray, step: float = 0.004) -> np.ndarray:
    """Points on the surface of a primitive, in the world frame."""
    if geometry.sphere is not None:
        r = geometry.sphere.radius
        n = max(8, int(np.ceil(4 * np.pi * r**2 / step**2)))
        i = np.arange(n) + 0.5
        phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
        pts = r * np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    elif geometry.cylinder is not None:
        r, h = geometry.cylinder.radius, geometry.cylinder.length
        ang = np.linspace(0, 2 * np.pi, int(np.ceil(2 * np.pi * r / step)), endpoint=False)
        zs = np.linspace(-h / 2, h / 2, int(np.ceil(h / step)) + 1)
        side = np.array([[r * np.cos(a), r * np.sin(a), z] for z in zs for a in ang])
        caps = np.array([[rr * np.cos(a), rr * np.sin(a), z] for z in (-h / 2, h / 2)
                         for rr in np.linspace(0, r, int(np.ceil(r / step)) + 1) for a in ang])
        pts = np.vstack([side, caps])
    else:
        size = np.asarray(geometry.box.size)
        axes = [np.linspace(-s / 2, s / 2, int(np.ceil(s / step)) + 1) for s in size]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        pts = grid[np.any(np.isclose(np.abs(grid), size / 2), axis=1)]
    return pts @ pose[:3, :3].T + pose[:3, 3]


def _signed_distance(geometry, pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Exact signed distance of world points to a primitive placed at ``pose``."""
    local = (points - pose[:3, 3]) @ pose[:3, :3]
    if geometry.sphere is not None:
        return np.linalg.norm(local, axis=1) - geometry.sphere.radius
    if geometry.cylinder is not None:
        d = np.column_stack([np.linalg.norm(local[:, :2], axis=1) - geometry.cylinder.radius,
                             np.abs(local[:, 2]) - geometry.cylinder.length / 2])
    else:
        d = np.abs(local) - np.asarray(geometry.box.size) / 2
    return np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(1), 0.0)


@pytest.mark.parametrize("pose_name", ["zero", "home"])
def test_no_self_collision_between_non_adjacent_links(urdf, pose_name):
    """Newton filters contacts between a joint's parent and child only: every other pair of links
    must be apart (more than 3 mm; surface sampled at 4 mm) at the zero and home poses."""
    q = np.zeros(14) if pose_name == "zero" else np.array(HOME_POSE)
    poses = fk_all(urdf, q)
    adjacent = {frozenset((j.parent, j.child)) for j in urdf.robot.joints}
    shapes = [(link.name, c.geometry, poses[link.name] @ c.origin) for link in urdf.robot.links
              for c in link.collisions]
    clouds = [_surface_points(g, t) for _, g, t in shapes]
    for i, (a, _, _) in enumerate(shapes):
        for k, (b, g_b, t_b) in enumerate(shapes):
            if a == b or frozenset((a, b)) in adjacent:
                continue
            d = _signed_distance(g_b, t_b, clouds[i]).min()
            assert d > 0.003, (pose_name, a, b, d)
