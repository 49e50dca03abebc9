"""Telemetry stream schedule: which message is due when, and SET/GET_MESSAGE_INTERVAL (pure).

A stream whose default interval is -1 is off until a client sets its rate (the IMU streams);
interval 0 restores the default.

Intervals are in simulation time, so lockstep runs stream at the same simulated rates at any speed.
The streams start staggered, each ``STAGGER_US`` after the one before it in the table (modulo its
interval), so that no iteration sends them all: started together, every stream of a rate fell due in
the same iteration (all the 1 Hz ones at each whole second), whose telemetry then took several times
an iteration's mean; in real time beside other vehicles the samples behind those iterations came
late (a 16-vehicle fleet: 29 % of its skipped samples in the first four of each second's 100). A
stream cannot be faster than the loop: an interval below the loop period is clamped to it, and the
actual interval is reported back (MESSAGE_INTERVAL, as PX4 does).
"""
from __future__ import annotations

from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
DISABLED = -1
NOT_AVAILABLE = 0        # MESSAGE_INTERVAL interval_us for a message that is not streamed

#: default stream intervals [us] by message id; SET_MESSAGE_INTERVAL changes them
DEFAULT_INTERVALS_US = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1_000_000,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,
    M.MAVLINK_MSG_ID_ATTITUDE: 100_000,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 100_000,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 100_000,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 200_000,
    M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 200_000,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 200_000,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 200_000,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1_000_000,
    M.MAVLINK_MSG_ID_HOME_POSITION: 2_000_000,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 200_000,
    M.MAVLINK_MSG_ID_VFR_HUD: 250_000,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1_000_000,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1_000_000,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1_000_000,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1_000_000,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1_000_000,     # with the onboard estimator only (EST_SOURCE 1)
    M.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: 200_000,  # while orbiting only
    # the IMU and barometer (while HIL_SENSOR is read): off by default, as in PX4's normal link mode
    M.MAVLINK_MSG_ID_HIGHRES_IMU: DISABLED,
    M.MAVLINK_MSG_ID_SCALED_IMU: DISABLED,
    M.MAVLINK_MSG_ID_RAW_IMU: DISABLED,
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: DISABLED,
}


STAGGER_US = 10_000      # the start of each stream after the one before it (one loop period at 100 Hz)
#: each stream's start within its interval: its place in the table times STAGGER_US
START_PHASE_US = {msg_id: i * STAGGER_US for i, msg_id in enumerate(DEFAULT_INTERVALS_US)}


class IntervalChange(NamedTuple):
    accepted: bool
    interval_us: int            # in effect after the request (-1 disabled)
    clamped: bool = False       # asked faster than the loop: set to the loop period


class StreamSchedule:
    def __init__(self) -> None:
        self.intervals_us = dict(DEFAULT_INTERVALS_US)
        self._next_due: dict[int, int | None] = {}     # None: at the next call (an interval just set)
        self._started = False       # the first call sets every stream's first time, staggered (once, not per call)

    def interval(self, msg_id: int) -> int:
        """Interval in effect [us]: -1 disabled, 0 not a stream (MESSAGE_INTERVAL's convention)."""
        return self.intervals_us.get(msg_id, NOT_AVAILABLE)

    def set_interval(self, msg_id: int, interval_us: float, period_us: int) -> IntervalChange:
        """SET_MESSAGE_INTERVAL: 0 restores the default, < 0 disables, else at most one per loop."""
        if msg_id not in DEFAULT_INTERVALS_US:
            return IntervalChange(False, NOT_AVAILABLE)
        clamped = False
        if interval_us == 0:
            value = DEFAULT_INTERVALS_US[msg_id]
        elif interval_us < 0:
            value = DISABLED
        else:
            value = int(interval_us)
            if value < period_us:
                value, clamped = period_us, True
        self.intervals_us[msg_id] = value
        self._next_due[msg_id] = None       # a stream a client sets starts at once, not staggered
        return IntervalChange(True, value, clamped)

    def due(self, now_us: int) -> list[int]:
        """Message ids due at ``now_us``. Each is next due one interval after its previous due time
        (so an interval that is not a multiple of the loop period keeps its mean rate), or one
        interval from now after a pause that skipped whole intervals (no burst to catch up)."""
        if not self._started:
            self._started = True
            for msg_id, interval in self.intervals_us.items():
                if interval > 0 and msg_id not in self._next_due:
                    self._next_due[msg_id] = now_us + START_PHASE_US[msg_id] % interval
        out = []
        for msg_id, interval in self.intervals_us.items():
            if interval <= 0:
                continue
            due = self._next_due.get(msg_id)
            if due is None:
                due = now_us
            if now_us >= due:
                due += interval
                self._next_due[msg_id] = due if due > now_us else now_us + interval
                out.append(msg_id)
        return out
