"""The barometer: ISA static pressure at the true altitude, with white noise and a slow linear
drift; its ``[sensors.baro]`` keys and fault events.

One altitude for every field: ``abs_pressure`` is the ISA pressure (:mod:`sitl_plant.atmosphere`)
at the true altitude above mean sea level plus noise and drift, ``pressure_alt`` the ISA altitude
of that measured pressure, ``temperature`` the ISA temperature at the true altitude. Defaults
(``model = "realistic"``): PX4-SITL_gazebo-classic ``gazebo_barometer_plugin.cpp`` (1 Pa RMS
pressure noise) and the Iris's ``baroDriftPaPerSec`` 0 (``models/iris/iris.sdf.jinja``).
Faults: ``freeze`` repeats the last reading, ``nan`` reports NaN in all three fields, ``off``
delivers no reading (the HIL_SENSOR marks the pressure fields not updated; the values are the
last reading), ``none`` is a working sensor again.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

from sitl_plant import atmosphere
from sitl_plant.noise import BARO_STREAM, NormalRows, stream_rng
from sitl_plant.schema import Key, override

NAN = math.nan


class BaroConfig(NamedTuple):
    """``[sensors.baro]``: one field per key."""

    noise_pa: float = 1.0
    drift_pa_s: float = 0.0


REALISTIC = BaroConfig()
IDEAL = BaroConfig(noise_pa=0.0, drift_pa_s=0.0)

KEYS: list[Key] = [
    Key("noise_pa", float, 0.0, 1000.0, unit="Pa", desc="white pressure noise, standard deviation per sample"),
    Key("drift_pa_s", float, -100.0, 100.0, unit="Pa/s", desc="linear pressure drift (pressure error = rate * t)"),
]

FAULTS = ("none", "freeze", "nan", "off")
EVENT_KEYS: dict[str, list[Key]] = {"baro_fault": [Key("fault", str, choices=FAULTS,
                                                       desc="none (working), freeze, nan or off (no reading)")]}


class BaroReading(NamedTuple):
    abs_pressure_hpa: float
    pressure_alt_m: float          # AMSL, ISA altitude of abs_pressure
    temperature_c: float


def config(table: dict[str, Any], ideal: bool) -> BaroConfig:
    """The configuration of a validated ``[sensors.baro]`` table over the model's defaults."""
    return override(IDEAL if ideal else REALISTIC, table)


class Baro:
    def __init__(self, cfg: BaroConfig, seed: int, period_s: float) -> None:
        self.noise_pa = cfg.noise_pa
        self.drift_per_sample_pa = cfg.drift_pa_s * period_s
        self.drift_pa = -self.drift_per_sample_pa     # the first sample (t = 0) has no drift yet
        self._rows = NormalRows(stream_rng(seed, BARO_STREAM), 1)
        self.fault = "none"
        self.last = BaroReading(NAN, NAN, NAN)

    def measure(self, altitude_amsl_m: float) -> BaroReading:
        """One sample at true altitude ``altitude_amsl_m`` [m]."""
        self.drift_pa += self.drift_per_sample_pa
        p_pa = atmosphere.pressure_pa(altitude_amsl_m) + self.drift_pa + self.noise_pa * self._rows.next()[0]
        if self.fault == "none":
            alt = atmosphere.altitude_amsl_m_from_pressure_pa(p_pa) if p_pa > 0.0 else NAN
            self.last = BaroReading(p_pa / 100.0, alt, atmosphere.temperature_c(altitude_amsl_m))
        elif self.fault == "nan":
            self.last = BaroReading(NAN, NAN, NAN)
        return self.last                             # frozen or off: the last reading again

    @property
    def off(self) -> bool:
        """No reading delivered (fault ``off``)."""
        return self.fault == "off"

    def apply(self, kind: str, values: dict[str, Any]) -> str:
        """A ``baro_fault`` event; the text reported for it."""
        self.fault = values["fault"]
        return f"baro fault {self.fault}"
