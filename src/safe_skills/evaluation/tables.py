"""The tables the commands print at their end: a rollout's rates and one evaluated repertoire's summary."""

from __future__ import annotations

from safe_skills.evaluation.metrics import bearing_summary


def print_rollout_table(result: dict) -> None:
    """Episodes, each constraint's violation rate, the safety rate, the speed and the faults of a rollout."""
    print(f"\nepisodes finished: {result['episodes_finished']} over {result['num_envs']} worlds")
    if result["episodes_finished"] == 0:
        print("(no episode reached its end: run at least env.episode_length steps for episode statistics)")
    print(f"{'constraint':<20}{'violation rate':>16}")
    for name, rate in result["violation_rates"].items():
        print(f"{name:<20}{rate:>16.3f}")
    print(f"{'safety rate':<20}{result['safety_rate']:>16.3f}")
    print(f"{'env steps/s':<20}{result['env_steps_per_second']:>16.1f}")
    faults = result["faults"]
    print(f"faults: {faults['nonfinite_worlds']} non-finite, {faults['overflow_worlds']} overflowed worlds reset; "
          f"{faults['nonfinite_actions']} non-finite action entries zeroed")


def print_eval_table(result: dict) -> None:
    """Safety per n at T_train and at the longest horizon, constraint rates, coverage and goal following."""
    print(f"\n{result['label']} (iteration {result['iteration']}), {result['num_envs']} episodes per setting")
    print(f"{'n':>6}{'safety@T_train':>16}{'safety@' + str(result['horizon']):>14}{'faults':>8}")
    for n, rate in result["safety_rate_per_n"].items():
        print(f"{n:>6}{rate:>16.3f}{result['safety_rate_over_horizon'][n][-1]:>14.3f}{result['faults_per_n'][n]:>8}")
    print(f"constraint violation rates at T_train (n = {result['constraints_reported_at_n']}):")
    for name, rate in result["constraint_violation_rate"].items():
        print(f"  {name:<18}{rate:.3f}")
    c = result["coverage"]
    print(f"coverage: {c['cells_3d']} cells ({c['cells_xy']} x-y) of {c['cell_size']} m over {c['num_skills']} skills")
    for g in result.get("goal_following_runs", [result["goal_following"]] if "goal_following" in result else []):
        kind = g.get("kind", "pose")
        rate = g.get("success_rate", g["position_success_rate"] if kind == "position" else g["pose_success_rate"])
        print(f"goal following ({kind} goals, {g.get('method', 'metra')}, re-planned every {g['replan_every']} steps): "
              f"success {rate:.3f}, final error {g['mean_final_position_error_m']:.3f} m (start "
              f"{g['mean_start_position_error_m']:.3f} m), "
              f"safety rate {g['safety_rate']:.3f}")
        if kind == "position" and "position_success_by_goal_bearing" in g:
            print(f"  by the goal's bearing from the start (goals): {bearing_summary(g['position_success_by_goal_bearing'])}")
    for c in result.get("calibration", []):
        how = "sampled" if c["stochastic"] else "mean"
        print(f"safety critic ({how} actions): E[Q_safe] {c['mean_predicted']:.4f} predicted, {c['mean_measured']:.4f} "
              f"measured; ECE {c['expected_calibration_error']:.4f}")
