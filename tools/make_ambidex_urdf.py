#!/usr/bin/env python3
"""Generate the AMBIDEX-like dual-arm URDF (``robots/ambidex_urdf/ambidex.urdf``).

No public model of NAVER LABS' AMBIDEX exists; this script authors one from the public facts
and estimates listed in ``robots/ambidex_urdf/README.md``. Every number is a named constant
below. The script is deterministic and needs only numpy and the standard library.

It also searches the home pose (both pads squeezing-ready on either side of the box) with a
Levenberg-Marquardt solver on its own forward kinematics, and prints it; the rounded values
are hard-coded as ``HOME_POSE`` in ``src/safe_skills/robots/ambidex.py``.

Usage::

    python tools/make_ambidex_urdf.py [--out PATH]

Frames (world = torso frame): x forward (towards the table), y left, z up; origin on the
floor. At zero joint angles each arm hangs straight down (-z).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# --------------------------------------------------------------------------------------------
# Constants (metres, kilograms, radians, seconds). Source tags refer to the README.
# --------------------------------------------------------------------------------------------
ROBOT_NAME = "ambidex"

# Placement (estimate)
SHOULDER_Y = 0.21  # |y| of each shoulder centre
SHOULDER_Z = 1.00  # height of the shoulder centres above the floor

# Segment lengths (estimates from figure labels of [S])
UPPER_ARM_LENGTH = 0.30  # shoulder centre to the first rolling-elbow centre
ELBOW_OFFSET = 0.08  # distance between the two rolling-elbow centres
FOREARM_LENGTH = 0.21  # second rolling-elbow centre to the wrist centre
WRIST_TO_FLANGE = 0.09
FLANGE_TO_PAD = 0.07  # flange to the pad centre, along the hand shaft
# The rolling (two-centre) elbow is modelled as one revolute joint half-way between its centres.
SHOULDER_TO_ELBOW_JOINT = UPPER_ARM_LENGTH + ELBOW_OFFSET / 2.0  # 0.34
ELBOW_JOINT_TO_WRIST = ELBOW_OFFSET / 2.0 + FOREARM_LENGTH  # 0.25

# Collision / visual primitives (estimates)
SHOULDER_SPHERE_RADIUS = 0.05
UPPER_ARM_RADIUS = 0.04
ELBOW_SPHERE_RADIUS = 0.045
FOREARM_RADIUS = 0.035
WRIST_SPHERE_RADIUS = 0.03
WRIST_BODY_RADIUS = 0.03  # wrist-to-flange housing on link 7
SHAFT_RADIUS = 0.02  # hand shaft, flange to bend [V]
SHAFT_LENGTH = FLANGE_TO_PAD  # 0.07
BEND_SECTION = 0.04  # square cross-section of the 90-degree bend block
BEND_REACH = 0.025  # shaft axis to the pad's back face, along the pad normal
PAD_SIZE = 0.09  # square pad side [V]
PAD_THICKNESS = 0.012
# Clearances between consecutive primitives of one arm (keep non-adjacent links apart)
GAP_SHOULDER_UPPER_ARM = 0.01
GAP_UPPER_ARM_ELBOW = 0.005
GAP_ELBOW_FOREARM = 0.005
GAP_FOREARM_WRIST = 0.02
GAP_WRIST_BODY = 0.005

# Torso (fixed base): a box behind the arms plus a shoulder yoke, both at x <= TORSO_FRONT_X
TORSO_BACK_X = -0.20
TORSO_FRONT_X = -0.05
TORSO_HALF_WIDTH = 0.15
TORSO_TOP_Z = 1.06
YOKE_HALF_WIDTH = 0.27
YOKE_BOTTOM_Z = 0.94
TORSO_MASS = 10.0  # estimate (not dynamically relevant: fixed base)

# Masses beyond the shoulder, per arm: sum 2.63 kg [S]; links 1-3 sum to 1.478 kg ([S]'s upper arm
# with its motors); split between links is an estimate.
LINK_MASSES = {
    "link1": 0.33,
    "link2": 0.30,
    "link3": 0.848,
    "link4": 0.60,
    "link5": 0.20,
    "link6": 0.13,
    "link7": 0.172,
    "pad": 0.05,
}
ARM_MASS = 2.63
MIN_INERTIA = 1e-4  # floor for each principal moment (small wrist/hand links)

# Joint table, right arm [S]: (name suffix, axis, lower, upper, max speed) ; efforts estimate
JOINT_TABLE = (
    # suffix  axis        lower    upper   velocity effort
    ("j1", (0, 1, 0), -3.142, 1.134, 8.71, 50.0),  # shoulder pitch
    ("j2", (1, 0, 0), -3.316, 0.035, 8.71, 50.0),  # shoulder roll
    ("j3", (0, 0, 1), -1.658, 2.967, 13.07, 25.0),  # shoulder yaw (upper-arm axis)
    ("j4", (0, 1, 0), -2.967, 0.087, 10.30, 30.0),  # elbow
    ("j5", (0, 0, 1), -1.571, 1.571, 20.58, 8.0),  # wrist roll (forearm axis)
    ("j6", (0, 1, 0), -1.571, 1.571, 20.58, 8.0),  # wrist pitch
    ("j7", (1, 0, 0), -5.236, 5.236, 28.52, 4.0),  # wrist yaw
)
# Joints whose sign flips on the left arm (rotation about x or z; mirror plane x-z)
MIRRORED_SIGN = {"j1": 1, "j2": -1, "j3": -1, "j4": 1, "j5": -1, "j6": 1, "j7": -1}
JOINT_DAMPING = 0.1
JOINT_FRICTION = 0.0

# Scene used for the home-pose search (matches the environment's table and box)
TABLE_TOP_Z = 0.70
TABLE_SIZE = (0.60, 0.90, 0.05)
TABLE_CENTRE_XY = (0.42, 0.0)
BOX_SIZE = 0.20
BOX_CENTRE = (0.42, 0.0, 0.80)
# Home pose targets (right pad; the left one mirrors it)
HOME_PAD_X = 0.42
HOME_PAD_Z = 0.80
HOME_PAD_CENTRE_Y = -0.135  # centre of the pad volume; face at -0.129, 2.9 cm from the box face
HOME_MAX_RANGE_FRACTION = 0.65  # search target; the requirement is 0.80
HOME_OBSTACLE_MARGIN = 0.02
HOME_ELBOW_MIN_Z = 0.85  # soft preference: keep the elbow and wrist well above the table top
HOME_WRIST_MIN_Z = 0.78
HOME_DECIMALS = 4


# --------------------------------------------------------------------------------------------
# Small math helpers
# --------------------------------------------------------------------------------------------
def rot_axis(axis, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    return rot_axis((0, 0, 1), y) @ rot_axis((0, 1, 0), p) @ rot_axis((1, 0, 0), r)


def matrix_to_rpy(m: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_to_matrix` (away from pitch = +-90 degrees)."""
    m = np.where(np.abs(m) < 1e-12, 0.0, m) + 0.0  # drop -0.0 and round-off
    pitch = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    roll = math.atan2(m[2, 1], m[2, 2])
    yaw = math.atan2(m[1, 0], m[0, 0])
    return roll, pitch, yaw


