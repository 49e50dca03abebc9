"""What a flight must achieve: the scenario's ``[[expect]]`` tables, checked and evaluated (pure).

A scenario file states its own pass/fail criteria::

    [[expect]]                         # Fig. 4: the peak after the disturbance
    metric = "max"
    column = "roll_rad"
    unit = "deg"
    t_s = [1.2, 5.0]
    min = 3.7
    max = 4.4

:func:`parse` checks the raw tables (``sitl_plant.scenario.Scenario.expect``, which the plant
keeps but never reads) against the firmware's log columns (``fc_firmware.logger.flightlog.ARRAYS``), the
units in their names and the flight's duration, and returns :class:`Expectation` records; any
mistake raises :class:`ExpectationError` naming the file, ``[expect #n]``, the key and what is
allowed, before anything flies. :func:`evaluate` measures each expectation on a
:class:`gcs_tools.logread.FlightData` (the reader of ``quadsitl plot`` and the tests) and returns
:class:`Result` records. No I/O, no clocks. The format is in docs/expectations.md.
"""
from __future__ import annotations

import difflib
import math
import re
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from fc_firmware.control.tilt_axis import MODE_NAMES
from fc_firmware.logger.flightlog import ARRAYS
from fc_firmware.logger.records import ADAPT_FIELDS, ESTIMATION_FIELDS
from sitl_plant.scenario import Scenario, ScenarioError

from gcs_tools import safety
from gcs_tools.logread import FlightData
from simlink.gravity import STANDARD_GRAVITY_M_S2


class ExpectationError(ScenarioError):
    """An ``[[expect]]`` table that cannot be evaluated; names file, ``[expect #n]``, key and allowed values."""


# ---------------------------------------------------------------- columns and their units

#: every log column, in log order
COLUMNS: tuple[str, ...] = tuple(name for fields in ARRAYS.values() for name in fields)
#: units are in the column names (``roll_rad``, ``vn_m_s``): the suffixes, longest match first
SUFFIX_UNITS = ("rad_s", "m_s2", "m_s", "rad", "nm", "mah", "m", "n", "v", "a")
#: the per-axis estimator/MRAC fields whose names carry no unit suffix but have one
AXIS_FIELD_UNITS = {"j_hat": "kg_m2", "xg_angle": "rad", "xg_rate": "rad_s",
                    "mrac_e_angle": "rad", "mrac_e_rate": "rad_s"}
#: for a column in unit U, the units an expectation may name and the factor from U to each;
#: "1": a flag, mode, fraction or gain logged as is (no unit in its name)
CONVERSIONS: dict[str, dict[str, float]] = {
    "rad": {"rad": 1.0, "deg": 180.0 / math.pi},
    "rad_s": {"rad_s": 1.0, "deg_s": 180.0 / math.pi},
    "m": {"m": 1.0, "cm": 100.0, "mm": 1000.0},
    "m_s": {"m_s": 1.0, "cm_s": 100.0, "km_h": 3.6},
    "m_s2": {"m_s2": 1.0, "g": 1.0 / STANDARD_GRAVITY_M_S2},
    "n": {"n": 1.0}, "nm": {"nm": 1.0}, "v": {"v": 1.0}, "a": {"a": 1.0}, "mah": {"mah": 1.0},
    "kg_m2": {"kg_m2": 1.0},
    "1": {"1": 1.0, "pct": 100.0},
}
LIMIT_COLUMNS = ("lim_u1", "lim_u2", "lim_u3", "lim_u4")
ESTIMATION_COLUMNS = frozenset(ESTIMATION_FIELDS)


def column_unit(name: str) -> str:
    """The unit of a log column (a key of :data:`CONVERSIONS`)."""
    if name in ADAPT_FIELDS:
        return AXIS_FIELD_UNITS.get(name.split("_", 1)[1], "1")
    for suffix in SUFFIX_UNITS:
        if name.endswith("_" + suffix):
            return suffix
    return "1"


# ---------------------------------------------------------------- records

