"""The in-process engine: plant and firmware stepped in one process, no sockets, no framing.

``quadsitl run --inprocess`` and ``quadsitl check`` (by default) fly a scenario here. It drives
the same two shells as the two-process lockstep (:class:`sitl_plant.simulator.Simulator` and
:class:`fc_firmware.vehicle.firmware_process.FirmwareProcess`) through the same contract: every message
crosses as :func:`simlink.wire.through_wire` makes it, with exactly the values a MAVLink receiver
decodes (float32 fields, integer time, chars as bytes), in the order the plant sends them. So the
firmware computes the same numbers and its onboard log is byte-identical to the two-process
lockstep log of the same scenario (``tests/test_engine.py`` asserts it for every shipped scenario).

In real time (:class:`RealTimeFleet`: ``quadsitl run --inprocess --realtime``, ``quadsitl up
--inprocess``) a fleet flies in one process, or in a few (:mod:`gcs_tools.inprocess_fleet`), each
vehicle with its ground-station links if asked: one wake-up a period for all of a process's
vehicles. What the two-process path has and this one has not: the plant's resend of
a lost sample (nothing is lost here), a vehicle whose firmware is a process of its own (a peer
simulator's, a crash that stays one vehicle's), and the lockstep GCS links (``--gcs`` needs
``--realtime`` here: lockstep would run the links as fast as the flight).
"""
from __future__ import annotations

import argparse
import copy
import math
import time
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware import main as fc_main
from fc_firmware.parameters.config import ConfigError
from fc_firmware.vehicle.firmware_process import FirmwareProcess
from fc_firmware.parameters.params import ParamError
from fc_firmware.logger.flightlog import ARRAYS, CONTROL_ARRAY
from fc_firmware.logger.log_store import UlogConverter
from fc_firmware.mavlink.signing import SigningError
from gcs_tools.logread import COMMAND_TYPES, FlightData, LoggedMessage, LoggedPlan, StatusText
from gcs_tools.pacer import Pacer, PacerCounts
from simlink.framing import statustext
from simlink import slack_gc
from simlink.process import logger
from simlink.wire import through_wire
from sitl_plant import scenario as scenario_mod
from sitl_plant.simulator import SampleOut, Simulator

say = logger("engine")
ANSWER = mavlink2.MAVLink_hil_actuator_controls_message    # what answers a sample (HEARTBEATs are not)
INJECTION = mavlink2.MAVLink_command_long_message          # a failure injection (simlink.failures)
PLANT_WARNINGS_SHOWN = 10      # plant warnings printed in full; the rest counted
TIMEOUT_CHECK_SAMPLES = 100    # the wall clock is read every this many samples (when a timeout is set)
NO_PROGRESS_S = 1e9            # fly_to_memory: a status line only at the start


class FlightFailed(RuntimeError):
    """A flight that could not be flown to its end (bad input, no answer from the firmware)."""


class FlightSummary(NamedTuple):
    scenario: str
    log: str
    sim_time_s: float
    wall_s: float
    samples: int
    plant_warnings: int

    @property
    def rtf(self) -> float:
        return self.sim_time_s / max(self.wall_s, 1e-9)


class Mailbox:
    """Stands in for the HIL link on the firmware's side: keeps what the loop sends."""

    def __init__(self) -> None:
        self.sent: list = []

    def send(self, *msgs) -> None:
        self.sent.extend(msgs)


def firmware_args(path: Path, log: str, params: Sequence[str], progress_s: float, instance: int = 0,
                  stats: str | None = None, gcs: Sequence[str] | None = None,
                  realtime: bool = False, named: bool = False) -> argparse.Namespace:
    """The firmware's command line for this flight, parsed by its own parser (same defaults): no GCS
    links, unless ``gcs`` gives their options (``[]``: the default ports of the instance); with
    ``named``, status lines that begin with the vehicle (one of a fleet)."""
    ap = argparse.ArgumentParser(prog="quadsitl fc")
    fc_main.add_arguments(ap)
    argv = ["--scenario", str(path), "--log", log, "--once", "--instance", str(instance),
            "--progress-s", str(progress_s)]
    argv += ["--no-gcs"] if gcs is None else list(gcs)
    if realtime:
        argv.append("--realtime")
    if named:
        argv.append("--name-vehicle")
    for item in params:
        argv += ["--param", item]
    if stats:
        argv += ["--stats", stats]
    args = ap.parse_args(argv)
    fc_main.instance_defaults(args)
    return args


