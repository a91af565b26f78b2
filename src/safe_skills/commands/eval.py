"""``safe-skills eval``: safety under other compositions and horizons, diversity, goal following, pictures.

This module finds the checkpoints, checks the settings and builds each one's scene; the measurements,
tables and comparison live in ``safe_skills.evaluation``."""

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
from safe_skills.commands.threads import apply_threads, check_threads
from safe_skills.config_utils import ConfigError, check_finite_config, require
from safe_skills.files import write_text_atomically
from safe_skills.runners.checkpoints import checkpoint_in

if TYPE_CHECKING:
    from safe_skills.skills.skill_policy import SkillCheckpoint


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
            paths += [checkpoint_in(p) for p in found]
        else:
            paths.append(checkpoint_in(entry))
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


def _job_order(path) -> tuple:
    """Sort key putting ``2_x`` before ``10_x`` (Hydra job numbers) and otherwise by name."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", str(path)))


def validate(cfg: DictConfig) -> None:
    """Every check that needs no simulator, including that each checkpoint is a readable skills checkpoint."""
    from safe_skills.skills.skill_policy import read_skill_checkpoint

    check_finite_config(cfg)
    check_device(cfg.device)
    check_seed(cfg.seed)
    check_threads(cfg.threads)
    _validate(cfg)
    for path in checkpoint_paths(cfg):
        read_skill_checkpoint(path)


def run(cfg: DictConfig, run_dir: Path) -> list[dict]:
    """Evaluate ``checkpoint`` (or each of ``checkpoints``/``sweep``, then compare them); write eval.json and
    plots into ``run_dir`` (by default ``RUN/eval/<time>`` beside the run)."""
    from safe_skills.skills.skill_policy import read_skill_checkpoint

    paths = checkpoint_paths(cfg)
    check_finite_config(cfg)
    _validate(cfg)
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device, bool(cfg.log.verbose))
    apply_threads(cfg.threads, device)
    checkpoints = [read_skill_checkpoint(p) for p in paths]  # fail before any simulation on a bad file
    results = []
    for i, ckpt in enumerate(checkpoints):
        out = run_dir if len(checkpoints) == 1 else run_dir / f"{i}_{_slug(ckpt.label)}"
        out.mkdir(parents=True, exist_ok=True)
        try:
            if ckpt.run_config.get("env", {}).get("name") == "pointmass":
                results.append(_evaluate_testbed(ckpt, cfg, device, out))
                continue
            results.append(evaluate_checkpoint(ckpt, cfg, device, out))
        except KeyboardInterrupt as stop:  # SIGINT or SIGTERM: every file written is whole (written atomically)
            from safe_skills.runners.stop_signals import stopped_by

            print(f"\n[eval] interrupted ({stopped_by(stop)}) while judging {ckpt.label}: its eval.json was not "
                  f"written{f'; {i} checkpoint(s) before it were judged' if i else ''}", flush=True)
            raise
    if any(r.get("testbed") for r in results):
        return results
    if len(results) > 1:
        from safe_skills.evaluation.comparison import write_comparison

        write_comparison(results, run_dir)
        print(f"[eval] wrote {shown_path(run_dir / 'compare.md')}, compare.json and compare.png", flush=True)
    print(f"[eval] results in {shown_path(run_dir)}", flush=True)
    return results


def _evaluate_testbed(ckpt: SkillCheckpoint, cfg: DictConfig, device: str, out: Path) -> dict:
    """A point-mass checkpoint: safety of composed skills and coverage (``evaluation.testbed``), to eval.json."""
    from safe_skills.evaluation.goal_following import method_phrase
    from safe_skills.evaluation.repertoire import goal_to_skill_cfg
    from safe_skills.evaluation.testbed import evaluate_testbed

    method = str(cfg.eval.goal.get("method", "metra"))
    result = evaluate_testbed(ckpt.path, num_envs=int(cfg.env.num_envs or 1024), seed=int(cfg.seed) + 1000,
                              device=device, goal_method=method, goal_to_skill=goal_to_skill_cfg(cfg.eval.goal))
    result["testbed"] = True
    write_text_atomically(out / "eval.json", json.dumps(result, indent=1))
    if result["calibration"]:
        from safe_skills.evaluation import plots
        from safe_skills.evaluation.calibration import calibration_line

        for c in result["calibration"]:
            print(calibration_line(c, result["label"]), flush=True)
        plots.plot_calibration({result["label"]: result["calibration"]}, out / "calibration.png")
    print(f"[eval] {result['label']} on the point-mass testbed: safety rate {result['safety_rate']:.3f} (mean actions), "
          f"{result['safety_rate_stochastic']:.3f} (sampled); coverage {result['coverage']} cells of "
          f"{result['cell_size']} m over {result['coverage_skills']} skills; {result['mean_skill_distance']:.2f} m per "
          f"skill", flush=True)
    for g in result["goal_following"]:
        print(f"[eval] goal following (reach goals, {method_phrase(g['method'])} re-planned every "
              f"{g['replan_every']} steps, {g['horizon']} steps): success {g['success_rate']:.3f}, median final error "
              f"{g['median_final_error_m']:.3f} m, safety rate {g['safety_rate']:.3f}", flush=True)
    print(f"[eval] wrote {out / 'eval.json'}", flush=True)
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
    from safe_skills.tasks.box_tasks import YAW_REFERENCES
    require(e.goal.yaw_reference in YAW_REFERENCES, "eval.goal.yaw_reference", e.goal.yaw_reference,
            " or ".join(YAW_REFERENCES))
    replan = e.goal.replan_every
    replan = list(replan) if OmegaConf.is_list(replan) else [replan]
    require(len(replan) > 0 and all(k is None or (isinstance(k, int) and k >= 1) for k in replan),
            "eval.goal.replan_every", replan, "an integer >= 1, null (n_train) or a non-empty list of them")
    from safe_skills.evaluation.goal_following import GOAL_METHODS
    from safe_skills.evaluation.repertoire import goal_kinds, goal_to_skill_cfg

    method = e.goal.get("method", "metra")
    require(method in GOAL_METHODS, "eval.goal.method", method, " or ".join(GOAL_METHODS))
    goal_to_skill_cfg(e.goal)
    goal_kinds(e.goal)
    horizon = e.goal.get("horizon")
    require(horizon is None or (isinstance(horizon, int) and horizon >= 1), "eval.goal.horizon", horizon,
            "an integer >= 1 or null")
    actions = list(e.calibration.actions)
    require(len(actions) > 0 and all(a in ("sampled", "mean") for a in actions), "eval.calibration.actions", actions,
            "a non-empty list of sampled and/or mean")
    extra = e.calibration.extra_steps
    require(extra is None or (isinstance(extra, int) and extra >= 0), "eval.calibration.extra_steps", extra,
            "an integer >= 0 or null")
    require(e.render.num_skills >= 1 and e.render.stride >= 1, "eval.render", OmegaConf.to_container(e.render),
            "num_skills >= 1 and stride >= 1")


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", label).strip("_")


def build_eval_env(ckpt: SkillCheckpoint, cfg: DictConfig, device: str, horizon: int):
    """The training scene of the checkpoint, with ``env.num_envs`` worlds and an episode longer than ``horizon``."""
    run_cfg = OmegaConf.create(ckpt.run_config)
    run_cfg.env.num_envs = cfg.env.num_envs
    run_cfg.env.episode_length = horizon + 1
    return make_env(run_cfg, device, seed=int(cfg.seed))


def evaluate_checkpoint(ckpt: SkillCheckpoint, cfg: DictConfig, device: str, out: Path) -> dict:
    """All measurements of one AMBIDEX checkpoint (``evaluation.repertoire``); writes ``out/eval.json`` and the
    PNG/GIF files."""
    from safe_skills.evaluation.calibration import load_safety_critic
    from safe_skills.evaluation.repertoire import evaluate_repertoire
    from safe_skills.evaluation.tables import print_eval_table
    from safe_skills.skills.skill_policy import FrozenSkills

    e = cfg.eval
    t_train, n_train = ckpt.episode_length, ckpt.steps_per_skill
    horizon = int(round(e.horizon_factor * t_train))
    ns = sorted(set(int(n) for n in e.steps_per_skill))
    require(max(ns) <= horizon, "eval.steps_per_skill", ns, f"values <= the longest horizon ({horizon})")
    # goals run eval.goal.horizon steps, which may be longer than the safety horizon (e.g. a downstream T of 250
    # on skills trained with T = 75): the episodes are made long enough for both
    goal_horizon = int(e.goal.get("horizon") or horizon)
    t0 = time.perf_counter()
    goal_note = f", goals {goal_horizon} steps" if e.goal.enabled and goal_horizon != horizon else ""
    print(f"[eval] {ckpt.label}: {ckpt.path} (iteration {ckpt.payload.get('iter')}), T_train = {t_train}, "
          f"n_train = {n_train}, horizon {horizon}{goal_note}", flush=True)
    skills = FrozenSkills(ckpt, device)
    env = build_eval_env(ckpt, cfg, device, max(horizon, goal_horizon) if e.goal.enabled else horizon)
    print(f"[eval] {env.num_envs} worlds on {device}", flush=True)
    result: dict = {
        "checkpoint": str(ckpt.path), "label": ckpt.label, "iteration": ckpt.payload.get("iter"),
        "device": device, "num_envs": env.num_envs, "T_train": t_train, "n_train": n_train, "horizon": horizon,
    }
    gamma = float(ckpt.run_config.get("algo", {}).get("safety_critic", {}).get("gamma", 0.99))
    result.update(evaluate_repertoire(env, skills, e, t_train=t_train, n_train=n_train, horizon=horizon,
                                      goal_horizon=goal_horizon, seed=int(cfg.seed), label=ckpt.label, out=out,
                                      critic=load_safety_critic(ckpt, device), critic_gamma=gamma))
    result["config"] = OmegaConf.to_container(cfg, resolve=True)
    result["run_config"] = ckpt.run_config
    result["wall_seconds"] = round(time.perf_counter() - t0, 1)
    write_text_atomically(out / "eval.json", json.dumps(result, indent=1))
    print_eval_table(result)
    print(f"[eval] wrote {shown_path(out / 'eval.json')} and {', '.join(result['files'])}", flush=True)
    return result
