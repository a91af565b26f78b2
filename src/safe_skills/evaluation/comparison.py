"""Several evaluated repertoires side by side: compare.json, compare.md and compare.png."""

from __future__ import annotations

import json
from pathlib import Path

from safe_skills.evaluation import plots
from safe_skills.files import write_text_atomically


def comparison_rows(results: list[dict]) -> list[dict]:
    """The numbers compared, one row per ``eval.json`` result."""
    return [{
        "label": r["label"], "checkpoint": r["checkpoint"], "iteration": r["iteration"],
        "safety_rate_per_n": r["safety_rate_per_n"],
        "safety_rate_at_longest_horizon": r["safety_rate_over_horizon"][str(r["constraints_reported_at_n"])][-1],
        "coverage_cells_3d": r["coverage"]["cells_3d"], "coverage_cells_xy": r["coverage"]["cells_xy"],
        "goal_position_success": r.get("goal_following", {}).get("position_success_rate"),
        "goal_method": r.get("goal_following", {}).get("method"),
        "constraint_violation_rate": r["constraint_violation_rate"],
        "calibration": [{k: c[k] for k in ("stochastic", "mean_predicted", "mean_measured", "expected_calibration_error")}
                        for c in r.get("calibration", [])],
    } for r in results]


def comparison_table(rows: list[dict]) -> list[str]:
    """The markdown table of :func:`comparison_rows` (safety per n of the first row's n values)."""
    ns = list(rows[0]["safety_rate_per_n"])
    header = ("| run | " + " | ".join(f"safety n={n}" for n in ns) + " | safety at 3T | cells (3-D) | goal success | "
              "E[Q_safe] predicted / measured (sampled) |")
    lines = [header, "|" + "---|" * (len(ns) + 5)]
    for row in rows:
        cells = " | ".join(f"{row['safety_rate_per_n'].get(n, float('nan')):.3f}" for n in ns)
        goal, method = row["goal_position_success"], row.get("goal_method")
        goal_cell = "-" if goal is None else f"{goal:.3f}" + (f" ({method})" if method else "")
        lines.append(f"| {row['label']} | {cells} | {row['safety_rate_at_longest_horizon']:.3f} | "
                     f"{row['coverage_cells_3d']} | {goal_cell} | {_calibration_cell(row)} |")
    return lines


def _calibration_cell(row: dict) -> str:
    sampled = [c for c in row.get("calibration", []) if c["stochastic"]]
    return f"{sampled[0]['mean_predicted']:.3f} / {sampled[0]['mean_measured']:.3f}" if sampled else "-"


def write_comparison(results: list[dict], run_dir: Path) -> None:
    """Write compare.json, compare.md and compare.png of several evaluated checkpoints into ``run_dir``; print
    the table."""
    rows = comparison_rows(results)
    write_text_atomically(run_dir / "compare.json", json.dumps(rows, indent=1))
    lines = comparison_table(rows)
    write_text_atomically(run_dir / "compare.md", "\n".join(lines) + "\n")
    plots.plot_comparison(rows, run_dir / "compare.png")
    calibrated = {r["label"]: r["calibration"] for r in results if r.get("calibration")}
    if calibrated:
        plots.plot_calibration(calibrated, run_dir / "calibration_compare.png")
    print("\n" + "\n".join(lines))
