#!/usr/bin/env python3
"""How safe a repertoire is under the compositions a high-level policy makes and its training did not: one skill
held for many steps, then a sharp turn to another (issue 19: HRL repeats a skill, then reverses the arm).

    python tools/skill_stress.py CHECKPOINT [--num-envs 512] [--warmup 50] [--holds 25 75] [--angles 0 90 180]
                                 [--after 25] [--blend 0] [--device cpu] [--seed 1] [--out F.json]

CHECKPOINT is a `safe-skills train` checkpoint. Every world starts from a reset and runs the frozen skills with
their mean actions: ``--warmup`` control steps of skills from the prior switched every n_train steps (the skills'
own composition scheme, so the pattern starts from states their training visited), then a skill A from the prior
held for H steps, then a skill B at angle theta from A (a random direction of that angle on the skill sphere) for
``--after`` steps, its first ``--blend`` steps on skills (k + 1) / (blend + 1) of the way from A to B on the great
circle (what ``task.switch_blend_steps`` does in HRL). The worlds are split evenly over the grid of H (``--holds``)
and theta (``--angles``, degrees); each world runs one cell. Per cell it prints and writes: the worlds safe when A
starts, the share of them that fail while A is held, and the share of those still safe at the switch that fail
in the ``--after`` steps after it, with the constraints violated first.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from pathlib import Path

import torch
from omegaconf import OmegaConf


def at_angle(a: torch.Tensor, angle: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Unit vectors at ``angle`` (rad, per row) from the unit rows of ``a``, in a random direction (N, d)."""
    other = torch.randn(a.shape, device=a.device, generator=generator)
    other = other - (other * a).sum(-1, keepdim=True) * a
    other = other / other.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.cos(angle).unsqueeze(-1) * a + torch.sin(angle).unsqueeze(-1) * other


