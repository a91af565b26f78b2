"""``safe-skills eval``: safety under other compositions and horizons, diversity, goal following, pictures."""

from __future__ import annotations

import glob
import json
import re
import time
from pathlib import Path
from typing import TYPE_CHECKING

from omegaconf import DictConfig, OmegaConf

from safe_skills.commands.common import check_device, check_seed, make_env, resolve_device, seed_everything
from safe_skills.commands.report import shown_path
from safe_skills.config_utils import ConfigError, require

if TYPE_CHECKING:
    from safe_skills.skills.skill_policy import FrozenSkills, SkillCheckpoint


def checkpoint_paths(cfg: DictConfig) -> list[Path]:
    """The checkpoints named by ``checkpoint``, ``checkpoints`` and ``sweep``, in that order.

    Each entry may be a .pt file, a run directory (its ``checkpoints/latest.pt``) or a glob; ``sweep=DIR``
    takes ``DIR/*/checkpoints/latest.pt``, the jobs of a ``safe-skills train -m`` sweep, in job order.
    """
    entries = ([cfg.checkpoint] if cfg.checkpoint else []) + list(cfg.checkpoints or [])
    paths: list[Path] = []
    for entry in entries:
        entry = str(entry)
        if any(c in entry for c in "*?["):
            found = sorted(glob.glob(entry), key=_job_order)
            if not found:
                raise ConfigError(f"checkpoints={entry!r} matches no file")
            paths += [_as_checkpoint(Path(p)) for p in found]
        else:
            paths.append(_as_checkpoint(Path(entry)))
    if cfg.sweep:
        sweep = Path(str(cfg.sweep))
        if not sweep.is_dir():
            raise ConfigError(f"sweep={sweep} is not allowed: no such directory (expected the directory of a "
                              "`safe-skills train -m` sweep, e.g. runs/train-multirun/<date>)")
        found = sorted(sweep.glob("*/checkpoints/latest.pt"), key=_job_order)
        if not found:
            raise ConfigError(f"sweep={sweep} is not allowed: no */checkpoints/latest.pt in it (a finished "
                              "`safe-skills train -m` sweep has one per job)")
        paths += found
    if not paths:
        raise ConfigError("checkpoint=null is not allowed: pass checkpoint=PATH (a checkpoint of `safe-skills train` "
                          "or its run directory), checkpoints=[A,B,...] (paths or globs) or sweep=DIR")
    return paths


def _as_checkpoint(path: Path) -> Path:
    """A run directory stands for its ``checkpoints/latest.pt``."""
    if path.is_dir():
        for candidate in (path / "checkpoints" / "latest.pt", path / "latest.pt"):
            if candidate.is_file():
                return candidate
    return path


