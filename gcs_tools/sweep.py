"""``quadsitl sweep CAMPAIGN.toml``: fly every run of a campaign on a Dask cluster; one results row per run.

The campaign file (``gcs_tools/campaign.py``, docs/campaigns.md) is checked whole before anything
flies. Then each run is a Dask task (:func:`run_task`): its scenario written to a temporary file,
flown by the in-process engine with the log kept in memory (``gcs_tools.engine.fly_to_memory``),
its metrics measured (``gcs_tools.expectations``), a row returned. The rows are appended to
``OUT/results.csv`` as they arrive (a journal: flushed per row) and ``OUT/results.parquet`` is
rewritten from them every few seconds and at the end (whole, atomically). A run that fails or
times out is a row with its error, and the campaign goes on.

Without ``--address`` a local cluster is started (``distributed.LocalCluster``: ``--workers``
worker processes, one thread each, on loopback) and closed at the end; with it, the same code
runs on an existing Dask cluster (``tcp://host:8786``: dask-jobqueue on SLURM/PBS, Dask on
Kubernetes, ``dask scheduler`` + ``dask worker`` by hand), whose workers have quadsitl installed.

A worker that dies takes its runs with it: the scheduler gives them to another worker, and the
client writes each run's row once, when its result arrives. ``--resume`` after Ctrl-C or a killed
client or scheduler reads the rows back and runs only the missing ones. ``--rerun ID`` flies one
run alone, here, and writes its scenario file and log (``OUT/runs/run-ID.toml``, ``.tlog``).
Exit codes: 0 done (whatever the runs' pass/fail), 1 a run differs on ``--rerun``, 2 bad input
(campaign, flags, unreachable cluster), 3 the cluster was lost, 130 interrupted.
"""
from __future__ import annotations

import argparse
import csv
import gc
import io
import json
import logging
import math
import os
import socket
import sys
import tempfile
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any, Callable, Iterator, NamedTuple, Sequence, TextIO

from simlink.process import Terminate, logger, restore_handlers, stop_on_sigterm, stopping

from gcs_tools import campaign as cm
from gcs_tools.engine import FlightFailed, fly_inprocess, fly_to_memory
from gcs_tools.logread import read_log

say = logger("quadsitl sweep")

RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
META = "campaign.json"
PARQUET_EVERY_S = 10.0        # the Parquet file is rewritten at most this often (and at the end)
IN_FLIGHT_PER_THREAD = 2      # runs handed to the cluster per worker thread (the rest wait here)
IN_FLIGHT_MIN = 4
CONNECT_TIMEOUT_S = 10.0      # --address: give up reaching the scheduler after this long
WAIT_S = 1.0                  # the campaign loop looks at the cluster's state at least this often
LOST_AFTER_S = 30.0           # a client without its scheduler this long: the cluster is lost
GATHER_TRIES = 3
COLLECT_EVERY = 20            # a worker collects garbage cycles every this many runs


# ---------------------------------------------------------------- one run (on a worker)

class Task(NamedTuple):
    """What a worker needs for one run (pickled to it)."""

    run: cm.Run
    scenario: dict[str, Any]
    metrics: tuple[cm.Metric, ...]
    period_us: int
    timeout_s: float


def make_task(c: cm.Campaign, run: cm.Run) -> Task:
    return Task(run, cm.scenario_data(c, run), c.metrics, c.period_us, c.timeout_s)


_RUNS_HERE = 0


