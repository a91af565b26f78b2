#!/usr/bin/env python3
"""How far, and which way, a repertoire turns and moves the box within a downstream episode (issue 19's reach question).

    python tools/skill_reach.py CHECKPOINT [--worlds 128] [--horizon 250] [--switch-every 250 10] [--blend M]
                                [--device cpu]

Runs the frozen skills of a `safe-skills train` checkpoint (mean actions, skills drawn from the prior) from a reset
for ``--horizon`` control steps, switched every k steps for each k of ``--switch-every`` (with ``--blend M``, each new
skill's first M steps on the way from the one before, as ``task.switch_blend_steps`` in HRL), and prints per k: the
final yaw change of the box (mean magnitude, share positive, quantiles), the unwrapped total turn, the share of 72
yaw goals around the circle that some world's end lies within 0.35 rad of (the orientation task's tolerance), and
the safety rate over the horizon, when the failing worlds first failed (by T_train, by 2 T_train, later) and on
which constraints; then when the turning happens (the median and 95th percentile of the yaw change
after 25, 50, 100 steps and at the end), how far the box tips from upright (its yaw means a turn on the table only
while it stands), and how many worlds end with a joint beyond ``--near-limit`` of its
half-range from the middle (``q_norm``; the safety bound is 0.95), with the joints most often so. For the position
task it prints the box's final displacement in the table plane (quantiles of x and y, share of worlds that moved it
toward each of eight compass sectors), the median distance it moves per ``k`` steps, and the share of a grid of goals
within +-``--position-range`` of the start that some world's end lies within ``--position-tolerance`` of.
"""

from __future__ import annotations

import argparse
import math

import torch
from omegaconf import OmegaConf

from safe_skills.evaluation.metrics import COMPASS_SECTORS, compass_sectors


def main() -> None:
    """Parse the arguments, run the rollouts, print one line per switching interval."""
    from safe_skills.commands.eval import build_eval_env
    from safe_skills.envs.kernels import JOINTS_START
    from safe_skills.evaluation.rollouts import run_skill_rollouts
    from safe_skills.rotations import tilt_of, wrap_angle, yaw_of
    from safe_skills.runners.checkpoints import CheckpointError
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--worlds", type=int, default=128)
    parser.add_argument("--horizon", type=int, default=250, help="control steps (the task's episode length)")
    parser.add_argument("--switch-every", type=int, nargs="+", default=[250, 10])
    parser.add_argument("--tolerance", type=float, default=0.35, help="rad: a goal counts as reached within this")
    parser.add_argument("--position-range", type=float, default=0.15, help="m: position goals within +-this in x, y")
    parser.add_argument("--position-tolerance", type=float, default=0.05, help="m: a position goal counts as reached")
    parser.add_argument("--near-limit", type=float, default=0.9, help="|q_norm| counted as near a joint limit")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--blend", type=int, default=0,
                        help="a new skill's first M control steps on the great circle from the one before (as "
                             "task.switch_blend_steps in HRL); M < every --switch-every")
    args = parser.parse_args()
    if args.blend < 0 or any(args.blend >= k for k in args.switch_every):
        raise SystemExit(f"skill_reach: --blend {args.blend}: expected 0 <= M < every --switch-every "
                         f"{args.switch_every}")
    torch.set_num_threads(1)
    try:
        ckpt = read_skill_checkpoint(args.checkpoint)
    except CheckpointError as error:  # missing, a directory, corrupt or not a repertoire: one line
        raise SystemExit(f"skill_reach: {error}")
    env = build_eval_env(ckpt, OmegaConf.create({"env": {"num_envs": args.worlds}, "seed": 0}), args.device, args.horizon)
    skills = FrozenSkills(ckpt, args.device)
    goals = torch.linspace(-math.pi, math.pi, 73, device=env.device)[:-1]
    for k in args.switch_every:
        # the same skills for every --blend (a paired comparison): drawn by the chooser, called every control step
        chooser = blended_prior(k, args.blend, skills.skill_dim, env.device, args.seed)
        record = run_skill_rollouts(env, skills, 1, args.horizon, seed=args.seed, record_box=True,
                                    choose_skill=chooser)
        yaw = yaw_of(record.box_rotations)  # (H + 1, N)
        final = wrap_angle(yaw[-1] - yaw[0])
        total = wrap_angle(yaw[1:] - yaw[:-1]).sum(0)
        reached = (wrap_angle(goals[:, None] - final[None]).abs().min(1).values < args.tolerance).float().mean()
        q = torch.quantile(final, torch.tensor([0.05, 0.25, 0.5, 0.75, 0.95], device=final.device))
        print(f"switched every {k}: final yaw change |mean| {final.abs().mean():.2f} rad, positive in "
              f"{(final > 0).float().mean():.2f}, quantiles 5/25/50/75/95 % {[round(float(v), 2) for v in q]}; "
              f"unwrapped turn from {total.min():.2f} to {total.max():.2f} rad; yaw goals within {args.tolerance} rad "
              f"of some world's end: {reached:.2f}; safety {record.safety_rate(args.horizon):.3f} "
              f"({args.worlds} worlds, {args.horizon} steps)", flush=True)
        print_failures(record, env.safety.names, int(ckpt.episode_length))
        change = wrap_angle(yaw - yaw[:1]).abs()
        times = sorted({t for t in (25, 50, 100) if t < args.horizon} | {args.horizon})
        course = ", ".join(f"{t}: {change[t].median():.2f} / {torch.quantile(change[t], 0.95):.2f}" for t in times)
        print(f"  |yaw change| median / 95 % after steps {course} rad", flush=True)
        print_tilt(tilt_of(record.box_rotations))
        q_norm = env.get_observations()["policy"][:, JOINTS_START : JOINTS_START + env.num_actions].abs()
        near = q_norm > args.near_limit
        joints = env.describe_state()["joint_names"]
        share = near.float().mean(0)  # per joint: the worlds near its limit
        often = [f"{joints[j]} {share[j]:.2f}" for j in share.argsort(descending=True)[:3] if share[j] > 0]
        print(f"  at the end, worlds with a joint beyond {args.near_limit} of its half-range: "
              f"{near.any(1).float().mean():.2f} ({', '.join(often) or 'none'})", flush=True)
        print_position_reach(record.box_positions, k, args.position_range, args.position_tolerance)