def transform(xyz=(0, 0, 0), rpy=(0, 0, 0)) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rpy_to_matrix(rpy)
    t[:3, 3] = xyz
    return t


# --------------------------------------------------------------------------------------------
# Model description
# --------------------------------------------------------------------------------------------
@dataclass
class Geom:
    kind: str  # "box" | "cylinder" | "sphere"
    xyz: tuple
    size: tuple  # box: (sx, sy, sz); cylinder: (radius, length); sphere: (radius,)
    rpy: tuple = (0.0, 0.0, 0.0)

    def volume(self) -> float:
        if self.kind == "box":
            return float(np.prod(self.size))
        if self.kind == "cylinder":
            return math.pi * self.size[0] ** 2 * self.size[1]
        return 4.0 / 3.0 * math.pi * self.size[0] ** 3

    def local_inertia(self, mass: float) -> np.ndarray:
        """Solid-primitive inertia about its own centre, in its own frame."""
        if self.kind == "box":
            sx, sy, sz = self.size
            return mass / 12.0 * np.diag([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])
        if self.kind == "cylinder":  # axis along local z
            r, h = self.size
            i_xy = mass * (3 * r**2 + h**2) / 12.0
            return np.diag([i_xy, i_xy, mass * r**2 / 2.0])
        r = self.size[0]
        return np.eye(3) * 0.4 * mass * r**2


