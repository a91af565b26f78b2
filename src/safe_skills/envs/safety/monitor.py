"""The safety monitor of the AMBIDEX scene: the enabled constraint kernels on top of the episode statistics."""

from __future__ import annotations

from typing import Any

from safe_skills.config_utils import ConfigError, from_mapping
from safe_skills.envs.ambidex_box_cfg import SafetyCfg
from safe_skills.envs.safety.constraints import CONSTRAINTS, SafetyConstraint, SceneView
from safe_skills.envs.safety.episode_stats import EpisodeSafetyStats


class SafetyMonitor(EpisodeSafetyStats):
    """Evaluates the indicator I(s) of every world from the registered constraints (see ``constraints.py``).

    A control step calls :meth:`begin_step`, then :meth:`check` after every physics substep (a violation
    between two policy steps counts), then :meth:`finish_step`.
    """

    def __init__(self, cfg: SafetyCfg, num_worlds: int, device: Any) -> None:
        self.cfg = cfg
        unknown = sorted(set(cfg.extra) - set(CONSTRAINTS))
        if unknown:
            raise ConfigError(
                f"safety.extra names unregistered constraint(s) {unknown}; registered: {sorted(CONSTRAINTS)}"
            )
        self.constraints: list[SafetyConstraint] = []
        for bit, (name, cls) in enumerate(CONSTRAINTS.items()):
            if hasattr(cfg, name) and name != "extra":
                ccfg = getattr(cfg, name)
            elif name in cfg.extra:
                ccfg = from_mapping(cls.config_type, cfg.extra[name], f"safety.extra.{name}")
            else:
                continue  # registered but not configured: off
            if getattr(ccfg, "enabled", True):
                self.constraints.append(cls(ccfg, bit))
        super().__init__(list(CONSTRAINTS), [c.name for c in self.constraints], num_worlds, device)

    def check(self, scene: SceneView) -> None:
        """OR the bits of every enabled constraint that the current state violates into ``mask``."""
        for constraint in self.constraints:
            constraint.launch(scene, self.num_worlds, self.mask, self.device)

    def evaluate(self, scene: SceneView) -> None:
        """One whole evaluation of the current state: clear, check, fold into the episodes."""
        self.begin_step()
        self.check(scene)
        self.finish_step()
