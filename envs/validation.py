"""One way to validate the config dataclasses (game, learner, run, evaluation): strict types, then ranges.

Every config checks itself at construction with these helpers, so a bad value is one
:class:`ConfigError` naming the field, the value and what is allowed, whoever built it: the
Python API, a command-line option, a TOML file or a run record read back. Types are strict
because values also arrive from TOML and JSON, where ``"false"`` or ``0`` would otherwise pass
for a bool and ``4.7`` for an int (Python's bool is an int, so it is refused wherever a number
is wanted). The dataclasses' annotations are the only description of the types.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from typing import Any, NoReturn

import numpy as np


class ConfigError(ValueError):
    """A setting that is not allowed; the message names it, its value and what is allowed."""


def fail(name: str, value: Any, allowed: str) -> NoReturn:
    """``invalid name=value: allowed``; a ``--flag`` name is worded as typed: ``invalid --steps 0: ...``."""
    if name.startswith("--"):
        shown = f"{value:g}" if isinstance(value, float) else repr(value) if isinstance(value, str) else value
        raise ConfigError(f"invalid {name} {shown}: {allowed}")
    raise ConfigError(f"invalid {name}={value!r}: {allowed}")


def _kinds(annotation: Any) -> tuple[Any, ...]:
    """``float | None`` -> (float, NoneType); ``int`` -> (int,)."""
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
        return typing.get_args(annotation)
    return (annotation,)


def _matches(value: Any, kind: Any) -> bool:
    if kind is type(None):
        return value is None
    if kind is bool:
        return isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if kind is str:
        return isinstance(value, str)
    return True  # containers (GameConfig.boxes) check their own items


def _describe(kinds: tuple[Any, ...]) -> str:
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string", type(None): "none"}
    return "must be " + " or ".join(names.get(k, getattr(k, "__name__", str(k))) for k in kinds)


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """A config class's resolved annotations: resolving them compiles each one, too slow to do per instance (a
    report builds a default config for every run)."""
    return typing.get_type_hints(cls)


def check_types(config: Any) -> None:
    """Check every field of a frozen dataclass against its annotation (and ``choices`` metadata), normalising.

    numpy scalars count as the Python value they hold, and an integer given for a float field
    becomes a float, so that a config and its round trip through TOML or JSON compare equal.
    """
    hints = _type_hints(type(config))
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if isinstance(value, np.generic):
            value = value.item()
        kinds = _kinds(hints[f.name])
        if not any(_matches(value, kind) for kind in kinds):
            fail(f.name, value, _describe(kinds))
        if float in kinds and isinstance(value, int):
            value = float(value)
        choices = f.metadata.get("choices")
        if choices is not None and value is not None:
            check_choice(f.name, value, choices)
        object.__setattr__(config, f.name, value)


def check_number(
    name: str, value: float, *, low: float | None = None, high: float | None = None, low_open: bool = False
) -> None:
    """A finite number in [low, high] ((low, high] with ``low_open``); either bound may be absent."""
    below = low is not None and (value <= low if low_open else value < low)
    if not math.isfinite(value) or below or (high is not None and value > high):
        fail(name, value, f"must be {_interval(low, high, low_open)}")


def _interval(low: float | None, high: float | None, low_open: bool) -> str:
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{low:g}, {high:g}]"
    if low is not None:
        return f"{'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f"<= {high:g}"
    return "a finite number"


def check_choice(name: str, value: str, allowed: typing.Sequence[str]) -> None:
    if value not in allowed:
        fail(name, value, f"allowed: {', '.join(allowed)}")


def check_names(cls: type, values: typing.Mapping[str, Any], what: str = "option") -> None:
    """Every key must be a field of ``cls``: the first unknown one is a ConfigError naming it."""
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        fail(what, unknown[0], f"allowed: {', '.join(sorted(known))}")
