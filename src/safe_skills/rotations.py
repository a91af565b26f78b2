"""Rotation matrices in torch: the geodesic angle between two, yaw about +z and tilt from upright (shapes (..., 3, 3))."""

from __future__ import annotations

import math

import torch


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Angles (rad) wrapped into [-pi, pi)."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def yaw_of(rotation: torch.Tensor) -> torch.Tensor:
    """Yaw about +z (rad) of rotation matrices (..., 3, 3)."""
    return torch.atan2(rotation[..., 1, 0], rotation[..., 0, 0])


def tilt_of(rotation: torch.Tensor) -> torch.Tensor:
    """Angle (rad, in [0, pi]) between the body's +z axis and the world's +z: 0 upright, pi/2 on its side."""
    return torch.arccos(rotation[..., 2, 2].clamp(-1.0, 1.0))


def rotation_angle(r_a: torch.Tensor, r_b: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (rad, in [0, pi]) between rotation matrices of shape (..., 3, 3)."""
    relative = r_a.transpose(-1, -2) @ r_b
    cos = (relative.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) * 0.5
    return torch.arccos(cos.clamp(-1.0, 1.0))


def yaw_rotation(yaw: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) about +z by ``yaw``."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero, one = torch.zeros_like(yaw), torch.ones_like(yaw)
    return torch.stack([c, -s, zero, s, c, zero, zero, zero, one], dim=-1).reshape(*yaw.shape, 3, 3)
