"""An in-process real-time fleet: its vehicles shared out between worker processes (shell).

``quadsitl run --inprocess --realtime`` and ``quadsitl up --inprocess`` fly their vehicles here:
in one process per ``VEHICLES_PER_PROCESS`` vehicles, at most one per core (:func:`processes_for`),
each process a :class:`gcs_tools.engine.RealTimeFleet`.
With more than one, the workers are forked (nothing to import again); once every worker has built
its vehicles, all start together, worker w's rounds due w / W of a period after the first's (due
at one instant, they would compete for the cores at once), and their summaries are merged in
vehicle order. A worker's failure is the fleet's; an interrupted fleet stops every worker (each
closes its logs and links) before it returns.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

from gcs_tools import engine
from gcs_tools.logread import FlightData
from simlink.process import Terminate, logger
from sitl_plant import scenario as scenario_mod

say = logger("quadsitl")
GO_LEAD_NS = 50_000_000       # the workers start this long after the last is built


#: the vehicles one real-time engine process flies before the fleet is shared out between processes
#: (16 took 4-7 ms of each 10 ms period on the 2-core development machine, p99 up to 11.6 ms)
VEHICLES_PER_PROCESS = 8


def processes_for(vehicles: int, cores: int) -> int:
    """How many processes fly a real-time in-process fleet: one per ``VEHICLES_PER_PROCESS`` vehicles,
    at most one per core (one process wakes once a period for all its vehicles: fewer is cheaper)."""
    return max(1, min(cores, -(-vehicles // VEHICLES_PER_PROCESS)))


def shares(vehicles: int, processes: int) -> list[range]:
    """The vehicles (0..vehicles-1) in ``processes`` contiguous shares, as even as they divide."""
    base, extra = divmod(vehicles, processes)
    out, start = [], 0
    for p in range(processes):
        n = base + (p < extra)
        out.append(range(start, start + n))
        start += n
    return out



class FleetVehicle(NamedTuple):
    """One vehicle of an in-process fleet: what its firmware is started with."""
    path: Path                   # its scenario
    log: str                     # its onboard log
    instance: int                # system id 1 + instance, its default ports
    gcs: Sequence[str] | None    # its GCS link options (None: no GCS links)
    params: Sequence[str]        # NAME=VALUE overrides
    stats: str | None            # --fc-stats file
    progress_s: float
    duration_s: float | None     # None: the scenario's


class Flown(NamedTuple):
    summary: engine.RealTimeSummary
    processes: int
    data: FlightData | None      # the first vehicle's log contents, if kept


def fly(vehicles: Sequence[FleetVehicle], keep: bool = False, cores: int | None = None,
        started: Callable[[], None] = lambda: None) -> Flown:
    """Fly ``vehicles`` in real time to their ends (see the module docstring), calling ``started()``
    once all are built and flying; with ``keep`` (one process) the first vehicle's log contents kept
    in memory too. Raises :class:`gcs_tools.engine.FlightFailed`; Terminate or KeyboardInterrupt
    when stopped."""
    periods = set()
    for path in {v.path for v in vehicles}:
        try:
            periods.add(scenario_mod.load(path).sample_period_us)
        except scenario_mod.ScenarioError as exc:
            raise engine.FlightFailed(str(exc)) from None
    if len(periods) > 1:
        raise engine.FlightFailed(f"the vehicles of a real-time in-process fleet share one sample period, "
                                  f"got {sorted(periods)} us")
    parts = shares(len(vehicles), processes_for(len(vehicles), cores or os.cpu_count() or 1))
    if len(parts) == 1:
        def go() -> None:
            started()
            return None
        summary, data = _fly_share(vehicles, keep, go)
        return Flown(summary, 1, data)
    return Flown(_fly_in_workers(vehicles, parts, started), len(parts), None)


def _fly_share(vehicles: Sequence[FleetVehicle], keep: bool,
               go: Callable[[], int | None] = lambda: None) -> tuple[engine.RealTimeSummary, FlightData | None]:
    """Fly ``vehicles`` in this process, in real time, once built from the time ``go()`` returns
    (None: at once)."""
    flights: list[engine.InProcessFlight] = []
    data_of: engine.MemoryLog | None = None
    converter = engine.UlogConverter()       # these vehicles' log downloads: one converter child for all
    try:
        for v in vehicles:
            flights.append(engine.InProcessFlight(v.path, v.log, v.params, v.duration_s, v.progress_s, v.instance,
                                                  v.stats, v.gcs, realtime=True, converter=converter))
            say(f"vehicle {1 + v.instance}: in-process, real time, firmware log {v.log}"
                + ("; GCS links open" if v.gcs is not None else ""))
        if keep:
            data_of = engine.MemoryLog()
            flights[0].fw.flog = engine.TeeLog(flights[0].fw.flog, data_of)
        fleet = engine.RealTimeFleet(flights)
        start_ns = go()
    except BaseException:
        for f in flights:
            f.fw.close()
        converter.close()
        raise
    try:
        summary = fleet.run(start_ns)
    finally:
        converter.close()
    return summary, data_of.data() if data_of is not None else None


def _fly_in_workers(vehicles: Sequence[FleetVehicle], parts: list[range],
                    started: Callable[[], None]) -> engine.RealTimeSummary:
    """Each part of the vehicles flown by a worker process of its own (the module docstring)."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    pipes, workers = [], []
    for part in parts:
        ours, theirs = ctx.Pipe()
        w = ctx.Process(target=_worker, args=([vehicles[k] for k in part], theirs), daemon=True)
        w.start()
        theirs.close()
        pipes.append(ours)
        workers.append(w)
    results: list[tuple[str, object]] = []
    try:
        built = [_receive(ours) for ours in pipes]        # ("built", "") from each, or its failure
        if all(kind == "built" for kind, _ in built):
            period_ns = scenario_mod.load(vehicles[0].path).sample_period_us * 1000
            start = time.monotonic_ns() + GO_LEAD_NS
            for n, ours in enumerate(pipes):
                ours.send(start + n * period_ns // len(pipes))
            started()
            results = [_receive(ours) for ours in pipes]
        else:
            results = built
    finally:
        for w in workers:
            if w.is_alive() and not all(r[0] == "ok" for r in results):
                w.terminate()
        for w in workers:
            w.join()
    for kind, value in results:
        if kind == "interrupted":
            raise KeyboardInterrupt
        if kind == "error":
            raise engine.FlightFailed(str(value))
    summaries = [value for _, value in results if isinstance(value, engine.RealTimeSummary)]
    rounds = engine.PacerCounts(*(sum(field) for field in zip(*(s.rounds for s in summaries))))
    return engine.RealTimeSummary([f for s in summaries for f in s.flights],
                                  [v for s in summaries for v in s.vehicles], rounds)


def _receive(conn) -> tuple[str, object]:
    try:
        return conn.recv()
    except EOFError:              # the worker died without a word
        return ("error", "a worker process of the fleet died")


def _worker(vehicles: Sequence[FleetVehicle], conn) -> None:
    """A fleet worker: build ``vehicles``, send ("built", ""), fly from the start time it is sent,
    send ("ok", summary); or ("error", why), ("interrupted", "")."""
    def go() -> int:
        conn.send(("built", ""))
        return int(conn.recv())

    try:
        summary, _ = _fly_share(vehicles, False, go)
        conn.send(("ok", summary))
    except engine.FlightFailed as exc:
        conn.send(("error", str(exc)))
    except (Terminate, KeyboardInterrupt):
        conn.send(("interrupted", ""))
    finally:
        conn.close()
