"""Synthetic sensor data for the estimator tests, from flights of the plant model.

A flight is the plant (``sitl_plant.vehicle.Vehicle``: eq. 12 integrated by RK4) flown in closed
loop by the firmware's controllers on the true state; its states and accelerations at every sample
are the truth. The sensors are measured from that truth here, with seeded noise in the manner of
PX4's Gazebo plugins (independent of the plant's own sensor models): white gyro and accelerometer
noise of a noise density (sigma = density / sqrt(dt)), optional constant biases, magnetometer
and barometer white noise, and GPS at ``gps_rate_hz`` whose message sent at t carries the truth
at t - ``gps_delay_ms`` with white position and velocity noise, quantised as HIL_GPS is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple, Union

import numpy as np

from fc_firmware.vehicle.autopilot import Autopilot
from fc_firmware.estimation.estimator import Estimator
from fc_firmware.estimation.inputs import GpsInput, SensorInput
from fc_firmware.vehicle.inner_loop import InnerLoop, Sample
from fc_firmware.parameters.param_table import make_param_table
from simlink.geo import PX4_SITL_HOME, to_global
from simlink.rotation import quat_to_euler, rotation_matrix
from sitl_plant import atmosphere
from sitl_plant.scenario import Scenario
from sitl_plant.sensors import MAG_NED_GAUSS
from sitl_plant.vehicle import Vehicle

PERIOD_US = 10_000
HOME = PX4_SITL_HOME
G = 9.80665
#: the declination of the field measured here, for ATT_MAG_DECL
MAG_DECL_DEG = math.degrees(math.atan2(MAG_NED_GAUSS[1], MAG_NED_GAUSS[0]))
#: PX4 Gazebo IMU plugin noise densities
GYRO_DENSITY = 0.00034               # rad/s/sqrt(Hz)
ACCEL_DENSITY = 0.004                # m/s^2/sqrt(Hz)


class Truth(NamedTuple):
    """The true state at every sample (arrays, one row per sample)."""

    time_us: np.ndarray
    q: np.ndarray                    # (n, 4) body -> NED
    rate: np.ndarray                 # (n, 3) body rates
    pos: np.ndarray                  # (n, 3) NED from HOME
    vel: np.ndarray                  # (n, 3)
    acc: np.ndarray                  # (n, 3) NED acceleration

    def euler_deg(self) -> np.ndarray:
        return np.degrees(np.array([quat_to_euler(*q) for q in self.q]))


def _record(v: Vehicle, rows: list) -> Sample:
    x = v.x
    rows.append((v.time_us, *x[3:7], *x[7:10], *x[10:13], *x[0:3], *v.xdot[0:3]))
    return Sample(v.time_us, tuple(x[3:7]), tuple(x[7:10]), x[12], (x[10], x[11]), tuple(x[0:3]))


def _truth(rows: list) -> Truth:
    a = np.array(rows)
    return Truth(a[:, 0].astype(np.int64), a[:, 1:5], a[:, 5:8], a[:, 8:11], a[:, 11:14], a[:, 14:17])


def _hover_start(v: Vehicle) -> None:
    """Start from hover: the vehicle's first derivative is with the rotors stopped (free fall)."""
    v.xdot = [0.0] * len(v.xdot)


def fly_attitude(duration_s: float, params: dict) -> Truth:
    """The paper's inner loop (InnerLoop) on the true state with ``params`` (e.g. the Fig. 7
    square waves), from hover at the origin."""
    p = make_param_table()
    p.update({"VEH_ARM_START": 1, **params})
    fc = InnerLoop(p)
    v = Vehicle(Scenario())
    _hover_start(v)
    rows: list = []
    for _ in range(round(duration_s * 1e6 / PERIOD_US)):
        out = fc.step(_record(v, rows))
        v.step([c * 600.0 for c in out.controls])
    return _truth(rows)


def fly_autopilot(duration_s: float, params: dict, script: Callable[[Autopilot, int], None]) -> Truth:
    """The whole autopilot (position control around the inner loop) on the true state, started armed
    in the air; ``script(autopilot, time_us)`` runs before every step (goto commands, ...)."""
    p = make_param_table()
    p.update({"VEH_ARM_START": 1, **params})
    ap = Autopilot(p)
    v = Vehicle(Scenario())
    _hover_start(v)
    rows: list = []
    for _ in range(round(duration_s * 1e6 / PERIOD_US)):
        s = _record(v, rows)
        script(ap, s.time_us)
        out = ap.step(s)
        v.step([c * 600.0 for c in out.controls])
    return _truth(rows)


