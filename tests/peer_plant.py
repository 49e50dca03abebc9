"""A stand-in peer plant: this project's physics served the way RotorPy 3.0.0's PX4Multirotor serves it.

What it copies from RotorPy (rotorpy/vehicles/px4_multirotor.py), the behaviour that matters to the
firmware:

* it listens (TCP) and sends nothing before the firmware's first HEARTBEAT (``wait_heartbeat``);
* per step: HIL_STATE_QUATERNION then HIL_SENSOR, stamped ``int(t * 1e6)`` with t a float summed
  step by step (so the spacing is sometimes 9999 or 10001 us);
* then it waits at most ``answer_window_s`` (RotorPy: 10 ms) of wall time for the first
  HIL_ACTUATOR_CONTROLS in the stream, whatever sample it answers (``recv_match``), and steps with
  it, or with the motors stopped if none came: it never waits longer, never resends;
* its integration takes wall time (RotorPy's Radau solver: about 8 ms a step), emulated by
  ``work_s`` of sleep after each step.
"""
from __future__ import annotations

import socket
import threading
import time
from collections import deque

from simlink.framing import MavStream
from sitl_plant import scenario as scenario_mod
from sitl_plant.simulator import Simulator

ANSWER = "HIL_ACTUATOR_CONTROLS"


class StandInPlant:
    """A plant on a loopback TCP port, run in a thread: ``start()``, the firmware connects to ``port``,
    ``join()`` re-raises what went wrong in it. A subclass's ``_fly(link)`` is the flight."""

    def __init__(self, accept_timeout_s: float = 30.0) -> None:
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.srv.settimeout(accept_timeout_s)
        self.port = self.srv.getsockname()[1]
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout_s: float) -> None:
        self._thread.join(timeout_s)
        assert not self._thread.is_alive(), "the stand-in plant did not finish"
        if self.error is not None:
            raise self.error

    def _run(self) -> None:
        try:
            conn, _ = self.srv.accept()
            self.srv.close()
            link = MavStream(conn, 1, 51)
            try:
                self._fly(link)
            finally:
                link.close()
        except BaseException as exc:      # reported by join()
            self.error = exc

    def _fly(self, link: MavStream) -> None:
        raise NotImplementedError


class RotorPyLikePlant(StandInPlant):
    """Run in a thread: ``start()``, fly the firmware to ``port``, ``join()``; then the counters."""

    def __init__(self, scenario_path, steps: int, answer_window_s: float = 0.01, work_s: float = 0.008,
                 accept_timeout_s: float = 30.0) -> None:
        self.sim = Simulator(scenario_mod.load(scenario_path))
        self.steps = steps
        self.answer_window_s, self.work_s = answer_window_s, work_s
        super().__init__(accept_timeout_s)
        self.unanswered = self.stale = self.heartbeats = self.steps_done = 0

    def _fly(self, link: MavStream) -> None:
        pending: deque = deque()            # what pymavlink would have buffered, in arrival order

        def read(timeout_s: float) -> None:
            for m in link.receive(timeout_s):
                if m.get_type() == "HEARTBEAT":
                    self.heartbeats += 1
                pending.append(m)

        while not self.heartbeats:          # wait_heartbeat()
            read(1.0)
        pending.clear()
        t = 0.0
        for _ in range(self.steps):
            out = self.sim.sample()
            by_type = {m.get_type(): m for m in out.messages}
            state, sensor = by_type["HIL_STATE_QUATERNION"], by_type["HIL_SENSOR"]   # RotorPy sends no HIL_GPS
            stamp = int(t * 1e6)
            state.time_usec = sensor.time_usec = stamp
            link.send(state, sensor)
            answer, deadline = None, time.monotonic() + self.answer_window_s
            while answer is None:
                while pending and answer is None:
                    m = pending.popleft()
                    if m.get_type() == ANSWER:
                        answer = m
                remaining = deadline - time.monotonic()
                if answer is not None or remaining <= 0:
                    break
                read(remaining)
            if answer is None:
                self.unanswered += 1
                self.sim.vehicle.step([0.0, 0.0, 0.0, 0.0])      # RotorPy: motors stopped for this step
            else:
                if answer.time_usec != stamp:
                    self.stale += 1
                self.sim.command(answer)
                self.sim.step()
            self.steps_done += 1
            t += self.sim.vehicle.period_us * 1e-6
            if self.work_s:
                time.sleep(self.work_s)