class MemoryLog:
    """Stands in for the onboard log (:class:`fc_firmware.logger.flightlog.FlightLog`) when a flight's
    records are wanted in memory, not in a file (``quadsitl sweep``): :meth:`data` is the
    :class:`~gcs_tools.logread.FlightData` that :func:`~gcs_tools.logread.read_log` would read
    from the .tlog of the same flight, value for value (the log holds float32, so do these
    columns; STATUSTEXTs as their MAVLink chunks and joined), without packing or parsing a frame."""

    def __init__(self) -> None:
        self.time_us: list[int] = []
        self.rows: dict[int, list[tuple[float, ...]]] = {i: [] for i in ARRAYS}
        self.events: list[tuple[int, str]] = []
        self.statustexts: list[StatusText] = []
        self.plans: list[LoggedPlan] = []
        self.origin: tuple[float, float, float] | None = None
        self.commands: list[LoggedMessage] = []

    def record(self, time_us: int, *arrays: tuple[float, ...] | None) -> None:
        """One iteration: the arrays in the order of ``FlightLog.record`` (control, adapt, nav, ...)."""
        self.time_us.append(time_us)
        for array_id, values in zip(ARRAYS, arrays):
            if values is not None:
                self.rows[array_id].append(values)

    def event(self, time_us: int, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        chunks = [m.text.decode(errors="replace") if isinstance(m.text, bytes) else m.text
                  for m in statustext(severity, text, 1)]
        self.events.extend((time_us, c) for c in chunks)
        self.statustexts.append(StatusText(time_us, severity, "".join(chunks)))

    def message(self, time_us: int, msg) -> None:
        """Another message of the log (the stored plans and their origin, commands and acks), kept as
        read_log keeps it."""
        m = through_wire(copy.copy(msg))      # a copy: packing stamps the header, and a command is still to be handled
        kind = m.get_type()
        if kind == "MISSION_COUNT":
            self.plans.append(LoggedPlan(time_us, m.mission_type, []))
        elif kind == "MISSION_ITEM_INT" and self.plans and self.plans[-1].mission_type == m.mission_type:
            self.plans[-1].items.append(m)
        elif kind == "GPS_GLOBAL_ORIGIN":
            self.origin = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
        elif kind in COMMAND_TYPES:
            self.commands.append(LoggedMessage(time_us, m))

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def data(self) -> FlightData:
        n = len(self.time_us)
        columns = {}
        for array_id, fields in ARRAYS.items():
            rows = self.rows[array_id]
            if len(rows) != n and array_id != CONTROL_ARRAY:
                continue                       # an array the firmware does not write (as read_log skips it)
            arr = np.array(rows, dtype=np.float32).astype(np.float64).reshape(-1, len(fields))
            columns.update({name: arr[:, i] for i, name in enumerate(fields)})
        return FlightData(np.array(self.time_us, dtype=np.int64), columns, list(self.events), list(self.statustexts),
                          list(self.plans), self.origin, list(self.commands))


class InProcessFlight:
    """One scenario flown in this process, one iteration at a time (the phases timed by bench/inprocess.py).

    Raises :class:`FlightFailed` with the reason for a scenario or parameter the firmware or the
    plant refuses."""

    def __init__(self, path: Path, log: str, params: Sequence[str] = (), duration_s: float | None = None,
                 progress_s: float = 1.0, instance: int = 0, stats: str | None = None,
                 gcs: Sequence[str] | None = None, realtime: bool = False,
                 converter: UlogConverter | None = None, named: bool = False) -> None:
        try:
            sc = scenario_mod.load(path)
            args = firmware_args(path, log, params, progress_s, instance, stats, gcs, realtime, named)
            ap, schedule = fc_main.build_controller(args)
        except (scenario_mod.ScenarioError, ConfigError, ParamError) as exc:
            raise FlightFailed(str(exc)) from None
        Path(log).parent.mkdir(parents=True, exist_ok=True)
        self.scenario = sc
        self.log = log
        self.duration_us = sc.duration_us if duration_s is None else round(duration_s * 1e6)
        self.sim = Simulator(sc)
        try:
            self.fw = FirmwareProcess(args, ap, schedule, converter)
        except (OSError, SigningError) as exc:     # a GCS link's port taken, a bad signing key
            raise FlightFailed(f"vehicle {1 + instance}'s GCS links (UDP {args.bind}:{args.gcs_port} and "
                               f":{args.api_port}): {exc}") from None
        self.box = Mailbox()
        self.ignored = self.fw.ignored_plant_ids     # what the firmware's link would only CRC-check
        self.sensors_read = bool(self.fw.state_input.reads - {"HIL_STATE_QUATERNION"})
        self.plant_warnings = 0

    @property
    def done(self) -> bool:
        return self.sim.time_us >= self.duration_us

    def sample(self) -> SampleOut:
        """The plant's sample (events applied, sensors read, messages encoded); without the sensor
        messages when the firmware reads none (EST_SOURCE 0: the wire would only CRC-check them)."""
        out = self.sim.sample(self.sensors_read)
        for ev in out.events:
            say(f"t={ev.time_us / 1e6:.3f} s: event: {ev.text}")
        return out

    def firmware(self, out: SampleOut):
        """The sample's messages handed to the firmware as decoded values; its answer."""
        fw, box, ignored = self.fw, self.box, self.ignored
        fw.read_ns = time.perf_counter_ns()
        for msg in (*out.messages, *out.texts):
            if type(msg).id not in ignored:
                fw.handle(box, through_wire(msg))
        answer = next((m for m in reversed(box.sent) if type(m) is ANSWER and m.time_usec == out.time_us), None)
        for m in box.sent:          # a failure injection, as the plant process takes it before the answer's step
            if type(m) is INJECTION:
                self.sim.inject(through_wire(m))
        box.sent.clear()
        if answer is None:
            raise FlightFailed(f"the firmware did not answer sample t={out.time_us} us")
        return answer

    def command(self, answer) -> None:
        """The answer handed back to the plant as decoded values."""
        warning = self.sim.command(through_wire(answer))
        if warning:
            self.plant_warnings += 1
            if self.plant_warnings <= PLANT_WARNINGS_SHOWN:
                say(f"t={self.sim.time_us / 1e6:.3f} s: plant: {warning}")

    def step(self) -> None:
        """The physics: one sample period."""
        self.sim.step()

    def fly_one_period(self) -> None:
        """One sample period: the plant's sample, the firmware's answer to it, the physics step."""
        self.command(self.firmware(self.sample()))
        self.sim.step()

    @property
    def samples(self) -> int:
        """The sample periods flown so far."""
        return self.sim.time_us // self.scenario.sample_period_us

    def summary(self, wall_s: float) -> FlightSummary:
        """The flight so far, flown in ``wall_s`` of wall clock."""
        return FlightSummary(self.scenario.name, self.log, self.sim.time_us / 1e6, wall_s, self.samples,
                             self.plant_warnings)

    def run(self, timeout_s: float | None = None) -> FlightSummary:
        """Fly to the end; close the log (also when a step raises). A flight still going after
        ``timeout_s`` wall-clock seconds raises :class:`FlightFailed`."""
        slack_gc.start()          # the firmware collects after each answer (simlink.slack_gc)
        start = time.monotonic()
        deadline = math.inf if timeout_s is None else start + timeout_s
        n = 0
        try:
            while not self.done:
                self.fly_one_period()
                n += 1
                if n % TIMEOUT_CHECK_SAMPLES == 0 and time.monotonic() > deadline:
                    raise FlightFailed(f"timed out: still flying after {timeout_s:g} s wall clock "
                                       f"(at t = {self.sim.time_us / 1e6:g} s of {self.duration_us / 1e6:g} s)")
        finally:
            self.fw.close()
            slack_gc.stop()
        return self.summary(time.monotonic() - start)


def fly_inprocess(path: Path, log: str, params: Sequence[str] = (), duration_s: float | None = None,
                  progress_s: float = 1.0, instance: int = 0, stats: str | None = None) -> FlightSummary:
    """Fly scenario file ``path`` to its end in this process, writing the firmware's log to ``log``.

    Raises :class:`FlightFailed` with the reason for a scenario or parameter the firmware or the
    plant refuses, or a sample the firmware does not answer."""
    return InProcessFlight(path, log, params, duration_s, progress_s, instance, stats).run()


class VehiclePacing(NamedTuple):
    """A vehicle of a real-time in-process flight: its samples, and those whose answer and step ended
    after the next sample was due (in the two-process real time: a command late at its plant)."""
    samples: int
    late: int


class RealTimeSummary(NamedTuple):
    flights: list[FlightSummary]
    vehicles: list[VehiclePacing]
    rounds: PacerCounts


class RealTimeFleet:
    """Vehicles flown in this process in real time (one process of :mod:`gcs_tools.inprocess_fleet`).

    Each round, at the wall-clock time it is due (:class:`gcs_tools.pacer.Pacer`), every vehicle
    in turn takes its sample, its firmware answers (and serves its GCS links, as after every answer)
    and its plant steps. So the process wakes once a period for the whole fleet and runs the
    vehicles back to back on warm caches, where two processes per vehicle wake three to four times
    a period each and pay a cold start every time (docs/benchmarks.md). The vehicles' clocks and
    logs are simulation time, as in every mode; a round that ends after the next is due is counted
    late for each vehicle whose part ended after it.

    ``clock_ns`` and ``sleep_s`` are the wall clock (a test's synthetic clock replaces them)."""

    def __init__(self, flights: Sequence[InProcessFlight], clock_ns: Callable[[], int] = time.monotonic_ns,
                 sleep_s: Callable[[float], None] = time.sleep) -> None:
        periods = {f.scenario.sample_period_us for f in flights}
        if len(periods) != 1:
            raise FlightFailed(f"the vehicles of a real-time in-process flight share one sample period, "
                               f"got {sorted(periods)} us")
        self.flights = list(flights)
        self.period_ns = periods.pop() * 1000
        self.clock_ns, self.sleep_s = clock_ns, sleep_s
        self.late = [0] * len(flights)
        self.pacer: Pacer | None = None          # the schedule, once flying

    def pacing(self) -> tuple[PacerCounts, list[VehiclePacing]]:
        """The rounds and each vehicle's samples so far (what a stopped fleet reports)."""
        rounds = self.pacer.counts if self.pacer is not None else PacerCounts(0, 0, 0, 0)
        return rounds, [VehiclePacing(f.samples, n) for f, n in zip(self.flights, self.late)]

    def run(self, start_ns: int | None = None) -> RealTimeSummary:
        """Fly every vehicle to its end, the first round due at ``start_ns`` on ``clock_ns`` (default:
        now); close their logs and links (also when a step raises)."""
        clock, flights = self.clock_ns, self.flights
        slack_gc.start()
        start = time.monotonic()
        pacer = self.pacer = Pacer(self.period_ns, clock() if start_ns is None else start_ns)
        try:
            while True:
                flying = [(k, f) for k, f in enumerate(flights) if not f.done]
                if not flying:
                    break
                wait = pacer.wait_ns(clock())
                if wait:
                    self.sleep_s(wait / 1e9)
                deadline = pacer.due_ns + self.period_ns
                for k, f in flying:
                    f.fly_one_period()
                    if clock() > deadline:
                        self.late[k] += 1
                pacer.finished(clock())
        finally:
            for f in flights:
                f.fw.close()
            slack_gc.stop()
        wall = time.monotonic() - start
        rounds, vehicles = self.pacing()
        return RealTimeSummary([f.summary(wall) for f in flights], vehicles, rounds)


def pacing_text(rounds: PacerCounts, vehicles: Sequence[VehiclePacing], rounds_note: str = "") -> str:
    """How a real-time in-process flight kept its schedule, as ``run`` and a stopped fleet print it
    (``rounds_note`` follows the rounds)."""
    return (f"late periods {rounds.late} of {rounds.rounds}{rounds_note}, late samples "
            f"{sum(v.late for v in vehicles)} of {sum(v.samples for v in vehicles)}, stalls {rounds.resyncs}")


class TeeLog:
    """The onboard log written to its file and kept in memory at once (``quadsitl check`` judges the
    flight on the memory, value for value what reading the file would give, and the user keeps
    the file)."""

    def __init__(self, file_log, memory: MemoryLog) -> None:
        self.file, self.memory = file_log, memory

    def record(self, time_us: int, *arrays: tuple[float, ...] | None) -> None:
        self.file.record(time_us, *arrays)
        self.memory.record(time_us, *arrays)

    def event(self, time_us: int, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        self.file.event(time_us, text, severity)
        self.memory.event(time_us, text, severity)

    def message(self, time_us: int, msg) -> None:
        self.file.message(time_us, msg)
        self.memory.message(time_us, msg)

    def flush(self) -> None:
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def fly_and_keep(path: Path, log: str, timeout_s: float | None = None, params: Sequence[str] = (),
                 duration_s: float | None = None, progress_s: float = NO_PROGRESS_S, instance: int = 0,
                 stats: str | None = None) -> tuple[FlightSummary, FlightData]:
    """Fly ``path`` in this process writing its .tlog to ``log`` (as :func:`fly_inprocess`) and return
    the log's contents too (:class:`MemoryLog`: no reading back)."""
    flight = InProcessFlight(path, log, params, duration_s, progress_s, instance, stats)
    memory = MemoryLog()
    flight.fw.flog = TeeLog(flight.fw.flog, memory)
    return flight.run(timeout_s), memory.data()


def fly_to_memory(path: Path, params: Sequence[str] = (), duration_s: float | None = None,
                  timeout_s: float | None = None) -> tuple[FlightSummary, FlightData]:
    """Fly scenario file ``path`` in this process with the log kept in memory (:class:`MemoryLog`):
    its summary and the :class:`~gcs_tools.logread.FlightData` its .tlog would hold. No file is
    written; one status line at the start, no progress lines after it. Raises :class:`FlightFailed` as :func:`fly_inprocess`,
    and for a flight longer than ``timeout_s`` wall-clock seconds."""
    flight = InProcessFlight(path, "", params, duration_s, progress_s=NO_PROGRESS_S)
    memory = MemoryLog()
    flight.fw.flog = memory
    return flight.run(timeout_s), memory.data()
