"""Campaign files: a base scenario, the axes to vary, the metrics to record (pure: no clocks, no flights).

A campaign (``quadsitl sweep CAMPAIGN.toml``) is a base scenario and axes over any of its keys::

    [campaign]
    name = "inertia_ratio"
    scenario = "fig7"                 # a shipped scenario or a file (relative to this one)
    repeats = 5                       # runs per point: scenario.seed = the point's seed + 0..4

    [base]                            # optional: scenario keys set on top of the base (same sections)
    scenario = { duration_s = 12.0 }

    [[axes]]                          # a grid axis: values, or a range
    name = "inertia_ratio"
    keys = ["plant.jx_kg_m2", "plant.jy_kg_m2"]
    scale = [0.01, 0.01]              # each key = scale * axis value
    values = [0.5, 1.0, 2.0, 4.0, 6.0]

    [[axes]]
    key = "firmware.params.ATT_MODE"
    values = [0, 1, 2]

    [[random]]                        # Monte-Carlo: `samples` draws per grid point
    key = "sensors.gyro_noise_rad_s"
    distribution = "uniform"
    low = 0.0
    high = 0.005

    [[metrics]]                       # the keys of an [[expect]] table (docs/expectations.md),
    metric = "overshoot_pct"          # the bound optional: with one, it decides pass/fail
    column = "roll_rad"
    reference = "roll_ref_rad"
    t_s = [6.0, 12.0]
    max = 20.0

A key is a dotted path into the scenario file: ``section.key``, ``firmware.params.NAME``, and a
number is a 1-based index into an array: ``events.2.t_s`` (the second ``[[events]]`` table),
``initial.position_m.3``. :func:`load` checks everything before anything flies: unknown
keys, every value of every axis and every random draw applied alone to the base scenario and
checked as the plant and the firmware check a scenario file (:func:`gcs_tools.run.validate`), empty
grids, distributions without a seed, and the metrics against the log columns
(:mod:`gcs_tools.expectations`); a mistake raises :class:`CampaignError` naming the file, the table
and the key. :func:`runs` expands the campaign into :class:`Run` records in a fixed order, and
:func:`scenario_data` gives the scenario of one run: every run is determined by its point and seed.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any, Iterator, NamedTuple, Sequence

import numpy as np

from fc_firmware.control import tilt_axis
from fc_firmware.parameters.config import ConfigError
from simlink import tables, textfile
from sitl_plant import scenario as scenario_mod

from gcs_tools import expectations as ex
from gcs_tools.logread import FlightData


class CampaignError(tables.TableError):
    """A campaign file that cannot be run; the message names the file, the table, the key."""


CAMPAIGN_KEYS = ("name", "description", "scenario", "repeats", "samples", "seed", "timeout_s", "retries")
AXIS_KEYS = ("name", "key", "keys", "scale", "values", "range")
RANGE_KEYS = ("start", "stop", "num", "step", "log")
DISTRIBUTION_KEYS = ("low", "high", "mean", "std", "values")
RANDOM_KEYS = ("name", "key", "keys", "scale", "distribution", "seed") + DISTRIBUTION_KEYS
DISTRIBUTIONS = {                # name: the keys it takes
    "uniform": ("low", "high"),
    "loguniform": ("low", "high"),
    "normal": ("mean", "std"),
    "integers": ("low", "high"),  # low..high inclusive
    "choice": ("values",),
}
SECTIONS = ("campaign", "base", "axes", "random", "metrics")
DEFAULT_TIMEOUT_S = 600.0        # wall clock per run
DEFAULT_RETRIES = 2              # resubmissions of a run whose worker failed (not of a run that failed)
MAX_RANGE_POINTS = 100_000
SEED_KEY = "scenario.seed"
#: the controller modes (ATT_MODE) by value, for tables and plots
MODE_NAMES = tilt_axis.MODE_NAMES
MODE_KEY = "firmware.params.ATT_MODE"


class Axis(NamedTuple):
    """One axis: its values set ``keys`` (each ``scale * value``). Random axes have ``values`` ()."""

    name: str
    keys: tuple[str, ...]
    scale: tuple[float, ...]
    values: tuple[Any, ...] = ()          # grid axis
    distribution: str = ""                # random axis
    params: tuple[tuple[str, Any], ...] = ()
    seed: int = 0

    @property
    def random(self) -> bool:
        return bool(self.distribution)

    @property
    def replicate(self) -> bool:
        """An axis over the noise seed only: its points are repeats of the others, not a variable to plot."""
        return self.keys == (SEED_KEY,)

    @property
    def is_mode(self) -> bool:
        return self.keys == (MODE_KEY,)


class Metric(NamedTuple):
    """One recorded value: an expectation of :mod:`gcs_tools.expectations` (bounded or not)."""

    name: str                             # its results column
    expectation: ex.Expectation
    bounded: bool                         # with a bound: it decides the run's pass/fail

    @property
    def unit(self) -> str:
        return self.expectation.measured_unit


class Campaign(NamedTuple):
    path: str
    name: str
    description: str
    scenario_path: str                    # the base scenario file
    base: dict[str, Any]                  # the base scenario's data, [base] applied, [[expect]] removed
    axes: tuple[Axis, ...]                # grid axes, then random axes
    samples: int                          # random draws per grid point (1 without random axes)
    repeats: int
    metrics: tuple[Metric, ...]
    timeout_s: float
    retries: int
    period_us: int
    fingerprint: str                      # of the campaign file and the base scenario file

    @property
    def grid(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if not a.random)

    @property
    def points(self) -> int:
        return math.prod(len(a.values) for a in self.grid) * self.samples

    @property
    def total(self) -> int:
        return self.points * self.repeats


class Run(NamedTuple):
    """One flight of a campaign: its point, repeat, noise seed and axis values (in ``Campaign.axes`` order)."""

    run_id: int
    point: int
    repeat: int
    seed: int
    values: tuple[Any, ...]


# ---------------------------------------------------------------- keys of a scenario

def split_key(key: str) -> list[str | int]:
    """``"events.2.t_s"`` -> ``["events", 1, "t_s"]`` (numbers: 1-based in the file, 0-based here)."""
    parts: list[str | int] = []
    for part in key.split("."):
        if not part:
            raise ValueError(f"{key!r}: empty part (expected section.key, e.g. plant.jx_kg_m2)")
        if part.isdigit():
            if int(part) < 1:
                raise ValueError(f"{key!r}: array indices start at 1")
            parts.append(int(part) - 1)
        else:
            parts.append(part)
    if len(parts) < 2 or not isinstance(parts[0], str):
        raise ValueError(f"{key!r}: expected section.key (e.g. plant.jx_kg_m2, firmware.params.ATT_MODE, events.1.t_s)")
    return parts


def set_key(data: dict[str, Any], key: str, value: Any) -> None:
    """Set dotted ``key`` in scenario ``data`` (tables are created; array entries must exist)."""
    parts = split_key(key)
    node: Any = data
    for i, part in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        where = ".".join(str(p + 1 if isinstance(p, int) else p) for p in parts[:i + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                n = len(node) if isinstance(node, list) else 0
                raise ValueError(f"{key!r}: {where} does not exist (the base scenario has {n} entries there)")
            node = node[part]
        else:
            if not isinstance(node, dict):
                raise ValueError(f"{key!r}: {where} is not a table")
            if part not in node:
                if isinstance(nxt, int):
                    raise ValueError(f"{key!r}: the base scenario has no {where}")
                node[part] = {}
            node = node[part]
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ValueError(f"{key!r}: index {last + 1} does not exist in the base scenario")
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ValueError(f"{key!r}: not a table")


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with the tables of ``over`` merged in key by key (arrays and values replaced)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


# ---------------------------------------------------------------- TOML out

def _toml_key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dumps(data: dict[str, Any]) -> str:
    """``data`` (what :func:`tomllib.loads` gives) as TOML text: ``tomllib.loads(dumps(d)) == d``."""
    lines: list[str] = []

    def table(d: dict[str, Any], prefix: str, header: str | None) -> None:
        if header is not None:
            lines.append(header)
        subs = []
        for k, v in d.items():
            if isinstance(v, dict) or _is_table_array(v):
                subs.append((k, v))
            else:
                lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in subs:
            name = f"{prefix}{_toml_key(k)}"
            if isinstance(v, dict):
                table(v, name + ".", f"[{name}]")
            else:
                for item in v:
                    table(item, name + ".", f"[[{name}]]")

    table(data, "", None)
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- reading a campaign

class _Where:
    def __init__(self, path: str, section: str) -> None:
        self.path, self.section = path, section

    def __str__(self) -> str:
        return f"{self.path}: [{self.section}]"

    def error(self, msg: str) -> CampaignError:
        return CampaignError(f"{self} {msg}")


def _table(where: _Where, raw: Any, allowed: Sequence[str]) -> dict[str, Any]:
    return tables.table(str(where), raw, allowed, CampaignError)


def _number(where: _Where, raw: dict[str, Any], key: str, integer: bool = False, positive: bool = False,
            default: Any = None) -> Any:
    v = raw.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise where.error(f"{key} = {v!r}: expected a finite number")
    if integer and not isinstance(v, int):
        raise where.error(f"{key} = {v!r}: expected an integer")
    if positive and v <= 0:
        raise where.error(f"{key} = {v!r}: expected a number > 0")
    return v


def _seed(where: _Where, v: Any, key: str = "seed") -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise where.error(f"{key} = {v!r}: expected an integer >= 0")
    return v


def _keys(where: _Where, raw: dict[str, Any]) -> tuple[tuple[str, ...], tuple[float, ...]]:
    if ("key" in raw) == ("keys" in raw):
        raise where.error("give exactly one of 'key' (a scenario key, e.g. plant.jx_kg_m2) or 'keys' (a list of them)")
    keys = [raw["key"]] if "key" in raw else raw["keys"]
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) for k in keys):
        raise where.error(f"keys = {keys!r}: expected a non-empty list of scenario keys")
    for k in keys:
        try:
            split_key(k)
        except ValueError as exc:
            raise where.error(f"key {exc}") from None
    scale = raw.get("scale", [1.0] * len(keys))
    if not isinstance(scale, list):
        scale = [scale]
    if len(scale) != len(keys) or any(isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s)
                                      for s in scale):
        raise where.error(f"scale = {raw.get('scale')!r}: expected {len(keys)} finite number(s), one per key")
    return tuple(keys), tuple(float(s) for s in scale)


def _grid_values(where: _Where, raw: dict[str, Any]) -> tuple[Any, ...]:
    if ("values" in raw) == ("range" in raw):
        raise where.error("give exactly one of 'values' (a list) or 'range' ({start, stop, num} or {start, stop, step})")
    if "values" in raw:
        values = raw["values"]
        if not isinstance(values, list):
            raise where.error(f"values = {values!r}: expected a list")
        if not values:
            raise where.error("values = []: an empty grid (an axis needs at least one value)")
        return tuple(values)
    rng = _table(_Where(where.path, f"{where.section} range"), raw["range"], RANGE_KEYS)
    rw = _Where(where.path, f"{where.section} range")
    start, stop = _number(rw, rng, "start"), _number(rw, rng, "stop")
    if start is None or stop is None:
        raise rw.error("needs start and stop")
    log = rng.get("log", False)
    if not isinstance(log, bool):
        raise rw.error(f"log = {log!r}: expected true or false")
    if ("num" in rng) == ("step" in rng):
        raise rw.error("give exactly one of 'num' (points, ends included) or 'step'")
    if "num" in rng:
        num = _number(rw, rng, "num", integer=True)
        if num < 1:
            raise rw.error(f"num = {num}: an empty grid (at least 1 point)")
        if num > MAX_RANGE_POINTS:
            raise rw.error(f"num = {num}: more than {MAX_RANGE_POINTS} points")
        if log:
            if start <= 0 or stop <= 0:
                raise rw.error("log = true needs start > 0 and stop > 0")
            return tuple(float(x) for x in np.geomspace(start, stop, num))
        return tuple(float(x) for x in np.linspace(start, stop, num))
    step = _number(rw, rng, "step", positive=True)
    if log:
        raise rw.error("log = true takes num, not step")
    n = math.floor((stop - start) / step + 1e-9) + 1
    if n < 1:
        raise rw.error(f"start = {start:g} > stop = {stop:g}: an empty grid")
    if n > MAX_RANGE_POINTS:
        raise rw.error(f"{n} points: more than {MAX_RANGE_POINTS}")
    integer = all(isinstance(v, int) for v in (start, stop, step))
    return tuple(start + i * step if integer else float(start + i * step) for i in range(n))


def _random_axis(where: _Where, raw: dict[str, Any], name: str, keys: tuple[str, ...], scale: tuple[float, ...],
                 campaign_seed: int | None) -> Axis:
    dist = raw.get("distribution")
    if dist not in DISTRIBUTIONS:
        raise where.error(f"distribution = {dist!r}: expected one of {', '.join(DISTRIBUTIONS)}")
    for k in DISTRIBUTION_KEYS:
        if k in raw and k not in DISTRIBUTIONS[dist]:
            raise where.error(f"{k!r} does not belong to distribution {dist!r} (it takes {', '.join(DISTRIBUTIONS[dist])})")
    if "seed" in raw:
        seed = _seed(where, raw["seed"])
    elif campaign_seed is not None:
        seed = campaign_seed
    else:
        raise where.error(f"distribution {dist!r} without a seed: give seed here or in [campaign] "
                          "(the draws must be the same every time the campaign is run)")
    params: dict[str, Any] = {}
    if dist == "choice":
        values = raw.get("values")
        if not isinstance(values, list) or not values:
            raise where.error(f"values = {values!r}: choice needs a non-empty list")
        params["values"] = values
    else:
        for k in DISTRIBUTIONS[dist]:
            v = _number(where, raw, k, integer=dist == "integers")
            if v is None:
                raise where.error(f"distribution {dist!r} needs {', '.join(DISTRIBUTIONS[dist])}")
            params[k] = v
        if dist in ("uniform", "loguniform", "integers") and not params["low"] < params["high"] + (dist == "integers"):
            raise where.error(f"low = {params['low']!r} must be below high = {params['high']!r}")
        if dist == "loguniform" and params["low"] <= 0:
            raise where.error("loguniform needs low > 0")
        if dist == "normal" and params["std"] <= 0:
            raise where.error(f"std = {params['std']!r}: expected > 0")
    return Axis(name, keys, scale, (), dist, tuple(params.items()), seed)


def draw(axis: Axis, sample: int) -> Any:
    """Random axis ``axis``'s value for draw ``sample``: a function of (seed, sample) alone, so
    more samples keep the earlier draws."""
    rng = np.random.default_rng([axis.seed, sample])
    p = dict(axis.params)
    if axis.distribution == "uniform":
        return float(rng.uniform(p["low"], p["high"]))
    if axis.distribution == "loguniform":
        return float(math.exp(rng.uniform(math.log(p["low"]), math.log(p["high"]))))
    if axis.distribution == "normal":
        return float(rng.normal(p["mean"], p["std"]))
    if axis.distribution == "integers":
        return int(rng.integers(p["low"], p["high"], endpoint=True))
    return p["values"][int(rng.integers(len(p["values"])))]


def _metrics(path: str, raw: Any, duration_s: float, period_us: int) -> tuple[Metric, ...]:
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        raise CampaignError(f"{path}: metrics must be an array of tables ([[metrics]])")
    out: list[Metric] = []
    for i, table in enumerate(raw, 1):
        bounded = "min" in table or "max" in table or table.get("metric") == "no_event"
        # an unbounded metric is measured with a bound no value reaches; its pass/fail is not used
        parsed_table = table if bounded else {**table, "max": sys.float_info.max}
        try:
            (e,) = ex.parse([parsed_table], path, duration_s, period_us)
        except ex.ExpectationError as exc:
            raise CampaignError(str(exc).replace("[expect #1]", f"[metrics #{i}]")) from None
        name = table.get("name") or _metric_name(e)
        if any(m.name == name for m in out):
            raise CampaignError(f"{path}: [metrics #{i}] name {name!r} is used twice (give each metric a name)")
        out.append(Metric(name, e._replace(number=i), bounded))
    return tuple(out)


def _metric_name(e: ex.Expectation) -> str:
    signal = e.column + (f"_minus_{e.minus}" if e.minus else "")
    return "_".join(p for p in (e.metric, signal, e.text.replace(" ", "_") if e.text else "") if p)


def shipped() -> list[str]:
    """The shipped campaigns' names (``sitl_plant/scenarios/campaigns/*.toml``, package data)."""
    return sorted(f.stem for f in (scenario_mod.shipped_dir() / "campaigns").glob("*.toml"))