@dataclass
class Link:
    name: str
    mass: float
    geoms: list = field(default_factory=list)  # collision == visual
    mass_geoms: list | None = None  # primitives carrying the mass (default: geoms)


@dataclass
class Joint:
    name: str
    kind: str  # "revolute" | "fixed"
    parent: str
    child: str
    xyz: tuple
    rpy: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (1, 0, 0)
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = 0.0
    effort: float = 0.0


def cylinder_z(z_top: float, z_bottom: float, radius: float, y: float = 0.0) -> Geom:
    """Cylinder along the local z axis between two heights (z_top > z_bottom)."""
    return Geom("cylinder", (0.0, y, 0.5 * (z_top + z_bottom)), (radius, z_top - z_bottom))


def box_between(lo, hi) -> Geom:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return Geom("box", tuple(0.5 * (lo + hi)), tuple(hi - lo))


def pad_frame_in_link7(side: str) -> tuple[tuple, tuple]:
    """Pad frame (centre of the contact face) in the link-7 frame: (xyz, rpy).

    Pad frame axes: +z = outward normal of the contact face (towards the other hand),
    +y = along the hand shaft towards its tip (link-7 -z), x = y cross z.
    """
    s = -1.0 if side == "right" else 1.0  # right pad normal is link7 +y, left is -y
    normal = np.array([0.0, -s, 0.0])
    y_axis = np.array([0.0, 0.0, -1.0])
    x_axis = np.cross(y_axis, normal)
    rot = np.column_stack([x_axis, y_axis, normal])
    face_offset = BEND_REACH + PAD_THICKNESS
    xyz = (0.0, -s * face_offset, -(WRIST_TO_FLANGE + FLANGE_TO_PAD))
    return xyz, matrix_to_rpy(rot)


