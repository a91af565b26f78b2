"""Headless animations of skills: the robot as a stick figure of its links and the box as a wireframe cube.

Drawn with matplotlib's Agg backend and written as a GIF by Pillow, so it needs no display, no OpenGL and
no GPU. Body positions come from the simulator state (relative to the robot's torso).
"""

from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402

_CUBE_EDGES = [(a, b) for a, b in itertools.combinations(range(8), 2) if bin(a ^ b).count("1") == 1]


def cube_corners(center: np.ndarray, rotation: np.ndarray, size: float) -> np.ndarray:
    """The 8 corners (8, 3) of a cube of edge ``size`` at ``center`` with orientation ``rotation``."""
    signs = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=float) * 2.0 - 1.0
    return center + (0.5 * size * signs) @ rotation.T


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
    """Animate W worlds side by side. ``bodies``: (H + 1, W, B, 3); ``box_rotations``: (H + 1, W, 3, 3)."""
    steps, worlds = bodies.shape[0], bodies.shape[1]
    frames = list(range(0, steps, max(1, stride)))
    box, size, pads = skeleton["box_body"], skeleton["box_size"], skeleton["pad_bodies"]
    fig = plt.figure(figsize=(3.2 * worlds, 3.4))
    axes = [fig.add_subplot(1, worlds, w + 1, projection="3d") for w in range(worlds)]
    table_z = float(bodies[0, 0, box, 2]) - 0.5 * size
    lines = []
    for w, ax in enumerate(axes):
        ax.set(xlim=(-0.1, 0.9), ylim=(-0.5, 0.5), zlim=(table_z - 0.3, table_z + 0.7))
        ax.set_box_aspect((1.0, 1.0, 1.0))
        ax.view_init(elev=22, azim=-150)
        ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
        xx, yy = np.meshgrid([0.12, 0.72], [-0.45, 0.45])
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
    animation.save(str(path), writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
