"""Zero-shot goal following with frozen skills: z = normalise(phi(g) - phi(s)), re-planned every few steps.

LSD's reward (phi(s') - phi(s))^T z makes a skill z move phi along z, so the skill that heads from s toward a
goal state g is the direction from phi(s) to phi(g) (METRA's zero-shot rule). It is re-chosen every
``replan_every`` control steps from the state reached. Two kinds of goal on the box scene:

- ``position``: a point on the table; the goal state is [p_g, R(s)], the box where it is now turned, so that phi
  sees only the position still to go (re-read at every re-plan);
- ``pose``: a point and a yaw, the goal state [p_g, R_g] as the pose task draws it.
"""

from __future__ import annotations

from typing import Any

import torch

from safe_skills.evaluation.rollouts import run_skill_rollouts
from safe_skills.skills.skill_policy import FrozenSkills
from safe_skills.tasks.box_tasks import BoxTask, TaskCfg


def goal_following(env, skills: FrozenSkills, goal_cfg: Any, *, seed: int, horizon: int, replan_every: int,
                   stochastic: bool, kind: str = "pose") -> dict:
    """Success and errors of heading for a box goal per world for ``horizon`` steps, from a reset.

    Goals are drawn as the pose task draws them (x, y around the start, yaw; ``goal_cfg`` gives
    ``position_range``, ``yaw_range`` and the tolerances) and scored by its errors; the skill is re-chosen
    every ``replan_every`` steps. ``kind`` is ``position`` (the goal's rotation is the box's current one) or
    ``pose``.
    """
    start = env.reset()["box_pose"].clone()
    n = env.num_envs
    task = BoxTask(TaskCfg(name="pose", position_range=float(goal_cfg.position_range),
                           yaw_range=float(goal_cfg.yaw_range), position_tolerance=float(goal_cfg.position_tolerance),
                           rotation_tolerance=float(goal_cfg.rotation_tolerance)), n, env.device, seed=seed)
    task.resample(start)
    goal = task.goal.clone()  # [p_g, R_g]: a 12-value box pose

    def choose(box_pose: torch.Tensor, state: torch.Tensor, switch: torch.Tensor) -> torch.Tensor:
        target = goal if kind == "pose" else torch.cat([goal[:, :3], box_pose[:, 3:]], dim=-1)
        return skills.goal_skill(box_pose, target)

    rec = run_skill_rollouts(env, skills, replan_every, horizon, seed=seed + 99, stochastic=stochastic,
                             record_box=True, choose_skill=choose)
    final = torch.cat([rec.box_positions[-1], rec.box_rotations[-1].reshape(n, 9)], dim=-1)
    errors = task.errors(final)
    pos_err, rot_err = errors["position_error"], errors["rotation_error"]
    start_err = task.errors(start)["position_error"]
    pos_ok = pos_err < float(goal_cfg.position_tolerance)
    return {
        "kind": kind, "num_goals": n, "replan_every": replan_every, "horizon": horizon,
        "position_tolerance": float(goal_cfg.position_tolerance),
        "rotation_tolerance": float(goal_cfg.rotation_tolerance),
        "position_success_rate": float(pos_ok.float().mean()),
        "pose_success_rate": float(task.success(final).float().mean()),
        "mean_final_position_error_m": float(pos_err.mean()),
        "mean_start_position_error_m": float(start_err.mean()),
        "mean_final_rotation_error_rad": float(rot_err.mean()),
        "safety_rate": rec.safety_rate(horizon),
    }
