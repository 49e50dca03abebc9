"""``quadsitl plant``: the physics process. TCP server of the HIL link (PX4 simulator convention)."""
from __future__ import annotations

import argparse
import json
import socket
import sys
import time
from collections import deque


from pymavlink.dialects.v20 import common as mavlink2

from simlink.framing import LinkClosed, MavStream
from simlink import sched, slack_gc
from simlink.process import Ring, Terminate, done_text, logger, percentiles_us, slow_tail, stop_on_sigterm, stopping
from simlink.spin import parse_spin_us, policy_for, spin_text

from sitl_plant import scenario as scenario_mod
from sitl_plant.actuator_watch import ActuatorWatch
from sitl_plant.lockstep import LockstepWait
from sitl_plant.realtime_wait import WaitKind, next_wait
from sitl_plant.simulator import Simulator
from sitl_plant.start_gate import HELD, hold

BASE_PORT = 4560
PLANT_SYSID, PLANT_COMPID = 1, 51   # as a PX4 simulator peer


log = logger("plant")


class PlantProcess:
    def __init__(self, sc: scenario_mod.Scenario, args: argparse.Namespace) -> None:
        self.sc = sc
        self.args = args
        self.sched = sched.Scheduling("normal", "normal")    # the loop's scheduler (``--sched-fifo``: simlink.sched)
        # PX4's start-up: the first sample one period after 0, none waits for an answer until a command comes
        self.sim_start_us = sc.sample_period_us if args.px4_start else 0
        self.sim = Simulator(sc, self.sim_start_us)
        self.vehicle = self.sim.vehicle
        self.check = self.sim.check
        self.wait = LockstepWait(args.resend_s, free_start=args.px4_start)
        self.spin = policy_for(args.spin_us)          # lockstep: how long to poll for the answer
        self.answers = ActuatorWatch(round(args.actuator_timeout_s * 1e9))
        self._heartbeats_seen = 0
        self._last_heartbeat_sent = -1.0
        self.duration_us = round(args.duration * 1e6) if args.duration is not None else sc.duration_us
        self.stalls = 0
        self.missed_commands = 0
        self.step_ns = 0
        self.physics_ns = Ring()         # per sample: the physics step's wall time
        self.gc = slack_gc.SlackCollector()    # the cyclic collector, run while the firmware computes
        self.turnaround_ns = 0           # lockstep, summed: command read -> next sample sent
        self.send_late_ns: deque[int] = deque(maxlen=100_000)   # real time: sample sent after its instant
        self.sent_a_period_late = 0    # real time: samples sent a whole period or more after their instant (the host's delay)
        self.wall_start = 0.0
        self._warned = 0

    def _warn(self, text: str) -> None:
        self._warned += 1
        if self._warned <= 10 or self._warned % 1000 == 0:
            log(f"t={self.vehicle.time_us / 1e6:.3f} s: {text} (warning #{self._warned})")

    def _send_sample(self, link: MavStream) -> int:
        out = self.sim.sample()
        for ev in out.events:
            log(f"t={ev.time_us / 1e6:.3f} s: event: {ev.text}")
        self._last_sample = out.messages
        link.send(*out.messages, *out.texts)
        return out.time_us

    def _take(self, msgs, t_us: int) -> bool:
        """Real time: apply every command read (the newest wins); True if the one answering ``t_us`` came."""
        answered = False
        for m in msgs:
            if m.get_type() != "HIL_ACTUATOR_CONTROLS":
                self._inject(m, t_us)
                continue
            if self.answers.stopped:
                log(f"t={t_us / 1e6:.3f} s: actuator commands back: motors follow them again")
            self.answers.answered(time.monotonic_ns())   # a command (for this sample or an older one) came
            warning = self.sim.command(m)
            if warning:
                self._warn(warning)
            answered = answered or m.time_usec == t_us
        return answered

    def _inject(self, m, t_us: int) -> None:
        """A failure injection from the firmware (COMMAND_LONG MAV_CMD_INJECT_FAILURE): applied now."""
        if m.get_type() == "COMMAND_LONG":
            refused = self.sim.injections_refused
            if not self.sim.inject(m):
                return
            if self.sim.injections_refused > refused:
                self._warn(f"failure injection {m.param1:g}/{m.param2:g}/{m.param3:g}: no such fault model, ignored")
            else:
                log(f"t={t_us / 1e6:.3f} s: failure injected by the firmware")

    def _step(self) -> None:
        t0 = time.perf_counter_ns()
        self.sim.step()
        dt = time.perf_counter_ns() - t0
        self.step_ns += dt
        self.physics_ns.append(dt)

    def run_lockstep(self, link: MavStream) -> None:
        speed = self.args.speed
        start = time.monotonic()
        read_ns = 0
        wait = self.wait
        while self.vehicle.time_us < self.duration_us:
            if speed > 0:   # paced lockstep (as Gazebo paces PX4): no faster than speed x real time
                pause_s = start + self.vehicle.time_us / 1e6 / speed - time.monotonic()
                if pause_s > 0:
                    time.sleep(pause_s)
            t_us = self._send_sample(link)
            wait.sent(t_us, time.monotonic())
            self.gc.collect()         # slack: the firmware computes its answer meanwhile
            if read_ns:
                self.turnaround_ns += time.perf_counter_ns() - read_ns
            if not wait.waits:        # PX4's start-up: real time, no waiting, until its first command
                self._free_step(link, start, t_us)
                continue
            next_report = self.args.stall_report_s
            while True:
                now = time.monotonic()
                if wait.resend_due(now):
                    # a lost frame must not hang lockstep: send the same sample again (the firmware answers a
                    # repeated sample without running another iteration)
                    link.send(*self._last_sample)
                    wait.resent(now)
                    waited = wait.waited_s(now)
                    if waited >= next_report:
                        next_report += self.args.stall_report_s
                        self.stalls += 1
                        log(f"lockstep stalled at t={t_us / 1e6:.3f} s: no answer from the firmware for "
                            f"{waited:.1f} s (simulation time frozen)")
                    if waited >= self.args.stall_timeout_s:
                        raise RuntimeError(f"firmware did not answer sample t={t_us} us within "
                                           f"{self.args.stall_timeout_s} s")
                budget_ns = self.spin.budget_ns()
                wait_ns = time.perf_counter_ns()
                msgs = link.receive(wait.remaining_s(now), spin_s=budget_ns / 1e9)
                read_ns = time.perf_counter_ns()
                self.spin.waited(budget_ns, read_ns - wait_ns)
                if self._take_answer(link, msgs):
                    break
            self._step()
            self._progress()

    def _take_answer(self, link: MavStream, msgs) -> bool:
        """Consume the messages read (heartbeats answered, warnings logged); True if one was the
        answer, which the plant then applies."""
        for m in msgs:
            self._inject(m, self.vehicle.time_us)
        answer, warnings = self.wait.take(msgs)
        self._answer_heartbeats(link)
        for text in warnings:
            self._warn(text)
        if answer is None:
            return False
        warning = self.sim.command(answer)
        if warning:
            self._warn(warning)
        return True

    def _free_step(self, link: MavStream, start_s: float, t_us: int) -> None:
        """One sample of PX4's start-up: read until its real-time instant ends, take a first command
        if one came, step on."""
        end_s = start_s + (t_us + self.sc.sample_period_us - self.sim_start_us) / 1e6
        while True:
            remaining = end_s - time.monotonic()
            if self._take_answer(link, link.receive(max(remaining, 0.0))):
                log(f"t={t_us / 1e6:.3f} s: first command: lockstep from now on")
                break
            if remaining <= 0:
                break
        self._step()
        self._progress()

    def _answer_heartbeats(self, link: MavStream) -> None:
        """A HEARTBEAT from the firmware is answered with the plant's own, at most once a second."""
        if self.wait.heartbeats > self._heartbeats_seen:
            self._heartbeats_seen = self.wait.heartbeats
            now = time.monotonic()
            if now - self._last_heartbeat_sent >= 1.0:
                self._last_heartbeat_sent = now
                link.send(mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_INVALID,
                                                             0, 0, mavlink2.MAV_STATE_ACTIVE, 3))

    def run_realtime(self, link: MavStream) -> None:
        period_ns = self.sc.sample_period_us * 1000
        start = time.monotonic_ns()
        watch = self.answers
        while self.vehicle.time_us < self.duration_us:
            deadline = start + (self.vehicle.time_us // self.sc.sample_period_us + 1) * period_ns
            t_us = self._send_sample(link)
            watch.sent(time.monotonic_ns())
            late_ns = time.monotonic_ns() - (deadline - period_ns)   # vs the sample's instant
            self.send_late_ns.append(late_ns)
            self.sent_a_period_late += late_ns >= period_ns
            self.gc.collect()         # slack: before the wait for the next deadline
            answered = False
            while True:                 # to the deadline, never polling (sitl_plant.realtime_wait)
                wait = next_wait(deadline - time.monotonic_ns())
                if wait.kind is WaitKind.STEP:
                    break
                if wait.kind is WaitKind.SOCKET:
                    msgs = link.receive(wait.ns / 1e9)
                else:
                    time.sleep(wait.ns / 1e9)
                    msgs = link.receive(0.0)
                if self._take(msgs, t_us):
                    answered = True
            if not answered:   # late (e.g. after a stall of the plant itself): what waits in the socket counts
                answered = self._take(link.receive(0.0), t_us)
            if not answered:
                self.missed_commands += 1
                self._warn(f"no command for sample t={t_us} us within its period ({self.missed_commands} missed)")
            if watch.stop_due(time.monotonic_ns()) and self.check.armed:
                log(f"t={t_us / 1e6:.3f} s: no actuator command for {self.args.actuator_timeout_s} s (the last one "
                    f"held until now): motors stopped")
                self.check.armed = False
            self._step()
            self._progress()

    def _progress(self) -> None:
        t = self.vehicle.time_us
        if t % 1_000_000 == 0:
            wall = time.monotonic() - self.wall_start
            log(f"t={t / 1e6:.1f} s  real-time factor {t / 1e6 / max(wall, 1e-9):.1f}x")

    def serve(self) -> int:
        port = self.args.port if self.args.port is not None else BASE_PORT + self.args.instance
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((self.args.bind, port))
        srv.listen(1)
        port = srv.getsockname()[1]
        log(f"scenario {self.sc.name!r} ({self.sc.path}), {self.args.mode}, "
            f"T={self.sc.sample_period_us} us x {self.sc.substeps} RK4 sub-steps, {self.duration_us / 1e6:g} s")
        print(f"LISTENING {self.args.bind}:{port}", flush=True)
        srv.settimeout(self.args.accept_timeout_s)
        try:
            conn, peer = srv.accept()
        except socket.timeout:
            log(f"no firmware connected within {self.args.accept_timeout_s} s")
            return 3
        finally:
            srv.close()
        log(f"firmware connected from {peer[0]}:{peer[1]}")
        if self.args.start_gate:      # said before CONNECTED: the supervisor's GO follows it
            log(HELD)
        print(f"CONNECTED {peer[0]}:{peer[1]}", flush=True)
        link = MavStream(conn, PLANT_SYSID, PLANT_COMPID)
        if self.args.start_gate:
            if not hold(sys.stdin, log):
                link.close()
                return 6
            phase_s = self.args.start_phase * self.sc.sample_period_us / 1e6
            time.sleep(phase_s)     # a fleet's plants spread over the period, not all due at one instant
            log(f"GO: the clock starts ({phase_s * 1e3:.2f} ms after GO)")
        slack_gc.start()
        if self.args.sched_fifo:
            self.sched = sched.enter()
            log(self.sched.text())
        self.wall_start = time.monotonic()
        try:
            (self.run_lockstep if self.args.mode == "lockstep" else self.run_realtime)(link)
        except LinkClosed as exc:
            log(f"firmware link lost at t={self.vehicle.time_us / 1e6:.3f} s: {exc}")
            return 4
        finally:
            stopping()            # a SIGTERM from now on must not cut the report short
            link.close()
            self._report(link)
        return 0

    def _report(self, link: MavStream) -> None:
        wall = time.monotonic() - self.wall_start
        n = self.vehicle.time_us // self.sc.sample_period_us
        stats = {
            "sim_time_s": self.vehicle.time_us / 1e6, "wall_s": wall, "samples": n,
            "rtf": self.vehicle.time_us / 1e6 / max(wall, 1e-9),
            "physics_us_per_sample": self.step_ns / 1e3 / max(n, 1),
            **percentiles_us("physics_us", self.physics_ns), **slow_tail("physics", self.physics_ns),
            **self.gc.report(),
            "turnaround_us_mean": self.turnaround_ns / 1e3 / max(n, 1),
            "spin_us": spin_text(self.args.spin_us), **self.spin.state().report(), "sched": self.sched.policy,
            **percentiles_us("send_late_us", self.send_late_ns), "sent_a_period_late": self.sent_a_period_late,
            "bad_frames": link.bad_frames, "rejected_nonfinite": self.check.rejected_nonfinite,
            "clamped": self.check.clamped, "stalls": self.stalls, "resends": self.wait.resends,
            "duplicate_answers": self.wait.duplicate_answers, "missed_commands": self.missed_commands,
            "motor_stops": self.answers.stops, "longest_answer_gap_s": self.answers.longest_gap_ns / 1e9,
        }
        log(done_text(stats, 1 + self.args.instance if getattr(self.args, "name_vehicle", False) else None))
        if self.args.stats:
            with open(self.args.stats, "w") as f:
                json.dump(stats, f, indent=1)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scenario", nargs="?",
                    help="scenario TOML file or shipped name, e.g. fig4 (default: built-in defaults)")
    ap.add_argument("--instance", type=int, default=0, help="instance i: listens on 4560+i (default 0)")
    ap.add_argument("--port", type=int, help="TCP port (overrides 4560+instance; 0 picks a free port)")
    ap.add_argument("--name-vehicle", action="store_true",
                    help="name the vehicle (1 + instance) in the closing statistics line, as a fleet's plants do")
    ap.add_argument("--bind", default="127.0.0.1", help="address to listen on (default loopback only)")
    ap.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's duration_s)")
    ap.add_argument("--realtime", dest="mode", action="store_const", const="realtime", default="lockstep",
                    help="pace samples to the wall clock instead of lockstep")
    ap.add_argument("--speed", type=float, default=0.0,
                    help="lockstep: at most this many times real time (default 0: as fast as possible)")
    ap.add_argument("--resend-s", type=float, default=0.05,
                    help="lockstep: send the sample again after this long without an answer")
    ap.add_argument("--stall-report-s", type=float, default=1.0, help="lockstep: report a stall after this long")
    ap.add_argument("--stall-timeout-s", type=float, default=30.0, help="lockstep: give up after this long")
    ap.add_argument("--actuator-timeout-s", type=float, default=0.5,
                    help="real time: hold the last command while the firmware's answers are late, stop the motors "
                         "after this long without one (an ESC's signal-loss timeout)")
    ap.add_argument("--accept-timeout-s", type=float, default=60.0, help="wait this long for the firmware")
    ap.add_argument("--stats", help="write run statistics (JSON) here at the end")
    ap.add_argument("--spin-us", type=parse_spin_us, default=None, metavar="auto|US",
                    help="lockstep: poll for the answer before blocking: auto (default) only while polling pays, "
                         "US a fixed budget, 0 block at once")
    sched.add_process_argument(ap)
    ap.add_argument("--start-gate", action="store_true",
                    help="after the firmware connected (CONNECTED printed) wait for a line GO on stdin before the "
                         "first sample: the clock, the real-time pacing and the RTF figures start at GO (a fleet's "
                         "supervisor releases all its vehicles at once); stdin closed first: exit 6")
    ap.add_argument("--start-phase", type=float, default=0.0, metavar="F",
                    help="with --start-gate: start the clock F sample periods after GO (0 <= F < 1; a fleet's "
                         "supervisor spreads its plants' samples over the period)")
    ap.add_argument("--px4-start", action="store_true",
                    help="lockstep start-up as PX4 SITL needs it: first sample at one period, samples at real time "
                         "without waiting until the first HIL_ACTUATOR_CONTROLS arrives, then lockstep")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="quadsitl plant", description=__doc__)
    add_arguments(ap)
    args = ap.parse_args(argv)
    if not 0.0 <= args.start_phase < 1.0:
        ap.error(f"--start-phase {args.start_phase:g}: a fraction of the sample period, 0 <= F < 1")
    return run(args)


def run(args: argparse.Namespace) -> int:
    try:
        sc = scenario_mod.load(scenario_mod.resolve(args.scenario)) if args.scenario else scenario_mod.Scenario()
    except scenario_mod.ScenarioError as exc:
        log(f"error: {exc}")
        return 2
    stop_on_sigterm()
    try:
        return PlantProcess(sc, args).serve()
    except Terminate as exc:
        log(f"stopped by {exc}")
        return 0
    except KeyboardInterrupt:
        log("interrupted")
        return 130
    except RuntimeError as exc:
        log(f"error: {exc}")
        return 5


if __name__ == "__main__":
    sys.exit(main())