def arm(side: str) -> tuple[list[Link], list[Joint]]:
    """Links and joints of one arm. ``side`` is "right" (y < 0) or "left" (y > 0)."""
    m = -1.0 if side == "right" else 1.0  # sign of y for lateral offsets (mirror)

    def n(suffix: str) -> str:
        return f"{side}_{suffix}"

    hand_z = -(WRIST_TO_FLANGE + FLANGE_TO_PAD)  # shaft end = pad centre height in link 7
    ny = -m  # side the pad faces in link 7: +y for the right hand (towards the left arm)
    # the 90-degree bend block: from BEND_SECTION/2 behind the shaft axis to the pad's back face
    bend_y = sorted((-ny * BEND_SECTION / 2, ny * BEND_REACH))
    bend = box_between((-BEND_SECTION / 2, bend_y[0], hand_z - BEND_SECTION / 2),
                       (BEND_SECTION / 2, bend_y[1], hand_z + BEND_SECTION / 2))
    pad_plate = Geom("box", (0, 0, -PAD_THICKNESS / 2), (PAD_SIZE, PAD_SIZE, PAD_THICKNESS))

    links = [
        Link(n("link1"), LINK_MASSES["link1"], [Geom("sphere", (0, 0, 0), (SHOULDER_SPHERE_RADIUS,))]),
        # link 2 is co-located with link 1 (shoulder actuators); no own collision shape
        Link(n("link2"), LINK_MASSES["link2"], [],
             mass_geoms=[Geom("sphere", (0, 0, 0), (SHOULDER_SPHERE_RADIUS,))]),
        Link(n("link3"), LINK_MASSES["link3"], [
            cylinder_z(-(SHOULDER_SPHERE_RADIUS + GAP_SHOULDER_UPPER_ARM),
                       -(SHOULDER_TO_ELBOW_JOINT - ELBOW_SPHERE_RADIUS - GAP_UPPER_ARM_ELBOW),
                       UPPER_ARM_RADIUS)]),
        Link(n("link4"), LINK_MASSES["link4"], [
            Geom("sphere", (0, 0, 0), (ELBOW_SPHERE_RADIUS,)),
            cylinder_z(-(ELBOW_SPHERE_RADIUS + GAP_ELBOW_FOREARM),
                       -(ELBOW_JOINT_TO_WRIST - WRIST_SPHERE_RADIUS - GAP_FOREARM_WRIST),
                       FOREARM_RADIUS)]),
        # link 5 (wrist roll) is co-located with the wrist centre; no own collision shape
        Link(n("link5"), LINK_MASSES["link5"], [],
             mass_geoms=[Geom("sphere", (0, 0, 0), (WRIST_SPHERE_RADIUS,))]),
        Link(n("link6"), LINK_MASSES["link6"], [Geom("sphere", (0, 0, 0), (WRIST_SPHERE_RADIUS,))]),
        Link(n("link7"), LINK_MASSES["link7"], [
            cylinder_z(-(WRIST_SPHERE_RADIUS + GAP_WRIST_BODY), -WRIST_TO_FLANGE, WRIST_BODY_RADIUS),
            cylinder_z(-WRIST_TO_FLANGE, hand_z, SHAFT_RADIUS),  # shaft, flange to bend
            bend,
        ]),
        Link(n("pad"), LINK_MASSES["pad"], [pad_plate]),  # in the pad frame (contact face at z=0)
    ]

    joint_origins = {
        "j1": (0.0, m * SHOULDER_Y, SHOULDER_Z),
        "j2": (0.0, 0.0, 0.0),
        "j3": (0.0, 0.0, 0.0),
        "j4": (0.0, 0.0, -SHOULDER_TO_ELBOW_JOINT),
        "j5": (0.0, 0.0, -ELBOW_JOINT_TO_WRIST),
        "j6": (0.0, 0.0, 0.0),
        "j7": (0.0, 0.0, 0.0),
    }
    chain = ["torso"] + [n(f"link{i}") for i in range(1, 8)]
    joints = []
    for i, (suffix, axis, lo, hi, vel, eff) in enumerate(JOINT_TABLE):
        if side == "left" and MIRRORED_SIGN[suffix] < 0:
            lo, hi = -hi, -lo
        joints.append(Joint(n(suffix), "revolute", chain[i], chain[i + 1], joint_origins[suffix],
                            axis=axis, lower=lo, upper=hi, velocity=vel, effort=eff))
    pad_xyz, pad_rpy = pad_frame_in_link7(side)
    joints.append(Joint(n("pad_joint"), "fixed", n("link7"), n("pad"), pad_xyz, pad_rpy))
    return links, joints


def torso() -> Link:
    body = box_between((TORSO_BACK_X, -TORSO_HALF_WIDTH, 0.0),
                       (TORSO_FRONT_X, TORSO_HALF_WIDTH, TORSO_TOP_Z))
    yoke = box_between((TORSO_BACK_X, -YOKE_HALF_WIDTH, YOKE_BOTTOM_Z),
                       (TORSO_FRONT_X, YOKE_HALF_WIDTH, TORSO_TOP_Z))
    return Link("torso", TORSO_MASS, [body, yoke])


def build_model() -> tuple[list[Link], list[Joint]]:
    links, joints = [torso()], []
    for side in ("right", "left"):
        arm_links, arm_joints = arm(side)
        links += arm_links
        joints += arm_joints
    assert abs(sum(LINK_MASSES.values()) - ARM_MASS) < 1e-9, "arm masses must sum to ARM_MASS"
    return links, joints