class Expectation(NamedTuple):
    """One checked ``[[expect]]`` table. Values in the signal's unit are in ``unit`` (see ``scale``)."""

    number: int                      # position in the file: [expect #number]
    metric: str
    name: str                        # the user's label ("" if none)
    column: str                      # the measured column ("" for events and missed samples)
    minus: str                       # a column subtracted from it ("" if none)
    unit: str                        # the unit values are written and measured in ("" if not needed)
    scale: float                     # column value * scale = value in ``unit``
    t0_us: int                       # window [t0, t1) in simulation time
    t1_us: int
    lo: float | None                 # bounds on the measured value (inclusive)
    hi: float | None
    reference: float | None = None   # step target (overshoot/settling) or value (converged_within_s)
    reference_column: str = ""       # a column whose changes are the steps
    initial: float = 0.0             # the value a numeric step starts from
    step_us: int = -1                # time of a numeric step
    band: float | None = None        # absolute settling band, in ``unit``
    band_pct: float | None = None    # settling band in % of the step
    rel_pct: float = 0.0             # converged_within_s: band in % of the value
    text: str = ""                   # event: a substring of the STATUSTEXT
    regex: str = ""                  # ... or a regular expression (re.search)
    flags: tuple[str, ...] = ()      # saturated_samples: the limit-flag columns
    safety: safety.SafetyConfig | None = None   # safety: the flight's config (name: the invariant's key)

    @property
    def description(self) -> str:
        """``#3 max(roll_rad) [deg] in 1.2..5 s``: what is measured (the report's expectation column)."""
        if self.metric == SAFETY:
            return f"safety: {safety.INVARIANTS[self.name].title}"
        signal = self.column + (f" - {self.minus}" if self.minus else "")
        u = f" {self.unit}" if self.unit not in ("", "1") else ""
        if self.metric in VALUE_METRICS:
            what = f"{self.metric}({signal})" + (f" [{self.unit}]" if self.unit != "1" else "")
        elif self.metric in STEP_METRICS:
            step = (f"steps of {self.reference_column}" if self.reference_column else
                    f"step at {self.step_us / 1e6:g} s {self.initial:g} -> {self.reference:g}{u}")
            band = ("" if self.metric == "overshoot_pct" else
                    f", band {self.band_pct:g} %" if self.band_pct is not None else f", band {self.band:g}{u}")
            what = f"{self.metric}({signal}, {step}{band})"
        elif self.metric == "converged_within_s":
            what = f"converged_within_s({signal} within {self.rel_pct:g} % of {self.reference:g}{u})"
        elif self.metric in EVENT_METRICS:
            what = f"{self.metric}({self.text!r})" if self.text else f"{self.metric}(/{self.regex}/)"
        elif self.metric == "saturated_samples":
            what = f"saturated_samples({', '.join(self.flags)})"
        else:
            what = self.metric
        label = f"{self.name}: " if self.name else ""
        return f"#{self.number} {label}{what} in {self.t0_us / 1e6:g}..{self.t1_us / 1e6:g} s"

    @property
    def measured_unit(self) -> str:
        """The unit of the measured value and its bounds ("" for a logged value without unit)."""
        unit = MEASURED_UNITS.get(self.metric, self.unit)
        return "" if unit == "1" else unit

    @property
    def bound(self) -> str:
        """``[3.7, 4.4] deg``, ``<= 0.1 deg``, ``>= 1 events``."""
        u = f" {self.measured_unit}" if self.measured_unit else ""
        if self.lo is not None and self.hi is not None:
            return f"{self.lo:g}{u}" if self.lo == self.hi else f"[{self.lo:g}, {self.hi:g}]{u}"
        return f">= {self.lo:g}{u}" if self.lo is not None else f"<= {self.hi:g}{u}"


class Result(NamedTuple):
    """One expectation measured on one flight."""

    expectation: str                 # Expectation.description
    measured: float                  # in ``unit``; NaN if it could not be measured (see reason)
    unit: str
    bound: str
    passed: bool
    reason: str                      # why it failed, or where the value was found


# ---------------------------------------------------------------- the format

VALUE_METRICS = ("max_abs", "rms", "mean", "final", "min", "max")
STEP_METRICS = ("overshoot_pct", "settling_time_s")
EVENT_METRICS = ("event", "no_event")
SAFETY = "safety"                # the built-in invariants (gcs_tools.safety); a table only turns them off
METRICS = VALUE_METRICS + STEP_METRICS + ("converged_within_s",) + EVENT_METRICS + (
    "saturated_samples", "missed_samples", SAFETY)
MEASURED_UNITS = {SAFETY: "violations", "overshoot_pct": "%", "settling_time_s": "s", "converged_within_s": "s",
                  "event": "events", "no_event": "events", "saturated_samples": "samples", "missed_samples": "samples"}
