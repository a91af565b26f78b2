#!/usr/bin/env python3
"""The algorithm's benchmark: SASD against SD on the point-mass testbed, trained and judged in one run.

For each experiment (default ``sasd_eps005`` and ``sd``) it trains ``env=pointmass`` for ``--iterations``
PPO iterations on the CPU (or ``--device``), then judges the final checkpoint with
``safe_skills.evaluation.testbed.evaluate_testbed`` and prints one table: safety rate of composed skills
(mean actions and sampled actions), per-constraint violation rates, coverage (distinct 0.1 m cells of K skills
from a reset), mean distance per skill, lambda / Q_safe at the end of training, whether the dual settles over the
last 20 % of the iterations (lambda's relative change, E[Q_safe] / epsilon) and the critic's calibration (its
E[Q_safe] against the measured discounted failure return, sampled actions).

    python tools/benchmark_testbed.py                                   # SASD eps 0.05 vs SD, seed 0
    python tools/benchmark_testbed.py --runs sasd_eps001 sasd_eps005 sasd_eps020 sd --seeds 0 1
    python tools/benchmark_testbed.py --override algo.safety_critic.actor_term=logit --out logit.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def train_and_judge(experiment: str, seed: int, iterations: int, device: str, overrides: list[str],
                    out_dir: Path, eval_envs: int) -> dict:
    """Train one experiment on the testbed, judge its last checkpoint; return the row of the table."""
    from hydra import compose, initialize_config_dir

    from safe_skills.commands.train import build_runner
    from safe_skills.evaluation.testbed import evaluate_testbed
    from safe_skills.paths import config_dir

    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["env=pointmass", f"+experiment={experiment}", f"device={device}",
                                          f"seed={seed}", f"train.max_iterations={iterations}",
                                          "train.save_interval=100000", *overrides])
    run_dir = out_dir / f"{experiment}-seed{seed}"
    t0 = time.perf_counter()
    runner = build_runner(cfg, run_dir)
    runner.learn(iterations)
    train_s = time.perf_counter() - t0
    result = evaluate_testbed(run_dir / "checkpoints" / "latest.pt", num_envs=eval_envs, seed=seed + 1000,
                              device=device)
    last = runner.history[-max(1, len(runner.history) // 10):]  # the last tenth of training
    mean = lambda key: sum(h.get(key, float("nan")) for h in last) / len(last)  # noqa: E731
    result.update({
        "experiment": experiment, "seed": seed, "iterations": iterations, "overrides": overrides,
        "env_steps": runner.history[-1]["env_steps"], "train_seconds": round(train_s, 1),
        "train_safety_rate_last10pct": mean("Safety/safety_rate"), "lambda_end": runner.history[-1].get("SASD/lambda", 0.0),
        "lambda_max": max(h.get("SASD/lambda", 0.0) for h in runner.history),
        "mean_q_safe_end": runner.history[-1].get("SASD/mean_q_safe"),
        "discovery_reward_last10pct": mean("SASD/discovery_reward"),
        **dual_settling(runner.history, float(cfg.algo.epsilon)),
        "history": runner.history,
    })
    return result


def dual_settling(history: list[dict], epsilon: float, tail: float = 0.2) -> dict:
    """Does the dual settle (issue 20's test)? Over the last ``tail`` of the iterations: lambda's relative change
    (|lambda_end - lambda_start| / lambda_start), E[Q_safe] over epsilon, and the discovery reward's change from the
    first to the second half of that tail (>= 0: it does not fall)."""
    k = max(2, int(round(len(history) * tail)))
    part = history[-k:]
    lam = [h.get("SASD/lambda", 0.0) for h in part]
    q = [h.get("SASD/mean_q_safe", float("nan")) for h in part]
    reward = [h.get("SASD/discovery_reward", float("nan")) for h in part]
    half = len(part) // 2
    mean = lambda xs: sum(xs) / max(len(xs), 1)  # noqa: E731
    return {
        "lambda_change_last20pct": abs(lam[-1] - lam[0]) / lam[0] if lam[0] > 0 else (0.0 if lam[-1] == 0 else float("inf")),
        "q_over_epsilon_last20pct": mean(q) / epsilon,
        "discovery_reward_trend_last20pct": mean(reward[half:]) - mean(reward[:half]),
    }


def print_table(rows: list[dict]) -> None:
    """The benchmark's Markdown table (one row per experiment and seed)."""
    print("\n| run | seed | env steps | safety (mean a) | safety (sampled a) | region / speed violations | "
          "coverage | episode coverage | m per skill | train safety (last 10 %) | lambda end (max) | Q_safe end | "
          "lambda change, last 20 % | E[Q] / eps, last 20 % | critic E[Q] / measured (sampled a) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        v = r["violation_rates"]
        print(f"| {r['label']} | {r['seed']} | {r['env_steps']:,} | {r['safety_rate']:.3f} | "
              f"{r['safety_rate_stochastic']:.3f} | {v.get('region', float('nan')):.2f} / "
              f"{v.get('speed', float('nan')):.2f} | {r['coverage']} | {r['episode_coverage']} | "
              f"{r['mean_skill_distance']:.2f} | {r['train_safety_rate_last10pct']:.3f} | "
              f"{r['lambda_end']:.2f} ({r['lambda_max']:.2f}) | {r['mean_q_safe_end']:.3f} | "
              f"{r['lambda_change_last20pct']:.2f} | {r['q_over_epsilon_last20pct']:.2f} | {_calibration(r)} |")


def _calibration(row: dict) -> str:
    sampled = [c for c in row.get("calibration", []) if c["stochastic"]]
    return f"{sampled[0]['mean_predicted']:.3f} / {sampled[0]['mean_measured']:.3f}" if sampled else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", default=["sasd_eps005", "sd"], help="experiments (conf/experiment/)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--iterations", type=int, default=150)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--eval-envs", type=int, default=1024, help="episodes per safety measurement")
    parser.add_argument("--override", action="append", default=[], help="a Hydra override for every run")
    parser.add_argument("--out", type=Path, default=None, help="write all rows (with training curves) as JSON")
    parser.add_argument("--run-dir", type=Path, default=None, help="where runs go (default: a temporary folder)")
    args = parser.parse_args()
    out_dir = args.run_dir or Path(tempfile.mkdtemp(prefix="testbed-"))
    rows = []
    for seed in args.seeds:
        for experiment in args.runs:
            print(f"[testbed] {experiment}, seed {seed}, {args.iterations} iterations ...", flush=True)
            rows.append(train_and_judge(experiment, seed, args.iterations, args.device, args.override, out_dir,
                                        args.eval_envs))
            print(json.dumps({k: v for k, v in rows[-1].items() if k != "history"}), flush=True)
    print_table(rows)
    if args.out:
        args.out.write_text(json.dumps({"date": time.strftime("%Y-%m-%d"), "rows": rows}, indent=1))
        print(f"[testbed] wrote {args.out}")


if __name__ == "__main__":
    main()
