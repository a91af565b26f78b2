"""Every run of the GPU plans (tools/fig7_plans/*.txt) passes `safe-skills hrl`'s checks on the committed skills, and
every skill run of the skill plans (tools/fig7_plans/skills/*.txt) passes `safe-skills train`'s.

A misspelt key or a refused value in a plan would cost a GPU call that is rarely lent; these checks compose each
run's config the way tools/gpu_fig7.sh builds its command and validate it, with no simulator (seconds).
"""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
import yaml
from omegaconf import ListConfig, OmegaConf

from safe_skills.commands import preflight

ROOT = Path(__file__).resolve().parents[1]
PLANS = sorted((ROOT / "tools" / "fig7_plans").glob("*.txt"))
SKILL_PLANS = sorted((ROOT / "tools" / "fig7_plans" / "skills").glob("*.txt"))
SKILLS = {"sasd": ROOT / "results/checkpoints/h100-2026-12-21/sasd_eps005_seed0_it300.pt",
          "sd": ROOT / "results/checkpoints/h100-2026-12-21/sd_seed0_it300.pt",
          # the repertoires of tools/fig7_plans/skills/composition.txt (H200, 2026-12-24): the runs resume on them
          **{name: ROOT / f"results/checkpoints/h200-2026-12-24-composition/{name}_seed0_it300.pt"
             for name in ("sasd_h5", "sasd_h5c05", "sasd_e002h5c05")}}


def plan_runs(plan: Path) -> list[tuple[str, str, str, str, str, list[str]]]:
    """(name, task, method, seed, env steps, overrides) of each run line of ``plan`` (comments and blanks skipped)."""
    runs = []
    for line in plan.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        name, task, method, seed, steps, *extra = shlex.split(line)
        runs.append((name, task, method, seed, steps, extra))
    return runs


def skill_plan_runs(plan: Path) -> list[tuple[str, str, list[str]]]:
    """(name, experiment, overrides) of each line of a skill plan (``SKILL_PLAN`` of tools/gpu_fig7.sh)."""
    runs = []
    for line in plan.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        name, experiment, *extra = shlex.split(line)
        runs.append((name, experiment, extra))
    return runs


def skill_names() -> set[str]:
    """Every repertoire an HRL plan may name: the default pair and the runs of the skill plans."""
    return {"sasd", "sd"} | {name for plan in SKILL_PLANS for name, _, _ in skill_plan_runs(plan)}


def test_there_are_plans_and_each_has_runs():
    assert PLANS, "no plan files under tools/fig7_plans"
    for plan in PLANS:
        runs = plan_runs(plan)
        assert runs, f"{plan.name} has no runs"
        names = [run[0] for run in runs]
        assert len(set(names)) == len(names), f"{plan.name} repeats a run name"


@pytest.mark.parametrize("plan", PLANS, ids=[p.stem for p in PLANS])
def test_every_plan_run_passes_the_command_s_checks(plan, tmp_path):
    for name, task, method, seed, steps, extra in plan_runs(plan):
        assert method == "saferl" or method in skill_names(), f"{plan.name}: {name} has method {method!r}"
        args = [f"task={task}", f"seed={seed}", "env.num_envs=4096", "device=cpu", f"train.max_env_steps={steps}",
                "train.save_interval=10", f"hydra.run.dir={tmp_path / name}"]
        # a skill plan's repertoire is checked against the committed SASD skills (same scene and dimensions)
        args.append("algo=saferl" if method == "saferl" else f"skills={SKILLS.get(method, SKILLS['sasd'])}")
        checked = preflight.run("hrl", [*args, *extra], multirun=False)
        assert checked.cfg.task.name == task and int(checked.cfg.train.max_env_steps) == int(steps), name


@pytest.mark.parametrize("plan", SKILL_PLANS, ids=[p.stem for p in SKILL_PLANS])
def test_every_skill_plan_run_passes_train_s_checks(plan, tmp_path):
    runs = skill_plan_runs(plan)
    assert runs, f"{plan.name} has no runs"
    names = [run[0] for run in runs]
    assert len(set(names)) == len(names) and not {"saferl"} & set(names), f"{plan.name}: names {names}"
    for name, experiment, extra in runs:
        assert (ROOT / "conf" / "experiment" / f"{experiment}.yaml").is_file(), f"{plan.name}: {name}: {experiment}"
        args = [f"+experiment={experiment}", "env.num_envs=4096", "device=cpu", "seed=0", "train.max_iterations=300",
                "train.save_interval=25", f"hydra.run.dir={tmp_path / name}"]
        checked = preflight.run("train", [*args, *extra], multirun=False)
        for override in extra:  # each override of the plan reaches the run's config as written
            key, value = override.split("=", 1)
            got = OmegaConf.select(checked.cfg, key.lstrip("+"))
            if isinstance(got, ListConfig):  # a list override, e.g. input_scale=[10,10,...]: compare the values
                assert OmegaConf.to_container(got) == yaml.safe_load(value), f"{plan.name}: {name}: {override}"
            else:
                assert str(got) == value, f"{plan.name}: {name}: {override}"
