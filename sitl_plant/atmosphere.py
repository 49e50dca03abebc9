"""The ISA troposphere: temperature and static pressure at an altitude above mean sea level.

International Standard Atmosphere (ISO 2533:1975, identical to the ICAO standard atmosphere) below
the tropopause (0 to 11 km): a linear temperature lapse and hydrostatic pressure,

    T(h) = T0 - L h
    p(h) = p0 (T(h) / T0) ^ (g0 M / (R L))          exponent g0 M / (R L) = 5.2559

with T0 = 288.15 K, p0 = 101 325 Pa, L = 0.0065 K/m, g0 = 9.80665 m/s^2, M = 0.0289644 kg/mol,
R = 8.31446 J/(mol K). Altitudes are geopotential [m]; the difference from geometric altitude is
negligible at a multicopter's heights. Pure functions, no state.
"""
from __future__ import annotations
from simlink.gravity import STANDARD_GRAVITY_M_S2

SEA_LEVEL_TEMPERATURE_K = 288.15
SEA_LEVEL_PRESSURE_PA = 101_325.0
LAPSE_RATE_K_M = 0.0065
MOLAR_MASS_AIR_KG_MOL = 0.0289644
GAS_CONSTANT_J_MOL_K = 8.31446
CELSIUS_ZERO_K = 273.15
#: g0 M / (R L) ~= 5.2559
PRESSURE_EXPONENT = STANDARD_GRAVITY_M_S2 * MOLAR_MASS_AIR_KG_MOL / (GAS_CONSTANT_J_MOL_K * LAPSE_RATE_K_M)


def temperature_k(altitude_amsl_m: float) -> float:
    """ISA air temperature [K] at ``altitude_amsl_m`` [m above mean sea level]."""
    return SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * altitude_amsl_m


def temperature_c(altitude_amsl_m: float) -> float:
    """ISA air temperature [degC] at ``altitude_amsl_m`` [m]."""
    return temperature_k(altitude_amsl_m) - CELSIUS_ZERO_K


def pressure_pa(altitude_amsl_m: float) -> float:
    """ISA static pressure [Pa] at ``altitude_amsl_m`` [m]; 0 where the lapse would take T below 0 K."""
    ratio = max(0.0, temperature_k(altitude_amsl_m) / SEA_LEVEL_TEMPERATURE_K)
    return SEA_LEVEL_PRESSURE_PA * ratio ** PRESSURE_EXPONENT


def pressure_hpa(altitude_amsl_m: float) -> float:
    """ISA static pressure [hPa] at ``altitude_amsl_m`` [m] (HIL_SENSOR's ``abs_pressure`` unit)."""
    return pressure_pa(altitude_amsl_m) / 100.0


def altitude_amsl_m_from_pressure_pa(static_pressure_pa: float) -> float:
    """The inverse of :func:`pressure_pa`: ISA pressure altitude [m] of ``static_pressure_pa`` [Pa] (> 0)."""
    ratio = (static_pressure_pa / SEA_LEVEL_PRESSURE_PA) ** (1.0 / PRESSURE_EXPONENT)
    return SEA_LEVEL_TEMPERATURE_K * (1.0 - ratio) / LAPSE_RATE_K_M


def altitude_amsl_m_from_pressure_hpa(static_pressure_hpa: float) -> float:
    """ISA pressure altitude [m] of ``static_pressure_hpa`` [hPa] (> 0)."""
    return altitude_amsl_m_from_pressure_pa(static_pressure_hpa * 100.0)
