"""What the estimators read: the HIL_SENSOR and HIL_GPS records, and the decision "is this sample
usable?" (pure).

A record is built from a message by :meth:`SensorInput.of` / :meth:`GpsInput.of` (no checks), then
judged by a validator. :class:`SensorValidator` judges each sensor of a HIL_SENSOR on its own (a
barometer fault must not take the gyro with it): the gyro, accelerometer, magnetometer and
barometer each get a :class:`Reject` reason, ``Reject.NONE`` meaning usable. :class:`GpsValidator`
judges a HIL_GPS as a whole. Both count every rejection by reason. A rejected value is never given
to an estimator.

Rejected are: a value that is NaN or infinite (NOT_FINITE); outside the ranges below, which no
sensor of the kind can report (OUT_OF_RANGE); a field the message marks as not updated
(NOT_UPDATED, HIL_SENSOR's ``fields_updated`` bits); a reading that repeats itself exactly
(STALE: a frozen or clipped sensor; below); a message time at or before the last accepted
one (REPEATED, BACKWARDS), or, for HIL_SENSOR, too far ahead of it (JUMP). After a JUMP, a second
message that follows the rejected time within the jump limit is accepted: the time base has really
moved (one bad frame is refused, a real jump costs one sample). A HIL_GPS time is a JUMP when too
far from the loop's (the last accepted HIL_SENSOR time), so a GPS back after an outage is not.

Stale (PX4's DataValidator ``ERROR_FLAG_STALE_DATA``): a real sensor's noise makes two readings
differ in their last bits, so an axis of the gyro, accelerometer or magnetometer, or the
barometer's pressure and pressure altitude, equal to the previous sample's for ``EST_STALE_N``
samples in a row is frozen, or clipped at its full scale (an accelerometer axis at its range reads
exactly +-range): not used until it changes. An exact 0 is not taken for stale (an axis of an
error-free sensor at rest); an error-free sensor (``[sensors] model = "ideal"``) repeats other
values at rest too: fly it with ``EST_STALE_N`` 0 (off).

Whether a GPS fix is good enough to fuse (fix type, satellites, accuracy) is not this module's
decision but the position estimator's (``EKF2_REQ_*``): a valid message may say "no fix".
"""
from __future__ import annotations

import math
from enum import Enum
from math import isfinite
from typing import Any, NamedTuple

from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("EST", [
    Param("EST_STALE_N", 10, 0, 1000, "", "samples in a row a sensor axis may repeat its reading exactly before "
          "it is taken as frozen or clipped (not fused until it changes); 0: off, for sensors without noise",
          integer=True),
])

# --- ranges no sensor of the kind reports: beyond them a value is corrupt, not a measurement
GYRO_ABS_MAX_RAD_S = 40.0           # MEMS gyros range to 2000 deg/s = 34.9 rad/s
ACCEL_ABS_MAX_M_S2 = 320.0          # 32 g, the largest common MEMS range
MAG_ABS_MAX_GAUSS = 16.0            # the earth's field is ~0.5 gauss; magnetometer ranges 4..16 gauss
PRESSURE_MIN_HPA = 10.0             # ~31 km altitude
PRESSURE_MAX_HPA = 1200.0           # above any sea-level pressure recorded
PRESSURE_ALT_MIN_M = -1000.0
PRESSURE_ALT_MAX_M = 30000.0
TEMPERATURE_MIN_C = -80.0
TEMPERATURE_MAX_C = 150.0
GPS_ALT_MIN_MM = -1_000_000         # -1 km
GPS_ALT_MAX_MM = 50_000_000         # 50 km
GPS_SPEED_ABS_MAX_CM_S = 20_000     # 200 m/s on any NED axis
LAT_ABS_MAX_E7 = 900_000_000
LON_ABS_MAX_E7 = 1_800_000_000

# --- time: how far a message may move the time base
MAX_SENSOR_JUMP_US = 1_000_000      # as the loop's time base (sample_gate.MAX_SAMPLE_JUMP_US)
GPS_MAX_AHEAD_US = 100_000          # a HIL_GPS time may lead the last HIL_SENSOR by this much
GPS_MAX_BEHIND_US = 1_000_000       # ... or lag it by this much

