"""Strict loading of typed configuration dataclasses from plain dicts (YAML).

Every user-tunable value in vfi-drake lives in a dataclass; this module turns nested dicts into
those dataclasses and rejects anything that does not fit, naming the offending field by its full
path (``scenario.controller.constraints[2].d_safe``) and the bad value. Dataclasses validate
their own values in ``__post_init__`` by raising ``ConfigError`` through :func:`require`.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Mapping, Sequence
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, misspelled, of the wrong type or out of range."""


def require(condition: bool, field: str, value: Any, why: str) -> None:
    """Raise ``ConfigError`` naming ``field`` and ``value`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(f"{field} = {value!r}: {why}")


def require_finite(field: str, value: float) -> None:
    require(isinstance(value, (int, float)) and math.isfinite(value), field, value, "must be a finite number")


def require_positive(field: str, value: float) -> None:
    require_finite(field, value)
    require(value > 0, field, value, "must be > 0")


def require_nonnegative(field: str, value: float) -> None:
    require_finite(field, value)
    require(value >= 0, field, value, "must be >= 0")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def convert(tp: Any, value: Any, path: str) -> Any:
    """Convert ``value`` to type ``tp``; raise ConfigError naming ``path`` when it cannot.

    The per-field step of :func:`from_dict`, usable on its own for a value whose type is a
    union of config dataclasses (e.g. one constraint config picked by its ``kind``).
    """
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is Union or origin is types.UnionType:
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        # Tagged unions of dataclasses pick their member by the "kind" key.
        dc_args = [a for a in args if dataclasses.is_dataclass(a)]
        if len(dc_args) > 1:
            return _convert_tagged(dc_args, value, path)
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return convert(arg, value, path)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{path} = {value!r}: matches none of {_type_name(tp)}")
    if origin is Literal:
        allowed = get_args(tp)
        require(value in allowed, path, value, f"must be one of {list(allowed)}")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        return from_dict(tp, value, path)
    if origin in (list, Sequence, tuple) or tp in (list, tuple):
        require(isinstance(value, (list, tuple)), path, value, "must be a list")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            require(len(value) == len(args), path, value, f"must have {len(args)} entries")
            items = [convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item_tp = args[0] if args else Any
            items = [convert(item_tp, v, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple or tp is tuple else items
    if origin in (dict, Mapping) or tp is dict:
        require(isinstance(value, Mapping), path, value, "must be a mapping")
        kt, vt = get_args(tp) or (Any, Any)
        return {convert(kt, k, f"{path} key"): convert(vt, v, f"{path}[{k!r}]") for k, v in value.items()}
    if tp is float:
        require(isinstance(value, (int, float)) and not isinstance(value, bool), path, value, "must be a number")
        return float(value)
    if tp is int:
        require(isinstance(value, int) and not isinstance(value, bool), path, value, "must be an integer")
        return int(value)
    if tp is bool:
        require(isinstance(value, bool), path, value, "must be true or false")
        return value
    if tp is str:
        require(isinstance(value, str), path, value, "must be a string")
        return value
    if isinstance(tp, type):
        require(isinstance(value, tp), path, value, f"must be a {_type_name(tp)}")
        return value
    return value


def _convert_tagged(classes: list[type], value: Any, path: str) -> Any:
    for cls in classes:
        if isinstance(value, cls):
            return value
    require(isinstance(value, Mapping), path, value, "must be a mapping with a 'kind' key")
    kinds = {}
    for cls in classes:
        kind_field = next((f for f in dataclasses.fields(cls) if f.name == "kind"), None)
        if kind_field is None:
            continue
        kinds[kind_field.default] = cls
    kind = value.get("kind")
    require(kind in kinds, f"{path}.kind", kind, f"must be one of {sorted(kinds)}")
    return from_dict(kinds[kind], value, path)


def from_dict(cls: type[T], data: Any, path: str = "config") -> T:
    """Build dataclass ``cls`` from ``data``, strictly: unknown or missing keys are errors."""
    if data is None:
        data = {}
    require(isinstance(data, Mapping), path, data, f"must be a mapping for {cls.__name__}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        close = {k: [n for n in fields if _similar(k, n)] for k in unknown}
        hint = "; ".join(f"did you mean {c[0]!r}?" for c in close.values() if c)
        raise ConfigError(
            f"{path}: unknown key(s) {unknown} for {cls.__name__} (allowed: {sorted(fields)})"
            + (f" — {hint}" if hint else "")
        )
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = convert(hints[name], data[name], f"{path}.{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{path}.{name}: missing required key for {cls.__name__}")
    try:
        return cls(**kwargs)
    except ConfigError as e:
        # Re-anchor field names raised by __post_init__ at this path.
        msg = str(e)
        raise ConfigError(msg if msg.startswith(path) else f"{path}.{msg}") from None


def to_dict(obj: Any) -> Any:
    """Plain-data (YAML/JSON-able) form of a config dataclass."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def _similar(a: str, b: str) -> bool:
    a, b = a.lower(), b.lower()
    if a in b or b in a:
        return True
    # One edit apart (typo) — cheap Levenshtein bound.
    if abs(len(a) - len(b)) > 1:
        return False
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        cur = [i]
        for j, cb in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb)))
        prev = cur
    return prev[-1] <= 2


__all__ = [
    "ConfigError",
    "convert",
    "from_dict",
    "to_dict",
    "require",
    "require_finite",
    "require_positive",
    "require_nonnegative",
]
