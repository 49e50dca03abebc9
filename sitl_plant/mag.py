"""The magnetometer: the earth's field in the body frame, an optional disturbance, and the same
error model as the IMU (:class:`~sitl_plant.triad.Triad`); its ``[sensors.mag]`` keys and events.

Defaults (``model = "realistic"``): PX4's Iris (PX4-SITL_gazebo-classic
``models/iris/iris.sdf.jinja``, ``gazebo_magnetometer_plugin``: noiseDensity 0.0004,
randomWalk 6.4e-06, biasCorrelationTime 600). The earth field is a fixed NED vector (roughly
central Europe, where PX4's SITL home lies). A disturbance is an extra field: in the body frame
(it turns with the vehicle: currents, magnets on board) or in NED (a local anomaly).
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

from sitl_plant.noise import MAG_STREAM, NormalRows, stream_rng
from sitl_plant.schema import Key, override, vector
from sitl_plant.triad import FAULTS, Triad, TriadErrors

#: Earth field in NED [gauss] (roughly central Europe)
MAG_NED_GAUSS = (0.21, 0.015, 0.43)


class MagConfig(NamedTuple):
    """``[sensors.mag]``: one field per key."""

    noise_density_gauss_rthz: float = 0.0004
    random_walk_gauss_s_rthz: float = 6.4e-06
    bias_correlation_time_s: float = 600.0
    earth_field_gauss: tuple[float, float, float] = MAG_NED_GAUSS
    disturbance_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)


REALISTIC = MagConfig()
IDEAL = REALISTIC._replace(noise_density_gauss_rthz=0.0, random_walk_gauss_s_rthz=0.0)

KEYS: list[Key] = [
    Key("noise_density_gauss_rthz", float, 0.0, 1.0, unit="gauss/sqrt(Hz)", desc="white noise density"),
    Key("random_walk_gauss_s_rthz", float, 0.0, 1.0, unit="gauss/s/sqrt(Hz)", desc="bias random walk"),
    Key("bias_correlation_time_s", float, 0.0, 1e7, unit="s", desc="bias correlation time; 0: pure random walk"),
    Key("earth_field_gauss", float, -2.0, 2.0, length=3, unit="gauss", desc="the earth's field, NED"),
    Key("disturbance_gauss", float, -10.0, 10.0, length=3, unit="gauss",
        desc="a constant extra field in the body frame, from the start"),
]

FRAMES = ("body", "ned")
EVENT_KEYS: dict[str, list[Key]] = {
    "mag_disturbance": [Key("field_gauss", float, -10.0, 10.0, length=3, unit="gauss",
                            desc="the extra field from now on (replaces that frame's previous one)"),
                        Key("frame", str, choices=FRAMES, optional=True, desc="body (default) or ned")],
    "mag_fault": [Key("fault", str, choices=FAULTS, desc="none, stuck or off, as gyro_fault")],
}


def config(table: dict[str, Any], ideal: bool) -> MagConfig:
    """The configuration of a validated ``[sensors.mag]`` table over the model's defaults."""
    return override(IDEAL if ideal else REALISTIC, table)


class Mag:
    """Measures the field in the body frame, given the body-to-NED rotation matrix R."""

    def __init__(self, cfg: MagConfig, seed: int, period_s: float) -> None:
        self.triad = Triad(TriadErrors(cfg.noise_density_gauss_rthz, cfg.random_walk_gauss_s_rthz,
                                       cfg.bias_correlation_time_s, 0.0, (1.0, 1.0, 1.0), math.inf),
                           period_s, NormalRows(stream_rng(seed, MAG_STREAM), 6))
        self.field_ned = cfg.earth_field_gauss          # earth field plus any NED disturbance
        self.earth_field = cfg.earth_field_gauss
        self.disturbance_body = cfg.disturbance_gauss

    def measure(self, R) -> tuple[float, float, float]:
        """The reading at attitude R (body to NED, rows of a 3x3 matrix)."""
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        x, y, z = self.field_ned
        dx, dy, dz = self.disturbance_body
        return self.triad.measure(r00 * x + r10 * y + r20 * z + dx, r01 * x + r11 * y + r21 * z + dy,
                                  r02 * x + r12 * y + r22 * z + dz)

    def apply(self, kind: str, values: dict[str, Any]) -> str:
        """A ``mag_disturbance`` or ``mag_fault`` event; the text reported for it."""
        if kind == "mag_fault":
            self.triad.fault = values["fault"]
            return f"mag fault {self.triad.fault}"
        field = vector(values["field_gauss"])
        frame = values.get("frame", "body")
        if frame == "body":
            self.disturbance_body = field
        else:
            e = self.earth_field
            self.field_ned = (e[0] + field[0], e[1] + field[1], e[2] + field[2])
        return "mag disturbance " + " ".join(f"{c:g}" for c in field) + f" gauss ({frame})"
