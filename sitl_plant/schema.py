"""The scenario file's key schema: the plant's error class and the check of one TOML table.

Shared by :mod:`sitl_plant.scenario` (which walks the file) and the modules that declare their
own keys next to the code that uses them (the sensor models: :mod:`sitl_plant.imu`,
:mod:`sitl_plant.baro`, :mod:`sitl_plant.mag`, :mod:`sitl_plant.gps`). What a key allows
(:class:`~simlink.tables.Key`) and the check itself are :mod:`simlink.tables`, shared with the
firmware's tables and the campaigns. Pure, no I/O.
"""
from __future__ import annotations

from typing import Any, TypeVar

from simlink import tables
from simlink.tables import Key, TableError

__all__ = ["Key", "ScenarioError", "check_table", "override", "vector"]

T = TypeVar("T")


class ScenarioError(TableError):
    """A scenario file that cannot be used; the message names file, key and allowed values."""


def check_table(path: str, section: str, data: Any, keys: list[Key]) -> dict[str, Any]:
    """Validate one TOML table ``[section]`` of file ``path`` against ``keys``; return it (values unchanged)."""
    return tables.check_table(f"{path}: [{section}]", data, keys, ScenarioError)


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
