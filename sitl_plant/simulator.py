"""The plant's side of one lockstep iteration, without I/O: sample out, command in, step.

:class:`Simulator` is what both engines drive: the plant process (``sitl_plant.main``) sends
:meth:`Simulator.sample`'s messages over the HIL link and feeds the decoded answer to
:meth:`Simulator.command`; the in-process engine (``gcs_tools.engine``) hands the same messages to
the firmware through :func:`simlink.wire.through_wire` (the values the wire would deliver) and back.
Scenario events (the plant's and the sensor faults) are applied at the sample time, before the
sample is measured, and told to the firmware as STATUSTEXT after the sample, so its log shows them.
A failure the firmware injects (:meth:`Simulator.inject`, a COMMAND_LONG MAV_CMD_INJECT_FAILURE it
sends before its answer: :mod:`sitl_plant.failures`) is applied at once, as the same fault events:
the step that answer commands flies with it, the next sample measures with it and reports it.

Transport delays (``[plant] sample_delay_samples``, ``answer_delay_samples``, N >= 0, default 0),
counted in samples so lockstep stays deterministic: a sample carries what was measured N samples
earlier, stamped with its own time (the firmware's clock and the lockstep echo are unchanged; the
first samples repeat the first measurement); the answer to sample k is applied to the step after
sample k + N (the motors stopped before the first answer arrives), as a peer simulator that
consumes every answer late does.
"""
from __future__ import annotations

from collections import deque
from typing import Generic, NamedTuple, TypeVar

from pymavlink.dialects.v20 import common as mavlink2

from simlink import failures as link_failures
from simlink.framing import statustext

from sitl_plant import failures
from sitl_plant.hil_link import CommandCheck, sample_messages, state_message
from sitl_plant.scenario import PLANT_EVENT_KEYS, Event, EventQueue, Scenario
from sitl_plant.sensors import Sensors
from sitl_plant.vehicle import AppliedEvent, Vehicle

T = TypeVar("T")
STOPPED: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)


class SampleOut(NamedTuple):
    """One sample: the HIL messages (sent in this order), then the event texts."""

    time_us: int
    messages: tuple            # HIL_STATE_QUATERNION, [HIL_GPS when a fix is due,] HIL_SENSOR (hil_link's contract)
    texts: tuple               # STATUSTEXT chunks of the events applied at this sample
    events: tuple[AppliedEvent, ...]


class DelayLine(Generic[T]):
    """A transport delay of ``n`` >= 0 pushes: :meth:`push` returns the value pushed ``n`` pushes
    earlier (``initial`` for the first ``n``, or, None, the first value pushed)."""

    def __init__(self, n: int, initial: T | None = None) -> None:
        self.n = n
        self._line: deque[T] = deque([initial] * n if initial is not None else (), maxlen=n + 1)

    def push(self, value: T) -> T:
        line = self._line
        if not line:
            line.extend([value] * self.n)
        line.append(value)
        return line[0]


class Simulator:
    """Vehicle, sensors and command validation for one scenario (pure: no sockets, no clocks)."""

    def __init__(self, sc: Scenario, start_us: int = 0) -> None:
        self.vehicle = Vehicle(sc)
        self.vehicle.time_us = start_us          # the first sample's time (PX4 wants it above 0)
        self.sensors = Sensors(sc.sensors, sc.seed, sc.sample_period_us)
        self._events = EventQueue(sc.events)
        self.check = CommandCheck()
        self.events_applied = 0
        self.injected: list[AppliedEvent] = []       # injected since the last sample (reported with it)
        self.injections_refused = 0                  # injections the plant has no model for
        self._measured: DelayLine | None = DelayLine(sc.sample_delay_samples) if sc.sample_delay_samples else None
        self._answers: DelayLine[tuple[float, ...]] | None = (
            DelayLine(sc.answer_delay_samples, STOPPED) if sc.answer_delay_samples else None)

    @property
    def time_us(self) -> int:
        return self.vehicle.time_us

    def sample(self, sensors: bool = True) -> SampleOut:
        """Apply the events due now, measure, and encode the sample's messages. ``sensors`` False: the
        HIL_STATE_QUATERNION alone (for a firmware that reads no sensor message: the in-process engine
        skips what the wire would only CRC-check; the truth and its noise stream are the same)."""
        v = self.vehicle
        t_us = v.time_us
        events = tuple(self.injected) + tuple(AppliedEvent(t_us, self._apply(ev)) for ev in self._events.due(t_us))
        self.injected.clear()
        texts: list = []
        for ev in events:
            self.events_applied += 1
            texts += statustext(mavlink2.MAV_SEVERITY_NOTICE, f"plant event: {ev.text}", self.events_applied)
        if not sensors:
            truth = self._delayed(self.sensors.truth.measure(v.x, v.xdot))
            return SampleOut(t_us, (state_message(t_us, truth),), tuple(texts), events)
        m = self._delayed(self.sensors.measure(t_us, v.x, v.xdot, v.accel_ned_m_s2, v.params.gravity_m_s2,
                                               v.gyro_rate_rad_s))
        if m.gps is not None and m.gps.time_us != t_us:         # a delayed fix goes out now
            m = m._replace(gps=m.gps._replace(time_us=t_us))
        return SampleOut(t_us, sample_messages(t_us, m), tuple(texts), events)

    def _delayed(self, measured: T) -> T:
        """The measurement this sample carries: ``measured``, or, with a sample delay, the one of
        ``sample_delay_samples`` samples earlier."""
        return measured if self._measured is None else self._measured.push(measured)

    def _apply(self, ev: Event) -> str:
        if ev.kind in PLANT_EVENT_KEYS:
            return self.vehicle.apply(ev)
        return self.sensors.apply(ev.kind, ev.values)

    def inject(self, msg) -> bool:
        """A message from the firmware other than its answer: a failure injection is applied now
        (True); anything else is not for the simulator (False). An injection the plant has no model
        for changes nothing and is counted."""
        if not link_failures.is_injection(msg):
            return False
        inj = link_failures.of_message(msg)
        todo = failures.events(inj) if inj is not None else []
        if not todo:
            self.injections_refused += 1
        for kind, values in todo:
            text = self._apply(Event(self.vehicle.time_us, kind, values))
            self.injected.append(AppliedEvent(self.vehicle.time_us, f"{text} (injected)"))
        return True

    def command(self, msg) -> str | None:
        """Take a HIL_ACTUATOR_CONTROLS; a warning text when it was rejected or clamped."""
        return self.check.accept(msg)

    def step(self) -> None:
        """Advance one sample period on the last valid command (motors stopped when disarmed); with
        an answer delay, on the one ``answer_delay_samples`` steps earlier."""
        controls = self.check.controls if self.check.armed else STOPPED
        if self._answers is not None:
            controls = self._answers.push(controls)
        w_max = self.vehicle.params.omega_max_rad_s
        self.vehicle.step([c * w_max for c in controls])
