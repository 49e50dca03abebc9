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

from fc_firmware.main import instance_refusal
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
    named: bool = False          # its status lines begin with "vehicle N: " (one of several)


class Flown(NamedTuple):
    summary: engine.RealTimeSummary
    processes: int
    data: FlightData | None      # the first vehicle's log contents, if kept


def refusal(vehicles: Sequence[FleetVehicle]) -> str | None:
    """Why ``vehicles`` cannot fly as one in-process real-time fleet (None: they can): none, an
    instance out of range, scenarios of different sample periods (one schedule paces them all)."""
    if not vehicles:
        return "no vehicles (--instances must be at least 1)"
    bad = [why for why in map(instance_refusal, (v.instance for v in vehicles)) if why]
    if bad:
        return bad[0]
    periods: dict[int, list[str]] = {}
    for path in dict.fromkeys(v.path for v in vehicles):
        try:
            periods.setdefault(scenario_mod.load(path).sample_period_us, []).append(Path(path).stem)
        except scenario_mod.ScenarioError as exc:
            return str(exc)
    if len(periods) > 1:
        return ("the vehicles of a real-time in-process fleet share one sample period, got "
                + "; ".join(f"{us} us ({', '.join(names)})" for us, names in sorted(periods.items())))
    return None


def fly(vehicles: Sequence[FleetVehicle], keep: bool = False, cores: int | None = None,
        started: Callable[[], None] = lambda: None) -> Flown:
    """Fly ``vehicles`` (as :func:`refusal` passed them) in real time to their ends (see the module
    docstring), calling ``started()`` once all are built and flying; with ``keep`` (one process) the
    first vehicle's log contents kept in memory too. Raises :class:`gcs_tools.engine.FlightFailed`;
    Terminate or KeyboardInterrupt when stopped."""
    parts = shares(len(vehicles), processes_for(len(vehicles), cores or len(os.sched_getaffinity(0))))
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
                                                  v.stats, v.gcs, realtime=True, converter=converter,
                                                  named=v.named))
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
    except (Terminate, KeyboardInterrupt):      # stopped: how real time was kept until then
        say(f"{_label(vehicles)} stopped: {engine.pacing_text(*fleet.pacing())}")
        raise
    finally:
        converter.close()
    return summary, data_of.data() if data_of is not None else None


def _fly_in_workers(vehicles: Sequence[FleetVehicle], parts: list[range],
                    started: Callable[[], None]) -> engine.RealTimeSummary:
    """Each part of the vehicles flown by a worker process of its own (the module docstring). The
    workers' messages are read as they come, from whichever sends: the first failure or death stops
    them all at once, as a signal to this process does."""
    import multiprocessing
    from multiprocessing.connection import wait

    ctx = multiprocessing.get_context("fork")
    pipes: list = []
    workers: list = []
    try:
        for part in parts:
            ours, theirs = ctx.Pipe()
            pipes.append(ours)
            w = ctx.Process(target=_worker, args=([vehicles[k] for k in part], theirs, pipes, os.getpid()),
                            daemon=True)
            workers.append(w)            # before start: a signal now still finds it in _stop
            w.start()
            theirs.close()
        labels = [_label([vehicles[k] for k in part]) for part in parts]

        def gather(expected: str) -> list[object]:
            """Each worker's next message, which must be ``expected``; FlightFailed at the first that is
            not. A worker interrupted while this process was not (a signal to it alone) fails the fleet
            naming its vehicles: a signal to the command, or to its group, reaches this process first."""
            got: dict[int, object] = {}
            while len(got) < len(pipes):
                ready = wait([c for n, c in enumerate(pipes) if n not in got])
                for n in [n for n, c in enumerate(pipes) if c in ready]:
                    try:
                        kind, value = pipes[n].recv()
                    except EOFError:
                        kind, value = "error", f"the worker process of {labels[n]} died (exit {_exit(workers[n])})"
                    if kind == "interrupted":
                        kind, value = "error", f"the worker process of {labels[n]} was stopped by a signal to it"
                    if kind != expected:
                        raise engine.FlightFailed(str(value))
                    got[n] = value
            return [got[n] for n in range(len(pipes))]

        gather("built")
        period_ns = scenario_mod.load(vehicles[0].path).sample_period_us * 1000
        start = time.monotonic_ns() + GO_LEAD_NS
        for n, ours in enumerate(pipes):
            ours.send(start + n * period_ns // len(pipes))
        started()
        summaries = [s for s in gather("ok") if isinstance(s, engine.RealTimeSummary)]
    finally:
        _stop(workers)
        for ours in pipes:
            ours.close()
    rounds = engine.PacerCounts(*(sum(field) for field in zip(*(s.rounds for s in summaries))))
    return engine.RealTimeSummary([f for s in summaries for f in s.flights],
                                  [v for s in summaries for v in s.vehicles], rounds)


def _label(vehicles: Sequence[FleetVehicle]) -> str:
    ids = [1 + v.instance for v in vehicles]
    return f"vehicles {ids[0]}-{ids[-1]}" if len(ids) > 1 else f"vehicle {ids[0]}"


def _exit(worker) -> object:
    worker.join(timeout=1.0)
    return worker.exitcode


STOP_WAIT_S = 10.0        # a stopped worker closes its logs and links within this, else it is killed


def _stop(workers: list) -> None:
    """Every worker still running asked to stop (SIGTERM, and SIGCONT for one that is stopped: it
    closes its logs and links), then reaped; those still running after ``STOP_WAIT_S`` in all, killed."""
    import signal
    for w in workers:
        if w.pid is not None and w.is_alive():
            w.terminate()
            os.kill(w.pid, signal.SIGCONT)
    deadline = time.monotonic() + STOP_WAIT_S
    for w in workers:
        if w.pid is None:                # never started
            continue
        w.join(timeout=max(deadline - time.monotonic(), 0.0))
        if w.is_alive():
            w.kill()
            w.join()


def _worker(vehicles: Sequence[FleetVehicle], conn, parents_ends: list, parent: int) -> None:
    """A fleet worker: build ``vehicles``, send ("built", ""), fly from the start time it is sent,
    send ("ok", summary); or ("error", why), ("interrupted", ""). ``parents_ends``: the parent's
    ends of the pipes forked so far (closed here: they are not this worker's)."""
    for end in parents_ends:
        end.close()
    _stop_with_parent(parent)

    def go() -> int:
        conn.send(("built", ""))
        return int(conn.recv())

    try:
        summary, _ = _fly_share(vehicles, False, go)
        conn.send(("ok", summary))
    except engine.FlightFailed as exc:
        conn.send(("error", str(exc)))
    except (Terminate, KeyboardInterrupt, EOFError):      # EOFError: the parent gone before GO
        conn.send(("interrupted", ""))
    except Exception as exc:          # a fault, not an input: reported as the fleet's failure, not a traceback
        conn.send(("error", f"{_label(vehicles)}: {exc!r}"))
    finally:
        conn.close()


def _stop_with_parent(parent: int) -> None:
    """A worker gets SIGTERM when its parent dies (Linux ``PR_SET_PDEATHSIG``): a fleet whose command
    was killed does not fly on with its ports bound. A parent already gone before the call: stop
    now. Elsewhere a no-op."""
    import ctypes
    import signal
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM))          # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGTERM)
