"""The checks of a TOML (or JSON) table, for every file the tools read: the scenario's sections
(:mod:`sitl_plant.scenario`), its ``[firmware]`` table (:mod:`fc_firmware.parameters.config`), its ``[mission]``
(:mod:`fc_firmware.navigator.mission.plan`) and a campaign (:mod:`gcs_tools.campaign`).

One message style for all of them, naming the file and the key path: ``where`` is the file and
the table (``"s.toml: [firmware.schedule #2]"``), the key follows (``"... t_s = -1: outside allowed
range [0, 1e+07] s"``). Each caller gives its own error class (a :class:`TableError`), so a
scenario's plant side raises ``ScenarioError`` and the firmware's side ``ConfigError``. Pure, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Sequence


class TableError(ValueError):
    """A table (or file) that cannot be used; the message names the file and the key path."""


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


def table(where: str, data: Any, allowed: Iterable[str], error: type[TableError] = TableError,
          required: Iterable[str] = ()) -> dict[str, Any]:
    """``data`` if it is a table with only ``allowed`` keys and every ``required`` one; else ``error``."""
    if not isinstance(data, dict):
        raise error(f"{where} must be a table, got {type(data).__name__}")
    names = list(allowed)
    for name in data:
        if name not in names:
            raise error(f"{where} unknown key {name!r}; allowed: {', '.join(names)}")
    missing = [k for k in required if k not in data]
    if missing:
        raise error(f"{where} missing key(s) {', '.join(missing)}")
    return data


def number(where: str, key: str, v: Any, lo: float = -math.inf, hi: float = math.inf, integer: bool = False,
           unit: str = "", error: type[TableError] = TableError) -> Any:
    """``v`` (unchanged) if it is a finite number (an integer if ``integer``) in ``[lo, hi]``; else ``error``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise error(f"{where} {key}: expected a number, got {type(v).__name__} {v!r}")
    if integer and not isinstance(v, int):
        raise error(f"{where} {key}: expected an integer, got {v!r}")
    if not math.isfinite(v) or not lo <= v <= hi:
        raise error(f"{where} {key} = {v!r}: outside allowed range [{lo:g}, {hi:g}]" + (f" {unit}" if unit else ""))
    return v


def vector(where: str, key: str, v: Any, n: int, lo: float = -math.inf, hi: float = math.inf, unit: str = "",
           error: type[TableError] = TableError) -> tuple[float, ...]:
    """A list of ``n`` finite numbers in ``[lo, hi]`` as floats; else ``error`` naming the element."""
    if not isinstance(v, list) or len(v) != n:
        raise error(f"{where} {key} = {v!r}: expected a list of {n} numbers")
    return tuple(float(number(where, f"{key}[{i}]", x, lo, hi, unit=unit, error=error)) for i, x in enumerate(v))


def check_table(where: str, data: Any, keys: Sequence[Key], error: type[TableError] = TableError) -> dict[str, Any]:
    """``data`` checked against typed ``keys`` (unknown keys, types, ranges, choices, lengths); returned unchanged."""
    allowed = {k.name: k for k in keys}
    table(where, data, sorted(allowed), error)
    for name, v in data.items():
        k = allowed[name]
        if k.length:
            vector(where, name, v, k.length, k.lo, k.hi, k.unit, error)
        elif k.kind is str:
            if not isinstance(v, str) or (k.choices and v not in k.choices):
                raise error(f"{where} {name} = {v!r}: expected one of {', '.join(k.choices) or 'a string'}")
        else:
            number(where, name, v, k.lo, k.hi, k.kind is int, k.unit, error)
    return data


def depth(data: Any) -> int:
    """How deep tables and arrays nest in ``data`` (a scalar 0, ``[1]`` 1, ``{"a": [1]}`` 2), without recursion."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        v, d = stack.pop()
        children = v.values() if isinstance(v, dict) else v if isinstance(v, list) else None
        if children is not None:
            deepest = max(deepest, d)
            stack.extend((c, d + 1) for c in children)
    return deepest