COMMON_KEYS = ("metric", "name", "t_s", "min", "max", "laws")
METRIC_KEYS: dict[str, tuple[str, ...]] = {
    **{m: ("column", "unit") for m in VALUE_METRICS},
    "overshoot_pct": ("column", "unit", "reference", "step_s", "initial"),
    "settling_time_s": ("column", "unit", "reference", "step_s", "initial", "band_pct", "band"),
    "converged_within_s": ("column", "unit", "value", "rel_pct"),
    "event": ("text", "regex"),
    "no_event": ("text", "regex"),
    "saturated_samples": ("column",),
    "missed_samples": (),
    SAFETY: ("off", "reason"),
}
_DIFFERENCE = re.compile(r"^\s*(\w+)\s*-\s*(\w+)\s*$")


class _Table:
    """Reading one raw table, with errors that name the file, the table and the key."""

    def __init__(self, path: str, index: int, raw: dict[str, Any]) -> None:
        self.where, self.raw = f"{path}: [expect #{index}]", raw

    def error(self, key: str, problem: str) -> ExpectationError:
        value = f" = {self.raw[key]!r}" if key in self.raw else ""
        return ExpectationError(f"{self.where} {key}{value}: {problem}")

    def number(self, key: str, default: float | None = None, positive: bool = False) -> float | None:
        v = self.raw.get(key)
        if v is None:
            return default
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.error(key, "expected a finite number")
        if positive and v <= 0:
            raise self.error(key, "expected a number > 0")
        return float(v)

    def string(self, key: str) -> str:
        v = self.raw.get(key, "")
        if not isinstance(v, str):
            raise self.error(key, "expected a string")
        return v

    def column(self, key: str, allowed: Sequence[str] = COLUMNS) -> str:
        name = self.raw.get(key)
        if not isinstance(name, str) or name not in allowed:
            near = difflib.get_close_matches(name, allowed, n=3) if isinstance(name, str) else []
            hint = f"did you mean {', '.join(near)}? " if near else ""
            raise self.error(key, f"not a log column; {hint}allowed: {', '.join(allowed)}")
        return name


def law_of(firmware: Any) -> int:
    """The tilt law (ATT_MODE) a scenario's ``[firmware]`` table selects (the default 0: fixed)."""
    params = firmware.get("params", {}) if isinstance(firmware, dict) else {}
    mode = params.get("ATT_MODE", 0) if isinstance(params, dict) else 0
    return int(mode) if isinstance(mode, (int, float)) and not isinstance(mode, bool) else 0


def applies(table: Any, own_law: int, law: int) -> bool:
    """Whether an ``[[expect]]`` table holds for a flight with tilt law ``law`` of a scenario written
    for ``own_law``: a table with ``laws = [...]`` for the laws it lists, one without for the
    scenario's own law (the paper's figures' numbers are its laws')."""
    laws = table.get("laws") if isinstance(table, dict) else None
    return law == own_law if laws is None else isinstance(laws, list) and law in laws


def with_law(data: dict[str, Any], law: int) -> dict[str, Any]:
    """Scenario file ``data`` flown with tilt law ``law``: ATT_MODE set, the name suffixed with the
    law's name, and only the ``[[expect]]`` tables that hold for it (:func:`applies`)."""
    own = law_of(data.get("firmware"))
    out = dict(data)
    firmware = dict(out.get("firmware", {}))
    firmware["params"] = dict(firmware.get("params", {}), ATT_MODE=law)
    out["firmware"] = firmware
    scenario = dict(out.get("scenario", {}))
    scenario["name"] = f"{scenario.get('name', 'scenario')}-{MODE_NAMES[law]}"
    out["scenario"] = scenario
    out["expect"] = [t for t in out.get("expect", []) if applies(t, own, law) or
                     (isinstance(t, dict) and t.get("metric") == SAFETY)]
    return out


def for_scenario(sc: Scenario, duration_s: float | None = None) -> tuple[Expectation, ...]:
    """The scenario's checked expectations that hold for its own tilt law (:func:`applies`), for a
    flight of ``duration_s`` (default: the scenario's), then the built-in safety invariants
    (:func:`safety_expectations`)."""
    duration_s = sc.duration_s if duration_s is None else duration_s
    own = law_of(sc.firmware)
    found = parse(sc.expect, sc.path, duration_s, sc.sample_period_us)
    tables = [t for t in sc.expect if t.get("metric") != SAFETY]       # parse checked: tables
    return (tuple(e for e, t in zip(found, tables) if applies(t, own, own))
            + safety_expectations(sc, duration_s))