def resolve(name: str | Path) -> Path:
    """A campaign file: ``name`` itself if it is a file, else the shipped campaign of that name."""
    p = Path(name)
    if p.is_file():
        return p
    stem = p.name.removesuffix(".toml")
    if p.name == str(name) and stem in shipped():
        return scenario_mod.shipped_dir() / "campaigns" / f"{stem}.toml"
    raise CampaignError(f"{name}: no such file, nor a shipped campaign ({', '.join(shipped())})")


def load(path: str | Path) -> Campaign:
    """Read and check a campaign file (see the module docstring); raise :class:`CampaignError`."""
    path = str(path)
    raw_bytes = textfile.read_bytes(path, "campaign file", CampaignError, textfile.MAX_TOML_BYTES)
    data = textfile.toml_of(raw_bytes, path, "campaign file", CampaignError)
    for section in data:
        if section not in SECTIONS:
            raise CampaignError(f"{path}: unknown section [{section}]; allowed: {', '.join(SECTIONS)}")
    cw = _Where(path, "campaign")
    camp = _table(cw, data.get("campaign", {}), CAMPAIGN_KEYS)
    if "scenario" not in camp:
        raise cw.error("missing key 'scenario' (the base scenario: a shipped name such as fig7, or a file)")
    scen = camp["scenario"]
    if not isinstance(scen, str):
        raise cw.error(f"scenario = {scen!r}: expected a shipped scenario name or a file")
    near = Path(path).parent / scen
    try:
        scenario_path = near if near.is_file() else scenario_mod.resolve(scen)
        scenario_file = str(scenario_path)
        scenario_bytes = textfile.read_bytes(scenario_file, "scenario file", scenario_mod.ScenarioError,
                                             textfile.MAX_TOML_BYTES)
        base_raw = textfile.toml_of(scenario_bytes, scenario_file, "scenario file", scenario_mod.ScenarioError)
    except scenario_mod.ScenarioError as exc:
        raise cw.error(f"scenario: {exc}") from None
    base_over = data.get("base", {})
    if not isinstance(base_over, dict):
        raise CampaignError(f"{path}: [base] must be a table (scenario sections)")
    base = merge(base_raw, base_over)
    base.pop("expect", None)               # the campaign's metrics judge its runs
    label = f"{path}: base scenario {scenario_path}" + (" with [base]" if base_over else "")
    _check_scenario(base, label)
    sc = scenario_mod.parse(base, label)
    seed = camp.get("seed")
    if seed is not None:
        seed = _seed(cw, seed)
    repeats = _number(cw, camp, "repeats", integer=True, positive=True, default=1)
    samples = _number(cw, camp, "samples", integer=True, positive=True)
    timeout_s = float(_number(cw, camp, "timeout_s", positive=True, default=DEFAULT_TIMEOUT_S))
    retries = _number(cw, camp, "retries", integer=True, default=DEFAULT_RETRIES)
    if retries < 0:
        raise cw.error(f"retries = {retries}: expected >= 0")
    for k in ("name", "description"):
        if not isinstance(camp.get(k, ""), str):
            raise cw.error(f"{k} = {camp[k]!r}: expected a string")

    axes: list[Axis] = []
    for section, raws in (("axes", data.get("axes", [])), ("random", data.get("random", []))):
        if not isinstance(raws, list):
            raise CampaignError(f"{path}: {section} must be an array of tables ([[{section}]])")
        for i, raw in enumerate(raws, 1):
            where = _Where(path, f"{section} #{i}")
            _table(where, raw, AXIS_KEYS if section == "axes" else RANDOM_KEYS)
            keys, scale = _keys(where, raw)
            name = raw.get("name", keys[0].split(".")[-1] if len(keys) == 1 else None)
            if not isinstance(name, str) or not name:
                raise where.error("name: give the axis a name (it has several keys)")
            if any(a.name == name for a in axes):
                raise where.error(f"name {name!r} is used by another axis")
            for k in keys:
                other = next((a for a in axes if k in a.keys), None)
                if other is not None:
                    raise where.error(f"key {k!r} is already varied by axis {other.name!r}")
            if section == "axes":
                axes.append(Axis(name, keys, scale, _grid_values(where, raw)))
            else:
                axes.append(_random_axis(where, raw, name, keys, scale, seed))
    if not any(a.random for a in axes):
        if samples not in (None, 1):
            raise cw.error(f"samples = {samples}: only with [[random]] axes")
        samples = 1
    elif samples is None:
        raise cw.error("missing key 'samples' (random draws per grid point) for the [[random]] axes")
    if repeats > 1 and any(SEED_KEY in a.keys for a in axes):
        raise cw.error(f"repeats = {repeats} and an axis on {SEED_KEY}: use one or the other "
                       "(repeats set scenario.seed to the point's seed + 0, 1, ...)")
    metrics = _metrics(path, data.get("metrics", []), sc.duration_s, sc.sample_period_us)
    fingerprint = hashlib.sha256(raw_bytes + b"\0" + scenario_bytes).hexdigest()
    name = camp.get("name", Path(path).stem)
    if not name or not all(ch.isalnum() or ch in "_-." for ch in name):
        raise cw.error(f"name = {name!r}: letters, digits, '_', '-', '.' only (it names files)")
    campaign = Campaign(path, name, camp.get("description", ""), str(scenario_path),
                        base, tuple(axes), samples, repeats, metrics, timeout_s, retries, sc.sample_period_us,
                        fingerprint)
    taken = [n for n, _ in FIXED_FRONT + FIXED_BACK]
    for n in [a.name for a in axes] + [m.name for m in metrics]:
        if n in taken:
            raise CampaignError(f"{path}: the name {n!r} is used twice among the results columns "
                                f"(axes, metrics and {', '.join(x for x, _ in FIXED_FRONT + FIXED_BACK)})")
        taken.append(n)
    _check_axes(campaign)
    return campaign


