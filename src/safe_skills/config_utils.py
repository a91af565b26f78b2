"""Turning Hydra/OmegaConf mappings into typed, validated config dataclasses.

Every config value that reaches the library passes through :func:`from_mapping`, so a misspelt key or
a value of the wrong type stops the program with a :class:`ConfigError` that names the key and what is
allowed, instead of being ignored.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, misspelt or outside its allowed range."""


def require(condition: bool, key: str, value: Any, allowed: str) -> None:
    """Raise :class:`ConfigError` naming ``key``, its ``value`` and what is ``allowed`` unless ``condition``."""
    if not condition:
        raise ConfigError(f"{key}={value!r} is not allowed: expected {allowed}")


def require_finite(key: str, value: float) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number."""
    require(isinstance(value, (int, float)) and math.isfinite(value), key, value, "a finite number")


def nonfinite_settings(tree: Any, prefix: str = "") -> list[tuple[str, float]]:
    """(dotted key, value) of every float in a nested mapping/list that is NaN or infinite."""
    found: list[tuple[str, float]] = []
    if isinstance(tree, Mapping):
        for key, value in tree.items():
            found += nonfinite_settings(value, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(tree, (list, tuple)):
        for i, value in enumerate(tree):
            found += nonfinite_settings(value, f"{prefix}[{i}]")
    elif isinstance(tree, float) and not math.isfinite(tree):
        found.append((prefix, tree))
    return found


def check_finite_config(cfg: Any) -> None:
    """Raise :class:`ConfigError` naming every key whose value is NaN or infinite (``algo.reward_scale=nan``):
    no setting of this project means anything as a NaN or an infinity, and a run on one diverges."""
    found = nonfinite_settings(_to_plain_unresolved(cfg))
    if not found:
        return
    listed = ", ".join(f"{key}={value}" for key, value in found)
    verb, what = ("is", "a finite number") if len(found) == 1 else ("are", "finite numbers")
    raise ConfigError(f"{listed} {verb} not allowed: expected {what} (NaN and infinities are refused in every "
                      "setting)")


def _to_plain_unresolved(value: Any) -> Any:
    """Plain containers of an OmegaConf config without resolving interpolations (they stay strings)."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(value, (DictConfig, ListConfig)):
        return OmegaConf.to_container(value, resolve=False)
    return value


def _to_plain(value: Any) -> Any:
    """Convert OmegaConf containers into plain Python objects."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(value, (DictConfig, ListConfig)):
            return OmegaConf.to_container(value, resolve=True)
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    return value


def _coerce(key: str, value: Any, annotation: Any) -> Any:
    """Check ``value`` against a type annotation, converting ints to floats and lists to tuples."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(key, value, arg)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0] if errors else f"{key}={value!r} is not allowed")
    if dataclasses.is_dataclass(annotation):
        if isinstance(value, annotation):
            return value
        require(isinstance(value, Mapping), key, value, f"a mapping of {annotation.__name__} fields")
        return from_mapping(annotation, value, key)
    if origin in (tuple, Sequence, list) or annotation in (tuple, list):
        require(isinstance(value, (list, tuple)), key, value, "a list")
        if origin is tuple and args and args[-1] is not Ellipsis:
            require(len(value) == len(args), key, value, f"a list of {len(args)} values")
            return tuple(_coerce(f"{key}[{i}]", v, a) for i, (v, a) in enumerate(zip(value, args)))
        inner = args[0] if args else Any
        items = [_coerce(f"{key}[{i}]", v, inner) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple or annotation is tuple else items
    if origin in (dict, Mapping):
        require(isinstance(value, Mapping), key, value, "a mapping")
        return dict(value)
    if annotation is Any:
        return value
    if annotation is float:
        require(isinstance(value, (int, float)) and not isinstance(value, bool), key, value, "a number")
        return float(value)
    if annotation is int:
        require(isinstance(value, int) and not isinstance(value, bool), key, value, "an integer")
        return value
    if annotation is bool:
        require(isinstance(value, bool), key, value, "true or false")
        return value
    if annotation is str:
        require(isinstance(value, str), key, value, "a string")
        return value
    return value


KEY_HINTS = {"algo.goal_map": "belongs to algo=hrl, the default of `safe-skills hrl`; +experiment=hrl_goal_map sets it "
                             "and is for `safe-skills hrl` with algo=hrl"}
"""Where a key that is unknown here belongs, added to the message that refuses it."""


def from_mapping(cls: type[T], mapping: Mapping[str, Any] | Any, prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``mapping``; unknown keys and wrong types raise :class:`ConfigError`.

    ``prefix`` is the dotted path of the mapping in the full config, used in error messages.
    """
    mapping = _to_plain(mapping) or {}
    require(isinstance(mapping, Mapping), prefix or cls.__name__, mapping, "a mapping")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        where = prefix or cls.__name__
        belong = "".join(f" ({where}.{k} {KEY_HINTS[f'{where}.{k}']})" for k in unknown if f"{where}.{k}" in KEY_HINTS)
        raise ConfigError(
            f"unknown key(s) {', '.join(f'{where}.{k}' for k in unknown)}; allowed keys of {where}: "
            + ", ".join(sorted(fields)) + belong
        )
    kwargs = {}
    for name, value in mapping.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _coerce(key, value, hints[name])
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except TypeError as err:  # a required field is missing
        raise ConfigError(f"{prefix or cls.__name__}: {err}") from err