def safety_expectations(sc: Scenario, duration_s: float | None = None) -> tuple[Expectation, ...]:
    """One expectation per invariant of :data:`gcs_tools.safety.INVARIANTS`, over the whole flight:
    0 violations. An invariant the scenario turns off (``[[expect]] metric = "safety"``, ``off``,
    ``reason``) is reported as not checked, with the reason."""
    duration_us = round((sc.duration_s if duration_s is None else duration_s) * 1e6)
    off = safety_off(sc.expect, sc.path)
    cfg = safety.config_for(sc)
    return tuple(Expectation(0, SAFETY, key, "", "", "", 1.0, 0, duration_us, None, 0.0, safety=cfg,
                             text=off.get(key, "")) for key in safety.INVARIANTS)


def safety_off(raw: Any, path: str) -> dict[str, str]:
    """The invariants the scenario's ``metric = "safety"`` tables turn off, with their reasons."""
    out: dict[str, str] = {}
    for i, table in enumerate(raw if isinstance(raw, (list, tuple)) else (), 1):
        if isinstance(table, dict) and table.get("metric") == SAFETY:
            out.update(_safety_table(_Table(path, i, table)))
    return out


def _safety_table(tb: _Table) -> dict[str, str]:
    for key in tb.raw:
        if key not in ("metric",) + METRIC_KEYS[SAFETY]:
            raise ExpectationError(f"{tb.where} unknown key {key!r} for metric safety; allowed: metric, off, reason")
    off = tb.raw.get("off")
    keys = ", ".join(safety.INVARIANTS)
    if not isinstance(off, list) or not off or any(k not in safety.INVARIANTS for k in off):
        raise (tb.error("off", f"expected a list of invariants to turn off, of: {keys}") if "off" in tb.raw else
               ExpectationError(f"{tb.where}: missing key 'off' (the invariants to turn off, of: {keys})"))
    reason = tb.string("reason").strip()
    if not reason:
        raise ExpectationError(f"{tb.where}: missing key 'reason' (why the flight may break these invariants)")
    return {k: reason for k in off}


def parse(raw: Any, path: str, duration_s: float, period_us: int) -> tuple[Expectation, ...]:
    """Check the raw ``[[expect]]`` tables of ``path`` for a flight of ``duration_s``; raise
    :class:`ExpectationError` on the first mistake."""
    if not isinstance(raw, (list, tuple)):
        raise ExpectationError(f"{path}: expect must be an array of tables ([[expect]])")
    out = []
    for i, table in enumerate(raw, 1):
        if not isinstance(table, dict):
            raise ExpectationError(f"{path}: [expect #{i}] must be a table ([[expect]])")
        if table.get("metric") == SAFETY:
            _safety_table(_Table(path, i, table))      # checked here; it only turns invariants off
            continue
        out.append(_parse_one(_Table(path, i, table), i, duration_s, period_us))
    return tuple(out)