def run_task(task: Task) -> dict[str, Any]:
    """Fly one run and measure it: its results row. Never raises for a failed flight: the row
    carries the error (a run that kills its worker is reported by the scheduler instead)."""
    global _RUNS_HERE
    run = task.run
    start = time.monotonic()
    values: list[float] = [math.nan] * len(task.metrics)
    failed: list[str] = []
    error, sim_s = "", math.nan
    quiet = io.StringIO()                 # the engine's and the firmware's status lines: not on the worker's terminal
    with tempfile.TemporaryDirectory(prefix="quadsitl-run-") as tmp, redirect_stderr(quiet), redirect_stdout(quiet):
        path = Path(tmp) / f"run-{run.run_id}.toml"
        try:
            path.write_text(cm.dumps(task.scenario))
            summary, data = fly_to_memory(path, timeout_s=task.timeout_s)
            sim_s = summary.sim_time_s
            values, failed = cm.measure(task.metrics, data, task.period_us)
        except FlightFailed as exc:
            error = str(exc).replace(str(path), f"run {run.run_id}")
        except Exception as exc:             # a crash of the simulation is this run's result, not the campaign's
            error = f"{type(exc).__name__}: {exc}".replace(str(path), f"run {run.run_id}")
    gc.unfreeze()                           # the engine froze the heap for its loop; let this flight's garbage go
    _RUNS_HERE += 1
    if _RUNS_HERE % COLLECT_EVERY == 0:
        gc.collect()
    return result_row(task, values, failed, error, time.monotonic() - start, sim_s,
                      f"{socket.gethostname()}:{os.getpid()}")


def result_row(task: Task, values: Sequence[float], failed: Sequence[str], error: str, wall_s: float,
               sim_s: float, worker: str) -> dict[str, Any]:
    run = task.run
    row: dict[str, Any] = {"run_id": run.run_id, "point": run.point, "repeat": run.repeat, "seed": run.seed}
    return {**row, "values": list(run.values), "metrics": list(values), "passed": not error and not failed,
            "failed": ",".join(failed), "error": error, "wall_s": wall_s, "sim_s": sim_s, "worker": worker}


def flat_row(c: cm.Campaign, r: dict[str, Any]) -> dict[str, Any]:
    """A row of :func:`run_task` keyed by the results columns."""
    out = {k: r[k] for k in ("run_id", "point", "repeat", "seed")}
    out.update({a.name: v for a, v in zip(c.axes, r["values"])})
    out.update({m.name: v for m, v in zip(c.metrics, r["metrics"])})
    out.update({k: r[k] for k in ("passed", "failed", "error", "wall_s", "sim_s", "worker")})
    return out


# ---------------------------------------------------------------- results on disk

def _to_text(v: Any, kind: str) -> str:
    if kind == "float":
        return repr(float(v))
    if kind == "json":
        return json.dumps(v)
    return str(v)


def _from_text(s: str, kind: str) -> Any:
    if kind == "int":
        return int(s)
    if kind == "float":
        return float(s)
    if kind == "bool":
        if s not in ("True", "False"):
            raise ValueError(f"{s!r} is not True or False")
        return s == "True"
    if kind == "json":
        return json.loads(s)
    return s


class ResultsError(RuntimeError):
    """An output directory that cannot take this campaign's results (the message says why)."""


