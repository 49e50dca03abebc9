"""The ISA troposphere against published values, and the plant's barometer fields consistent with it."""
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_plant import atmosphere as isa
from sitl_plant.hil_link import sample_messages
from sitl_plant.model import PZ, Q0
from sitl_plant.sensors import Sensors

EARTH_RADIUS_GEOPOTENTIAL_M = 6_356_766.0     # U.S. Standard Atmosphere 1976


def geopotential_m(geometric_m):
    return EARTH_RADIUS_GEOPOTENTIAL_M * geometric_m / (EARTH_RADIUS_GEOPOTENTIAL_M + geometric_m)


# ISA defining values at the layer bases (geopotential altitude): [m], [Pa], [K]
@pytest.mark.parametrize("alt_m, pressure_pa, temperature_k", [(0.0, 101_325.0, 288.15), (11_000.0, 22_632.1, 216.65)])
def test_isa_layer_bases(alt_m, pressure_pa, temperature_k):
    assert isa.pressure_pa(alt_m) == pytest.approx(pressure_pa, abs=1.0)
    assert isa.temperature_k(alt_m) == pytest.approx(temperature_k, abs=1e-9)


# U.S. Standard Atmosphere 1976 table (identical to ISA below 32 km), by geometric altitude: [m], [Pa], [K]
@pytest.mark.parametrize("geometric_m, pressure_pa, temperature_k", [
    (1_000.0, 89_876.0, 281.651), (2_000.0, 79_501.0, 275.154), (5_000.0, 54_048.0, 255.676),
    (10_000.0, 26_500.0, 223.252)])
def test_isa_table(geometric_m, pressure_pa, temperature_k):
    h = geopotential_m(geometric_m)
    assert isa.pressure_pa(h) == pytest.approx(pressure_pa, abs=1.5)    # table rounded to 5 digits
    assert isa.temperature_k(h) == pytest.approx(temperature_k, abs=1e-3)


def test_isa_units():
    assert isa.pressure_hpa(0.0) == 1013.25 and isa.temperature_c(0.0) == 15.0
    assert isa.temperature_c(1000.0) == pytest.approx(8.5, abs=1e-9)
    assert isa.temperature_c(5000.0) == pytest.approx(-17.5, abs=1e-9)
    assert isa.pressure_hpa(1000.0) == pytest.approx(100 * isa.pressure_pa(1000.0) / 1e4, rel=1e-15)
    assert isa.pressure_hpa(488.0) == pytest.approx(955.98, abs=0.01)   # PX4's SITL home altitude
    assert isa.PRESSURE_EXPONENT == pytest.approx(5.2558, abs=1e-4)     # g0 M / (R L)


@pytest.mark.parametrize("alt_m", [-400.0, 0.0, 488.0, 1234.5, 5000.0, 10_999.0])
def test_pressure_altitude_round_trip(alt_m):
    assert isa.altitude_amsl_m_from_pressure_pa(isa.pressure_pa(alt_m)) == pytest.approx(alt_m, abs=1e-6)
    assert isa.altitude_amsl_m_from_pressure_hpa(isa.pressure_hpa(alt_m)) == pytest.approx(alt_m, abs=1e-6)


def on_the_wire(msg):
    """The message as the firmware decodes it (float32 fields, integer alt)."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    return mav.decode(bytearray(msg.pack(mav)))


@pytest.mark.parametrize("ned_z_m", [0.0, -1.5, -120.25, 35.0])
def test_hil_sensor_barometer_is_consistent_with_the_sample_altitude(ned_z_m):
    x = [0.0] * 13
    x[Q0] = 1.0
    x[PZ] = ned_z_m
    m = Sensors({"model": "ideal"}, seed=1, period_us=10_000).measure(0, x, [0.0] * 13, (0.0, 0.0, 0.0), 9.81)
    by_type = {msg.get_type(): on_the_wire(msg) for msg in sample_messages(0, m)}
    sensor, state = by_type["HIL_SENSOR"], by_type["HIL_STATE_QUATERNION"]
    assert sensor.pressure_alt == pytest.approx(isa.altitude_amsl_m_from_pressure_hpa(sensor.abs_pressure), abs=0.1)
    assert sensor.pressure_alt == pytest.approx(state.alt / 1000.0, abs=0.01)
    assert sensor.temperature == pytest.approx(isa.temperature_c(sensor.pressure_alt), abs=0.01)
    assert state.alt / 1000.0 == pytest.approx(488.0 - ned_z_m, abs=0.001)
