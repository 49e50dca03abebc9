"""The GPS receiver: a fix at its own rate, measured ``delay_s`` before it is sent, with white
position and velocity noise; its ``[sensors.gps]`` keys and fault events.

Every sample the true NED position and velocity go into a short history; on the samples where a
fix is due (every 1/``rate_hz`` from t = 0: the first sample at or after each due time) the fix
reports the state of ``delay_s`` ago (rounded to whole sample periods; the first sample's state
until the history is that long) plus noise drawn for that fix. The message is stamped with the
time it is sent: the receiver's latency is not in the data, as on a real receiver, and the
firmware compensates a known delay (PX4: ``EKF2_GPS_DELAY``).

Defaults (``model = "realistic"``): rate 10 Hz; delay 0.12 s (PX4-SITL_gazebo-classic
``gazebo_gps_plugin.h``, ``gps_delay_``); horizontal noise 0.5 m per axis, vertical 1.5 times
and vertical velocity 1.2 times the horizontal, the ratios of PX4's ``SensorGpsSim``
(``src/modules/simulation/sensor_gps_sim``), which also gives eph 0.9 m, epv 1.78 m, 10
satellites (``SIM_GPS_USED``) and a 3D fix; horizontal velocity noise 0.1 m/s.
``model = "ideal"``: no noise, no delay.
Faults: ``lost`` (no fix is sent), ``no_fix`` (a fix with fix_type 1, no satellites and no
position: see :mod:`sitl_plant.hil_link`), ``stuck`` (the last fix sent again, stamped with its
new time), ``wrong`` (PX4's wrong GPS: the fix 1° north and 1° east, 100 m higher, its velocity
5 m/s more north, 8 m/s more west, 2 m/s more down), ``none`` (working again).
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any, NamedTuple

from simlink.geo import PX4_SITL_HOME, GeoPoint, to_local
from sitl_plant.noise import GPS_STREAM, NormalRows, stream_rng
from sitl_plant.schema import Key, override

GPS_FIX_TYPE_NO_FIX = 1
GPS_FIX_TYPE_3D_FIX = 3


class GpsConfig(NamedTuple):
    """``[sensors.gps]``: one field per key."""

    rate_hz: float = 10.0
    delay_s: float = 0.12
    horizontal_noise_m: float = 0.5
    vertical_noise_m: float = 0.75
    horizontal_velocity_noise_m_s: float = 0.1
    vertical_velocity_noise_m_s: float = 0.12
    eph_m: float = 0.9
    epv_m: float = 1.78
    fix_type: int = GPS_FIX_TYPE_3D_FIX
    satellites_visible: int = 10


REALISTIC = GpsConfig()
IDEAL = REALISTIC._replace(delay_s=0.0, horizontal_noise_m=0.0, vertical_noise_m=0.0,
                           horizontal_velocity_noise_m_s=0.0, vertical_velocity_noise_m_s=0.0)

KEYS: list[Key] = [
    Key("rate_hz", float, 1.0, 50.0, unit="Hz", desc="fixes per second (at most one per sample)"),
    Key("delay_s", float, 0.0, 1.0, unit="s", desc="age of the reported state when sent (whole sample periods)"),
    Key("horizontal_noise_m", float, 0.0, 100.0, unit="m", desc="north and east position noise, std per fix"),
    Key("vertical_noise_m", float, 0.0, 100.0, unit="m", desc="altitude noise, std per fix"),
    Key("horizontal_velocity_noise_m_s", float, 0.0, 10.0, unit="m/s", desc="vn and ve noise, std per fix"),
    Key("vertical_velocity_noise_m_s", float, 0.0, 10.0, unit="m/s", desc="vd noise, std per fix"),
    Key("eph_m", float, 0.01, 600.0, unit="m", desc="reported horizontal accuracy (HIL_GPS eph, cm)"),
    Key("epv_m", float, 0.01, 600.0, unit="m", desc="reported vertical accuracy (HIL_GPS epv, cm)"),
    Key("fix_type", int, 0, 8, desc="reported GPS_FIX_TYPE (3: 3D fix)"),
    Key("satellites_visible", int, 0, 254, desc="reported satellite count"),
]

FAULTS = ("none", "lost", "no_fix", "stuck", "wrong")
EVENT_KEYS: dict[str, list[Key]] = {"gps_fault": [Key("fault", str, choices=FAULTS,
                                                      desc="none (working), lost, no_fix, stuck or wrong")]}
#: fault ``wrong``: the position offset [m NED] of 1 deg north, 1 deg east and 100 m up from the home
#: (flat-earth, as the fix's projection), and the velocity offset [m/s NED] (PX4's FailureInjection)
WRONG_OFFSET_NED_M = to_local(PX4_SITL_HOME, GeoPoint(PX4_SITL_HOME.lat_deg + 1.0, PX4_SITL_HOME.lon_deg + 1.0,
                                                      PX4_SITL_HOME.alt_m + 100.0))
WRONG_VELOCITY_NED_M_S = (5.0, -8.0, 2.0)


class GpsFix(NamedTuple):
    """One fix as the receiver reports it (SI units; :mod:`sitl_plant.hil_link` encodes HIL_GPS)."""

    time_us: int                              # when sent
    fix_type: int
    position_ned_m: tuple[float, float, float]    # measured delay_s before time_us, with noise
    velocity_ned_m_s: tuple[float, float, float]
    eph_m: float
    epv_m: float
    satellites_visible: int


def config(table: dict[str, Any], ideal: bool) -> GpsConfig:
    """The configuration of a validated ``[sensors.gps]`` table over the model's defaults."""
    return override(IDEAL if ideal else REALISTIC, table)


