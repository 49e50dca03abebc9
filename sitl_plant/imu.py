"""The IMU: gyroscope and accelerometer, two :class:`~sitl_plant.triad.Triad` instances, and their
``[sensors.imu]`` keys and fault events.

Defaults (``model = "realistic"``) are the noise figures of PX4's default SITL vehicle, the Iris
of PX4-SITL_gazebo-classic (``models/iris/iris.sdf.jinja``, the ``gazebo_imu_plugin`` element:
gyroscopeNoiseDensity 0.00018665, gyroscopeRandomWalk 3.8785e-05, gyroscopeBiasCorrelationTime
1000, gyroscopeTurnOnBiasSigma 0.0087, accelerometerNoiseDensity 0.00186,
accelerometerRandomWalk 0.006, accelerometerBiasCorrelationTime 300,
accelerometerTurnOnBiasSigma 0.196); the ranges are the full scale of the IMUs of current
flight controllers (±2000 deg/s, ±16 g). ``model = "ideal"`` sets every error to zero (scale 1).
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

from sitl_plant.noise import ACCEL_STREAM, GYRO_STREAM, NormalRows, stream_rng
from sitl_plant.schema import Key, override, vector
from sitl_plant.triad import FAULTS, Triad, TriadErrors
from simlink.gravity import STANDARD_GRAVITY_M_S2



class ImuConfig(NamedTuple):
    """``[sensors.imu]``: one field per key."""

    gyro_noise_density_rad_s_rthz: float = 0.00018665
    gyro_random_walk_rad_s2_rthz: float = 3.8785e-05
    gyro_bias_correlation_time_s: float = 1000.0
    gyro_turn_on_bias_sigma_rad_s: float = 0.0087
    gyro_scale_factor: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gyro_range_rad_s: float = math.radians(2000.0)
    accel_noise_density_m_s2_rthz: float = 0.00186
    accel_random_walk_m_s3_rthz: float = 0.006
    accel_bias_correlation_time_s: float = 300.0
    accel_turn_on_bias_sigma_m_s2: float = 0.196
    accel_scale_factor: tuple[float, float, float] = (1.0, 1.0, 1.0)
    accel_range_m_s2: float = 16.0 * STANDARD_GRAVITY_M_S2


REALISTIC = ImuConfig()
IDEAL = REALISTIC._replace(gyro_noise_density_rad_s_rthz=0.0, gyro_random_walk_rad_s2_rthz=0.0,
                           gyro_turn_on_bias_sigma_rad_s=0.0, accel_noise_density_m_s2_rthz=0.0,
                           accel_random_walk_m_s3_rthz=0.0, accel_turn_on_bias_sigma_m_s2=0.0)

KEYS: list[Key] = [
    Key("gyro_noise_density_rad_s_rthz", float, 0.0, 1.0, unit="rad/s/sqrt(Hz)",
        desc="gyro white noise density (std per sample = density * sqrt(sample rate))"),
    Key("gyro_random_walk_rad_s2_rthz", float, 0.0, 1.0, unit="rad/s^2/sqrt(Hz)", desc="gyro bias random walk"),
    Key("gyro_bias_correlation_time_s", float, 0.0, 1e7, unit="s",
        desc="gyro bias correlation time (first-order Gauss-Markov); 0: pure random walk"),
    Key("gyro_turn_on_bias_sigma_rad_s", float, 0.0, 1.0, unit="rad/s", desc="std of the gyro's turn-on bias, per axis"),
    Key("gyro_scale_factor", float, 0.5, 2.0, length=3, desc="gyro scale factor per axis"),
    Key("gyro_range_rad_s", float, 0.1, 1000.0, unit="rad/s", desc="gyro full scale: readings clip at +-range"),
    Key("accel_noise_density_m_s2_rthz", float, 0.0, 10.0, unit="m/s^2/sqrt(Hz)",
        desc="accelerometer white noise density"),
    Key("accel_random_walk_m_s3_rthz", float, 0.0, 10.0, unit="m/s^3/sqrt(Hz)", desc="accelerometer bias random walk"),
    Key("accel_bias_correlation_time_s", float, 0.0, 1e7, unit="s",
        desc="accelerometer bias correlation time; 0: pure random walk"),
    Key("accel_turn_on_bias_sigma_m_s2", float, 0.0, 10.0, unit="m/s^2",
        desc="std of the accelerometer's turn-on bias, per axis"),
    Key("accel_scale_factor", float, 0.5, 2.0, length=3, desc="accelerometer scale factor per axis"),
    Key("accel_range_m_s2", float, 1.0, 10_000.0, unit="m/s^2", desc="accelerometer full scale: readings clip at +-range"),
]

EVENT_KEYS: dict[str, list[Key]] = {
    "gyro_bias_step": [Key("bias_rad_s", float, -10.0, 10.0, length=3, unit="rad/s",
                           desc="added to the gyro bias from now on")],
    "accel_bias_step": [Key("bias_m_s2", float, -100.0, 100.0, length=3, unit="m/s^2",
                            desc="added to the accelerometer bias from now on")],
    "accel_clipping": [Key("range_m_s2", float, 1.0, 10_000.0, unit="m/s^2",
                           desc="the accelerometer's full scale from now on")],
    "gyro_fault": [Key("fault", str, choices=FAULTS, desc="none (working), stuck (last reading repeated) or off "
                       "(no reading: HIL_SENSOR marks the gyro not updated)")],
    "accel_fault": [Key("fault", str, choices=FAULTS, desc="none, stuck or off, as gyro_fault")],
}


def config(table: dict[str, Any], ideal: bool) -> ImuConfig:
    """The configuration of a validated ``[sensors.imu]`` table over the model's defaults."""
    return override(IDEAL if ideal else REALISTIC, table)


