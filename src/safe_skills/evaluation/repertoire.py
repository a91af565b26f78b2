"""Everything ``safe-skills eval`` measures of one AMBIDEX skill repertoire: safety per composition and horizon,
per-constraint rates, coverage, zero-shot goal following and pictures."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch

from safe_skills.evaluation import metrics, plots
from safe_skills.evaluation.calibration import calibration_line, measure_calibration
from safe_skills.evaluation.goal_following import goal_following, method_phrase
from safe_skills.evaluation.rollouts import run_skill_rollouts
from safe_skills.config_utils import from_mapping, require
from safe_skills.models.safety_critic import SafetyCritic
from safe_skills.skills.goal_to_skill import GoalToSkillCfg
from safe_skills.skills.skill_policy import FrozenSkills


def summary_horizons(t_train: int, horizon: int) -> list[int]:
    """Horizons reported in the summary: multiples of T_train / 2 up to the longest horizon."""
    step = max(1, t_train // 2)
    return sorted(set(list(range(step, horizon + 1, step)) + [t_train, horizon]))


def evaluate_repertoire(env, skills: FrozenSkills, eval_cfg: Any, *, t_train: int, n_train: int, horizon: int,
                        seed: int, label: str, out: Path, critic: SafetyCritic | None = None,
                        critic_gamma: float = 0.99, goal_horizon: int | None = None) -> dict:
    """Measure ``skills`` in ``env`` (episodes longer than ``horizon`` and than ``goal_horizon``, the goal
    following's steps, null: ``horizon``) as ``eval_cfg`` (the ``eval`` section) says; the plots and the
    animation go to ``out``, their names to ``result["files"]``. With ``critic`` (the run's Q_safe, discount
    ``critic_gamma``) also its calibration."""
    e = eval_cfg
    stochastic = bool(e.stochastic)
    ns = sorted(set(int(n) for n in e.steps_per_skill))
    names = [n for n in env.safety.names if n in env.safety.enabled_names]
    columns = [env.safety.names.index(n) for n in names]
    result: dict = {"stochastic": stochastic, "constraints": names}
    files: list[str] = []

    # 1. safety rate per n at T_train, and over time up to the longest horizon (Figs. 5, 6, 4)
    per_n, per_n_constraints, curves, faults = {}, {}, {}, {}
    time_course = None
    for i, n in enumerate(ns):
        rec = run_skill_rollouts(env, skills, n, horizon, seed=seed + 101 * i, stochastic=stochastic)
        per_n[n] = rec.safety_rate(t_train)
        rates = rec.constraint_rates(t_train).cpu().numpy()[columns]
        per_n_constraints[n] = dict(zip(names, map(float, rates)))
        curves[n] = rec.safety_curve().cpu().numpy()
        faults[n] = int(rec.faults.sum())
        if n == min(ns, key=lambda m: abs(m - n_train)):
            time_course = rec.constraint_active.cpu().numpy()[:, columns]
            result["constraint_violation_rate"] = per_n_constraints[n]
            result["constraint_violation_rate_over_horizon"] = dict(
                zip(names, map(float, rec.constraint_rates(horizon).cpu().numpy()[columns])))
            result["constraints_reported_at_n"] = n
        print(f"[eval] n = {n:>4}: safety rate {per_n[n]:.3f} at T_train, {float(curves[n][-1]):.3f} at {horizon}",
              flush=True)
    result["safety_rate_per_n"] = {str(n): per_n[n] for n in ns}
    result["constraint_violation_rate_per_n"] = {str(n): per_n_constraints[n] for n in ns}
    result["safety_rate_over_horizon"] = {str(n): [float(v) for v in curves[n]] for n in ns}
    horizons = summary_horizons(t_train, horizon)
    result["safety_rate_at_horizon"] = {str(n): {str(h): float(curves[n][h - 1]) for h in horizons} for n in ns}
    result["constraint_time_course"] = {name: [float(v) for v in time_course[:, k]] for k, name in enumerate(names)}
    result["faults_per_n"] = {str(n): faults[n] for n in ns}
    files.append(plots.plot_safety_vs_n(per_n, n_train, out / "safety_vs_n.png", label).name)
    files.append(plots.plot_safety_vs_horizon(curves, t_train, out / "safety_vs_horizon.png", label).name)
    files.append(plots.plot_constraint_time_course(time_course, names, out / "constraint_time_course.png",
                                                   f"{label}, n = {result['constraints_reported_at_n']}").name)

    # 2. diversity: coverage of K random skills, each run for n_train steps from a reset
    result["coverage"], positions = _coverage(env, skills, e, n_train=n_train, seed=seed, stochastic=stochastic)
    shown = positions[:, : int(e.trajectories.num_skills)].cpu().numpy()
    files.append(plots.plot_box_trajectories(shown, n_train, out / "box_trajectories.png", label).name)

    # 3. zero-shot goal following: the skill re-chosen every k steps (each k of the list) by eval.goal.method
    if e.goal.enabled:
        runs, fit = goal_following_runs(env, skills, e.goal, n_train=n_train, horizon=goal_horizon or horizon,
                                        seed=seed, stochastic=stochastic)
        result["goal_following"] = runs[0]  # the first kind (position by default), the first re-planning interval
        result["goal_following_runs"] = runs
        if fit is not None:
            result["goal_to_skill_fit"] = fit

    # 4. the safety critic's predicted failure probability against the measured one
    if e.calibration.enabled and critic is not None:
        result["calibration"] = calibration_runs(env, skills, critic, e.calibration, n_train=n_train,
                                                 t_train=t_train, horizon=horizon, gamma=critic_gamma, seed=seed,
                                                 label=label)
        files.append(plots.plot_calibration({label: result["calibration"]}, out / "calibration.png").name)
    elif e.calibration.enabled:
        print("[eval] calibration skipped: the checkpoint holds no safety critic (slimmed without it)", flush=True)

    # 5. pictures of a few skills
    if e.render.enabled:
        from safe_skills.evaluation.render import render_skills

        files.append(render_skills(env, skills, e.render, steps_per_skill=n_train, seed=seed, stochastic=stochastic,
                                   out=out).name)
    result["files"] = files
    return result


def _coverage(env, skills: FrozenSkills, e: Any, *, n_train: int, seed: int, stochastic: bool
              ) -> tuple[dict, torch.Tensor]:
    """Cells visited by the box under ``e.coverage.num_skills`` random skills (one per world when null), each
    held for n_train steps from a reset, with their mean motion; and the box positions (n_train + 1, K, 3)."""
    k_skills = int(e.coverage.num_skills or env.num_envs)
    positions, rotations = [], []
    for b in range((k_skills + env.num_envs - 1) // env.num_envs):
        rec = run_skill_rollouts(env, skills, n_train, n_train, seed=seed + 7 + b, stochastic=stochastic,
                                 record_box=True)
        take = min(env.num_envs, k_skills - b * env.num_envs)
        positions.append(rec.box_positions[:, :take])
        rotations.append(rec.box_rotations[:, :take])
    positions, rotations = torch.cat(positions, 1), torch.cat(rotations, 1)
    motion = metrics.per_skill_motion(positions, rotations, n_train)
    cell = e.coverage.cell_size
    coverage = {
        "num_skills": k_skills, "steps_per_skill": n_train, "cell_size": float(cell),
        "cells_3d": metrics.unique_cells(positions, cell, dims=3),
        "cells_xy": metrics.unique_cells(positions, cell, dims=2),
        "start_cells_3d": metrics.unique_cells(positions[:1], cell, dims=3),
        **motion,
    }
    print(f"[eval] coverage: {coverage['cells_3d']} cells of {cell} m ({coverage['cells_xy']} in x-y) over "
          f"{k_skills} skills; mean displacement {motion['mean_displacement_m']:.3f} m, rotation "
          f"{motion['mean_rotation_rad']:.3f} rad", flush=True)
    return coverage, positions


def goal_following_runs(env, skills: FrozenSkills, goal_cfg: Any, *, n_train: int, horizon: int, seed: int,
                        stochastic: bool) -> tuple[list[dict], dict | None]:
    """Zero-shot goal following for every re-planning interval of ``goal_cfg.replan_every`` (null: n_train), on
    each kind of goal of ``goal_cfg.kinds`` (:func:`goal_kinds`); each for ``goal_cfg.horizon`` steps (null:
    ``horizon``; ``env``'s episodes must be longer), the skill chosen by ``goal_cfg.method``. For ``learned``, the forward model is first fitted on the skills' outcomes recorded in
    ``env`` (``goal_cfg.learned``); its fit report is returned beside the runs (else None)."""
    intervals = goal_cfg.replan_every
    intervals = [intervals] if intervals is None or isinstance(intervals, int) else list(intervals)
    intervals = [int(k or n_train) for k in intervals]
    steps = int(goal_cfg.get("horizon") or horizon)
    if steps >= env.max_episode_length:
        raise ValueError(f"goal following needs episodes longer than its {steps} steps; the env's are "
                         f"{env.max_episode_length} (build it with env.episode_length > eval.goal.horizon)")
    method = str(goal_cfg.get("method", "metra"))
    selector, fit = None, None
    if method == "learned":
        from safe_skills.evaluation.goal_following import box_practice_goals
        from safe_skills.evaluation.skill_outcomes import BOX_FEATURES, learn_goal_to_skill

        learned_cfg = goal_to_skill_cfg(goal_cfg)
        record_steps = int(learned_cfg.steps or steps)
        t0 = time.perf_counter()
        practice = box_practice_goals(goal_cfg, env.num_envs, env.device, seed=seed + 7919)
        selector, report = learn_goal_to_skill(env, skills, BOX_FEATURES, learned_cfg, steps=record_steps,
                                               seed=seed + 31, stochastic=stochastic, practice=practice,
                                               log=lambda line: print(f"[eval] goal-to-skill map: {line}", flush=True))
        fit = {"record_steps_per_world": record_steps, "practice_rounds": learned_cfg.practice_rounds,
               "plan_depth": learned_cfg.plan_depth, "seconds": round(time.perf_counter() - t0, 1), **report.as_dict()}
        r2 = report.validation_r2[-1]
        print(f"[eval] goal-to-skill map: {report.num_samples} samples from {env.num_envs} worlds x {record_steps} "
              f"steps of prior skills and {learned_cfg.practice_rounds} practice round(s), {fit['seconds']:.0f} s; "
              f"held-out R^2 after {learned_cfg.horizons[-1]} steps: x {r2[0]:.2f}, y {r2[1]:.2f}, yaw {r2[2]:.2f}, "
              f"state {report.validation_state_r2:.2f}; plan depth {learned_cfg.plan_depth}", flush=True)
    how = method_phrase("metra" if selector is None else "learned")
    runs = []
    for kind in goal_kinds(goal_cfg):
        for k in intervals:
            g = goal_following(env, skills, goal_cfg, seed=seed, horizon=steps, replan_every=k, stochastic=stochastic,
                               kind=kind, selector=selector)
            runs.append(g)
            print(f"[eval] goal following ({kind} goals, {how} re-planned every {k} steps, {steps} steps): success "
                  f"{g['success_rate']:.3f}, final position error {g['mean_final_position_error_m']:.3f} m, final "
                  f"rotation error {g['mean_final_rotation_error_rad']:.3f} rad, safety rate "
                  f"{g['safety_rate']:.3f}", flush=True)
            if kind == "position":
                print(f"[eval]   within {g['position_tolerance']} m at some step {g['position_reached_at_any_step_rate']:.3f}; "
                      f"success by the goal's bearing from the start (goals): "
                      f"{metrics.bearing_summary(g['position_success_by_goal_bearing'])}", flush=True)
    return runs, fit


def goal_kinds(goal_cfg: Any) -> list[str]:
    """``eval.goal.kinds`` (default position and pose), each one of :data:`GOAL_KINDS`, checked."""
    from safe_skills.evaluation.goal_following import GOAL_KINDS

    kinds = goal_cfg.get("kinds", None)
    kinds = ["position", "pose"] if kinds is None else ([kinds] if isinstance(kinds, str) else list(kinds))
    require(len(kinds) > 0 and all(k in GOAL_KINDS for k in kinds) and len(set(kinds)) == len(kinds),
            "eval.goal.kinds", kinds, f"a non-empty list of distinct {', '.join(GOAL_KINDS)}")
    return kinds


def goal_to_skill_cfg(goal_cfg: Any) -> GoalToSkillCfg:
    """``eval.goal.learned`` as a checked :class:`GoalToSkillCfg`."""
    return from_mapping(GoalToSkillCfg, goal_cfg.get("learned") or {}, "eval.goal.learned")


def calibration_runs(env, skills: FrozenSkills, critic: SafetyCritic, calibration_cfg: Any, *, n_train: int,
                     t_train: int, horizon: int, gamma: float, seed: int, label: str) -> list[dict]:
    """The critic's calibration on the training composition, with sampled and/or mean actions
    (``calibration_cfg.actions``), each followed ``calibration_cfg.extra_steps`` past T_train (null: up to
    ``horizon``)."""
    extra = calibration_cfg.extra_steps
    extra = horizon - t_train if extra is None else min(int(extra), horizon - t_train)
    runs = []
    for which in calibration_cfg.actions:
        c = measure_calibration(env, skills, critic, steps_per_skill=n_train, t_train=t_train, gamma=gamma,
                                extra_steps=max(extra, 0), seed=seed + 211, stochastic=which == "sampled")
        print(calibration_line(c, label), flush=True)
        runs.append(c)
    return runs
