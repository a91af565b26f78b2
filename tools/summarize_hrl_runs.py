"""The table of `safe-skills hrl` runs from their TensorBoard events (the paper's Fig. 7 analog).

    python tools/summarize_hrl_runs.py OUT_DIR LABEL=RUN_DIR [LABEL=RUN_DIR ...]

Writes OUT_DIR/hrl_compare.md: per run, the env steps, the safety rate and task success over the first and
the last fifth of the iterations, and the task reward per step at the end. The curves come from
tools/plot_training_curves.py (tools/cpu_hrl_compare.sh calls both).
"""

from __future__ import annotations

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


def main(argv: list[str]) -> None:
    """Parse ``OUT_DIR LABEL=RUN_DIR ...`` and write the table."""
    if len(argv) < 2 or any("=" not in a for a in argv[1:]):
        raise SystemExit(__doc__)
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    runs = {label: read_run(Path(path)) for label, path in (a.split("=", 1) for a in argv[1:])}
    lines = ["| run | env steps | safety rate (first / last fifth) | success (first / last fifth) | reward/step (last fifth) |",
             "|---|---|---|---|---|"]
    for label, c in runs.items():
        lines.append(f"| {label} | {int(c['env steps'][-1]):,} | {fifth(c['safety rate'], False):.3f} / "
                     f"{fifth(c['safety rate'], True):.3f} | {fifth(c['success'], False):.3f} / "
                     f"{fifth(c['success'], True):.3f} | {fifth(c['reward/step'], True):.3f} |")
    (out / "hrl_compare.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'hrl_compare.md'}")


if __name__ == "__main__":
    main(sys.argv[1:])
