"""A stand-in real-time plant that delivers a stretch of samples late: this project's physics paced at
its period, answered by the firmware as usual, except that from ``hold_at_s`` (simulated) on it
keeps the samples of ``late_s`` of flight back (the physics runs on, holding the last command, as a
stalled link or a stopped peer would leave it) and then sends them all at once.

Records every answer (sample time, armed bit) and the vehicle's height, for the tests to judge."""
from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mavlink2

from peer_plant import StandInPlant
from simlink.framing import MavStream
from sitl_plant import scenario as scenario_mod
from sitl_plant.model import PZ
from sitl_plant.simulator import Simulator


class LatePlant(StandInPlant):
    def __init__(self, scenario_path, duration_s: float, hold_at_s: float, late_s: float) -> None:
        self.sim = Simulator(scenario_mod.load(scenario_path))
        self.duration_us = round(duration_s * 1e6)
        self.hold_at_us, self.late_s = round(hold_at_s * 1e6), late_s
        super().__init__()
        self.answers: dict[int, bool] = {}         # sample time -> armed
        self.heights: list[tuple[int, float]] = []   # (time_us, height above ground m)
        self.late_times: list[int] = []            # the samples delivered late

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
        k = 0
        while self.sim.time_us < self.duration_us:
            out = self.sim.sample()
            t = out.time_us
            if held_until is None and t >= self.hold_at_us and not self.late_times:
                held_until = time.monotonic() + self.late_s
            if held_until is not None:
                held.extend((*out.messages, *out.texts))
                self.late_times.append(t)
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