# --- HIL_SENSOR fields_updated bits (MAVLink HIL_SENSOR_UPDATED_FLAGS)
ACCEL_BITS = 0b111
GYRO_BITS = 0b111 << 3
MAG_BITS = 0b111 << 6
ABS_PRESSURE_BIT = 1 << 9
PRESSURE_ALT_BIT = 1 << 11
TEMPERATURE_BIT = 1 << 12
BARO_BITS = ABS_PRESSURE_BIT | PRESSURE_ALT_BIT

#: HIL_GPS ``eph``/``epv`` value for "unknown", ``satellites_visible`` likewise
UINT16_UNKNOWN = 65535
UINT8_UNKNOWN = 255


class Reject(Enum):
    """Why a value was not usable (NONE: usable)."""

    NONE = "ok"
    NOT_FINITE = "not finite"
    OUT_OF_RANGE = "out of range"
    NOT_UPDATED = "not updated"
    REPEATED = "time repeated"
    BACKWARDS = "time went backwards"
    JUMP = "time jumped"
    STALE = "stale (repeats its reading: frozen or clipped)"


class SensorInput(NamedTuple):
    """One HIL_SENSOR: body FRD axes; the accelerometer measures specific force."""

    time_us: int
    gyro_x_rad_s: float
    gyro_y_rad_s: float
    gyro_z_rad_s: float
    accel_x_m_s2: float
    accel_y_m_s2: float
    accel_z_m_s2: float
    mag_x_gauss: float
    mag_y_gauss: float
    mag_z_gauss: float
    abs_pressure_hpa: float
    pressure_alt_m: float            # ISA pressure altitude, AMSL
    temperature_c: float
    fields_updated: int

    @classmethod
    def of(cls, m: Any) -> "SensorInput":
        """The record of a HIL_SENSOR message (any object with its field names)."""
        return cls(m.time_usec, m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc, m.xmag, m.ymag, m.zmag,
                   m.abs_pressure, m.pressure_alt, m.temperature, m.fields_updated)

    @property
    def gyro_rad_s(self) -> tuple[float, float, float]:
        return self.gyro_x_rad_s, self.gyro_y_rad_s, self.gyro_z_rad_s

    @property
    def accel_m_s2(self) -> tuple[float, float, float]:
        return self.accel_x_m_s2, self.accel_y_m_s2, self.accel_z_m_s2

    @property
    def mag_gauss(self) -> tuple[float, float, float]:
        return self.mag_x_gauss, self.mag_y_gauss, self.mag_z_gauss


class GpsInput(NamedTuple):
    """One HIL_GPS, in its wire units. ``time_us`` is when it was sent: the measurement is older by
    the receiver's delay (``EKF2_GPS_DELAY``)."""

    time_us: int
    fix_type: int                    # GPS_FIX_TYPE: 3 = 3D fix
    lat_e7: int                      # degE7
    lon_e7: int
    alt_mm: int                      # AMSL
    eph_cm: int                      # horizontal dilution x 100 (PX4: accuracy [cm]); 65535 unknown
    epv_cm: int
    vel_cm_s: int                    # ground speed; 65535 unknown
    vn_cm_s: int
    ve_cm_s: int
    vd_cm_s: int
    cog_cdeg: int                    # course over ground; 65535 unknown
    satellites_visible: int          # 255 unknown

    @classmethod
    def of(cls, m: Any) -> "GpsInput":
        """The record of a HIL_GPS message (any object with its field names)."""
        return cls(m.time_usec, m.fix_type, m.lat, m.lon, m.alt, m.eph, m.epv, m.vel, m.vn, m.ve, m.vd, m.cog,
                   m.satellites_visible)


class SensorVerdict(NamedTuple):
    """Which sensors of one HIL_SENSOR are usable (Reject.NONE) and, if not, why."""

    time: Reject
    gyro: Reject
    accel: Reject
    mag: Reject
    baro: Reject

    @property
    def imu_ok(self) -> bool:
        """Gyro and accelerometer both usable: the estimators can step on this sample."""
        return self.gyro is Reject.NONE and self.accel is Reject.NONE


#: the verdict of a sample whose every sensor is usable (the same object every time: test with ``is``)
ALL_OK = SensorVerdict(Reject.NONE, Reject.NONE, Reject.NONE, Reject.NONE, Reject.NONE)


def _vector(x: float, y: float, z: float, limit: float, updated: bool) -> Reject:
    if not updated:
        return Reject.NOT_UPDATED
    if not isfinite(x + y + z):                    # NaN or inf in any (or finite values so huge they overflow)
        return Reject.NOT_FINITE
    if abs(x) > limit or abs(y) > limit or abs(z) > limit:
        return Reject.OUT_OF_RANGE
    return Reject.NONE