class ResultStore:
    """``OUT/results.csv`` (appended and flushed per row) and ``OUT/results.parquet`` (rewritten
    from all rows, atomically), with ``OUT/campaign.json`` naming the campaign they belong to."""

    def __init__(self, out: Path, c: cm.Campaign, resume: bool) -> None:
        self.out, self.columns = out, cm.columns(c)
        self.csv_path, self.parquet_path, self.meta_path = out / RESULTS_CSV, out / RESULTS_PARQUET, out / META
        self.rows: dict[int, dict[str, Any]] = {}
        self._last_parquet = time.monotonic()
        out.mkdir(parents=True, exist_ok=True)
        meta = campaign_meta(c)
        if self.meta_path.exists() and self.csv_path.exists():
            old = json.loads(self.meta_path.read_text())
            if old.get("fingerprint") != c.fingerprint:
                raise ResultsError(f"{out} holds the results of another campaign ({old.get('path')}, or this file "
                                   f"before it changed): choose another --out or remove it")
            if not resume:
                raise ResultsError(f"{out} already holds results of this campaign: --resume to run what is "
                                   f"missing, or choose another --out")
            self._read_back()
        elif resume and not self.csv_path.exists():
            say(f"--resume: {out} has no results yet; starting the campaign")
        self.meta_path.write_text(json.dumps(meta, indent=1) + "\n")
        new = not self.csv_path.exists()
        self._csv_file = open(self.csv_path, "a", newline="")
        self._csv = csv.writer(self._csv_file)
        if new:
            self._csv.writerow([n for n, _ in self.columns])
            self._csv_file.flush()

    def _read_back(self) -> None:
        """The rows of an earlier session; a last line cut short (the process was killed while
        writing it) is dropped from the file; a run found twice counts once."""
        raw = self.csv_path.read_bytes()
        if raw and not raw.endswith(b"\n"):
            raw = raw[:raw.rfind(b"\n") + 1]
            with open(self.csv_path, "r+b") as f:
                f.truncate(len(raw))
        reader = csv.reader(io.StringIO(raw.decode()))
        header = next(reader, None)
        names = [n for n, _ in self.columns]
        if header != names:
            raise ResultsError(f"{self.csv_path}: its columns are not this campaign's ({names})")
        for i, line in enumerate(reader, 2):
            if len(line) != len(names):
                raise ResultsError(f"{self.csv_path}:{i}: {len(line)} fields, expected {len(names)}")
            try:
                row = {n: _from_text(s, kind) for s, (n, kind) in zip(line, self.columns)}
            except ValueError as exc:
                raise ResultsError(f"{self.csv_path}:{i}: {exc}") from None
            self.rows.setdefault(row["run_id"], row)

    @property
    def done(self) -> set[int]:
        return set(self.rows)

    def append(self, row: dict[str, Any]) -> bool:
        """Record ``row`` (keyed by the results columns); False if its run is already recorded."""
        if row["run_id"] in self.rows:
            return False
        self.rows[row["run_id"]] = row
        self._csv.writerow([_to_text(row[n], kind) for n, kind in self.columns])
        self._csv_file.flush()
        if time.monotonic() - self._last_parquet >= PARQUET_EVERY_S:
            self.write_parquet()
        return True

    def write_parquet(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq
        types = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string(), "json": pa.string()}
        rows = [self.rows[k] for k in sorted(self.rows)]
        arrays = {}
        for name, kind in self.columns:
            col = [r[name] for r in rows]
            arrays[name] = pa.array([json.dumps(v) for v in col] if kind == "json" else col, type=types[kind])
        tmp = self.parquet_path.with_suffix(".parquet.tmp")
        pq.write_table(pa.table(arrays), tmp)
        os.replace(tmp, self.parquet_path)
        self._last_parquet = time.monotonic()

    def close(self) -> None:
        if not self._csv_file.closed:
            self._csv_file.close()
            self.write_parquet()


def campaign_meta(c: cm.Campaign) -> dict[str, Any]:
    """What ``OUT/campaign.json`` says of the campaign (``quadsitl sweep-plot`` reads it)."""
    return {"name": c.name, "description": c.description, "path": c.path, "scenario": c.scenario_path,
            "fingerprint": c.fingerprint, "runs": c.total, "points": c.points, "repeats": c.repeats,
            "axes": [{"name": a.name, "keys": list(a.keys), "scale": list(a.scale), "random": a.random,
                      "replicate": a.replicate, "mode": a.is_mode,
                      "values": list(a.values) if not a.random else None,
                      "distribution": a.distribution or None} for a in c.axes],
            "metrics": [{"name": m.name, "unit": m.unit, "bounded": m.bounded,
                         "description": m.expectation.description,
                         "bound": m.expectation.bound if m.bounded else None} for m in c.metrics],
            "columns": [{"name": n, "type": t} for n, t in cm.columns(c)],
            "mode_names": {str(k): v for k, v in cm.MODE_NAMES.items()}}


# ---------------------------------------------------------------- progress

def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


class Progress:
    """Runs done and failed, the rate and the time left (pure: the caller passes the time)."""

    WIDTH = 24

    def __init__(self, total: int, done: int, failed: int, now: float) -> None:
        self.total, self.done, self.failed = total, done, failed
        self.start, self.start_done = now, done

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += failed

    def rate(self, now: float) -> float:
        """Runs per second in this session."""
        return (self.done - self.start_done) / max(now - self.start, 1e-9)

    def line(self, now: float) -> str:
        rate = self.rate(now)
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        filled = self.WIDTH * self.done // max(self.total, 1)
        return (f"[{'#' * filled}{'.' * (self.WIDTH - filled)}] {self.done}/{self.total} runs, "
                f"{self.failed} failed, {rate:.2f} runs/s, {_duration(left)} left")