class Imu:
    """Gyroscope and accelerometer of one vehicle; noise from their own seeded streams."""

    def __init__(self, cfg: ImuConfig, seed: int, period_s: float) -> None:
        self.gyro = Triad(TriadErrors(cfg.gyro_noise_density_rad_s_rthz, cfg.gyro_random_walk_rad_s2_rthz,
                                      cfg.gyro_bias_correlation_time_s, cfg.gyro_turn_on_bias_sigma_rad_s,
                                      cfg.gyro_scale_factor, cfg.gyro_range_rad_s),
                          period_s, NormalRows(stream_rng(seed, GYRO_STREAM), 6))
        self.accel = Triad(TriadErrors(cfg.accel_noise_density_m_s2_rthz, cfg.accel_random_walk_m_s3_rthz,
                                       cfg.accel_bias_correlation_time_s, cfg.accel_turn_on_bias_sigma_m_s2,
                                       cfg.accel_scale_factor, cfg.accel_range_m_s2),
                           period_s, NormalRows(stream_rng(seed, ACCEL_STREAM), 6))

    def apply(self, kind: str, values: dict[str, Any]) -> str:
        """A fault event of :data:`EVENT_KEYS`; the text reported for it."""
        if kind in ("gyro_fault", "accel_fault"):
            triad = self.gyro if kind == "gyro_fault" else self.accel
            triad.fault = values["fault"]
            return f"{kind[:-len('_fault')]} fault {triad.fault}"
        if kind == "gyro_bias_step":
            step = vector(values["bias_rad_s"])
            self.gyro.step_bias(step)
            return "gyro bias step " + " ".join(f"{c:g}" for c in step) + " rad/s"
        if kind == "accel_bias_step":
            step = vector(values["bias_m_s2"])
            self.accel.step_bias(step)
            return "accel bias step " + " ".join(f"{c:g}" for c in step) + " m/s^2"
        self.accel.range = float(values["range_m_s2"])
        return f"accel range {self.accel.range:g} m/s^2 (clipping)"