def check_sensor_values(s: SensorInput) -> tuple[Reject, Reject, Reject, Reject]:
    """(gyro, accel, mag, baro) verdicts of one HIL_SENSOR's values, time aside (pure)."""
    f = s.fields_updated
    gyro = _vector(s.gyro_x_rad_s, s.gyro_y_rad_s, s.gyro_z_rad_s, GYRO_ABS_MAX_RAD_S, f & GYRO_BITS == GYRO_BITS)
    accel = _vector(s.accel_x_m_s2, s.accel_y_m_s2, s.accel_z_m_s2, ACCEL_ABS_MAX_M_S2, f & ACCEL_BITS == ACCEL_BITS)
    mag = _vector(s.mag_x_gauss, s.mag_y_gauss, s.mag_z_gauss, MAG_ABS_MAX_GAUSS, f & MAG_BITS == MAG_BITS)
    p, alt = s.abs_pressure_hpa, s.pressure_alt_m
    if f & BARO_BITS != BARO_BITS:
        baro = Reject.NOT_UPDATED
    elif not isfinite(p + alt):
        baro = Reject.NOT_FINITE
    elif not (PRESSURE_MIN_HPA <= p <= PRESSURE_MAX_HPA and PRESSURE_ALT_MIN_M <= alt <= PRESSURE_ALT_MAX_M):
        baro = Reject.OUT_OF_RANGE
    elif f & TEMPERATURE_BIT and isfinite(s.temperature_c) and not (
            TEMPERATURE_MIN_C <= s.temperature_c <= TEMPERATURE_MAX_C):
        baro = Reject.OUT_OF_RANGE              # a sensor reporting 500 degC reports garbage pressure too
    else:
        baro = Reject.NONE
    return gyro, accel, mag, baro


def check_gps_values(g: GpsInput) -> Reject:
    """The verdict on one HIL_GPS's values, time aside (pure). Integer fields are finite by type;
    a non-integer (a decoder that produced a float NaN) is NOT_FINITE."""
    for v in g[1:]:
        if not isinstance(v, int) and not (isinstance(v, float) and math.isfinite(v)):
            return Reject.NOT_FINITE
    if not (abs(g.lat_e7) <= LAT_ABS_MAX_E7 and abs(g.lon_e7) <= LON_ABS_MAX_E7
            and GPS_ALT_MIN_MM <= g.alt_mm <= GPS_ALT_MAX_MM
            and abs(g.vn_cm_s) <= GPS_SPEED_ABS_MAX_CM_S and abs(g.ve_cm_s) <= GPS_SPEED_ABS_MAX_CM_S
            and abs(g.vd_cm_s) <= GPS_SPEED_ABS_MAX_CM_S and 0 <= g.fix_type <= 8
            and 0 <= g.eph_cm <= UINT16_UNKNOWN and 0 <= g.epv_cm <= UINT16_UNKNOWN
            and 0 <= g.satellites_visible <= UINT8_UNKNOWN):
        return Reject.OUT_OF_RANGE
    return Reject.NONE


class _Clock:
    """The last accepted time of one message stream; judges the next (no JUMP if ``max_jump_us`` < 0)."""

    def __init__(self, max_jump_us: int) -> None:
        self.max_jump_us = max_jump_us
        self.last_us = -1
        self._jumped_to_us = -1           # the time a JUMP was refused at: a second one close to it re-syncs

    def check(self, time_us: int) -> Reject:
        last = self.last_us
        if last >= 0:
            if time_us == last:
                return Reject.REPEATED
            if time_us < last:
                return Reject.BACKWARDS
            if 0 <= self.max_jump_us < time_us - last:
                jumped, self._jumped_to_us = self._jumped_to_us, time_us
                if not (0 <= jumped < time_us and time_us - jumped <= self.max_jump_us):
                    return Reject.JUMP
        self.last_us = time_us
        self._jumped_to_us = -1
        return Reject.NONE


def _count(counts: dict[Reject, int], reason: Reject) -> None:
    if reason is not Reject.NONE:
        counts[reason] = counts.get(reason, 0) + 1


