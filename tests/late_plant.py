"""A stand-in real-time plant that delivers stretches of samples late: this project's physics paced at
its period, answered by the firmware as usual, except that at each hold (``Hold``: from ``at_s``
simulated on) it keeps the samples of ``late_s`` of wall time back (the physics runs on, holding the
last command, as a stalled link or a stopped peer would leave it) and then sends them all at once.

Records every answer (sample time, armed bit) and the vehicle's height, for the tests to judge."""
from __future__ import annotations

import time
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from peer_plant import StandInPlant
from simlink.framing import MavStream
from sitl_plant import scenario as scenario_mod
from sitl_plant.model import PZ
from sitl_plant.simulator import Simulator


class Hold(NamedTuple):
    at_s: float          # simulated time the hold starts at
    late_s: float        # wall time the samples are kept back


class LatePlant(StandInPlant):
    def __init__(self, scenario_path, duration_s: float, holds: list[Hold]) -> None:
        self.sim = Simulator(scenario_mod.load(scenario_path))
        self.duration_us = round(duration_s * 1e6)
        self.holds = sorted(holds)
        super().__init__()
        self.answers: dict[int, bool] = {}         # sample time -> armed
        self.heights: list[tuple[int, float]] = []   # (time_us, height above ground m)
        self.late_times: list[list[int]] = [[] for _ in self.holds]   # per hold: the samples delivered late

    def _take(self, msgs) -> None:
        for m in msgs:
            if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                self.answers[m.time_usec] = bool(m.mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
                self.sim.command(m)

    def _fly(self, link: MavStream) -> None:
        period_s = self.sim.vehicle.period_us / 1e6
        start = time.monotonic()
        held: list = []
        held_until = None
        due = 0                     # the next hold
        k = 0
        while self.sim.time_us < self.duration_us:
            out = self.sim.sample()
            t = out.time_us
            if held_until is None and due < len(self.holds) and t >= round(self.holds[due].at_s * 1e6):
                held_until = time.monotonic() + self.holds[due].late_s
                due += 1
            if held_until is not None:
                held.extend((*out.messages, *out.texts))
                self.late_times[due - 1].append(t)
            else:
                link.send(*out.messages, *out.texts)
            k += 1
            deadline = start + k * period_s
            while True:
                remaining = deadline - time.monotonic()
                self._take(link.receive(max(remaining, 0.0)))
                if remaining <= 0:
                    break
            if held_until is not None and time.monotonic() >= held_until:
                link.send(*held)          # all at once, late
                held, held_until = [], None
            self.sim.step()
            self.heights.append((t, -self.sim.vehicle.x[PZ]))