def mass_properties(link: Link) -> tuple[np.ndarray, np.ndarray]:
    """COM and inertia about the COM (link frame) for the link mass spread over its primitives
    in proportion to their volumes; principal moments floored at MIN_INERTIA."""
    geoms = link.mass_geoms if link.mass_geoms is not None else link.geoms
    vols = np.array([g.volume() for g in geoms])
    masses = link.mass * vols / vols.sum()
    centres = np.array([g.xyz for g in geoms], dtype=float)
    com = (masses[:, None] * centres).sum(0) / link.mass
    inertia = np.zeros((3, 3))
    for g, mg, c in zip(geoms, masses, centres):
        r = rpy_to_matrix(g.rpy)
        d = c - com
        inertia += r @ g.local_inertia(mg) @ r.T + mg * (d @ d * np.eye(3) - np.outer(d, d))
    w, v = np.linalg.eigh(inertia)
    w = np.maximum(w, MIN_INERTIA)
    inertia = v @ np.diag(w) @ v.T
    inertia[np.abs(inertia) < 1e-12] = 0.0
    assert np.all(np.linalg.eigvalsh(inertia) > 0), link.name
    p = np.linalg.eigvalsh(inertia)
    assert p[0] + p[1] >= p[2] - 1e-12, f"triangle inequality fails for {link.name}"
    return com, inertia


# --------------------------------------------------------------------------------------------
# URDF writer
# --------------------------------------------------------------------------------------------
def fmt(v: float, digits: int = 6) -> str:
    s = f"{v:.{digits}g}"
    return "0" if s in ("-0", "0") else s


def fmt3(v, digits: int = 6) -> str:
    return " ".join(fmt(float(x), digits) for x in v)


ANGLE_DIGITS = 12  # rpy angles such as pi/2 need more digits than lengths


def geom_xml(g: Geom) -> str:
    if g.kind == "box":
        return f'<box size="{fmt3(g.size)}"/>'
    if g.kind == "cylinder":
        return f'<cylinder radius="{fmt(g.size[0])}" length="{fmt(g.size[1])}"/>'
    return f'<sphere radius="{fmt(g.size[0])}"/>'


def link_xml(link: Link) -> str:
    com, inertia = mass_properties(link)
    lines = [f'  <link name="{link.name}">', "    <inertial>",
             f'      <origin xyz="{fmt3(com)}" rpy="0 0 0"/>',
             f'      <mass value="{fmt(link.mass)}"/>',
             '      <inertia ixx="{}" ixy="{}" ixz="{}" iyy="{}" iyz="{}" izz="{}"/>'.format(
                 *(fmt(inertia[i, j]) for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)))),
             "    </inertial>"]
    for tag in ("visual", "collision"):
        for g in link.geoms:
            lines += [f"    <{tag}>",
                      f'      <origin xyz="{fmt3(g.xyz)}" rpy="{fmt3(g.rpy, ANGLE_DIGITS)}"/>',
                      f"      <geometry>{geom_xml(g)}</geometry>"]
            if tag == "visual":
                lines.append('      <material name="grey"/>' if "pad" not in link.name
                             else '      <material name="pad"/>')
            lines.append(f"    </{tag}>")
    lines.append("  </link>")
    return "\n".join(lines)


def joint_xml(j: Joint) -> str:
    lines = [f'  <joint name="{j.name}" type="{j.kind}">', f'    <parent link="{j.parent}"/>',
             f'    <child link="{j.child}"/>',
             f'    <origin xyz="{fmt3(j.xyz)}" rpy="{fmt3(j.rpy, ANGLE_DIGITS)}"/>']
    if j.kind == "revolute":
        lines += [f'    <axis xyz="{fmt3(j.axis)}"/>',
                  f'    <limit lower="{fmt(j.lower)}" upper="{fmt(j.upper)}" effort="{fmt(j.effort)}" '
                  f'velocity="{fmt(j.velocity)}"/>',
                  f'    <dynamics damping="{fmt(JOINT_DAMPING)}" friction="{fmt(JOINT_FRICTION)}"/>']
    lines.append("  </joint>")
    return "\n".join(lines)


def urdf_text(links: list[Link], joints: list[Joint]) -> str:
    out = ['<?xml version="1.0"?>',
           "<!-- AMBIDEX-like dual-arm robot. GENERATED by tools/make_ambidex_urdf.py: do not edit. -->",
           "<!-- Numbers and their sources: robots/ambidex_urdf/README.md -->",
           f'<robot name="{ROBOT_NAME}">',
           '  <material name="grey"><color rgba="0.75 0.75 0.78 1"/></material>',
           '  <material name="pad"><color rgba="0.15 0.15 0.15 1"/></material>']
    out += [link_xml(link) for link in links]
    out += [joint_xml(j) for j in joints]
    out.append("</robot>")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------------