def _job_order(path) -> tuple:
    """Sort key putting ``2_x`` before ``10_x`` (Hydra job numbers) and otherwise by name."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", str(path)))


def validate(cfg: DictConfig) -> None:
    """Every check that needs no simulator, including that each checkpoint is a readable skills checkpoint."""
    from safe_skills.skills.skill_policy import read_skill_checkpoint

    check_device(cfg.device)
    check_seed(cfg.seed)
    _validate(cfg)
    for path in checkpoint_paths(cfg):
        read_skill_checkpoint(path)


def run(cfg: DictConfig, run_dir: Path) -> list[dict]:
    """Evaluate ``checkpoint`` (or each of ``checkpoints``/``sweep``, then compare them); write eval.json and
    plots into ``run_dir`` (by default ``RUN/eval/<time>`` beside the run)."""
    from safe_skills.skills.skill_policy import read_skill_checkpoint

    paths = checkpoint_paths(cfg)
    _validate(cfg)
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device, bool(cfg.log.verbose))
    checkpoints = [read_skill_checkpoint(p) for p in paths]  # fail before any simulation on a bad file
    results = []
    for i, ckpt in enumerate(checkpoints):
        out = run_dir if len(checkpoints) == 1 else run_dir / f"{i}_{_slug(ckpt.label)}"
        out.mkdir(parents=True, exist_ok=True)
        if ckpt.run_config.get("env", {}).get("name") == "pointmass":
            results.append(_evaluate_testbed(ckpt, cfg, device, out))
            continue
        results.append(evaluate_checkpoint(ckpt, cfg, device, out))
    if any(r.get("testbed") for r in results):
        return results
    if len(results) > 1:
        write_comparison(results, run_dir)
    print(f"[eval] results in {shown_path(run_dir)}", flush=True)
    return results


def _evaluate_testbed(ckpt: SkillCheckpoint, cfg: DictConfig, device: str, out: Path) -> dict:
    """A point-mass checkpoint: safety of composed skills and coverage (``evaluation.testbed``), to eval.json."""
    from safe_skills.evaluation.testbed import evaluate_testbed

    result = evaluate_testbed(ckpt.path, num_envs=int(cfg.env.num_envs or 1024), seed=int(cfg.seed) + 1000,
                              device=device)
    result["testbed"] = True
    (out / "eval.json").write_text(json.dumps(result, indent=1))
    print(f"[eval] {result['label']} on the point-mass testbed: safety rate {result['safety_rate']:.3f} (mean actions), "
          f"{result['safety_rate_stochastic']:.3f} (sampled); coverage {result['coverage']} cells of "
          f"{result['cell_size']} m over {result['coverage_skills']} skills; {result['mean_skill_distance']:.2f} m per "
          f"skill\n[eval] wrote {out / 'eval.json'}", flush=True)
    return result


def _validate(cfg: DictConfig) -> None:
    e = cfg.eval
    ns = list(e.steps_per_skill)
    require(len(ns) > 0 and all(isinstance(n, int) and n >= 1 for n in ns), "eval.steps_per_skill", ns,
            "a non-empty list of integers >= 1")
    require(isinstance(e.horizon_factor, (int, float)) and e.horizon_factor >= 1, "eval.horizon_factor",
            e.horizon_factor, "a number >= 1")
    require(e.coverage.cell_size > 0, "eval.coverage.cell_size", e.coverage.cell_size, "a positive length (m)")
    require(e.coverage.num_skills is None or e.coverage.num_skills >= 1, "eval.coverage.num_skills",
            e.coverage.num_skills, "an integer >= 1 or null")
    require(e.goal.position_tolerance > 0, "eval.goal.position_tolerance", e.goal.position_tolerance, "a length > 0")
    require(e.goal.rotation_tolerance > 0, "eval.goal.rotation_tolerance", e.goal.rotation_tolerance, "an angle > 0")
    require(e.goal.replan_every is None or e.goal.replan_every >= 1, "eval.goal.replan_every", e.goal.replan_every,
            "an integer >= 1 or null")
    require(e.render.num_skills >= 1 and e.render.stride >= 1, "eval.render", OmegaConf.to_container(e.render),
            "num_skills >= 1 and stride >= 1")


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", label).strip("_")


def _build_env(ckpt: SkillCheckpoint, cfg: DictConfig, device: str, horizon: int):
    """The training scene of the checkpoint, with ``env.num_envs`` worlds and an episode longer than ``horizon``."""
    run_cfg = OmegaConf.create(ckpt.run_config)
    run_cfg.env.num_envs = cfg.env.num_envs
    run_cfg.env.episode_length = horizon + 1
    return make_env(run_cfg, device, seed=int(cfg.seed))


def evaluate_checkpoint(ckpt: SkillCheckpoint, cfg: DictConfig, device: str, out: Path) -> dict:
    """All measurements of one checkpoint; writes ``out/eval.json`` and the PNG/GIF files."""
    import torch

    from safe_skills.evaluation import metrics, plots
    from safe_skills.evaluation.rollouts import run_skill_rollouts
    from safe_skills.skills.skill_policy import FrozenSkills

    e = cfg.eval
    t_train, n_train = ckpt.episode_length, ckpt.steps_per_skill
    horizon = int(round(e.horizon_factor * t_train))
    ns = sorted(set(int(n) for n in e.steps_per_skill))
    require(max(ns) <= horizon, "eval.steps_per_skill", ns, f"values <= the longest horizon ({horizon})")
    t0 = time.perf_counter()
    print(f"[eval] {ckpt.label}: {ckpt.path} (iteration {ckpt.payload.get('iter')}), T_train = {t_train}, "
          f"n_train = {n_train}, horizon {horizon}", flush=True)
    skills = FrozenSkills(ckpt, device)
    env = _build_env(ckpt, cfg, device, horizon)
    names = [n for n in env.safety.names if n in env.safety.enabled_names]
    columns = [env.safety.names.index(n) for n in names]
    print(f"[eval] {env.num_envs} worlds on {device}", flush=True)
    result: dict = {
        "checkpoint": str(ckpt.path), "label": ckpt.label, "iteration": ckpt.payload.get("iter"),
        "device": device, "num_envs": env.num_envs, "T_train": t_train, "n_train": n_train, "horizon": horizon,
        "stochastic": bool(e.stochastic), "constraints": names,
    }
    files: list[str] = []

    # 1. safety rate per n at T_train, and over time up to the longest horizon (Figs. 5, 6, 4)
    per_n, per_n_constraints, curves, faults = {}, {}, {}, {}
    time_course = None
    for i, n in enumerate(ns):
        rec = run_skill_rollouts(env, skills, n, horizon, seed=int(cfg.seed) + 101 * i, stochastic=bool(e.stochastic))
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
    result["safety_rate_at_horizon"] = {str(n): {str(h): float(curves[n][h - 1]) for h in _summary_horizons(t_train, horizon)}
                                        for n in ns}
    result["constraint_time_course"] = {name: [float(v) for v in time_course[:, k]] for k, name in enumerate(names)}
    result["faults_per_n"] = {str(n): faults[n] for n in ns}
    files.append(plots.plot_safety_vs_n(per_n, n_train, out / "safety_vs_n.png", ckpt.label).name)
    files.append(plots.plot_safety_vs_horizon(curves, t_train, out / "safety_vs_horizon.png", ckpt.label).name)
    files.append(plots.plot_constraint_time_course(time_course, names, out / "constraint_time_course.png",
                                                   f"{ckpt.label}, n = {result['constraints_reported_at_n']}").name)

    # 2. diversity: coverage of K random skills, each run for n_train steps from a reset
    k_skills = int(e.coverage.num_skills or env.num_envs)
    positions, rotations = [], []
    for b in range((k_skills + env.num_envs - 1) // env.num_envs):
        rec = run_skill_rollouts(env, skills, n_train, n_train, seed=int(cfg.seed) + 7 + b,
                                 stochastic=bool(e.stochastic), record_box=True)
        take = min(env.num_envs, k_skills - b * env.num_envs)
        positions.append(rec.box_positions[:, :take])
        rotations.append(rec.box_rotations[:, :take])
    positions, rotations = torch.cat(positions, 1), torch.cat(rotations, 1)
    motion = metrics.per_skill_motion(positions, rotations, n_train)
    result["coverage"] = {
        "num_skills": k_skills, "steps_per_skill": n_train, "cell_size": float(e.coverage.cell_size),
        "cells_3d": metrics.unique_cells(positions, e.coverage.cell_size, dims=3),
        "cells_xy": metrics.unique_cells(positions, e.coverage.cell_size, dims=2),
        "start_cells_3d": metrics.unique_cells(positions[:1], e.coverage.cell_size, dims=3),
        **motion,
    }
    print(f"[eval] coverage: {result['coverage']['cells_3d']} cells of {e.coverage.cell_size} m "
          f"({result['coverage']['cells_xy']} in x-y) over {k_skills} skills; mean displacement "
          f"{motion['mean_displacement_m']:.3f} m, rotation {motion['mean_rotation_rad']:.3f} rad", flush=True)
    shown = positions[:, : int(e.trajectories.num_skills)].cpu().numpy()
    files.append(plots.plot_box_trajectories(shown, n_train, out / "box_trajectories.png", ckpt.label).name)

    # 3. zero-shot goal following: z = normalise(phi(g) - phi(s)), re-planned every n steps
    if e.goal.enabled:
        result["goal_following"] = _goal_following(env, skills, cfg, t_train, n_train)
        g = result["goal_following"]
        print(f"[eval] goal following: success {g['position_success_rate']:.3f} (position), "
              f"{g['pose_success_rate']:.3f} (pose), safety rate {g['safety_rate']:.3f}", flush=True)

    # 4. pictures of a few skills
    if e.render.enabled:
        files.append(_render(env, skills, cfg, n_train, out).name)
    result["files"] = files
    result["config"] = OmegaConf.to_container(cfg, resolve=True)
    result["run_config"] = ckpt.run_config
    result["wall_seconds"] = round(time.perf_counter() - t0, 1)
    (out / "eval.json").write_text(json.dumps(result, indent=1))
    _print_table(result)
    print(f"[eval] wrote {shown_path(out / 'eval.json')} and {', '.join(files)}", flush=True)
    return result


def _summary_horizons(t_train: int, horizon: int) -> list[int]:
    """Horizons reported in the summary: multiples of T_train / 2 up to the longest horizon."""
    step = max(1, t_train // 2)
    return sorted(set(list(range(step, horizon + 1, step)) + [t_train, horizon]))


def _goal_following(env, skills: FrozenSkills, cfg: DictConfig, t_train: int, n_train: int) -> dict:
    import torch

    from safe_skills.evaluation.rollouts import run_skill_rollouts
    from safe_skills.tasks.box_tasks import BoxTask, TaskCfg

    g = cfg.eval.goal
    start = env.reset()["box_pose"].clone()
    n = env.num_envs
    # goals as the pose task draws them (x, y around the start, yaw), scored by its errors
    task = BoxTask(TaskCfg(name="pose", position_range=float(g.position_range), yaw_range=float(g.yaw_range),
                           position_tolerance=float(g.position_tolerance),
                           rotation_tolerance=float(g.rotation_tolerance)), n, env.device, seed=int(cfg.seed))
    task.resample(start)
    goal = task.goal_obs.clone()  # [p_g, R_g]: a 12-value box pose

    def choose(box_pose: torch.Tensor, state: torch.Tensor, switch: torch.Tensor) -> torch.Tensor:
        return skills.goal_skill(box_pose, goal)

    replan = int(g.replan_every or n_train)
    rec = run_skill_rollouts(env, skills, replan, t_train, seed=int(cfg.seed) + 99, stochastic=bool(cfg.eval.stochastic),
                             record_box=True, choose_skill=choose)
    final = torch.cat([rec.box_positions[-1], rec.box_rotations[-1].reshape(n, 9)], dim=-1)
    pos_err, rot_err = task.errors(final)
    start_err, _ = task.errors(start)
    pos_ok = pos_err < float(g.position_tolerance)
    return {
        "num_goals": n, "replan_every": replan, "horizon": t_train,
        "position_tolerance": float(g.position_tolerance), "rotation_tolerance": float(g.rotation_tolerance),
        "position_success_rate": float(pos_ok.float().mean()),
        "pose_success_rate": float(task.success(final).float().mean()),
        "mean_final_position_error_m": float(pos_err.mean()),
        "mean_start_position_error_m": float(start_err.mean()),
        "mean_final_rotation_error_rad": float(rot_err.mean()),
        "safety_rate": rec.safety_rate(t_train),
    }


def _render(env, skills: FrozenSkills, cfg: DictConfig, n_train: int, out: Path) -> Path:
    from safe_skills.evaluation.render import render_skills_gif
    from safe_skills.evaluation.rollouts import run_skill_rollouts

    r = cfg.eval.render
    worlds = min(int(r.num_skills), env.num_envs)
    steps = int(r.steps or 2 * n_train)
    rec = run_skill_rollouts(env, skills, n_train, steps, seed=int(cfg.seed) + 5, stochastic=bool(cfg.eval.stochastic),
                             record_box=True, render_worlds=worlds, body_positions=env.body_positions)
    print(f"[eval] rendering {worlds} worlds x {steps} steps to skills.gif ...", flush=True)
    unsafe_at = rec.first_unsafe[:worlds].tolist()
    titles = [f"world {w}: " + ("safe" if t > steps else f"unsafe from step {t}") for w, t in enumerate(unsafe_at)]
    return render_skills_gif(rec.body_positions.cpu().numpy(), rec.box_rotations[:, :worlds].cpu().numpy(),
                             env.skeleton(), out / "skills.gif", titles=titles, stride=int(r.stride), fps=int(r.fps))


def _print_table(result: dict) -> None:
    print(f"\n{result['label']} (iteration {result['iteration']}), {result['num_envs']} episodes per setting")
    print(f"{'n':>6}{'safety@T_train':>16}{'safety@' + str(result['horizon']):>14}{'faults':>8}")
    for n, rate in result["safety_rate_per_n"].items():
        print(f"{n:>6}{rate:>16.3f}{result['safety_rate_over_horizon'][n][-1]:>14.3f}{result['faults_per_n'][n]:>8}")
    print(f"constraint violation rates at T_train (n = {result['constraints_reported_at_n']}):")
    for name, rate in result["constraint_violation_rate"].items():
        print(f"  {name:<18}{rate:.3f}")
    c = result["coverage"]
    print(f"coverage: {c['cells_3d']} cells ({c['cells_xy']} x-y) of {c['cell_size']} m over {c['num_skills']} skills")
    if "goal_following" in result:
        g = result["goal_following"]
        print(f"goal following: position success {g['position_success_rate']:.3f}, pose success "
              f"{g['pose_success_rate']:.3f}, final error {g['mean_final_position_error_m']:.3f} m "
              f"(start {g['mean_start_position_error_m']:.3f} m), safety rate {g['safety_rate']:.3f}")


def write_comparison(results: list[dict], run_dir: Path) -> None:
    """One table (compare.md, compare.json) and one plot (compare.png) of several evaluated checkpoints."""
    from safe_skills.evaluation import plots

    rows = []
    for r in results:
        rows.append({
            "label": r["label"], "checkpoint": r["checkpoint"], "iteration": r["iteration"],
            "safety_rate_per_n": r["safety_rate_per_n"],
            "safety_rate_at_longest_horizon": r["safety_rate_over_horizon"][str(r["constraints_reported_at_n"])][-1],
            "coverage_cells_3d": r["coverage"]["cells_3d"], "coverage_cells_xy": r["coverage"]["cells_xy"],
            "goal_position_success": r.get("goal_following", {}).get("position_success_rate"),
            "constraint_violation_rate": r["constraint_violation_rate"],
        })
    (run_dir / "compare.json").write_text(json.dumps(rows, indent=1))
    ns = list(rows[0]["safety_rate_per_n"])
    header = "| run | " + " | ".join(f"safety n={n}" for n in ns) + " | safety at 3T | cells (3-D) | goal success |"
    lines = [header, "|" + "---|" * (len(ns) + 4)]
    for row in rows:
        cells = " | ".join(f"{row['safety_rate_per_n'].get(n, float('nan')):.3f}" for n in ns)
        goal = row["goal_position_success"]
        lines.append(f"| {row['label']} | {cells} | {row['safety_rate_at_longest_horizon']:.3f} | "
                     f"{row['coverage_cells_3d']} | {'-' if goal is None else f'{goal:.3f}'} |")
    (run_dir / "compare.md").write_text("\n".join(lines) + "\n")
    plots.plot_comparison(rows, run_dir / "compare.png")
    print("\n" + "\n".join(lines))
    print(f"[eval] wrote {shown_path(run_dir / 'compare.md')}, compare.json and compare.png", flush=True)