@dataclass
class Noise:
    gyro_density: float = GYRO_DENSITY
    accel_density: float = ACCEL_DENSITY
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mag_gauss: float = 0.004
    baro_m: float = 0.1
    gps_pos_m: float = 0.5           # horizontal, each axis
    gps_alt_m: float = 0.8
    gps_vel_m_s: float = 0.1
    gps_rate_hz: float = 10.0
    gps_delay_ms: float = 150.0
    seed: int = 1


Event = Union[SensorInput, GpsInput]


def sensor_stream(t: Truth, noise: Noise) -> list[Event]:
    """HIL_SENSOR every sample and HIL_GPS at its rate (just after the HIL_SENSOR of its time)."""
    rng = np.random.default_rng(noise.seed)
    n = len(t.time_us)
    dt = PERIOD_US * 1e-6
    gyro = t.rate + np.array(noise.gyro_bias_rad_s) + rng.normal(0.0, noise.gyro_density / math.sqrt(dt), (n, 3))
    mag_n = rng.normal(0.0, noise.mag_gauss, (n, 3))
    accel_n = rng.normal(0.0, noise.accel_density / math.sqrt(dt), (n, 3))
    baro_n = rng.normal(0.0, noise.baro_m, n)
    gps_every = round(1e6 / noise.gps_rate_hz / PERIOD_US)
    gps_delay = round(noise.gps_delay_ms * 1000 / PERIOD_US)
    gps_pn = rng.normal(0.0, noise.gps_pos_m, (n, 2))
    gps_an = rng.normal(0.0, noise.gps_alt_m, n)
    gps_vn = rng.normal(0.0, noise.gps_vel_m_s, (n, 3))
    events: list[Event] = []
    for k in range(n):
        R = np.array(rotation_matrix(*t.q[k]))
        f = R.T @ (t.acc[k] - np.array([0.0, 0.0, G])) + np.array(noise.accel_bias_m_s2) + accel_n[k]
        m = R.T @ np.array(MAG_NED_GAUSS) + mag_n[k]
        alt = HOME.alt_m - t.pos[k, 2] + baro_n[k]
        events.append(SensorInput(int(t.time_us[k]), *gyro[k], *f, *m, atmosphere.pressure_hpa(alt), alt,
                                  atmosphere.temperature_c(alt), 0x1FFF))
        if k % gps_every == 0 and k >= gps_delay:
            j = k - gps_delay
            north, east = t.pos[j, 0] + gps_pn[k, 0], t.pos[j, 1] + gps_pn[k, 1]
            geo = to_global(HOME, north, east, t.pos[j, 2] + gps_an[k])
            vn, ve, vd = (t.vel[j] + gps_vn[k]) * 100.0
            events.append(GpsInput(int(t.time_us[k]), 3, round(geo.lat_deg * 1e7), round(geo.lon_deg * 1e7),
                                   round(geo.alt_m * 1000), round(noise.gps_pos_m * 100), round(noise.gps_alt_m * 100),
                                   round(math.hypot(vn, ve)), round(vn), round(ve), round(vd), 0, 10))
    return events


def euler_error_deg(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """(n, 3) roll, pitch, yaw of the estimate less the truth's, yaw wrapped [deg]."""
    e = np.degrees(np.array([quat_to_euler(*a) for a in q_est]) - np.array([quat_to_euler(*b) for b in q_true]))
    e[:, 2] = (e[:, 2] + 180.0) % 360.0 - 180.0
    return e


def rms(x: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


class Run(NamedTuple):
    """The estimator's outputs at every HIL_SENSOR (rows as in the truth) and the estimator itself."""

    q: np.ndarray
    bias: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    xy_valid: np.ndarray
    z_valid: np.ndarray
    estimator: "Estimator"


def estimator_params(noise: Noise, **params: float):
    """The firmware's parameter table with the declination and GPS delay of ``noise``'s sensors."""
    p = make_param_table()
    p.update({"ATT_MAG_DECL": MAG_DECL_DEG, "EKF2_GPS_DELAY": noise.gps_delay_ms, **params})
    return p


def run_estimator(events: list[Event], params, origin=HOME) -> Run:
    """Feed ``events`` in order to a fresh :class:`Estimator`; sample its output after every HIL_SENSOR."""
    est = Estimator(params, origin)
    q, bias, pos, vel, xy, z = [], [], [], [], [], []
    for e in events:
        if isinstance(e, GpsInput):
            est.on_gps(e)
            continue
        est.on_sensor(e)
        a, p = est.output()
        q.append(a.q)
        bias.append(a.gyro_bias_rad_s)
        pos.append(p.position_ned_m)
        vel.append(p.velocity_ned_m_s)
        xy.append(p.xy_valid)
        z.append(p.z_valid)
    return Run(np.array(q), np.array(bias), np.array(pos), np.array(vel), np.array(xy), np.array(z), est)