# Forward kinematics and home-pose search (right arm; the left arm mirrors it)
# --------------------------------------------------------------------------------------------
def fk(joints: list[Joint], q: dict[str, float]) -> dict[str, np.ndarray]:
    """World transforms of all links for joint values ``q`` (joints listed parent-first)."""
    poses = {"torso": np.eye(4)}
    for j in joints:
        t = poses[j.parent] @ transform(j.xyz, j.rpy)
        if j.kind == "revolute":
            r = np.eye(4)
            r[:3, :3] = rot_axis(j.axis, q.get(j.name, 0.0))
            t = t @ r
        poses[j.child] = t
    return poses


def sample_spheres(g: Geom) -> tuple[np.ndarray, np.ndarray]:
    """Conservative sphere cover of a primitive, in the link frame: (centres, radii)."""
    t = transform(g.xyz, g.rpy)
    if g.kind == "sphere":
        pts, rad = np.zeros((1, 3)), np.array([g.size[0]])
    elif g.kind == "cylinder":
        r, h = g.size
        zs = np.linspace(-h / 2, h / 2, max(2, int(math.ceil(h / 0.01)) + 1))
        pts = np.column_stack([np.zeros_like(zs), np.zeros_like(zs), zs])
        rad = np.full(len(zs), r)
    else:
        axes = [np.linspace(-s / 2, s / 2, max(2, int(math.ceil(s / 0.01)) + 1)) for s in g.size]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        rad = np.zeros(len(pts))
    return pts @ t[:3, :3].T + t[:3, 3], rad


def aabb_signed_distance(p: np.ndarray, lo, hi) -> np.ndarray:
    """Signed distance of points to an axis-aligned box (negative inside)."""
    lo, hi = np.asarray(lo), np.asarray(hi)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    d = np.abs(p - c) - h
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    inside = np.minimum(d.max(-1), 0.0)
    return outside + inside


def scene_obstacles() -> list[tuple[np.ndarray, np.ndarray]]:
    tx, ty = TABLE_CENTRE_XY
    sx, sy, sz = TABLE_SIZE
    table = (np.array([tx - sx / 2, ty - sy / 2, TABLE_TOP_Z - sz]),
             np.array([tx + sx / 2, ty + sy / 2, TABLE_TOP_Z]))
    c, h = np.array(BOX_CENTRE), BOX_SIZE / 2
    box = (c - h, c + h)
    return [table, box]


