"""Typed config fields: what each allows, and the one-line errors for values that break it.

``config.py`` declares the fields with :func:`setting`; :func:`coerce` checks a raw (YAML) value against
its field's type and metadata: type, NaN and +-inf, range (via :mod:`sami_ray.ranges`), choices, empty
strings or lists, and sizes no machine has (every integer fits int64, strings fit a path).
"""

from __future__ import annotations

import typing
from dataclasses import field
from typing import Any

from sami_ray.ranges import range_violation

INT64_MAX = (1 << 63) - 1  # every integer ends up in numpy/torch int64 (seeds, counters, sizes)
SIZE_MAX = 1 << 16  # layer widths and per-batch counts: far beyond any machine's memory already
MAX_PATH = 4096  # Linux PATH_MAX; one path component is at most 255 bytes


class ConfigError(ValueError):
    """A config value is unknown, mistyped or out of range. The message is one line."""


def setting(
    default: Any,
    help: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    choices: tuple | None = None,
    items: dict | None = None,
    nonempty: bool = False,
    omit_default: bool = False,
):
    """A field with its help and what is allowed: a range, choices, the range of each list item
    (``items``), and whether an empty string or list is refused. ``omit_default``: the resolved config
    leaves the field out while it has its default (a field added after runs and presets were recorded)."""
    meta = {
        "help": help,
        "low": low,
        "high": high,
        "low_open": low_open,
        "choices": choices,
        "items": items or {},
        "nonempty": nonempty,
        "omit_default": omit_default,
    }
    return field(default=default, metadata=meta)


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is tuple:
        return f"a list of {_describe(typing.get_args(tp)[0])}"
    return getattr(tp, "__name__", str(tp))


def coerce(path: str, tp: Any, value: Any, meta: dict) -> Any:
    origin = typing.get_origin(tp)
    if origin is tuple:
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected {_describe(tp)}, got {short(value)}")
        if meta.get("nonempty") and not value:
            raise ConfigError(f"{path}: expected a non-empty list")
        item_tp = typing.get_args(tp)[0]
        return tuple(coerce(f"{path}[{i}]", item_tp, v, meta.get("items", {})) for i, v in enumerate(value))
    _check_type(path, tp, value)
    value = float(value) if tp is float else value
    _check_range(path, value, meta)
    return value


def short(value: Any) -> str:
    """repr, cut so that a huge value still gives a readable one-line message."""
    text = repr(value)
    return text if len(text) <= 80 else text[:60] + f"... ({len(text)} characters)"


def _check_type(path: str, tp: Any, value: Any) -> None:
    expected = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}[tp]
    if tp is bool:
        ok = isinstance(value, bool)
    elif tp is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    else:
        ok = isinstance(value, tp) and not isinstance(value, bool)
    if not ok:
        raise ConfigError(f"{path}: expected {expected}, got {short(value)}")


def _check_range(path: str, value: Any, meta: dict) -> None:
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{path}={short(value)} is not allowed: choose one of {', '.join(map(str, choices))}")
    if isinstance(value, str):
        if meta.get("nonempty") and not value.strip():
            raise ConfigError(f"{path}: expected a non-empty string")
        if len(value) > MAX_PATH or "\0" in value:
            raise ConfigError(f"{path}={short(value)}: expected at most {MAX_PATH} characters and no NUL")
        return
    if isinstance(value, bool):
        return
    high = meta.get("high")
    if isinstance(value, int) and high is None:
        high = INT64_MAX
    problem = range_violation(value, meta.get("low"), high, meta.get("low_open", False))
    if problem:
        raise ConfigError(f"{path}={short(value)} {problem}")
