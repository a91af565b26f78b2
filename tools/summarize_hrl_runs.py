"""The table of `safe-skills hrl` runs from their TensorBoard events (the paper's Fig. 7 analog).

    python tools/summarize_hrl_runs.py OUT_DIR LABEL=RUN_DIR [LABEL=RUN_DIR ...]

Writes OUT_DIR/hrl_compare.md (and hrl_compare.json): per run, the env steps; the safety rate at its worst
logged iteration and over the last fifth of the iterations; task success over the first and last fifth, at equal
env steps (the mean over the iterations in the last tenth of the shortest run's steps) and the env steps at
which a 5-iteration moving mean of success first reaches 0.5 and 0.8; the task reward per step at the end.
Labels of the form ``METHOD#SEED`` (e.g. ``HRL on SASD skills#1``) are also averaged per method (mean, and the
spread across seeds). The curves come from tools/plot_training_curves.py.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plot_training_curves import read_scalars  # noqa: E402

TAGS = {"safety rate": "Safety/safety_rate", "success": "Task/success_rate", "reward/step": "Task/mean_reward_per_step"}


def read_run(run_dir: Path) -> dict[str, np.ndarray]:
    """Env steps and the three curves of one run, one value per iteration."""
    scalars = read_scalars(run_dir)
    missing = [tag for tag in (*TAGS.values(), "Perf/env_steps") if tag not in scalars]
    if missing:
        raise SystemExit(f"{run_dir}: no TensorBoard scalars {missing} (is it a finished safe-skills hrl run?)")
    curves = {name: scalars[tag][1] for name, tag in TAGS.items()}
    curves["env steps"] = scalars["Perf/env_steps"][1]
    return curves


def fifth(values: np.ndarray, last: bool) -> float:
    """Mean over the first or the last fifth of the iterations (at least one), skipping iterations in which
    no episode finished (logged as NaN)."""
    k = max(1, len(values) // 5)
    part = values[-k:] if last else values[:k]
    return float(np.nanmean(part)) if np.isfinite(part).any() else float("nan")


def steps_to_reach(steps: np.ndarray, values: np.ndarray, level: float, window: int = 5) -> float:
    """Env steps at which the moving mean (over ``window`` iterations) of ``values`` first reaches ``level``;
    NaN if it never does."""
    filled = np.where(np.isfinite(values), values, 0.0)
    if len(filled) < window:
        window = max(1, len(filled))
    means = np.convolve(filled, np.ones(window) / window, mode="valid")
    hit = np.nonzero(means >= level)[0]
    return float(steps[hit[0] + window - 1]) if len(hit) else float("nan")


def mean_near(steps: np.ndarray, values: np.ndarray, at: float) -> float:
    """Mean of ``values`` over the iterations whose env steps lie in (0.9 at, at] (else the last value logged
    at or before ``at``)."""
    finite = np.isfinite(values) & (steps <= at)
    keep = finite & (steps > 0.9 * at)
    if keep.any():
        return float(values[keep].mean())
    return float(values[finite][-1]) if finite.any() else float("nan")


def summarize(runs: dict[str, dict[str, np.ndarray]]) -> tuple[list[dict], float]:
    """One row of figures per run, and the env steps at which success is compared (the shortest run's)."""
    equal = float(min(c["env steps"][-1] for c in runs.values()))
    rows = []
    for label, c in runs.items():
        safety, success, steps = c["safety rate"], c["success"], c["env steps"]
        rows.append({
            "run": label, "env_steps": int(steps[-1]),
            "safety_min": float(np.nanmin(safety)) if np.isfinite(safety).any() else float("nan"),
            "safety_last": fifth(safety, True), "success_first": fifth(success, False),
            "success_last": fifth(success, True), "success_at_equal_steps": mean_near(steps, success, equal),
            "steps_to_0.5": steps_to_reach(steps, success, 0.5), "steps_to_0.8": steps_to_reach(steps, success, 0.8),
            "reward_last": fifth(c["reward/step"], True),
        })
    return rows, equal


def group_rows(rows: list[dict]) -> list[dict]:
    """Rows of ``METHOD#SEED`` labels averaged per method with two seeds or more (``*_spread``: max - min across
    its seeds)."""
    groups: dict[str, list[dict]] = {}
    for row in rows:
        if "#" in row["run"]:
            groups.setdefault(row["run"].split("#", 1)[0], []).append(row)
    out = []
    for method, members in groups.items():
        if len(members) < 2:
            continue
        merged = {"run": f"{method} (mean of {len(members)} seeds)", "seeds": len(members)}
        for key in members[0]:
            if key == "run":
                continue
            vals = np.array([m[key] for m in members], dtype=float)
            merged[key] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
            merged[f"{key}_spread"] = float(np.nanmax(vals) - np.nanmin(vals)) if np.isfinite(vals).any() else float("nan")
        out.append(merged)
    return out


def _fmt(value: float, digits: int = 3) -> str:
    return "-" if not np.isfinite(value) else f"{value:.{digits}f}"


def _steps(value: float) -> str:
    return "never" if not np.isfinite(value) else f"{value / 1e6:.1f} M"


def table(rows: list[dict], equal: float) -> list[str]:
    """The Markdown table of :func:`summarize` (and :func:`group_rows`) rows."""
    lines = [f"| run | env steps | safety (worst iteration / last fifth) | success (first / last fifth) | success at "
             f"{equal / 1e6:.1f} M steps | steps to success 0.5 / 0.8 | reward/step (last fifth) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        spread = r.get("success_at_equal_steps_spread")
        at_equal = _fmt(r["success_at_equal_steps"]) + (f" +- {spread / 2:.3f}" if spread is not None and
                                                        np.isfinite(spread) else "")
        lines.append(f"| {r['run']} | {int(r['env_steps']):,} | {_fmt(r['safety_min'])} / {_fmt(r['safety_last'])} | "
                     f"{_fmt(r['success_first'])} / {_fmt(r['success_last'])} | {at_equal} | "
                     f"{_steps(r['steps_to_0.5'])} / {_steps(r['steps_to_0.8'])} | {_fmt(r['reward_last'])} |")
    return lines


def main(argv: list[str]) -> None:
    """Parse ``OUT_DIR LABEL=RUN_DIR ...`` and write the table."""
    if len(argv) < 2 or any("=" not in a for a in argv[1:]):
        raise SystemExit(__doc__)
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    runs = {label: read_run(Path(path)) for label, path in (a.split("=", 1) for a in argv[1:])}
    rows, equal = summarize(runs)
    groups = group_rows(rows)
    lines = table(rows + groups, equal)
    (out / "hrl_compare.md").write_text("\n".join(lines) + "\n")
    (out / "hrl_compare.json").write_text(json.dumps({"equal_env_steps": equal, "rows": rows, "groups": groups},
                                                     indent=1))
    print("\n".join(lines))
    print(f"wrote {out / 'hrl_compare.md'} and hrl_compare.json")


if __name__ == "__main__":
    main(sys.argv[1:])
