"""The scenario file's key schema: what one key allows, and the check of one TOML table against it.

Shared by :mod:`sitl_plant.scenario` (which walks the file) and the modules that declare their
own keys next to the code that uses them (the sensor models: :mod:`sitl_plant.imu`,
:mod:`sitl_plant.baro`, :mod:`sitl_plant.mag`, :mod:`sitl_plant.gps`). Pure, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar("T")


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names file, key and allowed values."""


@dataclass(frozen=True)
class Key:
    """One allowed key: type, inclusive range (numbers) or choices (strings), vector length."""

    name: str
    kind: type
    lo: float = -math.inf
    hi: float = math.inf
    length: int = 0          # > 0: a list of that many numbers
    choices: tuple[str, ...] = ()
    desc: str = ""
    unit: str = ""           # named in range errors
    optional: bool = False   # events: may be left out (a table's keys are all optional)


def _check_number(where: str, v: Any, k: Key) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"{where}: expected a number, got {type(v).__name__} {v!r}")
    if k.kind is int and not isinstance(v, int):
        raise ScenarioError(f"{where}: expected an integer, got {v!r}")
    if not math.isfinite(v) or not k.lo <= v <= k.hi:
        unit = f" {k.unit}" if k.unit else ""
        raise ScenarioError(f"{where} = {v!r}: outside allowed range [{k.lo:g}, {k.hi:g}]{unit}")
    return v


def check_table(path: str, section: str, data: Any, keys: list[Key]) -> dict[str, Any]:
    """Validate one TOML table against ``keys``; return it (values unchanged)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: [{section}] must be a table, got {type(data).__name__}")
    allowed = {k.name: k for k in keys}
    for name, v in data.items():
        where = f"{path}: [{section}] {name}"
        k = allowed.get(name)
        if k is None:
            raise ScenarioError(f"{path}: [{section}] unknown key {name!r}; allowed: {', '.join(sorted(allowed))}")
        if k.length:
            if not isinstance(v, list) or len(v) != k.length:
                raise ScenarioError(f"{where}: expected a list of {k.length} numbers, got {v!r}")
            for i, vi in enumerate(v):
                _check_number(f"{where}[{i}]", vi, k)
        elif k.kind is str:
            if not isinstance(v, str) or (k.choices and v not in k.choices):
                raise ScenarioError(f"{where} = {v!r}: expected one of {', '.join(k.choices) or 'a string'}")
        else:
            _check_number(where, v, k)
    return data


def vector(v: Any) -> tuple[float, float, float]:
    """A validated 3-list as a tuple of floats."""
    x, y, z = (float(c) for c in v)
    return (x, y, z)


def override(defaults: T, table: dict[str, Any]) -> T:
    """``defaults`` (a NamedTuple of a model's settings, one field per key) with the values of a
    validated table: lists as tuples of floats, numbers as the defaults' type (int or float)."""
    values: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, list):
            values[k] = vector(v)
        else:
            values[k] = int(v) if type(getattr(defaults, k)) is int else float(v)
    return defaults._replace(**values)  # type: ignore[attr-defined]