def search_home_pose(links: list[Link], joints: list[Joint]) -> np.ndarray:
    """Right-arm home pose (7 values) by Levenberg-Marquardt on a weighted residual."""
    right = [j for j in joints if j.name.startswith("right_")]
    rev = [j for j in right if j.kind == "revolute"]
    lo = np.array([j.lower for j in rev])
    hi = np.array([j.upper for j in rev])
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    link_by_name = {link.name: link for link in links}
    # sphere covers of every right-arm link that may touch the scene (links 3.. and the pad)
    covers = {}
    for name in ("right_link3", "right_link4", "right_link6", "right_link7", "right_pad"):
        parts = [sample_spheres(g) for g in link_by_name[name].geoms]
        covers[name] = (np.concatenate([p for p, _ in parts]), np.concatenate([r for _, r in parts]))
    torso_boxes = [(np.array(g.xyz) - np.array(g.size) / 2, np.array(g.xyz) + np.array(g.size) / 2)
                   for g in link_by_name["torso"].geoms]
    obstacles = scene_obstacles() + torso_boxes
    target_pos = np.array([HOME_PAD_X, HOME_PAD_CENTRE_Y + PAD_THICKNESS / 2, HOME_PAD_Z])
    target_normal = np.array([0.0, 1.0, 0.0])

    def residual(q: np.ndarray) -> np.ndarray:
        poses = fk(right, {j.name: v for j, v in zip(rev, q)})
        pad = poses["right_pad"]
        res = [(pad[:3, 3] - target_pos) / 1e-3, (pad[:3, 2] - target_normal) / 1e-2]
        frac = (q - mid) / half
        res.append(np.maximum(np.abs(frac) - HOME_MAX_RANGE_FRACTION, 0.0) / 1e-2)
        res.append(0.3 * frac)  # weak pull towards the middle of each range
        res.append(np.array([max(0.0, HOME_ELBOW_MIN_Z - poses["right_link4"][2, 3]),
                             max(0.0, HOME_WRIST_MIN_Z - poses["right_link6"][2, 3])]) / 5e-3)
        for name, (pts, rad) in covers.items():
            t = poses[name]
            wp = pts @ t[:3, :3].T + t[:3, 3]
            for a, b in obstacles:
                pen = HOME_OBSTACLE_MARGIN + rad - aabb_signed_distance(wp, a, b)
                res.append(np.maximum(pen, 0.0) / 2e-3)
        return np.concatenate(res)

    def solve(q: np.ndarray) -> tuple[np.ndarray, float]:
        lam = 1e-2
        r = residual(q)
        cost = r @ r
        for _ in range(300):
            jac = np.empty((len(r), len(q)))
            for k in range(len(q)):
                dq = np.zeros_like(q)
                dq[k] = 1e-6
                jac[:, k] = (residual(q + dq) - residual(q - dq)) / 2e-6
            jtj, jtr = jac.T @ jac, jac.T @ r
            while True:
                step = -np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-9), jtr)
                q_new = np.clip(q + step, lo, hi)
                r_new = residual(q_new)
                if r_new @ r_new < cost:
                    q, r, cost, lam = q_new, r_new, r_new @ r_new, max(lam / 3, 1e-7)
                    break
                lam *= 4
                if lam > 1e8:
                    return q, cost
            if np.linalg.norm(step) < 1e-10:
                break
        return q, cost

    best = None
    for q1 in (-0.6, -1.0):
        for q2 in (-0.4, -0.8):
            for q3 in (0.0, 0.8):
                for q4 in (-1.2, -1.8):
                    q0 = np.array([q1, q2, q3, q4, 0.0, 0.0, 0.0])
                    q, cost = solve(q0)
                    if best is None or cost < best[1]:
                        best = (q, cost)
    return best[0]


def mirror_right_to_left(q_right: np.ndarray) -> np.ndarray:
    return np.array([MIRRORED_SIGN[s] * v for (s, *_), v in zip(JOINT_TABLE, q_right)])


def report_home(joints: list[Joint], home: np.ndarray) -> None:
    names = [j.name for j in joints if j.kind == "revolute"]
    poses = fk(joints, dict(zip(names, home)))
    for side in ("right", "left"):
        t = poses[f"{side}_pad"]
        print(f"  {side}_pad face centre {np.round(t[:3, 3], 4).tolist()}"
              f" normal {np.round(t[:3, 2], 3).tolist()}"
              f" shaft {np.round(t[:3, 1], 3).tolist()}")
        for link in ("link4", "link6"):
            print(f"  {side}_{link} origin {np.round(poses[f'{side}_{link}'][:3, 3], 3).tolist()}")
    lo = np.array([j.lower for j in joints if j.kind == "revolute"])
    hi = np.array([j.upper for j in joints if j.kind == "revolute"])
    frac = np.abs(2 * (home - (lo + hi) / 2) / (hi - lo))
    print(f"  max |range fraction| {frac.max():.3f} (limit 0.8)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    default_out = Path(__file__).resolve().parents[1] / "robots" / "ambidex_urdf" / "ambidex.urdf"
    parser.add_argument("--out", type=Path, default=default_out, help="output URDF path")
    parser.add_argument("--skip-home", action="store_true", help="do not search the home pose")
    args = parser.parse_args()

    links, joints = build_model()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(urdf_text(links, joints))
    print(f"wrote {args.out}")

    if not args.skip_home:
        q_right = search_home_pose(links, joints)
        home = np.round(np.concatenate([q_right, mirror_right_to_left(q_right)]), HOME_DECIMALS)
        home[home == 0] = 0.0
        print("HOME_POSE = (")
        for name, v in zip([j.name for j in joints if j.kind == "revolute"], home):
            print(f"    {v: .{HOME_DECIMALS}f},  # {name}")
        print(")")
        report_home(joints, home)


if __name__ == "__main__":
    main()
