"""Headless animations of skills: the robot as a stick figure of its links and the box as a wireframe cube.

Drawn with matplotlib's Agg backend and written as a GIF by Pillow, so it needs no display, no OpenGL and
no GPU. Body positions come from the simulator state (relative to the robot's torso).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import warp as wp  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402

from safe_skills.evaluation.rollouts import run_skill_rollouts  # noqa: E402
from safe_skills.files import atomic_path  # noqa: E402
from safe_skills.skills.skill_policy import FrozenSkills  # noqa: E402

_CUBE_EDGES = [(a, b) for a, b in itertools.combinations(range(8), 2) if bin(a ^ b).count("1") == 1]


def cube_corners(center: np.ndarray, rotation: np.ndarray, size: float) -> np.ndarray:
    """The 8 corners (8, 3) of a cube of edge ``size`` at ``center`` with orientation ``rotation``."""
    signs = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=float) * 2.0 - 1.0
    return center + (0.5 * size * signs) @ rotation.T


def body_positions(env) -> torch.Tensor:
    """(N, bodies per world, 3) body origins of an :class:`~safe_skills.envs.AmbidexBoxEnv`, relative to each
    world's torso (a copy)."""
    bodies = env.layout.bodies_per_world
    q = wp.to_torch(env.state.body_q).reshape(env.num_envs, bodies, 7)
    return q[..., :3] - wp.to_torch(env.scene.env_origin).unsqueeze(1)


def skeleton(env) -> dict:
    """World 0's drawing recipe: the (parent, child) body pairs of the robot, the box body and its edge, the
    pad bodies and the table top's extent (x and y, relative to the torso) from the env config."""
    model, layout = env.model, env.layout
    parent = model.joint_parent.numpy()[: model.joint_count // env.num_envs]
    child = model.joint_child.numpy()[: len(parent)]
    robot = set(layout.robot_bodies)
    links = [(int(p), int(c)) for p, c in zip(parent, child) if p in robot and c in robot]
    table = env.cfg.table
    extent = (table.center_x - 0.5 * table.size_x, table.center_x + 0.5 * table.size_x, -0.5 * table.size_y,
              0.5 * table.size_y)
    return {"links": links, "box_body": layout.box_body, "box_size": env.cfg.box.size,
            "pad_bodies": list(layout.pad_bodies), "table_extent": extent}


def render_skills(env, skills: FrozenSkills, render_cfg: Any, *, steps_per_skill: int, seed: int, stochastic: bool,
                  out: Path) -> Path:
    """Run ``render_cfg.num_skills`` worlds of skills switched every ``steps_per_skill`` steps for
    ``render_cfg.steps`` steps (``2 x steps_per_skill`` when null) and animate them into ``out/skills.gif``."""
    worlds = min(int(render_cfg.num_skills), env.num_envs)
    steps = int(render_cfg.steps or 2 * steps_per_skill)
    rec = run_skill_rollouts(env, skills, steps_per_skill, steps, seed=seed + 5, stochastic=stochastic,
                             record_box=True, render_worlds=worlds, body_positions=lambda: body_positions(env))
    print(f"[eval] rendering {worlds} worlds x {steps} steps to skills.gif ...", flush=True)
    unsafe_at = rec.first_unsafe[:worlds].tolist()
    titles = [f"world {w}: " + ("safe" if t > steps else f"unsafe from step {t}") for w, t in enumerate(unsafe_at)]
    return render_skills_gif(rec.body_positions.cpu().numpy(), rec.box_rotations[:, :worlds].cpu().numpy(),
                             skeleton(env), out / "skills.gif", titles=titles, stride=int(render_cfg.stride),
                             fps=int(render_cfg.fps))


def render_skills_gif(
    bodies: np.ndarray,
    box_rotations: np.ndarray,
    skeleton: dict,
    path: Path,
    *,
    titles: list[str] | None = None,
    stride: int = 3,
    fps: int = 20,
) -> Path:
    """Animate W worlds side by side. ``bodies``: (H + 1, W, B, 3); ``box_rotations``: (H + 1, W, 3, 3);
    ``skeleton`` as :func:`skeleton` makes it."""
    steps, worlds = bodies.shape[0], bodies.shape[1]
    frames = list(range(0, steps, max(1, stride)))
    box, size, pads = skeleton["box_body"], skeleton["box_size"], skeleton["pad_bodies"]
    fig = plt.figure(figsize=(3.2 * worlds, 3.4))
    axes = [fig.add_subplot(1, worlds, w + 1, projection="3d") for w in range(worlds)]
    table_z = float(bodies[0, 0, box, 2]) - 0.5 * size
    x_lo, x_hi, y_lo, y_hi = skeleton["table_extent"]
    lines = []
    for w, ax in enumerate(axes):
        ax.set(xlim=(-0.1, 0.9), ylim=(-0.5, 0.5), zlim=(table_z - 0.3, table_z + 0.7))
        ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.view_init(elev=22, azim=-150)
        ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
        xx, yy = np.meshgrid([x_lo, x_hi], [y_lo, y_hi])
        ax.plot_surface(xx, yy, np.full_like(xx, table_z), color="tan", alpha=0.35)
        ax.set_title(titles[w] if titles else f"skill {w}", fontsize=8)
        links = [ax.plot([], [], [], color="0.25", lw=2)[0] for _ in skeleton["links"]]
        pad_marks = ax.plot([], [], [], "o", color="tab:blue", ms=4)[0]
        edges = [ax.plot([], [], [], color="tab:red", lw=1.2)[0] for _ in _CUBE_EDGES]
        trail = ax.plot([], [], [], color="tab:red", lw=0.6, alpha=0.6)[0]
        lines.append((links, pad_marks, edges, trail))

    def draw(frame: int):
        artists = []
        for w, (links, pad_marks, edges, trail) in enumerate(lines):
            p = bodies[frame, w]
            for line, (a, b) in zip(links, skeleton["links"]):
                line.set_data_3d([p[a, 0], p[b, 0]], [p[a, 1], p[b, 1]], [p[a, 2], p[b, 2]])
            pad_marks.set_data_3d(p[pads, 0], p[pads, 1], p[pads, 2])
            corners = cube_corners(p[box], box_rotations[frame, w], size)
            for line, (a, b) in zip(edges, _CUBE_EDGES):
                line.set_data_3d(corners[[a, b], 0], corners[[a, b], 1], corners[[a, b], 2])
            path_so_far = bodies[: frame + 1, w, box]
            trail.set_data_3d(path_so_far[:, 0], path_so_far[:, 1], path_so_far[:, 2])
            artists += [*links, pad_marks, *edges, trail]
        return artists

    animation = FuncAnimation(fig, draw, frames=frames, blit=False)
    try:
        with atomic_path(path) as partial:
            animation.save(str(partial), writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return path
