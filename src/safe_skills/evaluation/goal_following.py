"""Zero-shot goal following with frozen skills, the skill re-chosen every few steps by one of two methods.

- ``metra``: LSD's reward (phi(s') - phi(s))^T z makes a skill z move phi along z, so the skill that heads from s
  toward a goal state g is z = normalise(phi(g) - phi(s)) (METRA's zero-shot rule);
- ``learned``: a forward model of the skills' outcomes chooses, among candidate skills, the one whose predicted
  path brings the box nearest the goal (:mod:`safe_skills.skills.goal_to_skill`).

The skill is re-chosen every ``replan_every`` control steps from the state reached. Two kinds of goal on the box
scene:

- ``position``: a point on the table; the goal state is [p_g, R(s)], the box where it is now turned, so that phi
  sees only the position still to go (re-read at every re-plan);
- ``pose``: a point and a yaw, the goal state [p_g, R_g] as the pose task draws it.
"""

from __future__ import annotations

from typing import Any

import torch

from safe_skills.evaluation.metrics import success_by_bearing
from safe_skills.evaluation.rollouts import run_skill_rollouts
from safe_skills.evaluation.skill_outcomes import BOX_FEATURES, PracticeGoals, box_goal_scale
from safe_skills.skills.goal_to_skill import GoalSkillSelector
from safe_skills.skills.skill_policy import FrozenSkills
from safe_skills.tasks.box_tasks import BoxTask, TaskCfg


GOAL_METHODS = ("metra", "learned")
GOAL_KINDS = ("position", "orientation", "pose")


def method_phrase(method: str) -> str:
    """How the console names a goal-following method."""
    return "z = normalise(phi(g) - phi(s))" if method == "metra" else "z from the learned goal-to-skill map"


def box_practice_goals(goal_cfg: Any, num_envs: int, device: str | torch.device, *, seed: int) -> PracticeGoals:
    """Position goals drawn as the measured ones are (other draws: ``seed``), for the learned map's practice."""
    task = BoxTask(TaskCfg(name="position", position_range=float(goal_cfg.position_range),
                           position_tolerance=float(goal_cfg.position_tolerance)), num_envs, device, seed=seed)

    def draw(obs) -> torch.Tensor:
        task.resample(obs["box_pose"])
        return BOX_FEATURES.read(torch.cat([task.goal[:, :3], obs["box_pose"][:, 3:]], dim=-1))

    scale = torch.tensor([float(goal_cfg.position_tolerance)] * 2 + [0.0], device=device)
    return PracticeGoals(draw, scale)


