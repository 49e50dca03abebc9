"""The plant's side of one lockstep iteration, without I/O: sample out, command in, step.

:class:`Simulator` is what both engines drive: the plant process (``sitl_plant.main``) sends
:meth:`Simulator.sample`'s messages over the HIL link and feeds the decoded answer to
:meth:`Simulator.command`; the in-process engine (``gcs_tools.engine``) hands the same messages to
the firmware through :func:`simlink.wire.through_wire` (the values the wire would deliver) and back.
Scenario events (the plant's and the sensor faults) are applied at the sample time, before the
sample is measured, and told to the firmware as STATUSTEXT after the sample, so its log shows them.
"""
from __future__ import annotations

from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from simlink.framing import statustext

from sitl_plant.hil_link import CommandCheck, sample_messages, state_message
from sitl_plant.scenario import PLANT_EVENT_KEYS, Event, EventQueue, Scenario
from sitl_plant.sensors import Sensors
from sitl_plant.vehicle import AppliedEvent, Vehicle


class SampleOut(NamedTuple):
    """One sample: the HIL messages (sent in this order), then the event texts."""

    time_us: int
    messages: tuple            # HIL_STATE_QUATERNION, [HIL_GPS when a fix is due,] HIL_SENSOR (hil_link's contract)
    texts: tuple               # STATUSTEXT chunks of the events applied at this sample
    events: tuple[AppliedEvent, ...]


class Simulator:
    """Vehicle, sensors and command validation for one scenario (pure: no sockets, no clocks)."""

    def __init__(self, sc: Scenario, start_us: int = 0) -> None:
        self.vehicle = Vehicle(sc)
        self.vehicle.time_us = start_us          # the first sample's time (PX4 wants it above 0)
        self.sensors = Sensors(sc.sensors, sc.seed, sc.sample_period_us)
        self._events = EventQueue(sc.events)
        self.check = CommandCheck()
        self.events_applied = 0

    @property
    def time_us(self) -> int:
        return self.vehicle.time_us

    def sample(self, sensors: bool = True) -> SampleOut:
        """Apply the events due now, measure, and encode the sample's messages. ``sensors`` False: the
        HIL_STATE_QUATERNION alone (for a firmware that reads no sensor message: the in-process engine
        skips what the wire would only CRC-check; the truth and its noise stream are the same)."""
        v = self.vehicle
        t_us = v.time_us
        events = tuple(AppliedEvent(t_us, self._apply(ev)) for ev in self._events.due(t_us))
        texts: list = []
        for ev in events:
            self.events_applied += 1
            texts += statustext(mavlink2.MAV_SEVERITY_NOTICE, f"plant event: {ev.text}", self.events_applied)
        if not sensors:
            return SampleOut(t_us, (state_message(t_us, self.sensors.truth.measure(v.x, v.xdot)),), tuple(texts), events)
        m = self.sensors.measure(t_us, v.x, v.xdot, v.accel_ned_m_s2, v.params.gravity_m_s2, v.gyro_rate_rad_s)
        return SampleOut(t_us, sample_messages(t_us, m), tuple(texts), events)

    def _apply(self, ev: Event) -> str:
        if ev.kind in PLANT_EVENT_KEYS:
            return self.vehicle.apply(ev)
        return self.sensors.apply(ev.kind, ev.values)

    def command(self, msg) -> str | None:
        """Take a HIL_ACTUATOR_CONTROLS; a warning text when it was rejected or clamped."""
        return self.check.accept(msg)

    def step(self) -> None:
        """Advance one sample period on the last valid command (motors stopped when disarmed)."""
        w_max = self.vehicle.params.omega_max_rad_s
        omega = [c * w_max for c in self.check.controls] if self.check.armed else [0.0] * 4
        self.vehicle.step(omega)
