#!/usr/bin/env python3
"""Plot TensorBoard scalars of several runs against env steps (the analog of the paper's Figs. 3 and 7).

    python tools/plot_training_curves.py --run SASD=runs/train/a --run SD=runs/train/b \
        --tag SASD/discovery_reward --tag Safety/safety_rate --out docs/img/sasd_vs_sd.png

Each ``--tag`` gets one panel; the x axis is ``Perf/env_steps`` when the run logged it, else the iteration.
A tag missing from a run is skipped for it.
Also prints, per run and tag, the mean over the last 10% of iterations (``--summary`` writes them as JSON).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_scalars(run_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{tag: (iterations, values)} of every scalar in the run's event files (all files, later ones win)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    scalars: dict[str, dict[int, float]] = {}
    for events_file in sorted(run_dir.glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events_file), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            scalars.setdefault(tag, {}).update({e.step: e.value for e in acc.Scalars(tag)})
    return {t: (np.array(sorted(v)), np.array([v[k] for k in sorted(v)])) for t, v in scalars.items()}


def _split_run(spec: str) -> tuple[str, Path]:
    """LABEL=RUN_DIR, where both may contain '=': split at the first '=' after which an existing directory follows."""
    for i, ch in enumerate(spec):
        if ch == "=" and Path(spec[i + 1:]).is_dir():
            return spec[:i], Path(spec[i + 1:])
    raise SystemExit(f"--run {spec!r}: expected LABEL=RUN_DIR with an existing run directory")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", action="append", required=True, help="LABEL=RUN_DIR (repeatable)")
    parser.add_argument("--tag", action="append", required=True, help="scalar tag to plot (repeatable)")
    parser.add_argument("--out", type=Path, required=True, help="PNG file")
    parser.add_argument("--max-steps", type=float, default=None, help="cut every curve at this many env steps")
    parser.add_argument("--smooth", type=int, default=1, help="moving-average window in iterations")
    parser.add_argument("--summary", type=Path, default=None, help="write final values as JSON here")
    args = parser.parse_args()
    runs = [_split_run(spec) for spec in args.run]
    fig, axes = plt.subplots(1, len(args.tag), figsize=(4.6 * len(args.tag), 3.4), squeeze=False)
    summary: dict = {}
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for index, (label, run_dir) in enumerate(runs):
        colour = colours[index % len(colours)]  # one colour per run in every panel, whichever tags it lacks
        scalars = read_scalars(run_dir)
        if not scalars:
            raise SystemExit(f"no TensorBoard scalars under {run_dir}")
        steps_by_it = dict(zip(*scalars["Perf/env_steps"])) if "Perf/env_steps" in scalars else None
        summary[label] = {"run": str(run_dir)}
        for ax, tag in zip(axes[0], args.tag):
            matches = [t for t in scalars if t == tag or t.endswith("/" + tag)]
            if not matches:
                continue
            its, values = scalars[matches[0]]
            x = np.array([steps_by_it.get(i, np.nan) for i in its]) if steps_by_it else its.astype(float)
            keep = np.isfinite(values) & np.isfinite(x)
            if args.max_steps is not None:
                keep &= x <= args.max_steps
            x, values = x[keep], values[keep]
            if values.size == 0:
                continue
            if args.smooth > 1 and values.size >= args.smooth:
                values = np.convolve(values, np.ones(args.smooth) / args.smooth, mode="valid")
                x = x[args.smooth - 1:]
            ax.plot(x, values, label=label, color=colour)
            tail = values[-max(1, values.size // 10):]
            summary[label][tag] = {"final_mean": float(tail.mean()), "env_steps": float(x[-1])}
            ax.set(title=tag, xlabel="env steps" if steps_by_it else "iteration")
    for ax in axes[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(json.dumps(summary, indent=1))
    if args.summary:
        args.summary.write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