def goal_following(env, skills: FrozenSkills, goal_cfg: Any, *, seed: int, horizon: int, replan_every: int,
                   stochastic: bool, kind: str = "pose", selector: GoalSkillSelector | None = None) -> dict:
    """Success and errors of heading for a box goal per world for ``horizon`` steps, from a reset.

    Goals are drawn as the pose task draws them (x, y around the start, yaw; ``goal_cfg`` gives
    ``position_range``, ``yaw_range``, ``yaw_reference`` and the tolerances) and scored by its errors; the skill is re-chosen
    every ``replan_every`` steps, by METRA's rule, or by ``selector`` (the learned map) when given. ``kind`` is
    ``position`` (the goal's rotation is the box's current one; the learned map scores the position alone),
    ``orientation`` (the goal's position is the box's current one; the map scores the yaw alone, success is the
    rotation within its tolerance, the orientation task's) or ``pose`` (the learned map scores the position in units
    of the position tolerance plus the yaw in units of the rotation tolerance / ``goal_cfg.learned.rotation_weight``).
    ``success_rate`` is the kind's own success.
    """
    if kind not in GOAL_KINDS:
        raise ValueError(f"kind={kind!r}: expected one of {GOAL_KINDS}")
    n = env.num_envs
    task = BoxTask(TaskCfg(name="pose", position_range=float(goal_cfg.position_range),
                           yaw_range=float(goal_cfg.yaw_range), yaw_reference=str(goal_cfg.yaw_reference),
                           position_tolerance=float(goal_cfg.position_tolerance),
                           rotation_tolerance=float(goal_cfg.rotation_tolerance)), n, env.device, seed=seed)
    angular = BOX_FEATURES.angular_mask(env.device)
    rotation_weight = float((goal_cfg.get("learned") or {}).get("rotation_weight", 1.0))  # the learned map's pose cost
    scale = box_goal_scale(kind, goal_cfg.position_tolerance, goal_cfg.rotation_tolerance, rotation_weight, env.device)
    goals: list[torch.Tensor] = []  # [p_g, R_g], a 12-value box pose per world, drawn at the rollout's own reset
    in_use: list[torch.Tensor] = []

    def goal_of(box_pose: torch.Tensor) -> torch.Tensor:
        if not goals:  # the first call sees the reset the rollout starts from: goals are drawn around it
            task.resample(box_pose)
            goals.append(task.goal.clone())
        return goals[0]

    def metra(box_pose: torch.Tensor, state: torch.Tensor, switch: torch.Tensor) -> torch.Tensor:
        goal = goal_of(box_pose)
        if kind == "position":  # the box's own rotation
            target = torch.cat([goal[:, :3], box_pose[:, 3:]], dim=-1)
        elif kind == "orientation":  # the box's own position
            target = torch.cat([box_pose[:, :3], goal[:, 3:]], dim=-1)
        else:
            target = goal
        return skills.goal_skill(box_pose, target)

    def learned(box_pose: torch.Tensor, state: torch.Tensor, switch: torch.Tensor) -> torch.Tensor:
        if in_use and not bool(switch.any()):  # the first call (the reset) always chooses, drawing the goals
            return in_use[0]
        z = selector.choose(state, BOX_FEATURES.read(box_pose), BOX_FEATURES.read(goal_of(box_pose)), scale, angular,
                            in_use=in_use[0] if in_use else None, keep=~switch if in_use else None,
                            hold=replan_every)
        in_use[:] = [z]
        return z

    rec = run_skill_rollouts(env, skills, replan_every, horizon, seed=seed + 99, stochastic=stochastic,
                             record_box=True, choose_skill=metra if selector is None else learned)
    goal = goals[0]
    start = torch.cat([rec.box_positions[0], rec.box_rotations[0].reshape(n, 9)], dim=-1)
    final = torch.cat([rec.box_positions[-1], rec.box_rotations[-1].reshape(n, 9)], dim=-1)
    errors = task.errors(final)
    pos_err, rot_err = errors["position_error"], errors["rotation_error"]
    start_err = task.errors(start)["position_error"]
    tolerance = float(goal_cfg.position_tolerance)
    pos_ok = pos_err < tolerance
    rot_ok = rot_err < float(goal_cfg.rotation_tolerance)
    pose_ok = task.success(final)
    # the box's planar distance to the goal at every step: was the goal reached and left, or never reached?
    path_err = (rec.box_positions[..., :2] - goal[None, :, :2]).norm(dim=-1)  # (horizon + 1, N)
    return {
        "kind": kind, "method": "metra" if selector is None else "learned", "num_goals": n, "replan_every": replan_every, "horizon": horizon,
        "position_tolerance": tolerance,
        "rotation_tolerance": float(goal_cfg.rotation_tolerance),
        "position_success_rate": float(pos_ok.float().mean()),
        "pose_success_rate": float(pose_ok.float().mean()),
        "orientation_success_rate": float(rot_ok.float().mean()),
        "success_rate": float({"position": pos_ok, "orientation": rot_ok, "pose": pose_ok}[kind].float().mean()),
        "mean_final_position_error_m": float(pos_err.mean()),
        "mean_start_position_error_m": float(start_err.mean()),
        "mean_final_rotation_error_rad": float(rot_err.mean()),
        "position_reached_at_any_step_rate": float((path_err < tolerance).any(0).float().mean()),
        "mean_least_position_error_m": float(path_err.min(0).values.mean()),
        "position_success_by_goal_bearing": success_by_bearing(goal[:, :2] - start[:, :2], pos_ok),
        "safety_rate": rec.safety_rate(horizon),
    }