def _parse_one(tb: _Table, index: int, duration_s: float, period_us: int) -> Expectation:
    raw = tb.raw
    metric = raw.get("metric")
    if metric not in METRICS:
        raise (tb.error("metric", f"unknown metric; allowed: {', '.join(METRICS)}") if "metric" in raw else
               ExpectationError(f"{tb.where}: missing key 'metric'; allowed: {', '.join(METRICS)}"))
    allowed = COMMON_KEYS + METRIC_KEYS[metric]
    for key in raw:
        if key not in allowed:
            raise ExpectationError(f"{tb.where} unknown key {key!r} for metric {metric}; "
                                   f"allowed: {', '.join(sorted(allowed))}")
    name = tb.string("name")
    laws = raw.get("laws", [0])
    if not isinstance(laws, list) or not laws or any(isinstance(v, bool) or v not in MODE_NAMES for v in laws):
        raise tb.error("laws", f"expected a list of tilt laws (ATT_MODE), of: {', '.join(map(str, MODE_NAMES))}")
    t0_us, t1_us = _window(tb, duration_s, period_us)
    lo, hi = _bounds(tb, metric)
    kw: dict[str, Any] = {}
    column = minus = unit = ""
    scale = 1.0
    if metric == "saturated_samples":
        kw["flags"] = (tb.column("column", LIMIT_COLUMNS),) if "column" in raw else LIMIT_COLUMNS
    elif "column" in METRIC_KEYS[metric]:
        column, minus, base = _signal(tb)
        unit, scale = _unit(tb, column, base, needed=metric in VALUE_METRICS + ("converged_within_s",)
                            or isinstance(raw.get("reference"), (int, float)) or "band" in raw)
        if metric in STEP_METRICS:
            kw.update(_step(tb, metric, base, duration_s))
            if "step_us" in kw and not t0_us <= kw["step_us"] < t1_us:
                raise tb.error("step_s", f"outside the window t_s = [{t0_us / 1e6:g}, {t1_us / 1e6:g}]")
        elif metric == "converged_within_s":
            kw["reference"] = tb.number("value")
            if kw["reference"] is None or kw["reference"] == 0:
                raise (tb.error("value", "expected a number other than 0 (the band is relative to it)") if "value" in raw
                       else ExpectationError(f"{tb.where}: missing key 'value' (the value {column} converges to, in unit)"))
            rel = tb.number("rel_pct", positive=True)
            if rel is None:
                raise ExpectationError(f"{tb.where}: missing key 'rel_pct' (the band, % of value)")
            kw["rel_pct"] = rel
    elif metric in EVENT_METRICS:
        given = [k for k in ("text", "regex") if k in raw]
        if len(given) != 1:
            raise ExpectationError(f"{tb.where}: give exactly one of 'text' (a substring of the STATUSTEXT) "
                                   f"or 'regex' (a regular expression)")
        value = tb.string(given[0])
        if not value:
            raise tb.error(given[0], "expected a non-empty string")
        if given[0] == "regex":
            try:
                re.compile(value)
            except re.error as exc:
                raise tb.error("regex", f"not a regular expression: {exc}") from None
        kw[given[0]] = value
    return Expectation(index, metric, name, column, minus, unit, scale, t0_us, t1_us, lo, hi, **kw)