class ProgressPrinter:
    """The progress line on a terminal (redrawn in place), else one line every few seconds."""

    EVERY_S = 5.0

    def __init__(self, progress: Progress, out: TextIO) -> None:
        self.p, self.out = progress, out
        self.tty = out.isatty()
        self._last = -math.inf

    def show(self, final: bool = False) -> None:
        now = time.monotonic()
        if self.tty:
            self.out.write("\r" + self.p.line(now) + ("\n" if final else ""))
        elif final or now - self._last >= self.EVERY_S:
            self.out.write(self.p.line(now) + "\n")
            self._last = now
        self.out.flush()


# ---------------------------------------------------------------- the campaign on a cluster

class ClusterLost(RuntimeError):
    """The scheduler went away (the campaign can be resumed)."""


class SweepSummary(NamedTuple):
    total: int
    done: int
    failed: int
    ran: int                   # runs flown in this session
    wall_s: float


def error_row(c: cm.Campaign, run: cm.Run, error: str) -> dict[str, Any]:
    task = Task(run, {}, c.metrics, c.period_us, c.timeout_s)
    return result_row(task, [math.nan] * len(c.metrics), [], error, math.nan, math.nan, "")


def sweep(c: cm.Campaign, client: Any, store: ResultStore, progress_out: TextIO | None = sys.stderr,
          on_row: Callable[[dict[str, Any]], None] | None = None) -> SweepSummary:
    """Run what ``store`` lacks of campaign ``c`` on Dask ``client``; each row into ``store`` as it arrives.

    ``on_row`` (if given) is called with each new row after it is stored. Raises
    :class:`ClusterLost` if the scheduler goes away, ``KeyboardInterrupt`` as usual; either way the
    rows that arrived are in ``store``."""
    from distributed import wait
    from distributed.scheduler import KilledWorker

    done = store.done
    todo: Iterator[cm.Run] = (r for r in cm.runs(c) if r.run_id not in done)
    failed0 = sum(not r["passed"] for r in store.rows.values())
    progress = Progress(c.total, len(done), failed0, time.monotonic())
    printer = ProgressPrinter(progress, progress_out) if progress_out is not None else None
    start, ran = time.monotonic(), 0
    pending: dict[str, tuple[cm.Run, Any]] = {}
    tag = c.fingerprint[:12]
    limit, limit_at = IN_FLIGHT_MIN, -math.inf
    lost_since: float | None = None

    def in_flight_limit() -> int:
        nonlocal limit, limit_at
        if time.monotonic() - limit_at > 5.0:             # the cluster may grow or shrink
            threads = sum(client.nthreads().values())
            limit, limit_at = max(IN_FLIGHT_MIN, IN_FLIGHT_PER_THREAD * threads), time.monotonic()
        return limit

    def fill() -> None:
        while len(pending) < in_flight_limit():
            run = next(todo, None)
            if run is None:
                return
            fut = client.submit(run_task, make_task(c, run), key=f"quadsitl-{tag}-run-{run.run_id}",
                                retries=c.retries, pure=False)
            pending[fut.key] = (run, fut)

    def record(r: dict[str, Any]) -> None:
        nonlocal ran
        row = flat_row(c, r)
        if store.append(row):
            ran += 1
            progress.update(not row["passed"])
            if on_row is not None:
                on_row(row)

    if printer:
        printer.show()
    try:
        fill()
        while pending:
            # the futures' states, as the scheduler reports them; the results of the finished ones
            # fetched in one round trip
            try:
                finished, _ = wait([f for _, f in pending.values()], timeout=WAIT_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                finished = set()
            except Exception as exc:                # futures cancelled: the scheduler that held them is gone
                raise ClusterLost(f"the cluster was lost ({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
            if not finished:
                if client.status != "running":
                    lost_since = lost_since or time.monotonic()
                    if time.monotonic() - lost_since > LOST_AFTER_S:
                        raise ClusterLost(f"the cluster was lost (client {client.status} for {LOST_AFTER_S:g} s)")
                else:
                    lost_since = None
                continue
            ok = [f for f in finished if f.status == "finished"]
            results = _gather(client, ok)
            for fut in finished:
                run, _ = pending.pop(fut.key)
                if fut.status == "finished":
                    r = results[fut.key]
                elif fut.status == "error":
                    err = fut.exception()
                    if isinstance(err, KilledWorker):    # it took down every worker it was given to
                        r = error_row(c, run, f"KilledWorker: the worker process died running it, each time it "
                                              f"was given to one ({err})")
                    else:                                # the task failed on the worker before flying (no quadsitl there?)
                        r = error_row(c, run, f"{type(err).__name__} on the worker: {err}")
                else:
                    raise ClusterLost(f"the cluster was lost (run {run.run_id}: {fut.status})")
                fut.release()
                record(r)
            if printer:
                printer.show()
            fill()
    finally:
        if pending:                                # interrupted: what was handed out is not needed any more
            try:
                client.cancel([f for _, f in pending.values()], force=True)
            except Exception:                      # the cluster is gone already
                pass
    if printer:
        printer.show(final=True)
    return SweepSummary(c.total, progress.done, progress.failed, ran, time.monotonic() - start)


# ---------------------------------------------------------------- clusters

def _gather(client: Any, futures: list[Any]) -> dict[str, Any]:
    """The results of finished ``futures``, by key, in one round trip (tried again on a comm fault)."""
    if not futures:
        return {}
    for attempt in range(GATHER_TRIES):
        try:
            return dict(zip((f.key for f in futures), client.gather(futures)))
        except Exception as exc:                     # a fault in the comm, or the scheduler is gone
            if client.status != "running" or attempt == GATHER_TRIES - 1:
                raise ClusterLost(f"the cluster was lost ({type(exc).__name__}: {exc})") from None
            time.sleep(0.5)
    raise AssertionError("unreachable")


def local_cluster(workers: int) -> Any:
    """A cluster on this machine: ``workers`` worker processes, one thread each, on loopback, no dashboard."""
    from distributed import LocalCluster
    logging.getLogger("distributed").setLevel(logging.ERROR)    # its INFO lines (workers come and go) are not ours
    # the scheduler's HTTP server (health, metrics) would take port 8787 even without a dashboard: a free one
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                        scheduler_port=0, dashboard_address=None, silence_logs=logging.ERROR,
                        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})


