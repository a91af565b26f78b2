"""PNG figures of an evaluation (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from safe_skills.files import atomic_path  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    try:
        with atomic_path(path) as partial:
            fig.savefig(partial, dpi=110)
    finally:
        plt.close(fig)
    return path


def plot_safety_vs_n(per_n: dict[int, float], train_n: int, path: Path, title: str = "") -> Path:
    """Safety rate at T_train for each skill duration n (the paper's Fig. 5)."""
    ns = sorted(per_n)
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.plot(ns, [per_n[n] for n in ns], "o-")
    ax.axvline(train_n, color="grey", ls=":", label=f"n_train = {train_n}")
    ax.set(xlabel="steps per skill n", ylabel="safety rate", ylim=(-0.02, 1.02), title=title or "safety rate vs n")
    ax.legend()
    return _save(fig, path)


def plot_safety_vs_horizon(curves: dict[int, np.ndarray], train_horizon: int, path: Path, title: str = "") -> Path:
    """Safety rate over time for every n, past the training horizon (the paper's Fig. 6)."""
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for n, curve in sorted(curves.items()):
        ax.plot(np.arange(1, len(curve) + 1), curve, label=f"n = {n}")
    ax.axvline(train_horizon, color="grey", ls=":", label="T_train")
    ax.set(xlabel="control step", ylabel="safety rate", ylim=(-0.02, 1.02), title=title or "safety rate vs horizon")
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_constraint_time_course(active: np.ndarray, names: list[str], path: Path, title: str = "") -> Path:
    """Share of worlds violating each constraint at every step (the analog of Fig. 4)."""
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for k, name in enumerate(names):
        ax.plot(np.arange(1, active.shape[0] + 1), active[:, k], label=name)
    ax.set(xlabel="control step", ylabel="share of worlds in violation", title=title or "constraint violations")
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_box_trajectories(positions: np.ndarray, steps_per_skill: int, path: Path, title: str = "") -> Path:
    """Box paths of K skills: top view (x, y) and height over time. ``positions``: (H + 1, K, 3)."""
    fig, (top, height) = plt.subplots(1, 2, figsize=(9, 3.8))
    colors = plt.cm.hsv(np.linspace(0, 1, positions.shape[1], endpoint=False))
    for k in range(positions.shape[1]):
        top.plot(positions[:, k, 0], positions[:, k, 1], color=colors[k], lw=1)
        top.plot(positions[-1, k, 0], positions[-1, k, 1], "o", color=colors[k], ms=3)
        height.plot(np.arange(positions.shape[0]), positions[:, k, 2], color=colors[k], lw=1)
    top.plot(positions[0, :, 0], positions[0, :, 1], "k+", ms=5, label="start")
    top.set(xlabel="x (m, forward)", ylabel="y (m, left)", title=title or f"box paths of {positions.shape[1]} skills")
    top.set_aspect("equal", adjustable="datalim")
    top.legend(fontsize=7)
    for t in range(steps_per_skill, positions.shape[0], steps_per_skill):
        height.axvline(t, color="grey", lw=0.5, ls=":")
    height.set(xlabel="control step", ylabel="box height z (m, from torso)", title="box height")
    return _save(fig, path)


def plot_comparison(rows: list[dict], path: Path) -> Path:
    """Several runs side by side: safety rate per n, and coverage (unique 5 cm cells)."""
    fig, (safety, coverage) = plt.subplots(1, 2, figsize=(10, 3.6))
    for row in rows:
        ns = sorted(int(n) for n in row["safety_rate_per_n"])
        safety.plot(ns, [row["safety_rate_per_n"][str(n)] for n in ns], "o-", label=row["label"])
    safety.set(xlabel="steps per skill n", ylabel="safety rate at T_train", ylim=(-0.02, 1.02))
    safety.legend(fontsize=7)
    labels = [row["label"] for row in rows]
    coverage.bar(range(len(rows)), [row["coverage_cells_3d"] for row in rows])
    coverage.set_xticks(range(len(rows)), labels, rotation=20, fontsize=7)
    coverage.set(ylabel="unique 5 cm cells visited by the box")
    return _save(fig, path)


def plot_calibration(runs: dict[str, list[dict]], path: Path) -> Path:
    """Reliability curves of the safety critic: mean measured discounted failure return against the mean
    prediction Q_safe per bin (log-log; the diagonal is a calibrated critic), one line per run and action kind."""
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    low = 1e-4
    ax.plot([low, 1], [low, 1], color="grey", ls=":", lw=1, label="calibrated")
    for label, results in runs.items():
        for r in results:
            bins = [b for b in r["bins"] if b["count"]]
            x = [max(b["mean_predicted"], low) for b in bins]
            y = [max(b["mean_measured"], low) for b in bins]
            how = "sampled" if r["stochastic"] else "mean"
            line, = ax.plot(x, y, "o-" if r["stochastic"] else "s--", ms=3,
                            label=f"{label}, {how}: E[Q] {r['mean_predicted']:.3f} / {r['mean_measured']:.3f}")
            ax.plot([max(r["mean_predicted"], low)], [max(r["mean_measured"], low)], "*", ms=10, color=line.get_color())
    ax.set(xscale="log", yscale="log", xlim=(low, 1.05), ylim=(low, 1.05), xlabel="predicted Q_safe(s, a) (bin mean)",
           ylabel="measured discounted failure return", title="safety critic calibration (star: E over all states)")
    ax.legend(fontsize=6)
    return _save(fig, path)