def _window(tb: _Table, duration_s: float, period_us: int) -> tuple[int, int]:
    flight = f"the flight lasts {duration_s:g} s: allowed 0 <= from < to <= {duration_s:g}"
    v = tb.raw.get("t_s", [0.0, duration_s])
    if (not isinstance(v, list) or len(v) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in v)):
        raise tb.error("t_s", "expected [from, to] in seconds, two numbers")
    t0, t1 = float(v[0]), float(v[1])
    if not 0.0 <= t0 < t1 <= duration_s:
        raise tb.error("t_s", f"window outside the flight; {flight}")
    t0_us, t1_us = round(t0 * 1e6), round(t1 * 1e6)
    if -(-t0_us // period_us) * period_us >= t1_us:
        raise tb.error("t_s", f"no sample in the window (sample period {period_us} us)")
    return t0_us, t1_us


def _bounds(tb: _Table, metric: str) -> tuple[float | None, float | None]:
    lo, hi = tb.number("min"), tb.number("max")
    if metric == "no_event":
        if lo is not None or hi is not None:
            raise ExpectationError(f"{tb.where}: no_event takes no bound (it requires 0 matching events; "
                                   f"use metric = \"event\" with min/max to bound a count)")
        return None, 0.0
    if lo is None and hi is None:
        if metric == "event":
            return 1.0, None                      # seen at least once
        raise ExpectationError(f"{tb.where}: missing bound: give min, max or both (in "
                               f"{MEASURED_UNITS.get(metric, 'the unit')})")
    if lo is not None and hi is not None and lo > hi:
        raise tb.error("min", f"greater than max = {hi:g}")
    return lo, hi


def _signal(tb: _Table) -> tuple[str, str, str]:
    """(column, subtracted column or "", their unit) of ``column = "a"`` or ``"a - b"``."""
    raw = tb.raw.get("column")
    if raw is None:
        raise ExpectationError(f"{tb.where}: missing key 'column' (a log column or \"a - b\"; see docs/expectations.md)")
    m = _DIFFERENCE.match(raw) if isinstance(raw, str) else None
    if m is None:
        column = tb.column("column")
        return column, "", column_unit(column)
    a, b = m.groups()
    for name in (a, b):
        if name not in COLUMNS:
            near = difflib.get_close_matches(name, COLUMNS, n=3)
            hint = f"did you mean {', '.join(near)}? " if near else ""
            raise tb.error("column", f"{name!r} is not a log column; {hint}allowed: {', '.join(COLUMNS)}")
    ua, ub = column_unit(a), column_unit(b)
    if ua != ub:
        raise tb.error("column", f"cannot subtract {b} [{ub}] from {a} [{ua}]: different units")
    return a, b, ua


def _unit(tb: _Table, column: str, base: str, needed: bool) -> tuple[str, float]:
    allowed = CONVERSIONS[base]
    unit = tb.raw.get("unit")
    if unit is None:
        if needed:
            raise ExpectationError(f"{tb.where}: missing key 'unit' (the unit of the values; "
                                   f"{column} is in {base}: allowed {', '.join(allowed)})")
        return "", 1.0
    if unit not in allowed:
        raise tb.error("unit", f"{column} is in {base}; allowed: {', '.join(allowed)}")
    return unit, allowed[unit]


def _step(tb: _Table, metric: str, base: str, duration_s: float) -> dict[str, Any]:
    raw, kw = tb.raw, dict[str, Any]()
    ref = raw.get("reference")
    if isinstance(ref, str):
        kw["reference_column"] = tb.column("reference")
        if column_unit(ref) != base:
            raise tb.error("reference", f"{ref} is in {column_unit(ref)}, the column in {base}")
        for key in ("step_s", "initial"):
            if key in raw:
                raise tb.error(key, "only with a numeric reference (the steps of a reference column are found in it)")
    elif ref is None:
        raise ExpectationError(f"{tb.where}: missing key 'reference' (the step's target value in unit, "
                               f"with step_s, or a reference column whose changes are the steps)")
    else:
        kw["reference"] = tb.number("reference")
        kw["initial"] = tb.number("initial", 0.0)
        step = tb.number("step_s")
        if step is None:
            raise ExpectationError(f"{tb.where}: missing key 'step_s' (the time of the step to reference)")
        if not 0.0 <= step < duration_s:
            raise tb.error("step_s", f"outside the flight (0 <= step_s < {duration_s:g})")
        if kw["reference"] == kw["initial"]:
            raise tb.error("reference", f"equals initial = {kw['initial']:g}: no step")
        kw["step_us"] = round(step * 1e6)
    if metric == "settling_time_s":
        given = [k for k in ("band_pct", "band") if k in raw]
        if len(given) != 1:
            raise ExpectationError(f"{tb.where}: give exactly one of 'band_pct' (% of the step) or 'band' (in unit)")
        kw[given[0]] = tb.number(given[0], positive=True)
    return kw


# ---------------------------------------------------------------- evaluation

class _Unmeasurable(Exception):
    """The value cannot be measured on this log (the message says why)."""


def evaluate(expectations: Sequence[Expectation], data: FlightData, period_us: int) -> list[Result]:
    """Each expectation measured on the flight ``data`` (sample period ``period_us``)."""
    return [evaluate_one(e, data, period_us) for e in expectations]


def evaluate_one(e: Expectation, data: FlightData, period_us: int) -> Result:
    try:
        if data.time_us.size == 0:
            raise _Unmeasurable("the log has no records")
        if data.time_us[-1] < e.t1_us - period_us:
            raise _Unmeasurable(f"the log ends at {data.time_us[-1] / 1e6:g} s, before the window's end "
                                f"{e.t1_us / 1e6:g} s")
        missing = [c for c in (e.column, e.minus, e.reference_column) if c and c not in data.columns]
        if missing:
            raise _Unmeasurable(f"the log has no column {', '.join(missing)} (the estimation columns are "
                                f"logged only with EST_SOURCE 1)")
        value, detail = _MEASURE[e.metric](e, data, period_us)
    except _Unmeasurable as exc:
        return Result(e.description, math.nan, e.measured_unit, e.bound, False, str(exc))
    passed = (e.lo is None or value >= e.lo) and (e.hi is None or value <= e.hi)
    reason = detail
    if not passed:
        side = (f"below the minimum {e.lo:g}" if e.lo is not None and not value >= e.lo
                else f"above the maximum {e.hi:g}")
        reason = side + (f" ({detail})" if detail else "")
    return Result(e.description, value, e.measured_unit, e.bound, passed, reason)


def _mask(e: Expectation, data: FlightData) -> np.ndarray:
    return (data.time_us >= e.t0_us) & (data.time_us < e.t1_us)


def _column(data: FlightData, name: str) -> np.ndarray:
    if name not in data.columns:
        why = (" (the onboard estimate's columns: a flight with EST_SOURCE 1)" if name in ESTIMATION_COLUMNS
               else " (a log written before that array existed)")
        raise _Unmeasurable(f"the log has no column {name}{why}")
    return data[name]


def _values(e: Expectation, data: FlightData, column: str = "") -> np.ndarray:
    """The signal (or ``column``) over the whole flight, in the expectation's unit."""
    if column:
        return _column(data, column) * e.scale
    x = _column(data, e.column)
    if e.minus:
        x = x - _column(data, e.minus)
        if column_unit(e.column) == "rad":          # an angle error: wrapped to [-pi, pi)
            x = (x + math.pi) % (2 * math.pi) - math.pi
    return x * e.scale


def _finite(x: np.ndarray, what: str) -> np.ndarray:
    if x.size == 0:
        raise _Unmeasurable("no samples in the window")
    bad = int(np.count_nonzero(~np.isfinite(x)))
    if bad:
        raise _Unmeasurable(f"{bad} of {x.size} samples of {what} in the window are NaN "
                            f"(a reference that is not controlled in that mode?)")
    return x


def _value_metric(e: Expectation, data: FlightData, period_us: int) -> tuple[float, str]:
    m = _mask(e, data)
    x, t = _finite(_values(e, data)[m], e.column), data.time_us[m] / 1e6
    if e.metric == "rms":
        return float(np.sqrt(np.mean(x * x))), ""
    if e.metric == "mean":
        return float(np.mean(x)), ""
    if e.metric == "final":
        return float(x[-1]), f"at {t[-1]:g} s"
    if e.metric == "max_abs":
        k = int(np.argmax(np.abs(x)))
        return float(abs(x[k])), f"at {t[k]:g} s"
    k = int(np.argmin(x) if e.metric == "min" else np.argmax(x))
    return float(x[k]), f"at {t[k]:g} s"


class _Step(NamedTuple):
    start: int                       # first sample of the response
    stop: int                        # one past its last sample
    initial: float
    target: float
    time_us: int                     # when the step happened


def _steps(e: Expectation, data: FlightData) -> list[_Step]:
    tus = data.time_us
    in_window = np.flatnonzero(_mask(e, data))
    end = int(in_window[-1]) + 1 if in_window.size else 0
    if not e.reference_column:
        start = int(np.searchsorted(tus, max(e.step_us, e.t0_us)))
        assert e.reference is not None
        return [_Step(start, end, e.initial, e.reference, e.step_us)] if start < end else []
    r = _values(e, data, e.reference_column)
    _finite(r[in_window], e.reference_column)
    changes = np.flatnonzero(r[1:] != r[:-1]) + 1
    steps = []
    for j, k in enumerate(changes):
        if e.t0_us <= tus[k] < e.t1_us:
            stop = min(int(changes[j + 1]) if j + 1 < changes.size else end, end)
            steps.append(_Step(int(k), stop, float(r[k - 1]), float(r[k]), int(tus[k])))
    return steps


def _step_metric(e: Expectation, data: FlightData, period_us: int) -> tuple[float, str]:
    steps = _steps(e, data)
    if not steps:
        raise _Unmeasurable("no step in the window" + (f" ({e.reference_column} is constant there)"
                                                      if e.reference_column else ""))
    y = _values(e, data)
    values = []
    for s in steps:
        seg = _finite(y[s.start:s.stop], e.column)
        size = s.target - s.initial
        if e.metric == "overshoot_pct":
            values.append(float(np.max((seg - s.target) * np.sign(size)) / abs(size) * 100.0))
            continue
        band = e.band if e.band is not None else (e.band_pct or 0.0) / 100.0 * abs(size)
        outside = np.flatnonzero(np.abs(seg - s.target) > band)
        if outside.size and outside[-1] == seg.size - 1:
            values.append(math.inf)              # still outside the band when the response ends
        else:
            first_in = s.start + (int(outside[-1]) + 1 if outside.size else 0)
            values.append((int(data.time_us[first_in]) - s.time_us) / 1e6)
    k = _worst(values, e.lo, e.hi)
    u = e.measured_unit
    if len(steps) == 1:
        detail = f"step at {steps[0].time_us / 1e6:g} s"
    else:
        detail = f"worst of {len(steps)} steps, at {steps[k].time_us / 1e6:g} s; all {min(values):.4g}..{max(values):.4g} {u}"
    if math.isinf(values[k]):
        detail = f"not settled within the band before the response ends; {detail}"
    return values[k], detail


def _worst(values: list[float], lo: float | None, hi: float | None) -> int:
    """Index of the value with the least margin to the bounds (the one the report shows)."""
    def margin(v: float) -> float:
        return min(v - lo if lo is not None else math.inf, hi - v if hi is not None else math.inf)
    return min(range(len(values)), key=lambda i: margin(values[i]))


def _converged(e: Expectation, data: FlightData, period_us: int) -> tuple[float, str]:
    m = _mask(e, data)
    x, tus = _finite(_values(e, data)[m], e.column), data.time_us[m]
    assert e.reference is not None
    outside = np.flatnonzero(np.abs(x / e.reference - 1.0) > e.rel_pct / 100.0)
    if outside.size and outside[-1] == x.size - 1:
        return math.inf, f"outside the band at the window's end ({x[-1]:.4g} {e.unit})"
    first_in = int(outside[-1]) + 1 if outside.size else 0
    return (int(tus[first_in]) - e.t0_us) / 1e6, f"within the band from {tus[first_in] / 1e6:g} s on"


def _matches(e: Expectation, text: str) -> bool:
    return e.text in text if e.text else re.search(e.regex, text) is not None


def _events(e: Expectation, data: FlightData, period_us: int) -> tuple[float, str]:
    """STATUSTEXTs with their chunks joined (a long text matches whole), at the time of their first chunk."""
    hits = [(m.time_us, m.text) for m in data.statustexts if e.t0_us <= m.time_us < e.t1_us and _matches(e, m.text)]
    detail = f"first {hits[0][1]!r} at {hits[0][0] / 1e6:g} s" if hits else ""
    return float(len(hits)), detail


def _safety(e: Expectation, data: FlightData, period_us: int) -> tuple[float, str]:
    """The invariant ``e.name`` on the whole flight: its violations, the first few in the reason."""
    if e.text:
        return 0.0, f"not checked: {e.text}"
    assert e.safety is not None
    found = safety.INVARIANTS[e.name].check(data, e.safety)
    shown = "; ".join(str(v) for v in found[:SAFETY_SHOWN])
    return float(len(found)), shown + (f"; and {len(found) - SAFETY_SHOWN} more" if len(found) > SAFETY_SHOWN else "")


SAFETY_SHOWN = 3                     # violations named in a result's reason


def _saturated(e: Expectation, data: FlightData, period_us: int) -> tuple[float, str]:
    m = _mask(e, data)
    sat = np.zeros(int(np.count_nonzero(m)), dtype=bool)
    for flag in e.flags:
        sat |= data[flag][m] != 0
    hit = np.flatnonzero(sat)
    return float(hit.size), (f"first at {data.time_us[m][hit[0]] / 1e6:g} s" if hit.size else "")


def _missed(e: Expectation, data: FlightData, period_us: int) -> tuple[float, str]:
    tus = data.time_us[_mask(e, data)]
    if tus.size == 0:
        raise _Unmeasurable("no samples in the window")
    leading = int(tus[0] - e.t0_us) // period_us          # the window began before the first sample
    gaps = np.diff(tus)
    missed = leading + int(np.maximum(np.rint(gaps / period_us).astype(np.int64) - 1, 0).sum())
    if not missed:
        return 0.0, ""
    if gaps.size == 0 or leading * period_us >= gaps.max():
        return float(missed), f"the first sample in the window is at {tus[0] / 1e6:g} s"
    k = int(np.argmax(gaps))
    return float(missed), f"largest gap {int(gaps[k])} us, after {tus[k] / 1e6:g} s"


_MEASURE: dict[str, Callable[[Expectation, FlightData, int], tuple[float, str]]] = {
    **{m: _value_metric for m in VALUE_METRICS},
    **{m: _step_metric for m in STEP_METRICS},
    "converged_within_s": _converged,
    **{m: _events for m in EVENT_METRICS},
    "saturated_samples": _saturated,
    "missed_samples": _missed,
    SAFETY: _safety,
}
assert set(_MEASURE) == set(METRICS) == set(METRIC_KEYS)
assert all(column_unit(c) in CONVERSIONS for c in COLUMNS)
