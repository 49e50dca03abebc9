"""The flight-controller process shell: the loop that wires the pure units to the links.

One iteration per plant sample (HIL_STATE_QUATERNION, or HIL_SENSOR with EST_SOURCE 1: the state
input's tick, :mod:`fc_firmware.vehicle.state_input`): the time base decides whether the sample is
run (:mod:`fc_firmware.vehicle.sample_gate`), the schedule is applied,
:class:`~fc_firmware.vehicle.inner_loop.InnerLoop` computes the rotor commands, the log is
written, the plant answered; then telemetry is sent and the ground-station links are read within
their wall-time budget (:mod:`fc_firmware.mavlink.rx_budget`). The plant's socket is always
drained before the loop judges it silent (:mod:`fc_firmware.commander.plant_watch`); of the samples queued
after a stall every one is fed to the estimator in order, only the newest runs the controllers and is answered. Everything here is wiring, timing statistics and I/O;
every decision lives in a pure unit.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import selectors
import socket
import sys
import time
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.vehicle import schedule as schedule_mod
from fc_firmware.parameters.config import ScheduledAction
from fc_firmware.control.tilt_axis import MODE_NAMES
from fc_firmware.vehicle.autopilot import Autopilot
from fc_firmware.vehicle.inner_loop import StepOutput
from fc_firmware.logger.flightlog import FlightLog, LogSink
from fc_firmware.logger.log_store import SnapshotStore, UlogConverter
from fc_firmware.logger.loop_stats import LoopStats, report_due
from fc_firmware.mavlink.gcs_links import GcsLinks
from fc_firmware.mavlink.protocol import GroundStationProtocol
from fc_firmware.navigator.mission.storage import log_messages as mission_log_messages
from fc_firmware.commander.commander import MODE_HOLD, MODE_LAND
from fc_firmware.commander.plant_watch import Gap, LossAction, PlantWatch, Queued, batch_roles, loss_action
from fc_firmware.vehicle.sample_gate import MAX_SAMPLE_JUMP_US, TimeBase, SampleTime
from simlink import failures
from simlink.framing import LinkClosed, MavStream
from simlink.hil import ARMED_BIT, LOCKSTEP_FLAG
from simlink import sched, slack_gc
from simlink.process import done_text, logger
from simlink.spin import policy_for, spin_text


log = logger("fc")

class PlantLink(Protocol):
    """Where the loop's answers go: the HIL link (:class:`~simlink.framing.MavStream`) or the
    in-process engine's mailbox."""

    def send(self, *msgs) -> None: ...


LOG_SIZE_CHECK_EVERY = 1000      # iterations between two looks at the log's size (--log-max-mb)
PLANT_HEARTBEAT_US = 1_000_000     # HEARTBEAT to the plant every simulated second (and at connect)

#: the plant's sensor messages, by name and id: those the state input does not read (EST_SOURCE) are
#: only CRC-checked on the link and skipped by the in-process engine
SENSOR_MESSAGES = {"HIL_SENSOR": mavlink2.MAVLINK_MSG_ID_HIL_SENSOR, "HIL_GPS": mavlink2.MAVLINK_MSG_ID_HIL_GPS}


