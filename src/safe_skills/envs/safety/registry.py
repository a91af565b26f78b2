"""The registry of unsafe-state indicators: built-in and user constraints are registered the same way.

A constraint is a Warp kernel and its settings, a dataclass subclassing :class:`ConstraintCfg` that names
both (``class BoxTiltCfg(ConstraintCfg, name="box_tilt", kernel=box_tilt_kernel)``): defining the class
registers the constraint (:func:`register_constraint`). The kernel runs with one thread per world and ORs
``1 << bit`` into ``mask[world]`` when that world's state violates the constraint. Its arguments are the
:class:`~safe_skills.envs.safety.scene_view.SceneView`, then the settings' :meth:`ConstraintCfg.kernel_inputs`,
then ``bit`` and ``mask``. A constraint's bit is its place in :data:`CONSTRAINTS`: the registration order,
with the paper's five first (``safe_skills.envs.safety`` registers them). docs/safety.md shows how to add one.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import warp as wp

from safe_skills.config_utils import ConfigError, require

MAX_CONSTRAINTS = 31
"""Constraints that fit the int32 mask (its sign bit is left alone)."""


@dataclass
class ConstraintCfg:
    """The settings every constraint has; a constraint's own settings subclass it with one field per threshold."""

    enabled: bool = True
    """False: the constraint is neither evaluated nor reported."""

    def __init_subclass__(cls, name: str | None = None, kernel: wp.Kernel | None = None, **kwargs: Any) -> None:
        """A subclass given a ``name`` registers its constraint: ``kernel`` configured by this class."""
        super().__init_subclass__(**kwargs)
        if name is not None:
            register_constraint(name, cls, kernel)

    def check(self, key: str) -> None:
        """Raise :class:`ConfigError` for a setting that is not allowed; ``key`` is ``safety.<name>``.

        Here: a float setting is a threshold, finite and above 0; the numbers of a list are finite. A
        constraint with other rules overrides this.
        """
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float):
                require(math.isfinite(value) and value > 0.0, f"{key}.{f.name}", value, "a finite threshold > 0")
            elif isinstance(value, (tuple, list)):
                for i, v in enumerate(value):
                    require(isinstance(v, (int, float)) and math.isfinite(v), f"{key}.{f.name}[{i}]", v,
                            "a finite number")

    def kernel_inputs(self) -> tuple:
        """The kernel's arguments between the scene and the bit: the fields after ``enabled``, in order, with
        a list of three numbers passed as a ``wp.vec3``."""
        inputs = []
        for f in dataclasses.fields(self)[1:]:
            value = getattr(self, f.name)
            inputs.append(wp.vec3(*value) if isinstance(value, (tuple, list)) and len(value) == 3 else value)
        return tuple(inputs)


@dataclass(frozen=True)
class Constraint:
    """A registered constraint: its name, the type of its settings and its Warp kernel."""

    name: str
    config_type: type[ConstraintCfg]
    kernel: wp.Kernel

    def launch(self, cfg: ConstraintCfg, bit: int, scene: Any, mask: wp.array, num_worlds: int, device: Any) -> None:
        """Run the kernel: ``mask[w] |= 1 << bit`` for every world ``w`` whose state violates the constraint."""
        wp.launch(self.kernel, dim=num_worlds, inputs=[scene, *cfg.kernel_inputs(), bit, mask], device=device)


CONSTRAINTS: dict[str, Constraint] = {}
"""The registered constraints by name, in bit order (the paper's five first)."""


def register_constraint(name: str, config_type: type[ConstraintCfg], kernel: wp.Kernel) -> Constraint:
    """Register ``kernel`` as the constraint ``name``, configured by ``config_type``; it takes the next free bit.

    Registering a name again from the module that first registered it (the module was reloaded) replaces
    the kernel and keeps the bit; any other repeat is an error.
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a safety constraint's name must be a Python identifier (it is a config key), got {name!r}")
    if not (isinstance(config_type, type) and issubclass(config_type, ConstraintCfg)):
        raise ValueError(f"the settings of safety constraint {name!r} must subclass ConstraintCfg, got {config_type!r}")
    if not isinstance(kernel, wp.Kernel):
        raise ValueError(f"safety constraint {name!r} needs a Warp kernel (a function under @wp.kernel), "
                         f"got {kernel!r}")
    known = CONSTRAINTS.get(name)
    if known is not None and known.config_type.__module__ != config_type.__module__:
        raise ValueError(f"a safety constraint named {name!r} is already registered "
                         f"(by {known.config_type.__module__})")
    if known is None and len(CONSTRAINTS) >= MAX_CONSTRAINTS:
        raise ValueError(f"at most {MAX_CONSTRAINTS} safety constraints fit the int32 mask")
    CONSTRAINTS[name] = Constraint(name, config_type, kernel)
    return CONSTRAINTS[name]


def import_constraint_modules(modules: Sequence[str]) -> list[str]:
    """Import the modules named in ``safety.modules``; the constraints they define register themselves."""
    require(isinstance(modules, Sequence) and not isinstance(modules, str), "safety.modules", modules,
            "a list of module names, e.g. [my_pkg.my_constraint]")
    for module in modules:
        require(isinstance(module, str) and bool(module), "safety.modules", list(modules),
                "a list of module names, e.g. [my_pkg.my_constraint]")
        try:
            importlib.import_module(module)
        except ImportError as err:
            raise ConfigError(f"safety.modules: cannot import {module!r} ({err}); a constraint module must be "
                              "importable, e.g. from a directory on PYTHONPATH") from err
    return list(modules)