class Gps:
    def __init__(self, cfg: GpsConfig, seed: int, period_us: int) -> None:
        self.cfg = cfg
        self.interval_us = round(1e6 / cfg.rate_hz)
        self.delay_samples = round(cfg.delay_s * 1e6 / period_us)
        self._history: deque[tuple] = deque(maxlen=self.delay_samples + 1)
        self._next_us = 0
        self._rows = NormalRows(stream_rng(seed, GPS_STREAM), 6)
        self.fault = "none"
        self._last: GpsFix | None = None     # the last fix sent (fault stuck)

    def sample(self, time_us: int, position_ned_m, velocity_ned_m_s) -> GpsFix | None:
        """Record this sample's true state; the fix to send now, if one is due."""
        self._history.append((position_ned_m, velocity_ned_m_s))
        if time_us < self._next_us:
            return None
        while self._next_us <= time_us:
            self._next_us += self.interval_us
        w = self._rows.next()          # drawn for every due fix: a fault does not shift the noise of later fixes
        if self.fault == "lost":
            return None
        c = self.cfg
        (n, e, d), (vn, ve, vd) = self._history[0]       # delay_samples ago (or the first sample)
        h, v, hv, vv = c.horizontal_noise_m, c.vertical_noise_m, c.horizontal_velocity_noise_m_s, c.vertical_velocity_noise_m_s
        if self.fault == "no_fix":
            return GpsFix(time_us, GPS_FIX_TYPE_NO_FIX, (math.nan,) * 3, (math.nan,) * 3, math.nan, math.nan, 0)
        if self.fault == "stuck" and self._last is not None:
            return self._last._replace(time_us=time_us)
        if self.fault == "wrong":
            (on, oe, od), (ovn, ove, ovd) = WRONG_OFFSET_NED_M, WRONG_VELOCITY_NED_M_S
            n, e, d, vn, ve, vd = n + on, e + oe, d + od, vn + ovn, ve + ove, vd + ovd
        self._last = GpsFix(time_us, c.fix_type, (n + h * w[0], e + h * w[1], d + v * w[2]),
                            (vn + hv * w[3], ve + hv * w[4], vd + vv * w[5]), c.eph_m, c.epv_m, c.satellites_visible)
        return self._last

    def apply(self, kind: str, values: dict[str, Any]) -> str:
        """A ``gps_fault`` event; the text reported for it."""
        self.fault = values["fault"]
        return f"gps fault {self.fault}"
