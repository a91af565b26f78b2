"""Diversity and goal-reaching measures of a skill repertoire (pure torch, device-agnostic)."""

from __future__ import annotations

import torch

from safe_skills.rotations import rotation_angle


def unique_cells(positions: torch.Tensor, cell_size: float = 0.05, dims: int = 3) -> int:
    """Number of distinct ``cell_size`` cubes (squares for ``dims=2``) that the points visit.

    ``positions``: (..., 3) box positions; the first ``dims`` coordinates count. This is the state-coverage
    measure of the LSD/METRA line of work, applied to the box position.
    """
    if cell_size <= 0:
        raise ValueError(f"cell_size must be positive, got {cell_size}")
    points = positions.reshape(-1, positions.shape[-1])[:, :dims]
    points = points[torch.isfinite(points).all(-1)]
    if points.numel() == 0:
        return 0
    cells = torch.floor(points / cell_size).to(torch.long)
    return int(torch.unique(cells, dim=0).shape[0])


def per_skill_motion(positions: torch.Tensor, rotations: torch.Tensor, steps_per_skill: int) -> dict[str, float]:
    """Mean box displacement (m) and rotation (rad) over each skill segment of ``steps_per_skill`` steps.

    ``positions``: (H + 1, N, 3), ``rotations``: (H + 1, N, 3, 3).
    """
    starts = torch.arange(0, positions.shape[0] - steps_per_skill, steps_per_skill, device=positions.device)
    if starts.numel() == 0:
        raise ValueError(f"a skill of {steps_per_skill} steps does not fit in {positions.shape[0] - 1} steps")
    ends = starts + steps_per_skill
    displacement = (positions[ends] - positions[starts]).norm(dim=-1)
    angle = rotation_angle(rotations[starts], rotations[ends])
    return {"mean_displacement_m": float(displacement.mean()), "mean_rotation_rad": float(angle.mean()),
            "segments": int(displacement.numel())}


COMPASS_SECTORS = ("+x", "+x+y", "+y", "-x+y", "-x", "-x-y", "-y", "+x-y")
"""Eight 45-degree sectors of directions in the table plane (world frame), each centred on its name."""


def compass_sectors(offsets: torch.Tensor) -> torch.Tensor:
    """(N,) the :data:`COMPASS_SECTORS` index of each (N, 2) planar offset's direction (0 = +x, 2 = +y, 4 = -x)."""
    angle = torch.atan2(offsets[:, 1], offsets[:, 0])
    return ((angle + torch.pi / 8) // (torch.pi / 4)).long() % 8


def success_by_bearing(offsets: torch.Tensor, success: torch.Tensor) -> dict[str, dict[str, float]]:
    """Per compass sector of the goals' offsets (N, 2) from where the box started: how many goals lie there and the
    share of them that ``success`` (N,) bool reached (None where a sector has no goal). Shows which directions a
    repertoire can carry the box."""
    sector = compass_sectors(offsets)
    out: dict[str, dict[str, float]] = {}
    for i, name in enumerate(COMPASS_SECTORS):
        here = sector == i
        count = int(here.sum())
        out[name] = {"goals": count, "success": round(float(success[here].float().mean()), 3) if count else None}
    return out


def bearing_summary(by_bearing: dict[str, dict[str, float]]) -> str:
    """One line of :func:`success_by_bearing`: ``+x 0.94 (16), +x+y ...``."""
    return ", ".join(f"{name} {v['success']:.2f} ({v['goals']})" if v["success"] is not None else f"{name} - (0)"
                     for name, v in by_bearing.items())