#: the results columns around the axes and metrics: (name, type)
FIXED_FRONT = (("run_id", "int"), ("point", "int"), ("repeat", "int"), ("seed", "int"))
FIXED_BACK = (("passed", "bool"), ("failed", "str"), ("error", "str"), ("wall_s", "float"), ("sim_s", "float"),
              ("worker", "str"))


def axis_type(axis: Axis) -> str:
    """The results column type of an axis: int, float, str or json (a list)."""
    if axis.random:
        if axis.distribution == "integers":
            return "int"
        if axis.distribution != "choice":
            return "float"
        values: Sequence[Any] = dict(axis.params)["values"]
    else:
        values = axis.values
    if any(isinstance(v, list) for v in values):
        return "json"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(isinstance(v, (int, float)) for v in values):
        return "float"
    return "str"


def columns(c: Campaign) -> list[tuple[str, str]]:
    """The results columns (name, type): one row per run."""
    return ([*FIXED_FRONT] + [(a.name, axis_type(a)) for a in c.axes] + [(m.name, "float") for m in c.metrics]
            + [*FIXED_BACK])


def _check_scenario(data: dict[str, Any], label: str) -> None:
    """``data`` checked as a scenario file on both sides (plant and firmware), errors naming ``label``."""
    from gcs_tools.run import validate       # the check `quadsitl run` makes (it imports the firmware's table)
    with tempfile.TemporaryDirectory(prefix="quadsitl-campaign-") as tmp:
        f = Path(tmp) / "point.toml"
        f.write_text(dumps(data))
        try:
            validate(f)
        except (scenario_mod.ScenarioError, ConfigError) as exc:
            raise CampaignError(str(exc).replace(str(f), label)) from None