class FirmwareProcess:
    def __init__(self, args: argparse.Namespace, ap: Autopilot,
                 schedule: list[ScheduledAction] | None = None, converter: UlogConverter | None = None) -> None:
        """``converter``: the ULog converter of the process, shared by its firmwares (an in-process fleet);
        by default the log store starts its own."""
        self.args = args
        self.sched = sched.Scheduling("normal", "normal")    # the loop's scheduler (``--sched-fifo``: simlink.sched)
        self.ap = ap
        self.fc = ap.fc                    # the inner loop
        self.schedule = schedule_mod.Schedule(schedule)
        self.clock = TimeBase()
        self.system_id = 1 + args.instance
        self._named = self.system_id if getattr(args, "name_vehicle", False) else None   # one of a fleet: named
        self._status_prefix = f"vehicle {self._named}: " if self._named is not None else ""
        self.gcs = GroundStationProtocol(ap, system_id=self.system_id)
        self.links = GcsLinks(self.gcs, log, self._log_message)
        if args.gcs:
            self.links.open(args.bind, [("gcs", args.gcs_port, args.gcs_remote), ("api", args.api_port, args.api_remote)],
                            self.system_id, args.signing_key)
        self._last_idle_heartbeat = 0.0
        self.flog: LogSink | None = FlightLog(args.log, self.system_id) if args.log else None
        self.log_store = SnapshotStore(args.log, ap.params, log, converter) if args.log and args.gcs else None
        if self.log_store is not None:      # log download and FTP /log serve the onboard log as ULog
            self.gcs.serve_logs(self.log_store)
        self._log_full = False               # --log-max-mb reached: control records stop, events go on
        self.stats = LoopStats()
        self.watch = PlantWatch(args.sample_timeout_s)
        self.state_input = ap.state_input           # which message runs the loop, the state it runs on
        self._refused_seen = 0
        self.last_controls: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self._next_print_us = 0
        self._next_plant_heartbeat_us = 0
        self._plant_link: MavStream | None = None
        self._last_answer: object | None = None
        self._last_wall_ns = 0
        self._last_run_us = -1             # the sample the loop last ran (real-time spacing statistic)
        self._plans_logged = dict(ap.missions.revision)   # the plan revisions already in the log
        self.read_ns = 0                  # when the current sample was read (turnaround statistics)
        self.spin = policy_for(args.spin_us if args.lockstep else 0.0)   # real time never polls
        self.gc = slack_gc.SlackCollector()     # the cyclic collector, run after the answer is sent

    def event(self, time_us: int, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO, logged: bool = True) -> None:
        """Report ``text`` (stderr, GCS); ``logged``: also into the onboard log (not for wall-clock notices
        in lockstep, which would make the log depend on the machine's speed)."""
        log(f"t={max(time_us, 0) / 1e6:.3f} s: {text}")
        self.gcs.status_text(text, severity)
        if self.flog and logged:
            self.flog.event(max(time_us, 0), text, severity)

    @property
    def last_time_us(self) -> int:
        return self.clock.last_us

    def _refused(self, time_us: int, step, count: int) -> None:
        """A sample time the clock did not adopt: reported (rate-limited), never run."""
        if report_due(count):
            last = self.clock.last_us
            why = (f"jumps more than {MAX_SAMPLE_JUMP_US} us ahead" if step.verdict is SampleTime.IMPLAUSIBLE
                   else f"not after {last} us")
            self.event(last, f"sample t={time_us} us {why}: ignored (#{count})", mavlink2.MAV_SEVERITY_WARNING)

    @property
    def ignored_plant_ids(self) -> frozenset[int]:
        """Message ids of the plant's messages this loop does not read."""
        reads = self.state_input.reads
        return frozenset(i for name, i in SENSOR_MESSAGES.items() if name not in reads)

    def handle(self, link: PlantLink, m) -> None:
        """One message from the plant (decoded): the state input's tick runs an iteration (HIL_STATE_QUATERNION,
        or HIL_SENSOR with EST_SOURCE 1), the other messages it reads are handed to it, a text is an event."""
        kind = m.get_type()
        si = self.state_input
        if kind == si.tick:
            self.iterate(link, m)
        elif kind == "STATUSTEXT":      # the simulator's scenario events
            self.event(max(self.last_time_us, 0), m.text, m.severity)
        elif kind in si.reads:
            si.take(m)
            self._report_refused()

    def _report_refused(self) -> None:
        """Bad sensor input the state input refused since the last call: reported (rate-limited)."""
        si = self.state_input
        if si.rejected > self._refused_seen:
            self._refused_seen = si.rejected
            if report_due(si.rejected):
                self.event(max(self.last_time_us, 0), f"sensor input refused, not fused: {si.last_rejected} "
                           f"(#{si.rejected})", mavlink2.MAV_SEVERITY_WARNING)

    def handle_batch(self, link: PlantLink, msgs: list) -> None:
        """The messages of one read from the plant, in order (:func:`batch_roles`): of several ticks
        (samples queued during a stall) every one goes through the clock and the state input (the
        estimator), only the newest runs the controllers and is answered; the older ones are counted
        as stale (the controllers never ran on them)."""
        if len(msgs) == 1:
            self.handle(link, msgs[0])
            return
        tick = self.state_input.tick
        roles = batch_roles([m.get_type() for m in msgs], [getattr(m, "time_usec", 0) for m in msgs], tick,
                            self.clock.last_us)
        newest = next((m.time_usec for m, r in zip(msgs, roles) if r is Queued.ANSWER), None)
        fed, fed_ns = 0, 0
        for m, r in zip(msgs, roles):
            if r is Queued.ANSWER or r is Queued.MESSAGE:
                self.handle(link, m)
                continue
            if r is Queued.ESTIMATE:
                t0 = time.perf_counter_ns()
                self.catch_up(m)
                fed, fed_ns = fed + 1, fed_ns + time.perf_counter_ns() - t0
            if m.time_usec != newest:     # not a resent copy of the newest: a sample the controllers never ran
                self.stats.stale_samples += 1
        if fed:
            self.stats.caught_up(fed, fed_ns)

    def catch_up(self, m) -> None:
        """A tick queued behind a newer one of the same read: through the sample clock and the state
        input (onboard: the estimator predicts with it and fuses what it carries), in order; neither
        the controllers nor the log nor an answer."""
        if self._adopt(m.time_usec, self.fc.params.integer("VEH_PERIOD_US")) is not SampleTime.NEW:
            return
        self.state_input.catch_up(m)
        self._report_refused()
        self._report_health(m.time_usec)

    def _adopt(self, t_us: int, period: int) -> SampleTime:
        """The sample clock's verdict on ``t_us`` (``period``: VEH_PERIOD_US); a refused time and an odd
        spacing are reported."""
        last_us = self.clock.last_us
        step = self.clock.check(t_us, period)
        if step.verdict is SampleTime.REPEATED:
            return step.verdict
        if step.verdict is not SampleTime.NEW:
            self._refused(t_us, step, self.clock.implausible if step.verdict is SampleTime.IMPLAUSIBLE
                          else self.clock.out_of_order)
            return step.verdict
        if step.resynced:
            self.event(t_us, f"sample time jumped {(t_us - last_us) / 1e6:.2f} s after a gap: time base re-synced",
                       mavlink2.MAV_SEVERITY_WARNING)
        if step.odd_spacing:
            self.event(t_us, f"sample spacing {t_us - last_us} us differs from VEH_PERIOD_US {period} us",
                       mavlink2.MAV_SEVERITY_WARNING)
        return step.verdict

    def _report_health(self, t_us: int) -> None:
        """The state input's health changes since the last call, as events."""
        for lost, text in self.state_input.health_notices():
            self.event(t_us, text, mavlink2.MAV_SEVERITY_WARNING if lost else mavlink2.MAV_SEVERITY_INFO)

    def iterate(self, link: PlantLink, m) -> None:
        """One loop iteration on the tick ``m`` (HIL_STATE_QUATERNION, or HIL_SENSOR with EST_SOURCE 1);
        always answers a sample it adopts."""
        t_us = m.time_usec
        period = self.fc.params.integer("VEH_PERIOD_US")
        verdict = self._adopt(t_us, period)
        if verdict is SampleTime.REPEATED:
            if self._last_answer is not None:   # the plant re-sent it (a frame was lost): answer again
                link.send(self._last_answer)
            return
        if verdict is not SampleTime.NEW:
            return
        if not self.args.lockstep:      # real time: how regularly the samples (our loop ticks) arrive
            now = time.monotonic_ns()
            if self._last_wall_ns and t_us - self._last_run_us == period:
                self.stats.period_error_ns.append(abs(now - self._last_wall_ns - period * 1000))
            self._last_wall_ns, self._last_run_us = now, t_us
        si = self.state_input
        sample = si.sample(m)
        self._report_refused()
        out: StepOutput | None = None
        self._report_health(t_us)
        if sample is None:   # hold the last command; count it
            self.stats.bad_samples += 1
            if report_due(self.stats.bad_samples):
                why = ("sensor sample refused or no attitude estimate yet" if si.onboard
                       else "NaN or unnormalised quaternion")
                self.event(t_us, f"invalid sample ({why}): holding last command "
                           f"(#{self.stats.bad_samples})", mavlink2.MAV_SEVERITY_WARNING)
            controls = self.last_controls
        else:
            if self.ap.origin is None:
                self.ap.origin = si.geo_origin()
            self.ap.plant_ok = True
            for action in self.schedule.due(t_us):
                for text in schedule_mod.apply(action, self.ap, t_us):
                    self.event(t_us, text)
            t0 = time.perf_counter_ns()
            out = self.ap.step(sample)
            dt = time.perf_counter_ns() - t0
            self.stats.compute_ns.append(dt)
            if dt > period * 1000:
                self.stats.overruns += 1
            controls = out.controls
            for text in out.events:
                self.event(t_us, text)
            for notice in self.ap.commander.take_notices():
                self.event(t_us, notice.text, notice.severity)
            if self.flog and self.ap.missions.revision != self._plans_logged:
                self._log_plans(t_us)
            if self.flog and not self._log_full:   # logged before the plant gets the answer: whatever it applied, the log holds
                self.flog.record(t_us, out.control, out.roll + out.pitch, out.nav, si.record())
                if self.stats.iterations % LOG_SIZE_CHECK_EVERY == 0:
                    self._check_log_size(t_us)
        self.last_controls = controls
        mode = ARMED_BIT if self.fc.armed or self.ap.motor_test.running else 0   # a motor test drives the rotors
        flags = LOCKSTEP_FLAG if self.args.lockstep else 0
        self._last_answer = mavlink2.MAVLink_hil_actuator_controls_message(t_us, list(controls) + [0.0] * 12, mode, flags)
        if self.ap.injections:          # before the answer: the plant applies them to the step it commands
            link.send(*self._forward_injections(t_us), self._last_answer)
        else:
            link.send(self._last_answer)
        sent_ns = time.perf_counter_ns()
        self.stats.turnaround_ns += sent_ns - self.read_ns
        if sent_ns - self.read_ns > period * 1000:
            self.stats.late_answers += 1
        self.links.budget.open(time.monotonic_ns())      # the GCS links' share of this iteration starts now
        setpoint_read_ns = self.links.take_setpoint_read_ns() if out is not None else None
        if setpoint_read_ns is not None:     # this iteration applied it
            self.stats.setpoint_latency_ns.append(sent_ns - setpoint_read_ns)
        # the rest of the iteration runs while the plant integrates (lockstep waits only for the answer)
        if t_us >= self._next_plant_heartbeat_us:      # PX4 heartbeats its simulator once a second
            self._next_plant_heartbeat_us = t_us + PLANT_HEARTBEAT_US
            link.send(self.gcs.heartbeat())
        if out is not None:
            self._progress(t_us, out)
        self.stats.iterations += 1
        self.send_telemetry(t_us)
        self.serve_gcs(t_us)
        self.gc.collect()

    def _forward_injections(self, t_us: int) -> list:
        """The accepted failure injections as the plant's COMMAND_LONGs (simlink.failures), reported."""
        out = []
        for inj in self.ap.injections:
            self.event(t_us, f"failure injected: {inj.text}", mavlink2.MAV_SEVERITY_WARNING)
            out.append(failures.to_plant(inj))
        self.ap.injections.clear()
        return out

    def serve_gcs(self, now_us: int) -> None:
        """The GCS links, within what is left of this iteration's budget (after the plant's answer)."""
        p = self.fc.params
        self.links.serve(max(now_us, 0), p.integer("GCS_RX_BUDGET_US") * 1000, p.integer("VEH_PERIOD_US") * 1000)

    def _check_log_size(self, t_us: int) -> None:
        """--log-max-mb: once the log is that large, its per-iteration records stop (events still logged)."""
        limit_mb = getattr(self.args, "log_max_mb", 0.0) or 0.0
        if limit_mb > 0 and self.args.log and os.path.getsize(self.args.log) >= limit_mb * 1e6:
            self._log_full = True
            self.event(t_us, f"log reached --log-max-mb {limit_mb:g} MB: per-iteration records stop",
                       mavlink2.MAV_SEVERITY_WARNING)

    def _log_message(self, t_us: int, msg) -> None:
        """A command received or an ack sent, into the onboard log (docs/telemetry.md)."""
        if self.flog is not None:
            self.flog.message(max(t_us, 0), msg)

    def _log_plans(self, t_us: int) -> None:
        """The newly stored plans into the log (with the origin they are placed about), for plots."""
        assert self.flog is not None
        store, origin = self.ap.missions, self.ap.origin
        if origin is not None:
            self.flog.message(t_us, mavlink2.MAVLink_gps_global_origin_message(
                round(origin.lat_deg * 1e7), round(origin.lon_deg * 1e7), round(origin.alt_m * 1000), t_us))
        for mission_type, revision in store.revision.items():
            if self._plans_logged.get(mission_type) != revision:
                for msg in mission_log_messages(store.plan(mission_type), mission_type):
                    self.flog.message(t_us, msg)
        self._plans_logged = dict(store.revision)

    def _progress(self, t_us: int, out: StepOutput) -> None:
        """A status line every --progress-s of simulation time (lockstep runs far faster than real time)."""
        if t_us >= self._next_print_us:
            self._next_print_us = t_us + round(self.args.progress_s * 1e6)
            c = out.control
            # one write with its newline (print writes the newline apart): a fleet's firmwares share a pipe
            sys.stdout.write(f"{self._status_prefix}t={t_us / 1e6:7.2f} s  {MODE_NAMES[self.fc.active_mode]:5s}"
                             f"  roll={math.degrees(c.roll_rad):6.2f} deg  pitch={math.degrees(c.pitch_rad):6.2f} deg"
                             f"  ref=({math.degrees(c.roll_ref_rad):5.1f}, {math.degrees(c.pitch_ref_rad):5.1f}) deg"
                             f"  Jx_hat={self.fc.roll.estimator.inertia:.4f}"
                             f"  Jy_hat={self.fc.pitch.estimator.inertia:.4f} kg m^2"
                             f"  z={c.z_m:6.3f} m  {'armed' if self.fc.armed else 'disarmed'}\n")
            sys.stdout.flush()

    def connect(self) -> MavStream:
        host, _, port = self.args.plant.rpartition(":")
        deadline = time.monotonic() + self.args.connect_timeout_s
        while True:
            try:
                sock = socket.create_connection((host or "127.0.0.1", int(port)), timeout=1.0)
                log(f"connected to plant {host}:{port}")
                # the plant messages the state input does not read are only CRC-checked
                link = MavStream(sock, self.system_id, 1, ignore=self.ignored_plant_ids)
                link.send(self.gcs.heartbeat())   # as PX4 does at connect: some simulators wait for it
                return link
            except OSError as exc:
                if time.monotonic() > deadline:
                    raise ConnectionError(f"no plant at {self.args.plant} within {self.args.connect_timeout_s} s: {exc}")
                time.sleep(0.05)

    def run(self) -> int:
        slack_gc.start()
        if self.args.sched_fifo:
            self.sched = sched.enter()
            log(self.sched.text())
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
            self.clock.reset()
            self.watch.reset()
            self.state_input.reset()
            self._refused_seen = 0
            self.ap.origin = None
            self._last_answer = None
            self._next_plant_heartbeat_us = 0

    def send_telemetry(self, now_us: int) -> None:
        self.gcs.counters.bad_samples = self.stats.bad_samples
        self.gcs.counters.rejected_sensor_input = self.state_input.rejected
        self.links.send_telemetry(now_us)

    def serve(self, link: MavStream) -> None:
        self._plant_link = link
        plant_only = selectors.DefaultSelector()        # the GCS budget used up: wait for the plant alone
        everything = selectors.DefaultSelector()
        plant_only.register(link.sock, selectors.EVENT_READ, None)
        everything.register(link.sock, selectors.EVENT_READ, None)
        for gl in self.links.links:
            everything.register(gl.sock, selectors.EVENT_READ, gl)
        timeout = self.args.sample_timeout_s
        self.watch.reset()
        self.watch.check(time.monotonic(), math.inf)     # the wait for the first sample is timed from the connection
        budget = self.links.budget
        try:
            while True:
                wait_s = timeout
                if budget.used_up:
                    wait_s = min(timeout, budget.reopens_in_ns(time.monotonic_ns(), self._period_ns()) / 1e9)
                gcs_ready = any(key.data is not None for key, _ in
                                self._wait(plant_only if budget.used_up else everything, wait_s))
                # the plant's socket first, whatever woke the loop (an interrupted wait returns nothing,
                # e.g. after SIGSTOP/SIGCONT): a sample waiting in the buffer is not silence
                self.read_ns = time.perf_counter_ns()
                msgs = link.receive(0.0)
                if msgs:
                    self._heard()
                    self.handle_batch(link, msgs)
                    self.gcs.counters.plant_bad_frames = link.bad_frames
                    continue
                if gcs_ready or budget.used_up:
                    self.serve_gcs(self.last_time_us)
                for m in link.flush_pending():       # quiet: a pending partial frame was garbage
                    if m.get_type() == self.state_input.tick:
                        self._heard()
                        self.iterate(link, m)
                self._check_silence()
        finally:
            plant_only.close()
            everything.close()
            self._plant_link = None

    def _period_ns(self) -> int:
        return self.fc.params.integer("VEH_PERIOD_US") * 1000

    def _heard(self) -> None:
        """Samples came: a reported gap has ended."""
        first = self.watch.last_heard_s is None
        gap = self.watch.heard(time.monotonic())
        if first and self.watch.first_wait_reported:
            self.event(0, f"first plant sample after {self.watch.first_wait_s:.1f} s: flying",
                       mavlink2.MAV_SEVERITY_INFO, logged=not self.args.lockstep)
        if gap is not None:
            self.event(self.last_time_us, f"plant samples back after {gap:.2f} s", mavlink2.MAV_SEVERITY_INFO,
                       logged=not self.args.lockstep)

    def _wait(self, sel: selectors.BaseSelector, timeout_s: float) -> list:
        """Ready links: in lockstep polled first for the spin policy's budget (no wake-up latency,
        :mod:`simlink.spin`), then waited for."""
        budget_ns = self.spin.budget_ns()
        t0 = time.perf_counter_ns()
        ready = (self._poll(sel, budget_ns / 1e9) if budget_ns > 0 else []) or sel.select(timeout_s)
        self.spin.waited(budget_ns, time.perf_counter_ns() - t0)
        return ready

    @staticmethod
    def _poll(sel: selectors.BaseSelector, duration_s: float) -> list:
        """Ready links within ``duration_s``, polled (never blocks)."""
        end = time.perf_counter() + duration_s
        while True:
            ready = sel.select(0)
            if ready or time.perf_counter() >= end:
                return ready

    def _check_silence(self) -> None:
        """No sample in the drained link: lockstep reports a stall (time frozen), real time rides a short
        gap out and takes the loss action after COM_PLANT_LOSS_T (:mod:`fc_firmware.commander.plant_watch`)."""
        lockstep = self.args.lockstep
        step = self.watch.check(time.monotonic(), math.inf if lockstep else self.fc.params["COM_PLANT_LOSS_T"])
        if step.gap is Gap.NONE:
            return
        if step.gap is Gap.FIRST:       # no sample yet this session: no stall, no loss (a held plant)
            if step.report:
                self.event(0, f"waiting for the first plant sample ({step.silent_s:.0f} s since the connection)",
                           mavlink2.MAV_SEVERITY_INFO, logged=not lockstep)
            self._idle()
            return
        if step.report:
            # in lockstep simulation time is frozen: the flight does not see the stall, nor does its log
            what = ("lockstep stalled: time frozen" if lockstep else
                    "lost" if step.gap is Gap.LOST else "riding it out, last command held")
            self.event(self.last_time_us, f"no plant sample for {step.silent_s:.1f} s ({what})",
                       mavlink2.MAV_SEVERITY_WARNING, logged=not lockstep)
        self.gcs.plant_ok = False
        if step.lost_now:
            self._plant_lost()
        self._idle()

    def _idle(self) -> None:
        """No sample to run: heartbeats on the wall clock (GCS links and plant), telemetry."""
        now = time.monotonic()
        if now - self._last_idle_heartbeat >= 1.0:   # heartbeat on the wall clock while idle
            self._last_idle_heartbeat = now
            self.links.send(self.gcs.heartbeat())
            if self._plant_link is not None:
                self._plant_link.send(self.gcs.heartbeat())
        self.send_telemetry(max(self.last_time_us, 0))

    def _plant_lost(self) -> None:
        """Real time, COM_PLANT_LOSS_T without a sample: the loss action (never a disarm in the air)."""
        ap, t_us = self.ap, self.last_time_us
        action = loss_action(self.fc.armed, ap.land.landed, self.fc.params.integer("COM_PLANT_ACT"))
        text = f"plant samples lost for {self.fc.params['COM_PLANT_LOSS_T']:g} s"
        if action is LossAction.DISARM:
            self.fc.disarm()
            self.fc.take_events()
            self.event(t_us, f"{text} on the ground: disarmed", mavlink2.MAV_SEVERITY_CRITICAL)
        elif action is not LossAction.NONE:
            mode = {LossAction.HOLD: MODE_HOLD, LossAction.LAND: MODE_LAND}.get(action)
            ap.commander.failsafe_action("plant", mode, text, ap.situation())
            for notice in ap.commander.take_notices():
                self.event(t_us, notice.text, notice.severity)

    def close(self) -> None:
        self.links.close()
        if self.log_store is not None:
            self.log_store.close()
        if self.flog:
            self.flog.close()
        c = self.clock
        summary = {**self.stats.summary({"out_of_order": c.out_of_order, "missed_samples": c.missed,
                                         "repeated_samples": c.repeated, "implausible_time": c.implausible,
                                         "sensor_input_refused": self.state_input.rejected,
                                         "gcs_faults": self.links.faults}),
                   "spin_us": spin_text(self.args.spin_us), **self.spin.state().report(), **self.gc.report(),
                   "sched": self.sched.policy, **self.links.summary()}
        log(done_text(summary, self._named))
        if self.args.stats:
            with open(self.args.stats, "w") as f:
                json.dump(summary, f, indent=1)


