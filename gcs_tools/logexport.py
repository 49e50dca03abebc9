"""``quadsitl log export``: the firmware's onboard log (.tlog) as CSV, Parquet or ULog.

    quadsitl log export logs/fig4.tlog --format csv                 # logs/fig4.csv, logs/fig4.events.csv
    quadsitl log export logs/fig4.tlog --format parquet -o f.parquet  # f.parquet, f.events.parquet
    quadsitl log export logs/flight.tlog --format ulog --scenario flight   # logs/flight.ulg, with parameters

Every named column of the log (gcs_tools.logread.read_log) with the time as ``time_us`` and
``t_s``; the STATUSTEXT events in a second file (CSV, Parquet) or as the ULog's logged messages.
Parquet needs pyarrow (pip install 'quadsitl[export]'). docs/telemetry.md has the details.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import IO, Any, Iterator

import numpy as np

from fc_firmware.parameters.config import ConfigError, load_firmware_table
from fc_firmware.logger.flightlog import ADAPT_ARRAY, ARRAYS, CONTROL_ARRAY, ESTIMATION_ARRAY, NAV_ARRAY
from fc_firmware.parameters.param_table import make_param_table
from sitl_plant.scenario import ScenarioError

from gcs_tools import ulog
from gcs_tools.px4_topics import px4_topics
from gcs_tools.logread import FlightData, LogError, read_firmware_log, warn_damage

FORMATS = {"csv": ".csv", "parquet": ".parquet", "ulog": ".ulg"}
EXTRA_HINT = "pip install 'quadsitl[export]'"
#: ULog topic of each log array (fc_firmware.logger.records: ControlRecord, AxisTelemetry per axis, NavRecord,
#: EstimationRecord)
TOPICS = {CONTROL_ARRAY: "fc_control", ADAPT_ARRAY: "fc_adaptive", NAV_ARRAY: "fc_nav",
          ESTIMATION_ARRAY: "fc_estimation"}
assert set(TOPICS) == set(ARRAYS)
TIME_COLUMNS = ("time_us", "t_s")
EVENT_COLUMNS = ("time_us", "t_s", "severity", "text")


class ExportError(Exception):
    """Bad input or an output that cannot be written; the message names the file."""


def column_dtype(values: np.ndarray) -> np.dtype:
    """float32 when every value is exactly a float32 (all of the log's: DEBUG_FLOAT_ARRAY), else float64."""
    f32 = values.astype(np.float32)
    exact = np.array_equal(f32.astype(np.float64), values, equal_nan=True)
    return np.dtype(np.float32) if exact else np.dtype(np.float64)


def load(path: Path, progress: bool = True) -> FlightData:
    """The log through :func:`read_firmware_log` (its damage, if any, warned on stderr), or
    :class:`ExportError` saying why it cannot be exported."""
    def report(records: int) -> None:
        print(f"quadsitl log export: {path}: {records} records read", file=sys.stderr, flush=True)

    try:
        data = read_firmware_log(str(path), progress=report if progress else None)
    except LogError as exc:
        raise ExportError(str(exc)) from None
    warn_damage("log export", str(path), data)
    return data


def events_path(out: Path) -> Path:
    """``f.csv`` -> ``f.events.csv`` (the events beside the columns)."""
    return out.with_name(f"{out.stem}.events{out.suffix}")


@contextlib.contextmanager
def replacing(path: Path, text: bool = False) -> Iterator[IO[Any]]:
    """Write ``path`` through a temporary file beside it, renamed over it only when complete."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with (open(tmp, "w", newline="") if text else open(tmp, "wb")) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def event_rows(data: FlightData) -> list[tuple[int, float, int, str]]:
    return [(e.time_us, e.time_us / 1e6, e.severity, e.text) for e in data.statustexts]


def write_csv(data: FlightData, out: Path) -> list[Path]:
    """Columns: ``time_us``, ``t_s``, then the log's columns; a value is Python's shortest repr of the
    float64, so a float32 value reads back exactly as float32 and as float64 (``nan`` for NaN)."""
    names = list(data.columns)
    values = np.column_stack([data.t] + [data.columns[n] for n in names]).tolist()
    with replacing(out, text=True) as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([*TIME_COLUMNS, *names])
        w.writerows([t_us, *row] for t_us, row in zip(data.time_us.tolist(), values))
    ev = events_path(out)
    with replacing(ev, text=True) as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(EVENT_COLUMNS)
        w.writerows(event_rows(data))
    return [out, ev]


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ExportError(f"--format parquet needs pyarrow, in the export extra: {EXTRA_HINT}") from None
    return pa, pq


def write_parquet(data: FlightData, out: Path, source: str) -> list[Path]:
    """One table (``time_us`` int64, ``t_s`` float64, the columns as float32) and one of events."""
    pa, pq = _pyarrow()
    ev = events_path(out)
    meta = {"quadsitl.source_log": source, "quadsitl.events": ev.name}
    cols = {"time_us": pa.array(data.time_us, pa.int64()), "t_s": pa.array(data.t, pa.float64())}
    cols.update({n: pa.array(c.astype(column_dtype(c))) for n, c in data.columns.items()})
    table = pa.table(cols).replace_schema_metadata(meta)
    rows = event_rows(data)
    events = pa.table({
        "time_us": pa.array([r[0] for r in rows], pa.int64()),
        "t_s": pa.array([r[1] for r in rows], pa.float64()),
        "severity": pa.array([r[2] for r in rows], pa.uint8()),
        "text": pa.array([r[3] for r in rows], pa.string()),
    }).replace_schema_metadata({"quadsitl.source_log": source})
    with replacing(out) as f:
        pq.write_table(table, f)
    with replacing(ev) as f:
        pq.write_table(events, f)
    return [out, ev]


def software_version() -> str:
    try:
        return metadata.version("quadsitl")
    except metadata.PackageNotFoundError:
        return "unknown"


def scenario_params(scenario: str, overrides: list[str]) -> tuple[dict[str, int | float], dict[str, int | float]]:
    """The firmware's parameter values for a scenario and ``--param`` overrides (as ``quadsitl run``
    applies them), and the defaults of those that differ."""
    from gcs_tools.run import check_params, resolve_scenario
    path = resolve_scenario(scenario)
    table = make_param_table()
    load_firmware_table(table, str(path))
    check_params(table, overrides)
    values = dict(table.values)
    defaults = {p.name: p.check(p.default) for p in table if p.check(p.default) != values[p.name]}
    return values, defaults


def read_params_json(path: Path) -> tuple[dict[str, int | float], dict[str, int | float]]:
    """``{"values": {NAME: value}, "defaults": {NAME: default}}`` (the firmware writes it for the logs
    it serves: its parameters in effect), or :class:`ExportError` naming the file."""
    try:
        doc = json.loads(path.read_text())
        values, defaults = doc["values"], doc.get("defaults", {})
        ok = all(isinstance(v, (int, float)) and not isinstance(v, bool)
                 for v in (*values.values(), *defaults.values()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ExportError(f"--params-json {path}: {exc}") from None
    if not ok:
        raise ExportError(f"--params-json {path}: values must be numbers")
    return dict(values), dict(defaults)


def ulog_topics(data: FlightData, params: dict[str, int | float] | None = None) -> list[ulog.Topic]:
    """One topic per log array present, its columns in the log's order, then PX4's standard topics
    made from them (:mod:`gcs_tools.px4_topics`; the parameters they need default to the firmware's)."""
    stamps = data.time_us.astype(np.uint64)
    topics = []
    for array_id, fields in ARRAYS.items():
        cols = {n: data.columns[n].astype(column_dtype(data.columns[n])) for n in fields if n in data.columns}
        if cols:
            topics.append(ulog.Topic(TOPICS[array_id], stamps, cols))
    values = {**{p.name: p.default for p in make_param_table()}, **(params or {})}
    return topics + px4_topics(stamps, data.columns, values, data.origin)


def write_ulog(data: FlightData, out: Path, source: str, params: dict[str, int | float],
               defaults: dict[str, int | float], scenario: str | None) -> list[Path]:
    info: dict[str, str | int] = {"sys_name": "quadsitl", "ver_hw": "SITL", "ver_sw": software_version(),
                                  "quadsitl_source_log": source}
    if scenario is not None:
        info["quadsitl_scenario"] = scenario
    strings = [ulog.LoggedString(e.time_us, e.severity, e.text) for e in data.statustexts]
    with replacing(out) as f:
        ulog.write(f, ulog_topics(data, params), strings, info=info, params=params, defaults=defaults)
    return [out]


def export(a: argparse.Namespace) -> tuple[FlightData, list[Path]]:
    """Check the arguments, read the log, write the files; returns the log and the files written
    (raises :class:`ExportError`)."""
    log = Path(a.log)
    out = Path(a.output) if a.output else log.with_suffix(FORMATS[a.format])
    params_json = getattr(a, "params_json", None)
    if (a.scenario or a.param or params_json) and a.format != "ulog":
        raise ExportError("--scenario, --param and --params-json give the ULog's parameters; use them with --format ulog")
    if params_json and a.scenario:
        raise ExportError("--params-json and --scenario both give the parameters; give one")
    if a.param and not a.scenario:
        raise ExportError("--param overrides the parameters of a --scenario; give the scenario flown too")
    if a.format == "parquet":
        _pyarrow()                     # before reading the log: say at once what to install
    outputs = [out] if a.format == "ulog" else [out, events_path(out)]
    for path in outputs:
        if log.exists() and path.exists() and path.samefile(log):
            raise ExportError(f"{path}: the output would overwrite the log itself; give another -o")
        if path.is_dir():
            raise ExportError(f"{path}: is a directory; -o takes a file name")
    params: dict[str, int | float] = {}
    defaults: dict[str, int | float] = {}
    if a.scenario:
        try:
            params, defaults = scenario_params(a.scenario, a.param)
        except ScenarioError as exc:
            raise ExportError(f"--scenario {a.scenario}: {exc}") from None
        except ConfigError as exc:             # names the scenario file or the --param item
            raise ExportError(str(exc)) from None
    if params_json:
        params, defaults = read_params_json(Path(params_json))
    data = load(log)
    try:
        if a.format == "csv":
            return data, write_csv(data, out)
        if a.format == "parquet":
            return data, write_parquet(data, out, log.name)
        return data, write_ulog(data, out, log.name, params, defaults, a.scenario)
    except OSError as exc:
        raise ExportError(f"cannot write {out}: {exc.strerror or exc}") from None
    except ValueError as exc:          # the ULog writer refuses what ULog cannot hold (time going back)
        raise ExportError(f"{log}: cannot be written as ULog: {exc}") from None


def export_main(a: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    try:
        data, files = export(a)
    except ExportError as exc:
        print(f"quadsitl log export: {exc}", file=sys.stderr)
        return 2
    t = data.t
    print(f"quadsitl log export: {a.log}: {len(t)} records ({t[0]:.2f} to {t[-1]:.2f} s), "
          f"{len(data.columns)} columns, {len(data.statustexts)} events -> {', '.join(map(str, files))} "
          f"in {time.perf_counter() - t0:.2f} s")
    return 0


def add_arguments(ap: argparse.ArgumentParser) -> None:
    sub = ap.add_subparsers(dest="log_command", required=True, metavar="{export}")
    p = sub.add_parser("export", help="write a firmware log as CSV, Parquet or ULog", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="the firmware's onboard .tlog")
    p.add_argument("--format", required=True, choices=sorted(FORMATS), help="output format")
    p.add_argument("-o", "--output", help="output file (default: LOG with the format's suffix: .csv, .parquet, .ulg)")
    p.add_argument("--scenario", help="ULog only: the scenario flown (file or shipped name), for the ULog's parameters")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="ULog only: a parameter override given to that run")
    p.add_argument("--params-json", metavar="FILE", help='ULog only: the parameters as JSON {"values": {...}, '
                   '"defaults": {...}} (what the firmware writes for the logs it serves)')
    p.set_defaults(func=export_main)