def _check_axes(c: Campaign) -> None:
    """Every value of every grid axis, and every random draw, applied alone to the base and checked."""
    for axis in c.axes:
        values = axis.values if not axis.random else tuple(draw(axis, s) for s in range(c.samples))
        seen: set[str] = set()
        for v in values:
            if not _plain(v):
                raise CampaignError(f"{c.path}: axis {axis.name!r} value {v!r}: expected a number, string or list of numbers")
            token = json.dumps(v)
            if token in seen:
                if not axis.random:
                    raise CampaignError(f"{c.path}: axis {axis.name!r} has the value {v!r} twice")
                continue
            seen.add(token)
            data = copy.deepcopy(c.base)
            try:
                for key, scale in zip(axis.keys, axis.scale):
                    set_key(data, key, _scaled(v, scale))
            except (ValueError, TypeError) as exc:
                raise CampaignError(f"{c.path}: axis {axis.name!r}: {exc}") from None
            _check_scenario(data, f"{c.path}: axis {axis.name!r} = {v!r}")


def _plain(v: Any) -> bool:
    """A value an axis may take: a number, a string, or a list of numbers."""
    if isinstance(v, list):
        return all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
    return isinstance(v, (int, float, str)) and not isinstance(v, bool)


def _scaled(v: Any, scale: float) -> Any:
    if scale == 1.0:
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(f"value {v!r} cannot be scaled (scale = {scale:g}): only numbers")
    return float(v * scale)


