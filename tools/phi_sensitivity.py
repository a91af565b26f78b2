#!/usr/bin/env python3
"""What a repertoire's state encoder phi sees of the box: its gain per metre of x and y and per radian of yaw.

    python tools/phi_sensitivity.py CHECKPOINT [CHECKPOINT ...] [--x 0.42] [--y 0.0]

The skill-discovery reward (phi(s') - phi(s))^T z (Eq. 8) pays only for motion that phi sees. For each checkpoint of
`safe-skills train` (AMBIDEX: phi reads the box pose, position and row-major rotation matrix) this prints, at the box's
rest pose on the table turned by each quarter turn of its start yaw, the Jacobian of phi with respect to (x, y, yaw):
the norm of each column (how far phi moves per metre of x, per metre of y, per radian of yaw) and its singular values
(how many independent directions of the box's planar motion phi tells apart). A 1-Lipschitz phi with the input scale
s has gains of at most s per unit of input; a singular value near 0 is a direction of the box's motion no skill is
rewarded for. Reads with ``weights_only=True``, on the CPU.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

import torch

from safe_skills.rotations import yaw_rotation

COORDINATES = ("x (per m)", "y (per m)", "yaw (per rad)")


def planar_box_pose(q: torch.Tensor, height: float) -> torch.Tensor:
    """The 12-value box pose (position, row-major rotation matrix) of a box at (x, y, yaw) = ``q`` on a table."""
    x, y, yaw = q.unbind(-1)
    position = torch.stack([x, y, torch.full_like(x, height)], dim=-1)
    return torch.cat([position, yaw_rotation(yaw).flatten(-2)], dim=-1)


def planar_jacobian(encode: Callable[[torch.Tensor], torch.Tensor], x: float, y: float, yaw: float,
                    height: float) -> torch.Tensor:
    """d phi / d (x, y, yaw) at one planar box pose, (skill_dim, 3)."""
    q = torch.tensor([x, y, yaw], dtype=torch.float32)
    with torch.enable_grad():
        try:
            return torch.autograd.functional.jacobian(lambda v: encode(planar_box_pose(v, height)), q, strict=True)
        except RuntimeError as error:  # strict: an encoder under no_grad is an error, not a Jacobian of zeros
            raise ValueError(f"phi gives no gradient with respect to the box pose (under torch.no_grad?): {error}")


def sensitivity(encode: Callable[[torch.Tensor], torch.Tensor], x: float, y: float, height: float,
                yaws: tuple[float, ...] = (0.0, math.pi / 2, math.pi, 3 * math.pi / 2)) -> dict[str, list[float]]:
    """The Jacobian's column norms and singular values, each averaged over the start yaws ``yaws``."""
    jacobians = torch.stack([planar_jacobian(encode, x, y, yaw, height) for yaw in yaws])
    return {"gains": jacobians.norm(dim=1).mean(0).tolist(),
            "singular_values": torch.linalg.svdvals(jacobians).mean(0).tolist()}


def main() -> None:
    """Parse the arguments and print one block per checkpoint."""
    from safe_skills.envs.ambidex_box_cfg import EnvCfg
    from safe_skills.models.discriminator import BOX_POSE_DIM
    from safe_skills.runners.checkpoints import CheckpointError
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", type=Path)
    cfg = EnvCfg()
    parser.add_argument("--x", type=float, default=cfg.box.home_x, help="m: the box's x on the table (its home)")
    parser.add_argument("--y", type=float, default=cfg.box.home_y, help="m: the box's y on the table (its home)")
    args = parser.parse_args()
    height = cfg.table.top_z + cfg.box.size / 2
    for path in args.checkpoints:
        if not path.is_file():
            raise SystemExit(f"phi_sensitivity: no checkpoint at {path}")
        try:
            ckpt = read_skill_checkpoint(path)
        except CheckpointError as error:
            raise SystemExit(f"phi_sensitivity: {error}")
        if int(ckpt.payload["fingerprint"]["discovery_dim"]) != BOX_POSE_DIM:
            raise SystemExit(f"phi_sensitivity: {path} is not an AMBIDEX repertoire (phi reads "
                             f"{ckpt.payload['fingerprint']['discovery_dim']} values, not the {BOX_POSE_DIM} of the box pose)")
        skills = FrozenSkills(ckpt, "cpu")
        result = sensitivity(skills.discriminator, args.x, args.y, height)
        scale = skills.discriminator.input_scale.tolist()
        heading = skills.discriminator.heading_scale
        rotation = "/".join(sorted({f"{v:g}" for v in scale[3:]}, key=float))
        print(f"{path}  (input scale: position {scale[0]:g}, rotation {rotation}"
              + (f", heading {float(heading):g})" if heading is not None else ")"))
        print("  gain        " + "  ".join(f"{name} {g:.3f}" for name, g in zip(COORDINATES, result["gains"])))
        print("  singular values " + " / ".join(f"{v:.4f}" for v in result["singular_values"]))


if __name__ == "__main__":
    main()