class _Repeats:
    """Counts, per value, the samples in a row it equalled the previous sample's (an exact 0 never
    counts). For two or three values; the usual sample (nothing repeats, nothing was repeating)
    costs three comparisons."""

    __slots__ = ("_last", "_count", "_three", "_repeating")

    def __init__(self, n: int) -> None:
        assert n in (2, 3)
        self._three = n == 3
        self._last: tuple[float, ...] = (math.nan,) * n
        self._count = [0] * n
        self._repeating = False

    def longest(self, values: tuple[float, ...]) -> int:
        """Feed one sample's values; the longest run of repeats among them."""
        last = self._last
        self._last = values
        if not self._repeating and values[0] != last[0] and values[1] != last[1] and (
                not self._three or values[2] != last[2]):
            return 0
        self._count = count = [k + 1 if x == y and x != 0.0 else 0 for x, y, k in zip(values, last, self._count)]
        longest = max(count)
        self._repeating = longest > 0
        return longest

    def forget(self) -> None:
        self._last = (math.nan,) * len(self._count)
        self._count = [0] * len(self._count)
        self._repeating = False


class SensorValidator:
    """Judges HIL_SENSOR records in arrival order; counts rejections per sensor and reason.
    ``stale_samples``: EST_STALE_N (0: no stale check)."""

    SENSORS = ("time", "gyro", "accel", "mag", "baro")

    def __init__(self, max_jump_us: int = MAX_SENSOR_JUMP_US, stale_samples: int = 10) -> None:
        self._clock = _Clock(max_jump_us)
        #: rejections, by sensor name then reason
        self.rejected: dict[str, dict[Reject, int]] = {name: {} for name in self.SENSORS}
        self.accepted = 0
        self.stale_samples = stale_samples
        self._repeats = {"gyro": _Repeats(3), "accel": _Repeats(3), "mag": _Repeats(3), "baro": _Repeats(2)}

    @property
    def last_us(self) -> int:
        """The last accepted HIL_SENSOR time (-1 before the first)."""
        return self._clock.last_us

    def _stale(self, sensor: str, verdict: Reject, values: tuple[float, ...]) -> Reject:
        """``verdict`` of a sensor's values, STALE if they repeat (see the module docstring)."""
        rep = self._repeats[sensor]
        if verdict is not Reject.NONE:
            rep.forget()
            return verdict
        n = self.stale_samples
        return Reject.STALE if rep.longest(values) >= n > 0 else verdict

    def check(self, s: SensorInput) -> SensorVerdict:
        t = self._clock.check(s.time_us) if isinstance(s.time_us, int) else Reject.NOT_FINITE
        if t is not Reject.NONE:
            _count(self.rejected["time"], t)
            return SensorVerdict(t, t, t, t, t)     # a sample at a wrong time is no sample at all
        gyro, accel, mag, baro = check_sensor_values(s)
        gyro = self._stale("gyro", gyro, s.gyro_rad_s)
        accel = self._stale("accel", accel, s.accel_m_s2)
        mag = self._stale("mag", mag, s.mag_gauss)
        baro = self._stale("baro", baro, (s.abs_pressure_hpa, s.pressure_alt_m))
        self.accepted += 1
        if gyro is accel is mag is baro is Reject.NONE:
            return ALL_OK
        r = self.rejected
        _count(r["gyro"], gyro)
        _count(r["accel"], accel)
        _count(r["mag"], mag)
        _count(r["baro"], baro)
        return SensorVerdict(t, gyro, accel, mag, baro)

    def total_rejected(self, sensor: str) -> int:
        return sum(self.rejected[sensor].values())


class GpsValidator:
    """Judges HIL_GPS records in arrival order: time after the last one's, and near the loop's (the
    last accepted HIL_SENSOR: a GPS back after an outage is not a jump); counts."""

    def __init__(self) -> None:
        self._clock = _Clock(-1)
        self.rejected: dict[Reject, int] = {}
        self.accepted = 0

    def check(self, g: GpsInput, loop_us: int = -1) -> Reject:
        """``loop_us``: the loop's time (the last accepted HIL_SENSOR), -1 if none yet."""
        if not isinstance(g.time_us, int):
            reason = Reject.NOT_FINITE
        elif loop_us >= 0 and not (loop_us - GPS_MAX_BEHIND_US <= g.time_us <= loop_us + GPS_MAX_AHEAD_US):
            reason = Reject.JUMP
        else:
            reason = check_gps_values(g)
            if reason is Reject.NONE:
                reason = self._clock.check(g.time_us)
        _count(self.rejected, reason)
        self.accepted += reason is Reject.NONE
        return reason

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())
