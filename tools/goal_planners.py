#!/usr/bin/env python3
"""Several goal-following planners on one fitted goal-to-skill map: which way of choosing skills reaches most goals.

    python tools/goal_planners.py CHECKPOINT [--worlds 128] [--map MAP.pt] \
        [--planners mean closest closest:1.0] [--replan-every 5] [--horizon 250] [--device cpu] [--seed 0] \
        [--kind pose --rotation-weights 1 0.5] [--env-override env.action.smoothing=0.5 ...]

Fits the learned goal-to-skill map of ``safe-skills eval`` once (its defaults, ``conf/eval.yaml``'s
``eval.goal.learned``: prior skills recorded for the goal horizon, one practice round), or loads one this tool saved
before (``--map``; written next to the checkpoint as ``<name>.goal_map.pt`` when not given and not there yet; or the
map a `safe-skills hrl` checkpoint of ``algo.goal_map.use=residual|prior`` carries: the one fitted for that run), then
follows the same position goals (or orientation or pose goals: ``--kind``; drawn as the eval draws them, ``--seed``) with each planner of ``--planners``:
``mean`` or ``closest`` (``eval.goal.learned.path_cost``), with ``:X`` the ``settle_within`` of X tolerances; for
pose goals each with each ``--rotation-weights`` (``eval.goal.learned.rotation_weight``). ``--env-override`` changes
a setting of the skills' scene for the goal following only (the map is fitted or loaded as without it), e.g. an
action filter the skills were not trained with.
Prints one line per planner: the share of goals within the tolerance at the end and at any step, the safety rate,
and the success by the goal's compass bearing from the box's start. A fit takes 10-12 minutes on one CPU thread at
128 worlds; each planner 5-7 minutes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]


def parse_planner(text: str) -> tuple[str, float]:
    """``closest:1.0`` -> ("closest", 1.0); ``mean`` -> ("mean", 0.0)."""
    from safe_skills.skills.goal_to_skill import PATH_COSTS

    how, _, settle = text.partition(":")
    if how not in PATH_COSTS:
        raise SystemExit(f"--planners {text!r}: expected {' or '.join(PATH_COSTS)}, optionally with :SETTLE_WITHIN")
    try:
        value = float(settle) if settle else 0.0
    except ValueError:
        raise SystemExit(f"--planners {text!r}: the settle_within after ':' must be a number >= 0") from None
    if not value >= 0:
        raise SystemExit(f"--planners {text!r}: the settle_within after ':' must be a number >= 0")
    return how, value


def with_env_overrides(ckpt, overrides: list[str]):
    """A copy of the skills checkpoint whose run config has each ``env.KEY=VALUE`` of ``overrides`` applied."""
    import dataclasses

    import yaml

    run_cfg = OmegaConf.create(ckpt.run_config)
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key.startswith("env."):
            raise SystemExit(f"--env-override {item!r}: expected env.KEY=VALUE")
        if OmegaConf.select(run_cfg, key, default=None) is None:
            raise SystemExit(f"--env-override {item!r}: the skills' run config has no {key}")
        OmegaConf.update(run_cfg, key, yaml.safe_load(value), merge=False)
    return dataclasses.replace(ckpt, run_config=OmegaConf.to_container(run_cfg, resolve=True))


def main() -> None:
    """Parse the arguments, fit or load the map, follow the goals with each planner."""
    from safe_skills.commands.eval import build_eval_env
    from safe_skills.evaluation.goal_following import box_practice_goals, goal_following
    from safe_skills.evaluation.metrics import bearing_summary
    from safe_skills.evaluation.repertoire import goal_to_skill_cfg
    from safe_skills.evaluation.skill_outcomes import BOX_FEATURES, learn_goal_to_skill
    from safe_skills.runners.checkpoints import CheckpointError
    from safe_skills.skills.goal_to_skill import GoalSkillSelector, SkillOutcomeModel
    from safe_skills.skills.skill_policy import FrozenSkills, read_skill_checkpoint

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--worlds", type=int, default=128)
    parser.add_argument("--map", type=Path, default=None, help="a map this tool saved (default: next to the checkpoint), or an HRL checkpoint with its map")
    parser.add_argument("--planners", nargs="+", default=["mean", "closest", "closest:1.0"])
    parser.add_argument("--replan-every", type=int, default=5)
    parser.add_argument("--horizon", type=int, default=250, help="control steps per goal (the HRL task's T)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--kind", choices=["position", "orientation", "pose"], default="position",
                        help="position goals, orientation goals (the yaw alone), or pose goals (a position and a yaw, "
                             "scored together)")
    parser.add_argument("--rotation-weights", type=float, nargs="+", default=[1.0],
                        help="pose goals: each planner with each of these eval.goal.learned.rotation_weight values")
    parser.add_argument("--env-override", action="append", default=[], metavar="KEY=VALUE",
                        help="a setting of the skills' scene (env.*) changed while following the goals, not while fitting")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args()
    planners = [parse_planner(p) for p in args.planners]
    torch.set_num_threads(1)
    goal_cfg = OmegaConf.load(ROOT / "conf" / "eval.yaml").eval.goal
    cfg = goal_to_skill_cfg(goal_cfg)
    try:
        ckpt = read_skill_checkpoint(args.checkpoint)
    except CheckpointError as error:
        raise SystemExit(f"goal_planners: {error}") from None
    if any(not (w > 0 and w < float("inf")) for w in args.rotation_weights):
        raise SystemExit(f"--rotation-weights {args.rotation_weights}: each must be a number > 0")
    if args.kind != "pose" and args.rotation_weights != [1.0]:
        raise SystemExit("--rotation-weights weighs the yaw of pose goals: use it with --kind pose")
    follow_ckpt = with_env_overrides(ckpt, args.env_override) if args.env_override else ckpt  # checked before a fit

    def scene(skill_ckpt):
        return build_eval_env(skill_ckpt, OmegaConf.create({"env": {"num_envs": args.worlds}, "seed": args.seed}),
                              args.device, args.horizon)

    env = None
    skills = FrozenSkills(ckpt, args.device)
    map_path = args.map or Path(args.checkpoint).with_suffix(".goal_map.pt")
    if map_path.exists():
        state = torch.load(map_path, map_location=args.device, weights_only=True)
        if "goal_map" in state:  # a `safe-skills hrl` checkpoint on the learned map: the map its prior used
            state = state["goal_map"]
        model = SkillOutcomeModel.from_state(state, args.device)
        print(f"map loaded from {map_path}", flush=True)
    else:
        env = scene(ckpt)  # the map is fitted in the skills' own scene
        practice = box_practice_goals(goal_cfg, env.num_envs, env.device, seed=args.seed + 7919)
        selector, report = learn_goal_to_skill(env, skills, BOX_FEATURES, cfg, steps=int(cfg.steps or args.horizon),
                                               seed=args.seed + 31, stochastic=False, practice=practice,
                                               log=lambda line: print(f"map: {line}", flush=True))
        model = selector.model
        print(f"map fitted: held-out R^2 after {cfg.horizons[-1]} steps {report.validation_r2[-1]}", flush=True)
        torch.save(model.to_state(), map_path)
        print(f"map saved to {map_path}", flush=True)
    model.eval()
    if env is None or follow_ckpt is not ckpt:
        env = scene(follow_ckpt)
    if args.env_override:
        print(f"following the goals with {' '.join(args.env_override)}", flush=True)
    results = []
    for (how, settle), weight in ((p, w) for p in planners for w in args.rotation_weights):
        goal_cfg.learned.rotation_weight = weight
        selector = GoalSkillSelector(model, skills.skill_dim, cfg.candidates, args.device, seed=args.seed,
                                     plan_depth=cfg.plan_depth, later_candidates=cfg.later_candidates, path_cost=how,
                                     settle_within=settle)
        g = goal_following(env, skills, goal_cfg, seed=args.seed, horizon=args.horizon,
                           replan_every=args.replan_every, stochastic=False, kind=args.kind, selector=selector)
        name = how + (f":{settle:g}" if settle else "") + (f" rotation_weight {weight:g}" if args.kind == "pose" else "")
        results.append({"planner": name, "rotation_weight": weight, **g})
        pose = f"{args.kind} success {g['success_rate']:.3f}, " if args.kind != "position" else ""
        print(f"{name}: {pose}within {g['position_tolerance']} m at the end {g['position_success_rate']:.3f}, at some step "
              f"{g['position_reached_at_any_step_rate']:.3f}, final error {g['mean_final_position_error_m']:.3f} m "
              f"and {g['mean_final_rotation_error_rad']:.3f} rad, safety {g['safety_rate']:.3f}; by bearing: {bearing_summary(g['position_success_by_goal_bearing'])}",
              flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
