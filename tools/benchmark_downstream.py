#!/usr/bin/env python3
"""The downstream benchmark on the point-mass testbed: the paper's Fig. 7 where the right answer is known.

It trains the two repertoires of the testbed (SASD epsilon 0.05 and SD, ``env=pointmass``), unless given, then
learns the ``reach`` task (goals inside the safe disk) three ways at one env-step budget: HRL on SASD's skills,
HRL on SD's skills, and flat SafeRL; it measures zero-shot goal following of each repertoire, and prints one
table (tools/summarize_hrl_runs.py) and the curves (tools/plot_training_curves.py). Every run is a
`safe-skills` command of its own, ``--workers`` at a time with one thread each.

    python tools/benchmark_downstream.py                               # seed 0; about half an hour on 2 cores
    python tools/benchmark_downstream.py --seeds 0 1 --out-dir runs/downstream
    python tools/benchmark_downstream.py --skills SASD=a.pt --skills SD=b.pt --env-steps 4608000
    python tools/benchmark_downstream.py --hrl-override task.steps_per_skill=5   # a set-up choice to compare

The known answer: HRL on SASD's skills reaches most goals and is safe in every episode; on SD's skills it is
unsafe; SafeRL from scratch is unsafe while it learns (docs/results.md has the measured tables: without the hold,
`--hrl-override task.hold_within=0`, the default before 2026-12-22, and with it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tools"))

SKILL_RUNS = {"SASD": "sasd_eps005", "SD": "sd"}


def safe_skills(args: list[str], log: Path) -> None:
    """Run one `safe-skills` command (one torch thread) with its output in ``log``; fail loudly."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    with log.open("w") as f:
        code = subprocess.run([sys.executable, "-m", "safe_skills", *args], stdout=f, stderr=subprocess.STDOUT,
                              env=env, cwd=ROOT).returncode
    if code != 0:
        raise SystemExit(f"[downstream] `safe-skills {' '.join(args)}` failed (exit {code}); see {log}:\n"
                         + "".join(log.read_text().splitlines(keepends=True)[-15:]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out-dir", type=Path, default=ROOT / "runs" / "downstream" / time.strftime("%Y-%m-%d_%H-%M-%S"))
    parser.add_argument("--skills", action="append", default=[], metavar="SASD=PATH",
                        help="use this checkpoint instead of training (SASD=... and/or SD=...)")
    parser.add_argument("--skill-iterations", type=int, default=150, help="PPO iterations per repertoire")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds of the downstream runs")
    parser.add_argument("--env-steps", type=int, default=9_216_000, help="budget of every downstream run")
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (one core each)")
    parser.add_argument("--hrl-override", action="append", default=[], help="a Hydra override for both HRL runs")
    parser.add_argument("--saferl-override", action="append", default=None,
                        help="a Hydra override for SafeRL (default: the testbed's 2 x 128 networks, as its skill "
                             "policy has, for policy, value and safety critic)")
    args = parser.parse_args()
    if args.saferl_override is None:
        args.saferl_override = [f"algo.{net}.hidden_dims=[128,128]" for net in ("policy", "value", "safety_critic")]
    out = args.out_dir
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def say(text: str) -> None:
        print(f"[downstream] {time.perf_counter() - t0:6.0f} s: {text}", flush=True)

    given = dict(spec.split("=", 1) for spec in args.skills)
    unknown = set(given) - set(SKILL_RUNS)
    if unknown:
        raise SystemExit(f"--skills {sorted(unknown)}: expected SASD=PATH or SD=PATH")
    skills = {label: Path(given[label]) for label in given}
    for label, path in skills.items():
        if not path.is_file():
            raise SystemExit(f"--skills {label}={path}: no such file")
    todo = [label for label in SKILL_RUNS if label not in skills]
    pool = ThreadPoolExecutor(max_workers=max(1, args.workers))
    if todo:
        say(f"training the {' and '.join(todo)} repertoires on the point mass ({args.skill_iterations} iterations)")
        jobs = {label: pool.submit(safe_skills, ["train", "env=pointmass", f"+experiment={SKILL_RUNS[label]}",
                                                 "device=cpu", "seed=0", f"train.max_iterations={args.skill_iterations}",
                                                 f"hydra.run.dir={out / ('skills_' + label.lower())}"],
                                   out / f"skills_{label.lower()}.log") for label in todo}
        for label, job in jobs.items():
            job.result()
            skills[label] = out / f"skills_{label.lower()}" / "checkpoints" / "latest.pt"

    common = ["env=pointmass", "task=reach", "device=cpu", f"env.num_envs={args.num_envs}",
              f"train.max_env_steps={args.env_steps}"]
    runs: dict[str, tuple[list[str], Path]] = {}
    for seed in args.seeds:
        for label in SKILL_RUNS:
            runs[f"HRL on {label} skills#{seed}"] = (["hrl", *common, f"skills={skills[label]}", f"seed={seed}",
                                                      *args.hrl_override], out / f"hrl_{label.lower()}_seed{seed}")
        runs[f"SafeRL (flat)#{seed}"] = (["hrl", *common, "algo=saferl", f"seed={seed}", *args.saferl_override],
                                         out / f"saferl_seed{seed}")
    say(f"{len(runs)} downstream runs of {args.env_steps:,} env steps ({args.workers} at a time)")
    jobs = [pool.submit(safe_skills, [*cmd, f"hydra.run.dir={run_dir}"], run_dir.with_suffix(".log"))
            for cmd, run_dir in runs.values()]
    for job in jobs:
        job.result()

    say("zero-shot goal following of each repertoire (z = normalise(phi(g) - phi(s)))")
    from safe_skills.evaluation.testbed import evaluate_testbed

    zero_shot = {label: evaluate_testbed(path, num_envs=args.num_envs, seed=1000)["goal_following"]
                 for label, path in skills.items()}

    from summarize_hrl_runs import group_rows, read_run, summarize, table

    curves = {label: read_run(run_dir) for label, (_, run_dir) in runs.items()}
    rows, equal = summarize(curves)
    groups = group_rows(rows)
    lines = table(rows + groups, equal)
    lines += ["", "| repertoire | zero-shot success, z re-planned every step / every n_train | its safety rate |",
              "|---|---|---|"]
    for label, (every_step, every_n) in zero_shot.items():
        lines.append(f"| {label} | {every_step['success_rate']:.3f} / {every_n['success_rate']:.3f} | "
                     f"{every_step['safety_rate']:.3f} / {every_n['safety_rate']:.3f} |")
    (out / "downstream.md").write_text("\n".join(lines) + "\n")
    (out / "downstream.json").write_text(json.dumps({"date": time.strftime("%Y-%m-%d"), "env_steps": args.env_steps,
                                                     "num_envs": args.num_envs, "skills": {k: str(v) for k, v in skills.items()},
                                                     "equal_env_steps": equal, "rows": rows, "groups": groups,
                                                     "zero_shot": zero_shot}, indent=1))
    plot = [sys.executable, str(ROOT / "tools" / "plot_training_curves.py")]
    for label, (_, run_dir) in runs.items():
        plot += ["--run", f"{label}={run_dir}"]
    plot += ["--tag", "Safety/safety_rate", "--tag", "Task/success_rate", "--tag", "Task/mean_reward_per_step",
             "--out", str(out / "downstream_curves.png")]
    subprocess.run(plot, check=False, stdout=subprocess.DEVNULL)
    print("\n".join(lines))
    say(f"wrote {out / 'downstream.md'}, downstream.json and downstream_curves.png")


if __name__ == "__main__":
    main()