def phase_masks(first_unsafe: torch.Tensor, a_start: torch.Tensor, switch_at: torch.Tensor, end: torch.Tensor,
                mine: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per world of ``mine``, from its first unsafe control step (0-based; past ``end`` when never): safe when A
    starts (step ``a_start``), failed while A is held (steps a_start .. switch_at - 1), safe at the switch, failed in
    the steps switch_at .. end - 1 on B."""
    safe_at_a = mine & (first_unsafe >= a_start)
    during = safe_at_a & (first_unsafe < switch_at)
    safe_at_switch = safe_at_a & ~during
    after = safe_at_switch & (first_unsafe < end)
    return safe_at_a, during, safe_at_switch, after


def main() -> None:
    """Parse the arguments, run the stress pattern in every world, print and write the per-cell table."""
    from safe_skills.commands.eval import build_eval_env
    from safe_skills.envs.safety.registry import CONSTRAINTS
    from safe_skills.runners.checkpoints import CheckpointError
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint
    from safe_skills.skills.skill_sampler import sample_unit_sphere
    from safe_skills.tasks.task_env import along_great_circle

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--num-envs", type=int, default=512)
    parser.add_argument("--warmup", type=int, default=50, help="control steps of prior skills before the pattern")
    parser.add_argument("--holds", type=int, nargs="+", default=[25, 75], help="H: control steps skill A is held")
    parser.add_argument("--angles", type=float, nargs="+", default=[0.0, 90.0, 180.0],
                        help="theta: degrees from A to B")
    parser.add_argument("--after", type=int, default=25, help="control steps of B after the switch")
    parser.add_argument("--blend", type=int, default=0, help="B's first control steps on the way from A")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if min(args.holds) < 1 or args.after < 1 or args.warmup < 0 or not 0 <= args.blend < args.after:
        raise SystemExit("skill_stress: expected --holds >= 1, --after >= 1, --warmup >= 0, 0 <= --blend < --after")
    if any(not 0.0 <= a <= 180.0 for a in args.angles):
        raise SystemExit(f"skill_stress: --angles {args.angles}: expected degrees in [0, 180]")
    torch.set_num_threads(1)
    try:
        ckpt = read_skill_checkpoint(args.checkpoint)
    except CheckpointError as error:
        raise SystemExit(f"skill_stress: {error}") from None
    horizon = args.warmup + max(args.holds) + args.after
    env = build_eval_env(ckpt, OmegaConf.create({"env": {"num_envs": args.num_envs}, "seed": args.seed}),
                         args.device, horizon)
    skills = FrozenSkills(ckpt, args.device)
    n, dev, n_train = env.num_envs, torch.device(env.device), int(ckpt.steps_per_skill)
    if skills.skill_dim < 2:
        raise SystemExit("skill_stress: skills of 1 dimension have no angle but 0 and 180 degrees between them")
    gen = torch.Generator(device=dev).manual_seed(args.seed + 99)
    cells = list(itertools.product(args.holds, args.angles))
    cell = torch.arange(n, device=dev) % len(cells)
    hold = torch.tensor([h for h, _ in cells], device=dev)[cell]
    angle = torch.tensor([math.radians(a) for _, a in cells], device=dev)[cell]
    a_start = torch.full((n,), args.warmup, device=dev)
    switch_at = a_start + hold  # the first control step (0-based) on B
    end = switch_at + args.after
    skill_a = sample_unit_sphere(n, skills.skill_dim, dev, gen)
    skill_b = at_angle(skill_a, angle, gen)
    warm = sample_unit_sphere(n, skills.skill_dim, dev, gen)
    # B's k-th control step for k < blend: (k + 1) / (blend + 1) of the way from A
    on_the_way = [along_great_circle(skill_a, skill_b, (k + 1) / (args.blend + 1)) for k in range(args.blend)]
    names = list(CONSTRAINTS)
    never = horizon + 1
    first_unsafe = torch.full((n,), never, dtype=torch.long, device=dev)
    first_mask = torch.zeros(n, dtype=torch.int32, device=dev)
    first_fault = torch.zeros(n, dtype=torch.bool, device=dev)
    obs = env.reset()
    with torch.no_grad():
        for t in range(horizon):
            if t < args.warmup and t % n_train == 0 and t > 0:
                warm = sample_unit_sphere(n, skills.skill_dim, dev, gen)
            into = t - switch_at  # control steps already on B (negative before the switch)
            on_b = skill_b
            for k, blended in enumerate(on_the_way):
                on_b = torch.where((into == k).unsqueeze(-1), blended, on_b)
            z = torch.where((t < a_start).unsqueeze(-1), warm,
                            torch.where((t < switch_at).unsqueeze(-1), skill_a, on_b))
            obs, _, dones, extras = env.step(skills.act(obs["policy"], z, stochastic=False))
            unsafe = (extras["unsafe"] > 0) | dones.to(torch.bool)  # a fault (no time-out within the horizon)
            fresh = unsafe & (first_unsafe == never) & (t < end)
            first_unsafe = torch.where(fresh, t, first_unsafe)
            first_mask = torch.where(fresh, extras["constraint_mask"].to(torch.int32), first_mask)
            first_fault = torch.where(fresh, dones.to(torch.bool), first_fault)
    rows = []
    for k, (h, a) in enumerate(cells):
        mine = cell == k
        safe_at_a, during, safe_at_switch, after = phase_masks(first_unsafe, a_start, switch_at, end, mine)
        counts = {name: int((((first_mask[after] >> bit) & 1) > 0).sum()) for bit, name in enumerate(names)}
        counts["fault"] = int(first_fault[after].sum())  # the state went non-finite (no constraint bit)
        rows.append({"hold": h, "angle_deg": a, "worlds": int(mine.sum()), "safe_at_start_of_a": int(safe_at_a.sum()),
                     "failed_while_held": int(during.sum()),
                     "fail_rate_while_held": float(during.sum()) / max(int(safe_at_a.sum()), 1),
                     "safe_at_switch": int(safe_at_switch.sum()), "failed_after_switch": int(after.sum()),
                     "fail_rate_after_switch": float(after.sum()) / max(int(safe_at_switch.sum()), 1),
                     "constraints_after_switch": {k2: v for k2, v in counts.items() if v}})
        print(f"hold {h:4d}, angle {a:5.0f}: {int(mine.sum())} worlds, {int(safe_at_a.sum())} safe at A's start; "
              f"failed while held {int(during.sum())} ({rows[-1]['fail_rate_while_held']:.3f}), in the "
              f"{args.after} steps after the switch {int(after.sum())} of {int(safe_at_switch.sum())} "
              f"({rows[-1]['fail_rate_after_switch']:.3f}) {rows[-1]['constraints_after_switch'] or ''}", flush=True)
    result = {"checkpoint": args.checkpoint, "t_train": int(ckpt.episode_length),
              "n_train": n_train, "warmup": args.warmup, "after": args.after, "blend": args.blend,
              "num_envs": n, "seed": args.seed, "cells": rows}
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
