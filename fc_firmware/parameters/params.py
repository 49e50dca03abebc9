"""Parameter table: each parameter declared once, next to the code that uses it.

As ArduPilot's ``var_info`` tables: every module declares a :class:`ParamGroup`;
the firmware collects the groups into one :class:`ParamTable`, which is the
single source for the scenario file's ``[firmware.params]``, the MAVLink
parameter protocol and ``docs/mavlink.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Iterator, Mapping

#: MAVLink ``param_id`` is a 16-byte char array.
PARAM_NAME_MAX = 16


class ParamError(ValueError):
    """A parameter name or value that the table rejects (the message says why)."""


@dataclass(frozen=True)
class Param:
    """One firmware parameter.

    Parameters
    ----------
    name : str
        MAVLink parameter id, at most 16 characters, upper case.
    default, minimum, maximum : float
        Default value and inclusive range.
    unit : str
        Unit of the value ("" when dimensionless).
    description : str
        One line, shown by ground stations and in the docs.
    integer : bool
        True for enumerations, flags and counts (sent as ``MAV_PARAM_TYPE_INT32``).
    """

    name: str
    default: float
    minimum: float
    maximum: float
    unit: str
    description: str
    integer: bool = False

    def __post_init__(self) -> None:
        if not (1 <= len(self.name) <= PARAM_NAME_MAX) or self.name != self.name.upper():
            raise ParamError(f"parameter name {self.name!r}: 1..{PARAM_NAME_MAX} upper-case characters")
        if not self.minimum <= self.default <= self.maximum:
            raise ParamError(f"parameter {self.name}: default {self.default} outside [{self.minimum}, {self.maximum}]")

    def check(self, value: float) -> float:
        """Return ``value`` as this parameter's type (``int`` for integer parameters, else ``float``),
        or raise :class:`ParamError` naming the range."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{self.name}: expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{self.name}: value {value} is not finite")
        if self.integer and value != int(value):
            raise ParamError(f"{self.name}: expected an integer, got {value}")
        if not self.minimum <= value <= self.maximum:
            raise ParamError(f"{self.name}: value {value:g} outside allowed range "
                             f"[{self.minimum:g}, {self.maximum:g}] {self.unit}".rstrip())
        return int(value) if self.integer else value


@dataclass(frozen=True)
class ParamGroup:
    """The parameters one module declares, e.g. ``ParamGroup("ATT", [...])``."""

    prefix: str
    params: tuple[Param, ...]

    def __init__(self, prefix: str, params: Iterable[Param]) -> None:
        object.__setattr__(self, "prefix", prefix)
        object.__setattr__(self, "params", tuple(params))
        for p in self.params:
            if not p.name.startswith(prefix + "_"):
                raise ParamError(f"parameter {p.name} does not start with its group prefix {prefix}_")


class ParamTable:
    """The firmware's live parameter values, in a fixed order (the MAVLink ``param_index``)."""

    def __init__(self, groups: Iterable[ParamGroup]) -> None:
        self._params: dict[str, Param] = {}
        for group in groups:
            for p in group.params:
                if p.name in self._params:
                    raise ParamError(f"parameter {p.name} declared twice")
                self._params[p.name] = p
        self._names = list(self._params)
        self._values = {name: p.check(p.default) for name, p in self._params.items()}
        #: incremented on every accepted change, so users can cache derived values
        self.revision = 0

    def __len__(self) -> int:
        return len(self._names)

    def __iter__(self) -> Iterator[Param]:
        return (self._params[n] for n in self._names)

    def __contains__(self, name: str) -> bool:
        return name in self._params

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    @property
    def values(self) -> Mapping[str, float]:
        """The live values by name, read-only (a plain mapping: the loop's hot paths read it
        without a Python-level ``__getitem__`` call; changes go through :meth:`set`)."""
        return self._values

    def integer(self, name: str) -> int:
        """The value of the integer parameter ``name``, typed as ``int``."""
        value = self._values[name]
        assert isinstance(value, int), f"{name} is not an integer parameter"
        return value

    def spec(self, name: str) -> Param:
        try:
            return self._params[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def index(self, name: str) -> int:
        self.spec(name)
        return self._names.index(name)

    def name_at(self, index: int) -> str:
        if not 0 <= index < len(self._names):
            raise ParamError(f"parameter index {index} outside [0, {len(self._names) - 1}]")
        return self._names[index]

    def set(self, name: str, value: float) -> float:
        """Set ``name`` after checking type and range; return the stored value."""
        checked = self.spec(name).check(value)
        if self._values[name] != checked:
            self._values[name] = checked
            self.revision += 1
        return checked

    def update(self, values: dict[str, float], source: str = "") -> None:
        """Set several values; all are checked before any is applied."""
        where = f"{source}: " if source else ""
        checked = {}
        for name, value in values.items():
            try:
                checked[name] = self.spec(name).check(value)
            except ParamError as exc:
                raise ParamError(where + str(exc)) from None
        for name, value in checked.items():
            self.set(name, value)
