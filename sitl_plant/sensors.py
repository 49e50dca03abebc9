"""The vehicle's sensors: what one sample measures, for HIL_SENSOR, HIL_GPS and HIL_STATE_QUATERNION.

* HIL_STATE_QUATERNION: the ground truth with the optional legacy truth-mode noise
  (:mod:`sitl_plant.truth`; the flat ``[sensors]`` keys).
* HIL_SENSOR: the realistic models, on by default with PX4's SITL figures: gyroscope and
  accelerometer (:mod:`sitl_plant.imu`), magnetometer (:mod:`sitl_plant.mag`), barometer
  (:mod:`sitl_plant.baro`), each with its own seeded noise stream (:mod:`sitl_plant.noise`).
* HIL_GPS: the GPS receiver (:mod:`sitl_plant.gps`), on the samples where a fix is due.

``[sensors] model = "ideal"`` makes the defaults of the realistic models error-free (the truth,
no delay); keys in ``[sensors.imu]``, ``[sensors.baro]``, ``[sensors.mag]`` and
``[sensors.gps]`` override the defaults of either model. Fault events (``gyro_bias_step``,
``accel_bias_step``, ``accel_clipping``, ``gyro_fault``, ``accel_fault``, ``mag_fault``, ``baro_fault``,
``gps_fault``, ``mag_disturbance``; an injected failure is one of these too, :mod:`sitl_plant.failures`)
change a model from the sample they are due at; a sensor that is off is named in
:attr:`SensorSample.off` (HIL_SENSOR marks its fields not updated). Pure (no I/O, no clocks).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

from simlink.geo import PX4_SITL_HOME
from simlink.rotation import rotation_matrix

from sitl_plant import baro, gps, imu, mag, truth
from sitl_plant.baro import BaroReading
from sitl_plant.gps import GpsFix
from sitl_plant.model import PX, PZ, Q0, Q3, VX, VZ, WX, WZ
from sitl_plant.schema import Key
from sitl_plant.truth import TruthState

#: the altitude of the NED origin [m AMSL] (PX4's SITL home)
HOME_ALT_M = PX4_SITL_HOME.alt_m
#: the earth's field in NED [gauss] the magnetometer measures by default (:data:`sitl_plant.mag.MAG_NED_GAUSS`)
MAG_NED_GAUSS = mag.MAG_NED_GAUSS

MODELS = ("realistic", "ideal")
#: the flat [sensors] keys: the legacy truth-mode noise, and the choice of model
KEYS: list[Key] = truth.KEYS + [Key("model", str, choices=MODELS,
                         desc="realistic (PX4's SITL noise figures, the default) or ideal (error-free) defaults")]
#: the sub-tables [sensors.NAME] and their keys
TABLES: dict[str, list[Key]] = {"imu": imu.KEYS, "baro": baro.KEYS, "mag": mag.KEYS, "gps": gps.KEYS}
#: the sensor fault events and their keys, by event type
EVENT_KEYS: dict[str, list[Key]] = {**imu.EVENT_KEYS, **baro.EVENT_KEYS, **gps.EVENT_KEYS, **mag.EVENT_KEYS}


class SensorSample(NamedTuple):
    """Everything one sample measures."""

    truth: TruthState                         # HIL_STATE_QUATERNION
    gyro_rad_s: tuple[float, float, float]    # HIL_SENSOR, body frame
    accel_m_s2: tuple[float, float, float]    # specific force, body frame
    mag_gauss: tuple[float, float, float]     # body frame
    baro: BaroReading
    gps: GpsFix | None                        # HIL_GPS, when a fix is sent at this sample
    off: tuple[str, ...] = ()                 # the sensors delivering no reading (of OFF_SENSORS)


#: the sensors that can be off, in HIL_SENSOR's order
OFF_SENSORS = ("accel", "gyro", "mag", "baro")


class Sensors:
    """All sensor models of one vehicle, configured by a validated ``[sensors]`` table."""

    def __init__(self, config: dict[str, Any], seed: int, period_us: int) -> None:
        ideal = config.get("model", "realistic") == "ideal"
        period_s = period_us * 1e-6
        self.truth = truth.TruthNoise(config, seed)
        self.imu = imu.Imu(imu.config(config.get("imu", {}), ideal), seed, period_s)
        self.mag = mag.Mag(mag.config(config.get("mag", {}), ideal), seed, period_s)
        self.baro = baro.Baro(baro.config(config.get("baro", {}), ideal), seed, period_s)
        self.gps = gps.Gps(gps.config(config.get("gps", {}), ideal), seed, period_us)
        self._appliers: dict[str, Callable[[str, dict[str, Any]], str]] = {}
        for model, kinds in ((self.imu, imu.EVENT_KEYS), (self.baro, baro.EVENT_KEYS), (self.gps, gps.EVENT_KEYS),
                             (self.mag, mag.EVENT_KEYS)):
            self._appliers.update(dict.fromkeys(kinds, model.apply))
        self.off: tuple[str, ...] = ()

    def apply(self, kind: str, values: dict[str, Any]) -> str:
        """A sensor fault event (a kind of :data:`EVENT_KEYS`); the text reported for it."""
        text = self._appliers[kind](kind, values)
        off = {"accel": self.imu.accel.off, "gyro": self.imu.gyro.off, "mag": self.mag.triad.off, "baro": self.baro.off}
        self.off = tuple(name for name in OFF_SENSORS if off[name])
        return text

    def measure(self, time_us: int, x: Sequence[float], xdot: Sequence[float], accel_ned_m_s2: Sequence[float],
                gravity_m_s2: float, rate_rad_s: Sequence[float] | None = None) -> SensorSample:
        """The sample at ``time_us`` of state ``x`` with derivative ``xdot`` (HIL_STATE_QUATERNION's
        accelerations) and actual acceleration ``accel_ned_m_s2`` (the accelerometer's: with the
        ground's reaction, :attr:`sitl_plant.vehicle.Vehicle.accel_ned_m_s2`); ``rate_rad_s`` the
        body rate the gyro measures (:attr:`sitl_plant.vehicle.Vehicle.gyro_rate_rad_s`; default
        the state's)."""
        q0, q1, q2, q3 = x[Q0:Q3 + 1]
        R = rotation_matrix(q0, q1, q2, q3)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        an, ae, ad = accel_ned_m_s2
        ad -= gravity_m_s2                                 # specific force (NED), into the body frame: R^T f
        accel = self.imu.accel.measure(r00 * an + r10 * ae + r20 * ad, r01 * an + r11 * ae + r21 * ad,
                                       r02 * an + r12 * ae + r22 * ad)
        wx, wy, wz = x[WX:WZ + 1] if rate_rad_s is None else rate_rad_s
        gyro = self.imu.gyro.measure(wx, wy, wz)
        position = tuple(x[PX:PZ + 1])
        return SensorSample(self.truth.measure(x, xdot), gyro, accel, self.mag.measure(R),
                            self.baro.measure(HOME_ALT_M - x[PZ]),
                            self.gps.sample(time_us, position, tuple(x[VX:VZ + 1])), self.off)
