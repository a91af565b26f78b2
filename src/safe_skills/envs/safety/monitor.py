"""The safety monitor of the AMBIDEX scene: the enabled constraint kernels on top of the episode statistics."""

from __future__ import annotations

from typing import Any

from safe_skills.envs.safety.config import SafetyCfg
from safe_skills.envs.safety.episode_stats import EpisodeSafetyStats
from safe_skills.envs.safety.registry import CONSTRAINTS
from safe_skills.envs.safety.scene_view import SceneView


class SafetyMonitor(EpisodeSafetyStats):
    """Evaluates the indicator I(s) of every world from the registered constraints (see ``registry.py``).

    A constraint's bit is its place in the registry; the ones ``cfg`` enables are evaluated. A control step
    calls :meth:`begin_step`, then :meth:`check` after every physics substep (a violation between two
    policy steps counts), then :meth:`finish_step`.
    """

    def __init__(self, cfg: SafetyCfg, num_worlds: int, device: Any) -> None:
        self.cfg = cfg
        names = list(CONSTRAINTS)
        self.active = [(CONSTRAINTS[name], settings, names.index(name))
                       for name, settings in cfg.constraints.items() if settings.enabled]
        super().__init__(names, [constraint.name for constraint, _, _ in self.active], num_worlds, device)

    def check(self, scene: SceneView) -> None:
        """OR the bits of every enabled constraint that the current state violates into ``mask``."""
        for constraint, settings, bit in self.active:
            constraint.launch(settings, bit, scene, self.mask, self.num_worlds, self.device)

    def evaluate(self, scene: SceneView) -> None:
        """One whole evaluation of the current state: clear, check, fold into the episodes."""
        self.begin_step()
        self.check(scene)
        self.finish_step()
