"""Which plant samples the loop runs on: the time base and sample validation (pure).

The firmware's clock is the plant's ``time_usec`` (integer us). A sample time is

* NEW when it is after the last one and at most MAX_SAMPLE_JUMP_US ahead: the loop runs once on it;
  a gap of more than one period counts the samples missed; a spacing that is not a whole number
  of periods is reported once;
* REPEATED when equal to the last one: the plant resent it (an answer was lost), so the last
  answer is sent again without running another iteration;
* OUT_OF_ORDER when before the last one, IMPLAUSIBLE when too far ahead (one bad frame must not
  move the time base): ignored and counted. A second time stamp that follows the refused one
  closely (within MAX_SAMPLE_JUMP_US after it) is a real jump, e.g. the plant silent for more than
  MAX_SAMPLE_JUMP_US in real time: the clock re-syncs to it (NEW, ``resynced``): a real jump costs
  one sample, a single bad frame none.

A NEW sample whose attitude quaternion or rates are not usable (NaN, not unit within 10 %) is
BAD: the time base moves on, the loop holds its last command.
"""
from __future__ import annotations

import math
from enum import Enum
from typing import Any, NamedTuple

from fc_firmware.vehicle.inner_loop import Sample, samples_between
from simlink.geo import GeoPoint, to_local

MAX_SAMPLE_JUMP_US = 1_000_000
QUAT_NORM_TOLERANCE = 0.1


class SampleTime(Enum):
    """What a sample's time stamp is to the loop."""

    NEW = "new"
    REPEATED = "repeated"
    OUT_OF_ORDER = "out of order"
    IMPLAUSIBLE = "implausible"


class TimeStep(NamedTuple):
    verdict: SampleTime
    missed: int = 0              # whole periods skipped before this sample
    odd_spacing: bool = False    # first spacing that is not a multiple of the period
    resynced: bool = False       # adopted after a refused jump it follows closely (a real jump)


class TimeBase:
    """The loop's clock from sample times; counts what it refuses."""

    def __init__(self, max_jump_us: int = MAX_SAMPLE_JUMP_US) -> None:
        self.max_jump_us = max_jump_us
        self.last_us = -1
        self.repeated = self.out_of_order = self.implausible = self.missed = 0
        self._spacing_reported = False
        self._jumped_to_us = -1          # the last time refused as IMPLAUSIBLE

    def reset(self) -> None:
        """A new plant session: the next sample starts the clock again."""
        self.last_us = -1
        self._jumped_to_us = -1

    def check(self, time_us: int, period_us: int) -> TimeStep:
        last = self.last_us
        if time_us == last:
            self.repeated += 1
            return TimeStep(SampleTime.REPEATED)
        resync = False
        if last >= 0 and time_us - last > self.max_jump_us:
            jumped, self._jumped_to_us = self._jumped_to_us, time_us
            if not (jumped >= 0 and 0 < time_us - jumped <= self.max_jump_us):
                self.implausible += 1
                return TimeStep(SampleTime.IMPLAUSIBLE)
            resync = True
        if time_us < last:
            self.out_of_order += 1
            return TimeStep(SampleTime.OUT_OF_ORDER)
        missed, odd = 0, False
        if last >= 0:
            gap = time_us - last
            missed = samples_between(gap, period_us)
            if gap % period_us and not self._spacing_reported:
                self._spacing_reported = odd = True
        self.missed += missed
        self.last_us = time_us
        self._jumped_to_us = -1
        return TimeStep(SampleTime.NEW, missed, odd, resync)


class Origin(NamedTuple):
    """The local NED origin: the first usable sample's position, as it came on the wire."""

    lat_e7: int
    lon_e7: int
    alt_mm: int

    @classmethod
    def of(cls, m: Any) -> "Origin":
        return cls(m.lat, m.lon, m.alt)

    @property
    def geo(self) -> GeoPoint:
        return GeoPoint(self.lat_e7 * 1e-7, self.lon_e7 * 1e-7, self.alt_mm / 1000.0)


def to_sample(m: Any, origin: Origin) -> Sample | None:
    """The measured state of HIL_STATE_QUATERNION ``m``, or None if it is not usable.

    Position is NED relative to ``origin`` (height from the integer millimetres, so the paper's
    height loop sees exactly what it always did), velocity from the cm/s fields."""
    q = tuple(m.attitude_quaternion)
    rates = (m.rollspeed, m.pitchspeed, m.yawspeed)
    if not all(math.isfinite(c) for c in (*q, *rates)):
        return None
    n = math.sqrt(sum(c * c for c in q))
    if abs(n - 1.0) > QUAT_NORM_TOLERANCE:
        return None
    north, east, _ = to_local(origin.geo, GeoPoint(m.lat * 1e-7, m.lon * 1e-7, m.alt / 1000.0))
    return Sample(m.time_usec, (q[0] / n, q[1] / n, q[2] / n, q[3] / n), rates, -(m.alt - origin.alt_mm) / 1000.0,
                  (north, east), (m.vx / 100.0, m.vy / 100.0, m.vz / 100.0))
