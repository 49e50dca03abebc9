"""``quadsitl fc``: the flight-controller process, a thin shell around :class:`FlightController`.

It connects to the plant (TCP client, PX4 convention), runs exactly one loop
iteration per plant sample, answers with HIL_ACTUATOR_CONTROLS and writes the
onboard log. Time comes only from the samples (integer us).
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import selectors
import socket
import sys
import time
from collections import deque

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.config import ConfigError, load_firmware_table
from fc_firmware.flight_controller import FlightController, Sample, make_param_table
from fc_firmware.flightlog import CONTROL_ARRAY, FlightLog
from fc_firmware.mavlink.link import UdpLink
from fc_firmware.mavlink import signing
from fc_firmware.mavlink.protocol import GroundStationProtocol
from fc_firmware.control.tilt_axis import MODE_NAMES
from simlink.framing import LinkClosed, MavStream
from fc_firmware.params import ParamError
from simlink.process import Terminate, logger, percentiles_us, stop_on_sigterm, stopping

BASE_PLANT_PORT = 4560
GCS_PORT, GCS_REMOTE_PORT = 18570, 14550       # PX4 SITL: GCS link
API_PORT, API_REMOTE_PORT = 14580, 14540       # PX4 SITL: offboard API link
GCS_BUDGET = 256                               # datagrams drained per link and iteration
MAX_SAMPLE_JUMP_US = 1_000_000                 # a sample further ahead is implausible: not adopted
ARMED_BIT = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
SETPOINT_MESSAGES = ("SET_ATTITUDE_TARGET", "MANUAL_CONTROL")
LOCKSTEP_FLAG = 1


log = logger("fc")


class LoopStats:
    """Per-iteration compute time and input error counters (wall-clock figures: never in the log)."""

    def __init__(self) -> None:
        self.iterations = 0
        self.compute_ns = deque(maxlen=100_000)
        self.turnaround_ns = 0                         # sum over iterations: sample read -> answer sent
        self.bad_samples = 0
        self.out_of_order = 0
        self.missed_samples = 0
        self.gcs_faults = 0
        self.period_error_ns = deque(maxlen=100_000)   # real time: |sample spacing on the wall clock - T|
        self.setpoint_latency_ns = deque(maxlen=100_000)  # GCS setpoint read -> the answer that applied it sent
        self.overruns = 0                              # iterations whose compute took longer than T
        self.repeated_samples = 0
        self.implausible_time = 0

    def summary(self) -> dict:
        c = self.compute_ns
        return {"iterations": self.iterations, "compute_us_mean": (sum(c) / len(c) / 1e3) if c else 0.0,
                **percentiles_us("compute_us", c),
                "bad_samples": self.bad_samples, "out_of_order": self.out_of_order,
                "missed_samples": self.missed_samples, "gcs_faults": self.gcs_faults,
                "repeated_samples": self.repeated_samples, "implausible_time": self.implausible_time,
                "overruns": self.overruns, "turnaround_us_mean": self.turnaround_ns / 1e3 / max(self.iterations, 1),
                "setpoints_timed": len(self.setpoint_latency_ns),
                **percentiles_us("period_error_us", self.period_error_ns),
                **percentiles_us("setpoint_latency_us", self.setpoint_latency_ns)}


class FirmwareProcess:
    def __init__(self, args: argparse.Namespace, fc: FlightController, schedule: list | None = None) -> None:
        self.args = args
        self.fc = fc
        self.schedule = list(schedule or [])
        self.gcs = GroundStationProtocol(fc, system_id=1 + args.instance)
        self.links: list[UdpLink] = []
        key = signing.load_key(args.signing_key) if args.signing_key else None
        if args.gcs:
            for k, (name, port, remote) in enumerate((("gcs", args.gcs_port, args.gcs_remote),
                                                      ("api", args.api_port, args.api_remote))):
                host, _, rport = remote.rpartition(":")
                self.links.append(UdpLink(name, (args.bind, port), (host or "127.0.0.1", int(rport)), 1 + args.instance,
                                          signing_key=key, link_id=k))
                log(f"{name} link on udp {self.links[-1].address[0]}:{self.links[-1].address[1]} -> {remote}"
                    + (" (signing required for state-changing messages)" if key else ""))
        self._last_idle_heartbeat = 0.0
        self.system_id = 1 + args.instance
        self.flog = FlightLog(args.log, self.system_id) if args.log else None
        self.stats = LoopStats()
        self.last_time_us = -1
        self.home_alt_mm: int | None = None
        self.last_controls = (0.0, 0.0, 0.0, 0.0)
        self._next_print_us = 0
        self._period_warned = False
        self._last_answer = None
        self._last_wall_ns = 0
        self._read_ns = 0                  # when the current sample was read (turnaround statistics)
        self._setpoint_read_ns: int | None = None   # when a GCS setpoint was read, until it is applied

    def event(self, time_us: int, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        log(f"t={max(time_us, 0) / 1e6:.3f} s: {text}")
        self.gcs.status_text(text, severity)
        if self.flog:
            self.flog.event(max(time_us, 0), text, severity)

    def _sample(self, m) -> Sample | None:
        q = tuple(m.attitude_quaternion)
        n = math.sqrt(sum(c * c for c in q)) if all(math.isfinite(c) for c in q) else 0.0
        rates = (m.rollspeed, m.pitchspeed, m.yawspeed)
        if n < 0.5 or abs(n - 1.0) > 0.1 or not all(math.isfinite(r) for r in rates):
            return None
        if self.home_alt_mm is None:
            self.home_alt_mm = m.alt
        return Sample(m.time_usec, tuple(c / n for c in q), rates, -(m.alt - self.home_alt_mm) / 1000.0)

    def iterate(self, link: MavStream, m) -> None:
        """One loop iteration on HIL_STATE_QUATERNION ``m``; always answers the sample."""
        t_us = m.time_usec
        if t_us == self.last_time_us and self._last_answer is not None:
            self.stats.repeated_samples += 1      # the plant re-sent it (a frame was lost): answer again
            link.send(self._last_answer)
            return
        if self.last_time_us >= 0 and t_us - self.last_time_us > MAX_SAMPLE_JUMP_US:
            self.stats.implausible_time += 1      # one bad frame must not move the time base
            if self.stats.implausible_time <= 10 or self.stats.implausible_time % 1000 == 0:
                self.event(self.last_time_us, f"sample t={t_us} us jumps more than {MAX_SAMPLE_JUMP_US} us ahead: "
                           f"ignored (#{self.stats.implausible_time})", mavlink2.MAV_SEVERITY_WARNING)
            return
        if t_us <= self.last_time_us:
            self.stats.out_of_order += 1
            if self.stats.out_of_order <= 10 or self.stats.out_of_order % 1000 == 0:
                self.event(self.last_time_us, f"sample t={t_us} us not after {self.last_time_us} us: ignored "
                           f"(#{self.stats.out_of_order})", mavlink2.MAV_SEVERITY_WARNING)
            return
        period = self.fc.params["VEH_PERIOD_US"]
        if not self.args.lockstep:      # real time: how regularly the samples (our loop ticks) arrive
            now = time.monotonic_ns()
            if self._last_wall_ns and t_us - self.last_time_us == period:
                self.stats.period_error_ns.append(abs(now - self._last_wall_ns - period * 1000))
            self._last_wall_ns = now
        if self.last_time_us >= 0:
            gap = t_us - self.last_time_us
            if gap > period:
                self.stats.missed_samples += gap // period - 1
            if gap % period and not self._period_warned:
                self._period_warned = True
                self.event(t_us, f"sample spacing {gap} us differs from VEH_PERIOD_US {period} us",
                           mavlink2.MAV_SEVERITY_WARNING)
        self.last_time_us = t_us
        sample = self._sample(m)
        if sample is None:   # hold the last command; count it
            self.stats.bad_samples += 1
            if self.stats.bad_samples <= 10 or self.stats.bad_samples % 1000 == 0:
                self.event(t_us, f"invalid sample (NaN or unnormalised quaternion): holding last command "
                           f"(#{self.stats.bad_samples})", mavlink2.MAV_SEVERITY_WARNING)
            controls = self.last_controls
        else:
            self._run_schedule(t_us)
            self.gcs.plant_ok = True
            self.serve_gcs(t_us)
            setpoint = self.gcs.setpoint(t_us)
            t0 = time.perf_counter_ns()
            out = self.fc.step(sample, setpoint)
            dt = time.perf_counter_ns() - t0
            self.stats.compute_ns.append(dt)
            if dt > period * 1000:
                self.stats.overruns += 1
            controls = out.controls
            for text in out.events:
                self.event(t_us, text)
            if self.flog:        # logged before the plant gets the answer: whatever it applied, the log holds
                self.flog.record(t_us, out.arrays)
        self.last_controls = controls
        mode = ARMED_BIT if self.fc.armed else 0
        flags = LOCKSTEP_FLAG if self.args.lockstep else 0
        self._last_answer = mavlink2.MAVLink_hil_actuator_controls_message(t_us, list(controls) + [0.0] * 12, mode, flags)
        link.send(self._last_answer)
        sent_ns = time.perf_counter_ns()
        self.stats.turnaround_ns += sent_ns - self._read_ns
        if self._setpoint_read_ns is not None and sample is not None:   # this iteration applied it
            self.stats.setpoint_latency_ns.append(sent_ns - self._setpoint_read_ns)
            self._setpoint_read_ns = None
        # the rest of the iteration runs while the plant integrates (lockstep waits only for the answer)
        if sample is not None:
            self._progress(t_us, out)
        self.stats.iterations += 1
        self.send_telemetry(t_us)

    def _run_schedule(self, t_us: int) -> None:
        """Scheduled parameter changes and commands due at this sample (simulation time)."""
        while self.schedule and self.schedule[0].time_us <= t_us:
            action = self.schedule.pop(0)
            if action.params:
                self.fc.params.update(action.params)
                self.event(t_us, "schedule: " + " ".join(f"{k}={v:g}" for k, v in action.params.items()))
            if action.command == "apply_inertia":
                self.fc.apply_inertia_estimates()
            elif action.command == "arm":
                self.fc.arm()
            elif action.command == "disarm":
                self.fc.disarm()

    def _progress(self, t_us: int, out) -> None:
        """A status line every --progress-s of simulation time (lockstep runs far faster than real time)."""
        if t_us >= self._next_print_us:
            self._next_print_us = t_us + round(self.args.progress_s * 1e6)
            c = out.arrays[CONTROL_ARRAY]
            print(f"t={t_us / 1e6:7.2f} s  {MODE_NAMES[self.fc.active_mode]:5s}"
                  f"  roll={math.degrees(c[0]):6.2f} deg  pitch={math.degrees(c[1]):6.2f} deg"
                  f"  ref=({math.degrees(c[6]):5.1f}, {math.degrees(c[7]):5.1f}) deg"
                  f"  Jx_hat={self.fc.roll.estimator.inertia:.4f}  Jy_hat={self.fc.pitch.estimator.inertia:.4f} kg m^2"
                  f"  z={c[9]:6.3f} m  {'armed' if self.fc.armed else 'disarmed'}", flush=True)

    def connect(self) -> MavStream:
        host, _, port = self.args.plant.rpartition(":")
        deadline = time.monotonic() + self.args.connect_timeout_s
        while True:
            try:
                sock = socket.create_connection((host or "127.0.0.1", int(port)), timeout=1.0)
                log(f"connected to plant {host}:{port}")
                # the loop controls on HIL_STATE_QUATERNION; HIL_SENSOR frames are only CRC-checked
                return MavStream(sock, self.system_id, 1, ignore=frozenset({mavlink2.MAVLINK_MSG_ID_HIL_SENSOR}))
            except OSError as exc:
                if time.monotonic() > deadline:
                    raise ConnectionError(f"no plant at {self.args.plant} within {self.args.connect_timeout_s} s: {exc}")
                time.sleep(0.05)

    def run(self) -> int:
        gc.freeze()       # start-up objects out of the collector's way: shorter pauses in the loop
        while True:
            link = self.connect()
            try:
                self.serve(link)
            except LinkClosed as exc:
                log(f"plant link closed at t={max(self.last_time_us, 0) / 1e6:.3f} s ({exc})")
            finally:
                link.close()
            if self.args.once:
                return 0
            # a new plant session: start over, disarmed
            self.fc.disarm()
            self.fc.take_events()
            self.event(self.last_time_us, "plant link lost: disarmed, waiting for a plant",
                       mavlink2.MAV_SEVERITY_CRITICAL)
            self.last_time_us = -1
            self.home_alt_mm = None
            self._last_answer = None

    def serve_gcs(self, now_us: int) -> None:
        """Drain every GCS link within its budget and answer (also while the plant is silent)."""
        for gl in self.links:
            for m, addr in gl.poll(GCS_BUDGET):
                if self._setpoint_read_ns is None and m.get_type() in SETPOINT_MESSAGES:
                    self._setpoint_read_ns = time.perf_counter_ns()   # the first since the last iteration
                try:
                    replies = self.gcs.handle(m, now_us)
                except Exception as exc:     # a protocol fault must never take the flight loop down
                    self._gcs_fault(f"{m.get_type()}: {exc!r}")
                    continue
                for r in replies:
                    if r.to_sender:
                        gl.send(r.msg, addr)
                    else:
                        for other in self.links:
                            other.send(r.msg)
            self.gcs.counters.bad_frames = sum(g.bad_frames for g in self.links)
            unsigned = sum(g.unsigned_rejected for g in self.links)
            if unsigned > self.gcs.counters.unsigned_rejected:
                self.gcs.counters.unsigned_rejected = unsigned
                if unsigned <= 10 or unsigned % 100 == 0:
                    self.gcs.status_text(f"unsigned, wrongly signed or replayed command rejected (#{unsigned})",
                                         mavlink2.MAV_SEVERITY_WARNING)

    def send_telemetry(self, now_us: int) -> None:
        if not self.links:
            return
        self.gcs.counters.bad_samples = self.stats.bad_samples
        try:
            msgs = self.gcs.telemetry(now_us)
        except Exception as exc:
            self._gcs_fault(f"telemetry: {exc!r}")
            return
        for msg in msgs:
            for gl in self.links:
                gl.send(msg)

    def _gcs_fault(self, text: str) -> None:
        self.gcs.counters.rejected_commands += 1
        self.stats.gcs_faults += 1
        if self.stats.gcs_faults <= 10 or self.stats.gcs_faults % 1000 == 0:
            log(f"GCS protocol fault #{self.stats.gcs_faults} (ignored, flight continues): {text}")

    def serve(self, link: MavStream) -> None:
        sel = selectors.DefaultSelector()
        sel.register(link.sock, selectors.EVENT_READ, None)
        for gl in self.links:
            sel.register(gl.sock, selectors.EVENT_READ, gl)
        timeout = self.args.sample_timeout_s
        last_sample = time.monotonic()
        reported = 0
        try:
            while True:
                plant_ready = False
                for key, _ in self._wait(sel, timeout):
                    if key.data is None:
                        plant_ready = True
                    else:
                        self.serve_gcs(max(self.last_time_us, 0))
                if plant_ready:
                    self._read_ns = time.perf_counter_ns()
                    for m in link.receive(0.0):
                        kind = m.get_type()
                        if kind == "HIL_STATE_QUATERNION":
                            self.iterate(link, m)
                        elif kind == "STATUSTEXT":      # the simulator's scenario events
                            self.event(max(self.last_time_us, 0), m.text, m.severity)
                    self.gcs.counters.plant_bad_frames = link.bad_frames
                    last_sample, reported = time.monotonic(), 0
                    continue
                self._read_ns = time.perf_counter_ns()
                for m in link.flush_pending():       # quiet: a pending partial frame was garbage
                    if m.get_type() == "HIL_STATE_QUATERNION":
                        self.iterate(link, m)
                silent = time.monotonic() - last_sample
                if silent >= timeout * (reported + 1):
                    reported += 1
                    self._plant_silent(silent, reported)
        finally:
            sel.close()

    def _wait(self, sel: selectors.BaseSelector, timeout_s: float) -> list:
        """Ready links: in lockstep polled for --spin-us first (no wake-up latency), then waited for."""
        if self.args.lockstep and self.args.spin_us > 0:
            return self._poll(sel, self.args.spin_us * 1e-6) or sel.select(timeout_s)
        return sel.select(timeout_s)

    @staticmethod
    def _poll(sel: selectors.BaseSelector, duration_s: float) -> list:
        """Ready links within ``duration_s``, polled (never blocks)."""
        end = time.perf_counter() + duration_s
        while True:
            ready = sel.select(0)
            if ready or time.perf_counter() >= end:
                return ready

    def _plant_silent(self, silent_s: float, reports: int) -> None:
        """No sample for ``silent_s``: lockstep reports a stall, real time fails safe; GCS stays served."""
        if reports == 1 or reports % 10 == 0:
            self.event(self.last_time_us, f"no plant sample for {silent_s:.1f} s "
                       f"({'lockstep stalled: time frozen' if self.args.lockstep else 'failsafe'})",
                       mavlink2.MAV_SEVERITY_WARNING)
        self.gcs.plant_ok = False
        if not self.args.lockstep and self.fc.armed:
            self.fc.disarm()
            self.fc.take_events()
            self.event(self.last_time_us, "failsafe: samples stopped, disarmed", mavlink2.MAV_SEVERITY_CRITICAL)
        now = time.monotonic()
        if self.links and now - self._last_idle_heartbeat >= 1.0:   # heartbeat on the wall clock while idle
            self._last_idle_heartbeat = now
            for gl in self.links:
                gl.send(self.gcs.heartbeat())
        self.send_telemetry(max(self.last_time_us, 0))

    def close(self) -> None:
        for gl in self.links:
            gl.close()
        if self.flog:
            self.flog.close()
        summary = {**self.stats.summary(), "gcs_datagrams": sum(g.datagrams for g in self.links),
                   "gcs_backlogged_polls": sum(g.backlogged for g in self.links)}
        log("done: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in summary.items()))
        if self.args.stats:
            with open(self.args.stats, "w") as f:
                json.dump(summary, f, indent=1)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--scenario", help="scenario/config TOML: its [firmware.params] are applied")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter (repeatable)")
    ap.add_argument("--instance", type=int, default=0, help="instance i: plant port 4560+i, system id 1+i")
    ap.add_argument("--plant", help="plant address HOST:PORT (default 127.0.0.1:4560+instance)")
    ap.add_argument("--log", help="write the onboard flight log (.tlog) here")
    ap.add_argument("--realtime", dest="lockstep", action="store_false", help="the plant runs in real time")
    ap.add_argument("--once", action="store_true", help="exit when the plant closes the link (end of a run)")
    ap.add_argument("--sample-timeout-s", type=float, default=0.1, help="report/failsafe after this long without samples")
    ap.add_argument("--connect-timeout-s", type=float, default=30.0, help="wait this long for the plant")
    ap.add_argument("--progress-s", type=float, default=1.0, help="print a status line every this many simulated s")
    ap.add_argument("--stats", help="write loop statistics (JSON) here at the end")
    ap.add_argument("--spin-us", type=float, default=0.0,
                    help="lockstep: poll the links this long before blocking (0: block at once); for a core per process")
    ap.add_argument("--no-gcs", dest="gcs", action="store_false", help="no ground-station links")
    ap.add_argument("--bind", default="127.0.0.1", help="address the GCS links bind to (default loopback only)")
    ap.add_argument("--gcs-port", type=int, help=f"GCS link port (default {GCS_PORT}+instance; 0: free port)")
    ap.add_argument("--gcs-remote", help=f"GCS address (default 127.0.0.1:{GCS_REMOTE_PORT}+instance)")
    ap.add_argument("--api-port", type=int, help=f"offboard API link port (default {API_PORT}+instance)")
    ap.add_argument("--api-remote", help=f"offboard API address (default 127.0.0.1:{API_REMOTE_PORT}+instance)")
    ap.add_argument("--signing-key", metavar="FILE",
                    help="MAVLink 2 signing key file (64 hex digits or a passphrase): state-changing messages must be signed")


def build_controller(args: argparse.Namespace) -> tuple[FlightController, list]:
    table = make_param_table()
    schedule = load_firmware_table(table, args.scenario) if args.scenario else []
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--param {item!r}: expected NAME=VALUE")
        try:
            table.set(name.strip().upper(), float(value))
        except ValueError as exc:
            raise ConfigError(f"--param {item!r}: {exc}") from None
    return FlightController(table), schedule


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="quadsitl fc", description=__doc__)
    add_arguments(ap)
    return run(ap.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    i = args.instance
    if not 0 <= i <= 254:
        log(f"error: --instance {i}: must be 0..254 (MAVLink system id 1 + instance)")
        return 2
    if args.plant is None:
        args.plant = f"127.0.0.1:{BASE_PLANT_PORT + i}"
    args.gcs_port = GCS_PORT + i if args.gcs_port is None else args.gcs_port
    args.api_port = API_PORT + i if args.api_port is None else args.api_port
    args.gcs_remote = args.gcs_remote or f"127.0.0.1:{GCS_REMOTE_PORT + i}"
    args.api_remote = args.api_remote or f"127.0.0.1:{API_REMOTE_PORT + i}"
    try:
        fc, schedule = build_controller(args)
    except (ConfigError, ParamError) as exc:
        log(f"error: {exc}")
        return 2
    stop_on_sigterm()
    try:
        proc = FirmwareProcess(args, fc, schedule)
    except signing.SigningError as exc:
        log(f"error: {exc}")
        return 2
    except OSError as exc:
        log(f"error: cannot open the GCS links: {exc}")
        return 3
    try:
        return proc.run()
    except Terminate as exc:
        log(f"stopped by {exc}")
        return 0
    except KeyboardInterrupt:
        log("interrupted")
        return 130
    except ConnectionError as exc:
        log(f"error: {exc}")
        return 3
    finally:
        stopping()            # a SIGTERM from now on must not cut close() and its summary short
        proc.close()


if __name__ == "__main__":
    sys.exit(main())
