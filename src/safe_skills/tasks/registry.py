"""Which downstream tasks exist, on which scene, with which settings class: one table for `safe-skills hrl`."""

from __future__ import annotations

from typing import Any

import torch

from safe_skills.config_utils import ConfigError, from_mapping
from safe_skills.tasks.box_tasks import BoxTask, TaskCfg
from safe_skills.tasks.goal_task import GoalTask, GoalTaskCfg
from safe_skills.tasks.point_tasks import PointReachTask, PointTaskCfg

TASKS: dict[str, tuple[str, type[GoalTaskCfg], type[GoalTask]]] = {
    "orientation": ("ambidex_box", TaskCfg, BoxTask),
    "position": ("ambidex_box", TaskCfg, BoxTask),
    "pose": ("ambidex_box", TaskCfg, BoxTask),
    "reach": ("pointmass", PointTaskCfg, PointReachTask),
}
"""task name -> (the env it runs on, its settings class, its task class)."""


def task_settings(mapping: Any, env_name: str) -> GoalTaskCfg:
    """The typed settings of the ``task`` config section for the scene ``env_name``; a task of another scene,
    an unknown task, key or value raises :class:`ConfigError` naming it."""
    name = (mapping or {}).get("name")
    if name not in TASKS:
        raise ConfigError(f"task={name!r} is not allowed: expected one of {', '.join(TASKS)}")
    scene, cfg_class, _ = TASKS[name]
    if scene != env_name:
        fits = ", ".join(n for n, (s, _, _) in TASKS.items() if s == env_name)
        raise ConfigError(f"task={name} is not allowed with env={env_name}: it is a task of env={scene}; "
                          f"tasks of env={env_name}: {fits}")
    return from_mapping(cfg_class, mapping, "task")


def make_task(cfg: GoalTaskCfg, num_envs: int, device: str | torch.device, seed: int = 0) -> GoalTask:
    """The task object of typed settings ``cfg``."""
    return TASKS[cfg.name][2](cfg, num_envs, device, seed=seed)