def connect(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> Any:
    """A client of the scheduler at ``address``; :class:`cm.CampaignError` if it cannot be reached."""
    from distributed import Client
    try:
        return Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        raise cm.CampaignError(f"--address {address}: cannot reach a Dask scheduler there within "
                               f"{timeout_s:g} s ({type(exc).__name__}: {exc})") from None


# ---------------------------------------------------------------- --rerun

def rerun(c: cm.Campaign, run_id: int, out: Path, log: Path | None = None) -> int:
    """Fly run ``run_id`` here, writing its scenario file and log; print its metrics; compare them
    with the recorded row, if any (exit 1 if they differ)."""
    run = cm.run_by_id(c, run_id)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    scenario_file = runs_dir / f"run-{run_id}.toml"
    scenario_file.write_text(cm.dumps(cm.scenario_data(c, run)))
    log = log or runs_dir / f"run-{run_id}.tlog"
    say(f"run {run_id}: point {run.point}, repeat {run.repeat}, seed {run.seed}, "
        + ", ".join(f"{a.name} = {v!r}" for a, v in zip(c.axes, run.values)))
    try:
        fly_inprocess(scenario_file, str(log), progress_s=1e9)
    except FlightFailed as exc:
        say(f"run {run_id} failed: {exc}")
        return 1
    values, failed = cm.measure(c.metrics, read_log(str(log)), c.period_us)
    for m, v in zip(c.metrics, values):
        print(f"{m.name} = {v!r} {m.unit}" + (f"   (bound {m.expectation.bound}: "
                                               f"{'fail' if m.name in failed else 'pass'})" if m.bounded else ""))
    print(f"scenario {scenario_file}\nlog {log}")
    recorded = _recorded_row(out, c, run_id)
    if recorded is None:
        return 0
    differ = [m.name for m, v in zip(c.metrics, values)
              if not (v == recorded[m.name] or (math.isnan(v) and math.isnan(recorded[m.name])))]
    if differ:
        say(f"run {run_id}: differs from {out / RESULTS_CSV} in {', '.join(differ)}")
        return 1
    say(f"run {run_id}: the same metrics as recorded in {out / RESULTS_CSV}")
    return 0


def _recorded_row(out: Path, c: cm.Campaign, run_id: int) -> dict[str, Any] | None:
    path = out / RESULTS_CSV
    if not path.exists():
        return None
    cols = cm.columns(c)
    with open(path, newline="") as f:
        reader = csv.reader(f)
        if next(reader, None) != [n for n, _ in cols]:
            return None
        for line in reader:
            if line and line[0] == str(run_id) and len(line) == len(cols):
                return {n: _from_text(s, k) for s, (n, k) in zip(line, cols)}
    return None


# ---------------------------------------------------------------- the command

def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("campaign", help="campaign file (TOML; docs/campaigns.md) or a shipped campaign's name "
                                     "(inertia_ratio)")
    ap.add_argument("--address", help="an existing Dask scheduler (tcp://host:8786); default: a local cluster")
    ap.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT_S, metavar="S",
                    help=f"--address: give up reaching the scheduler after S seconds (default {CONNECT_TIMEOUT_S:g})")
    ap.add_argument("--workers", type=int, default=0, help="local cluster: worker processes (default: one per core)")
    ap.add_argument("--out", help="results directory (default: sweeps/<campaign name>)")
    ap.add_argument("--resume", action="store_true", help="run only the runs missing from --out")
    ap.add_argument("--rerun", type=int, metavar="ID", help="fly run ID alone, here, writing its scenario and log")
    ap.add_argument("--log", help="--rerun: the log file (default OUT/runs/run-ID.tlog)")


