"""The ``safety`` config group: the settings of every registered constraint, and the modules that add more."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from safe_skills.config_utils import ConfigError, from_mapping
from safe_skills.envs.safety.registry import CONSTRAINTS, ConstraintCfg, import_constraint_modules


class SafetyCfg:
    """The settings of every registered constraint, by name in bit order.

    ``modules`` are imported first, so that the constraints they register can be configured by name like
    the built-in ones: ``SafetyCfg(modules=["my_pkg.box_tilt"], box_tilt={"max_tilt": 0.4})``. A registered
    constraint given no settings runs with its defaults; ``enabled: false`` switches one off.
    """

    def __init__(self, modules: Sequence[str] = (), **settings: ConstraintCfg | Mapping[str, Any] | None) -> None:
        self.modules = import_constraint_modules(modules)
        unknown = sorted(set(settings) - set(CONSTRAINTS))
        if unknown:
            raise ConfigError(
                f"safety.{unknown[0]} is not a registered constraint; registered: {', '.join(CONSTRAINTS)}; "
                "a constraint of your own registers itself when its module is named in safety.modules "
                "(docs/safety.md)")
        self.constraints: dict[str, ConstraintCfg] = {}
        for name, constraint in CONSTRAINTS.items():
            value, key = settings.get(name), f"safety.{name}"
            if value is None:
                value = constraint.config_type()
            elif not isinstance(value, constraint.config_type):
                value = from_mapping(constraint.config_type, value, key)
            value.check(key)
            self.constraints[name] = value

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> SafetyCfg:
        """Build from the composed ``safety`` config: ``modules`` and one entry per constraint."""
        entries = dict(mapping.items())
        modules = entries.pop("modules", None)
        # run configs written before user constraints sat beside the built-in ones kept theirs under `extra`
        entries.update(entries.pop("extra", None) or {})
        return cls(modules if modules is not None else [], **entries)

    def __repr__(self) -> str:
        return f"SafetyCfg(modules={self.modules!r}, constraints={self.constraints!r})"