def blended_prior(every: int, blend: int, dim: int, device: str, seed: int):
    """A ``choose_skill`` for ``run_skill_rollouts`` called every control step: a skill from the prior every
    ``every`` steps, its first ``blend`` steps (k + 1) / (blend + 1) of the way from the one before on the great
    circle (the first skill of an episode unblended)."""
    from safe_skills.skills.skill_sampler import sample_unit_sphere
    from safe_skills.tasks.task_env import along_great_circle

    gen = torch.Generator(device=device).manual_seed(seed + 31)
    state: dict = {"t": 0, "from": None, "to": None}

    def choose(box_pose: torch.Tensor, policy_state: torch.Tensor, switch: torch.Tensor) -> torch.Tensor:
        t = state["t"]
        state["t"] += 1
        if t % every == 0:
            fresh = sample_unit_sphere(box_pose.shape[0], dim, device, gen)
            state["from"] = fresh if state["to"] is None else state["to"]
            state["to"] = fresh
        into = t % every
        if t >= every and into < blend:
            return along_great_circle(state["from"], state["to"], (into + 1) / (blend + 1))
        return state["to"]

    return choose


def print_tilt(tilt: torch.Tensor, tipped: float = 0.3) -> None:
    """The box's tilt from upright (H + 1, N): once tipped, its yaw is no longer a turn on the table."""
    worst = tilt.max(0).values
    print(f"  box tilt from upright: largest in an episode median / 95 % {worst.median():.2f} / "
          f"{torch.quantile(worst, 0.95):.2f} rad; worlds tipped past {tipped} rad at some step "
          f"{(worst > tipped).float().mean():.2f}, at the end {(tilt[-1] > tipped).float().mean():.2f}", flush=True)


def print_failures(record, names: list[str], t_train: int) -> None:
    """Print when the unsafe worlds first failed (within T_train, 2 T_train, later) and which constraints fired
    first (a world may count for several)."""
    first = record.first_unsafe
    failed = first <= record.horizon
    if not failed.any():
        print("  no world failed", flush=True)
        return
    when = [int((failed & (first <= t_train)).sum()), int((failed & (first > t_train) & (first <= 2 * t_train)).sum()),
            int((failed & (first > 2 * t_train)).sum())]
    at_first = record.constraint_first[failed] == first[failed].unsqueeze(-1)
    which = ", ".join(f"{name} {int(at_first[:, c].sum())}" for c, name in enumerate(names) if int(at_first[:, c].sum()))
    print(f"  {int(failed.sum())} worlds failed: first by T_train = {t_train} {when[0]}, by 2 T_train {when[1]}, later "
          f"{when[2]}; constraints at the first failure: {which}", flush=True)


def print_position_reach(box_positions: torch.Tensor, k: int, half_range: float, tolerance: float) -> None:
    """Print where the box ends in the table plane relative to its start, per world, and which goals that covers."""
    xy = box_positions[..., :2]  # (H + 1, N, 2), world frame
    final = xy[-1] - xy[0]
    q = torch.tensor([0.05, 0.5, 0.95], device=xy.device)
    qx, qy = (torch.quantile(final[:, i], q) for i in range(2))
    sector = compass_sectors(final)
    moved = final.norm(dim=1) > tolerance
    shares = [float(((sector == i) & moved).float().mean()) for i in range(len(COMPASS_SECTORS))]
    per_chunk = (xy[k::k] - xy[:-k:k]).norm(dim=2).median() if xy.shape[0] > k else final.norm(dim=1).median()
    axis = torch.linspace(-half_range, half_range, 13, device=xy.device)
    grid = torch.stack(torch.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    reached = (torch.cdist(grid, final).min(1).values < tolerance).float().mean()
    print(f"  box displacement x 5/50/95 % {[round(float(v), 3) for v in qx]} m, y {[round(float(v), 3) for v in qy]} m; "
          f"moved over {tolerance} m toward " + ", ".join(f"{n} {v:.2f}" for n, v in zip(COMPASS_SECTORS, shares)) +
          f"; median move per {k} steps {per_chunk:.3f} m; position goals within {tolerance} m of some world's end: "
          f"{reached:.2f}", flush=True)


if __name__ == "__main__":
    main()