def main(args: argparse.Namespace) -> int:
    try:
        c = cm.load(cm.resolve(args.campaign))
    except cm.CampaignError as exc:
        say(str(exc))
        return 2
    out = Path(args.out or Path("sweeps") / c.name)
    if args.rerun is not None:
        try:
            return rerun(c, args.rerun, out, Path(args.log) if args.log else None)
        except cm.CampaignError as exc:
            say(str(exc))
            return 2
    if args.workers < 0 or (args.workers and args.address):
        say("--workers: a number >= 1, for the local cluster only (an --address cluster has its own workers)")
        return 2
    say(f"{c.name}: {c.total} runs ({c.points} points x {c.repeats} repeats), results in {out}")
    cluster = client = store = None
    old = stop_on_sigterm()
    try:
        if args.address:
            client = connect(args.address, args.connect_timeout)
        else:
            cluster = local_cluster(args.workers or os.cpu_count() or 1)
            from distributed import Client
            client = Client(cluster)
        store = ResultStore(out, c, args.resume)
        s = sweep(c, client, store)
        say(f"done: {s.done}/{s.total} runs, {s.failed} failed or erred, {s.ran} flown now in {s.wall_s:.1f} s; "
            f"{out / RESULTS_PARQUET}")
        return 0
    except (cm.CampaignError, ResultsError) as exc:
        say(str(exc))
        return 2
    except ClusterLost as exc:
        say(f"{exc}; the finished runs are in {out / RESULTS_CSV}: --resume to run the rest")
        return 3
    except (KeyboardInterrupt, Terminate):
        n = len(store.rows) if store else 0
        say(f"interrupted: {n}/{c.total} runs in {out / RESULTS_CSV}; --resume runs the rest")
        return 130
    finally:
        stopping()
        if store is not None:
            store.close()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        restore_handlers(old)