# ---------------------------------------------------------------- expanding it

def runs(c: Campaign) -> Iterator[Run]:
    """Every run of ``c``, ``run_id`` 0, 1, ...: grid points in order (the last axis fastest), each
    with ``samples`` random draws, each with ``repeats`` seeds."""
    grid = c.grid
    random = tuple(a for a in c.axes if a.random)
    base_seed = int(c.base.get("scenario", {}).get("seed", 0))
    seed_axis = next((i for i, a in enumerate(c.axes) if SEED_KEY in a.keys), None)
    run_id = point = 0
    for combo in itertools.product(*(a.values for a in grid)):
        for sample in range(c.samples):
            values = tuple(combo) + tuple(draw(a, sample) for a in random)
            seed0 = base_seed
            if seed_axis is not None:
                ax = c.axes[seed_axis]
                seed0 = int(_scaled(values[seed_axis], ax.scale[ax.keys.index(SEED_KEY)]))
            for r in range(c.repeats):
                yield Run(run_id, point, r, seed0 + r, values)
                run_id += 1
            point += 1


def run_by_id(c: Campaign, run_id: int) -> Run:
    if not 0 <= run_id < c.total:
        raise CampaignError(f"{c.path}: no run {run_id} (runs 0..{c.total - 1})")
    return next(itertools.islice(runs(c), run_id, None))


def scenario_data(c: Campaign, run: Run) -> dict[str, Any]:
    """The scenario file of ``run``: the base with its axis values and seed set."""
    data = copy.deepcopy(c.base)
    for axis, v in zip(c.axes, run.values):
        for key, scale in zip(axis.keys, axis.scale):
            set_key(data, key, _scaled(v, scale))
    set_key(data, SEED_KEY, run.seed)
    set_key(data, "scenario.name", f"{c.name}-{run.run_id}")
    set_key(data, "scenario.description", f"campaign {c.name} run {run.run_id}: seed {run.seed}, "
            + ", ".join(f"{a.name} = {v!r}" for a, v in zip(c.axes, run.values)))
    return data


# ---------------------------------------------------------------- measuring a run

def measure(metrics: Sequence[Metric], data: FlightData, period_us: int) -> tuple[list[float], list[str]]:
    """Each metric's value on flight ``data`` (NaN where it cannot be measured) and the names of
    the bounded metrics it fails."""
    values, failed = [], []
    for m in metrics:
        r = ex.evaluate_one(m.expectation, data, period_us)
        values.append(r.measured)
        if m.bounded and not r.passed:
            failed.append(m.name)
    return values, failed
