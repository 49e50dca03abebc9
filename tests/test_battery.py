"""Simulated battery against closed forms computed here: hover power, linear drain, sag, warnings (pure)."""
import math

import numpy as np
import pytest

from fc_firmware.commander.battery import (PARAMS, WARNING_CRITICAL, WARNING_EMERGENCY, WARNING_LOW, WARNING_NONE, BatterySim,
                                 charge_state)
from fc_firmware.parameters.params import ParamTable

# the paper's quadrotor (Table I)
MASS_KG, G_M_S2, B_NS2, D_NMS2 = 0.58, 9.81, 1.55e-5, 2.82e-7
OMEGA_HOVER_RAD_S = math.sqrt(MASS_KG * G_M_S2 / (4 * B_NS2))
HOVER = (OMEGA_HOVER_RAD_S,) * 4


def battery(**params) -> BatterySim:
    p = ParamTable(PARAMS)
    p.update(params)
    return BatterySim(p)


def physical_current_a(power_w: float, v_oc: float, r_ohm: float) -> float:
    """The smaller real root of R I^2 - V_oc I + P = 0 (numpy), the current of P = I (V_oc - I R)."""
    roots = np.roots([r_ohm, -v_oc, power_w])
    return float(min(r.real for r in roots if abs(r.imag) < 1e-9))


def test_parameter_groups_keep_their_prefixes_and_px4_defaults():
    for group in PARAMS:
        assert all(p.name.startswith(group.prefix + "_") for p in group.params)
    assert {g.prefix for g in PARAMS} == {"BAT1", "BAT", "SIM_BAT"}
    p = ParamTable(PARAMS)
    assert p["BAT1_N_CELLS"] == 3 and isinstance(p["BAT1_N_CELLS"], int)
    assert (p["BAT1_CAPACITY"], p["BAT1_V_EMPTY"], p["BAT1_V_CHARGED"], p["BAT1_R_INTERNAL"]) == (2200, 3.5, 4.05, 0.02)
    assert (p["BAT_LOW_THR"], p["BAT_CRIT_THR"], p["BAT_EMERGEN_THR"]) == (0.15, 0.07, 0.05)
    assert (p["SIM_BAT_EFF"], p["SIM_BAT_MIN_PCT"], p["SIM_BAT_START"]) == (0.7, 0.0, 1.0)


def test_hover_power_of_the_papers_quad():
    # shaft power per rotor: torque d w^2 times speed w; 4 rotors; 70 % efficient -> ~44.8 W
    power_w = 4 * D_NMS2 * OMEGA_HOVER_RAD_S ** 3 / 0.7
    assert 44.0 < power_w < 46.0
    bat = battery()
    assert bat.electrical_power_w(HOVER, D_NMS2) == pytest.approx(power_w, rel=1e-12)
    state = bat.update(0.01, HOVER, D_NMS2)
    assert state.current_a * state.voltage_v == pytest.approx(power_w, rel=1e-9)    # terminal power = demand
    assert state.current_a == pytest.approx(physical_current_a(power_w, 3 * 4.05, 0.02), rel=1e-9)


def test_spin_direction_does_not_matter():
    a, b = battery(), battery()
    assert a.update(0.01, HOVER, D_NMS2) == b.update(0.01, (OMEGA_HOVER_RAD_S, -OMEGA_HOVER_RAD_S) * 2, D_NMS2)


def test_voltage_sags_by_i_r():
    bat = battery(BAT1_R_INTERNAL=0.05)
    state = bat.update(0.01, HOVER, D_NMS2)
    assert 3 * 4.05 - state.voltage_v == pytest.approx(state.current_a * 0.05, rel=1e-12)
    stiff = battery(BAT1_R_INTERNAL=0.0).update(0.01, HOVER, D_NMS2)
    assert stiff.voltage_v == pytest.approx(3 * 4.05) and stiff.current_a < state.current_a


def test_constant_power_drains_the_charge_at_the_rate_of_the_quadratic():
    """V_oc held fixed (V_EMPTY = V_CHARGED) at constant power: the current solves the quadratic and the
    charge falls linearly at I / capacity."""
    bat = battery(BAT1_R_INTERNAL=0.02, BAT1_V_EMPTY=3.8, BAT1_V_CHARGED=3.8)
    power_w = 4 * D_NMS2 * OMEGA_HOVER_RAD_S ** 3 / 0.7
    current_a = physical_current_a(power_w, 3 * 3.8, 0.02)
    rate_per_s = current_a / (2200 * 3.6)              # capacity in coulombs
    dt_s, steps = 0.01, 60_000                          # 10 min
    for k in range(1, steps + 1):
        state = bat.update(dt_s, HOVER, D_NMS2)
        if k % 6000 == 0:
            assert state.remaining == pytest.approx(1.0 - rate_per_s * k * dt_s, abs=1e-9)
    assert state.current_a == pytest.approx(current_a, rel=1e-9)
    assert state.used_mah == pytest.approx(current_a * steps * dt_s / 3.6, rel=1e-9)
    assert state.time_remaining_s == pytest.approx(state.remaining * 2200 * 3.6 / current_a, rel=1e-9)


def test_current_rises_as_the_voltage_falls():
    bat = battery(BAT1_CAPACITY=100.0)
    first = bat.update(0.01, HOVER, D_NMS2)
    for _ in range(5_000):
        last = bat.update(0.01, HOVER, D_NMS2)
    assert last.remaining < first.remaining and last.voltage_v < first.voltage_v and last.current_a > first.current_a
    v_oc = 3 * (3.5 + last.remaining * 0.55)                           # the charge at the last step's start
    assert last.current_a == pytest.approx(physical_current_a(bat.power_w, v_oc, 0.02), rel=1e-3)


def test_warnings_in_order_at_their_thresholds():
    """A small pack at full throttle: each warning starts at the first step whose charge is below its threshold."""
    bat = battery(BAT1_CAPACITY=500.0)
    rotors = (600.0,) * 4
    seen: dict[int, float] = {}
    previous = bat.state
    while bat.state.remaining > 0.01:
        state = bat.update(0.01, rotors, D_NMS2)
        if state.warning != previous.warning:
            assert state.warning == previous.warning + 1                   # one level at a time, never back
            seen[state.warning] = state.remaining
            threshold = {WARNING_LOW: 0.15, WARNING_CRITICAL: 0.07, WARNING_EMERGENCY: 0.05}[state.warning]
            assert previous.remaining >= threshold > state.remaining
        previous = state
    assert list(seen) == [WARNING_LOW, WARNING_CRITICAL, WARNING_EMERGENCY]
    assert 0.149 < seen[WARNING_LOW] < 0.15 and 0.069 < seen[WARNING_CRITICAL] < 0.07
    assert 0.049 < seen[WARNING_EMERGENCY] < 0.05


def test_charge_states_are_mavlinks():
    assert [charge_state(w) for w in (WARNING_NONE, WARNING_LOW, WARNING_CRITICAL, WARNING_EMERGENCY)] == [1, 2, 3, 4]


def test_zero_rotor_speed_draws_nothing():
    bat = battery()
    for _ in range(1000):
        state = bat.update(0.01, (0.0,) * 4, D_NMS2)
    assert state.current_a == 0.0 and state.remaining == 1.0 and state.used_mah == 0.0
    assert state.voltage_v == pytest.approx(3 * 4.05) and state.time_remaining_s == 0.0     # unknown at no current


@pytest.mark.parametrize("min_pct", [0.0, 30.0])
def test_the_charge_does_not_fall_below_sim_bat_min_pct(min_pct):
    bat = battery(BAT1_CAPACITY=20.0, SIM_BAT_MIN_PCT=min_pct)
    for _ in range(1000):
        state = bat.update(0.01, (600.0,) * 4, D_NMS2)
    assert state.remaining == pytest.approx(min_pct / 100, abs=1e-12) and state.remaining >= min_pct / 100
    assert state.used_mah == pytest.approx(20.0 * (1 - min_pct / 100))
    assert state.voltage_v == pytest.approx(3 * (3.5 + state.remaining * 0.55) - state.current_a * 0.02)


def test_reset_restores_sim_bat_start():
    bat = battery(BAT1_CAPACITY=20.0, SIM_BAT_START=0.8)
    assert bat.state.remaining == 0.8
    for _ in range(1000):
        bat.update(0.01, HOVER, D_NMS2)
    assert bat.state.remaining < 0.8 and bat.state.used_mah > 0
    bat.reset()
    assert bat.state.remaining == 0.8 and bat.state.used_mah == 0.0 and bat.state.current_a == 0.0
    assert bat.state.voltage_v == pytest.approx(3 * (3.5 + 0.8 * 0.55))


def test_power_beyond_the_packs_maximum_is_clamped():
    """P > V_oc^2 / (4 R): no real root; the current is V_oc / (2 R), the voltage V_oc / 2."""
    bat = battery(BAT1_R_INTERNAL=1.0)                         # max power 12.15^2 / 4 = 36.9 W < hover's 44.8 W
    state = bat.update(0.01, HOVER, D_NMS2)
    assert bat.power_limited
    assert state.current_a == pytest.approx(3 * 4.05 / 2) and state.voltage_v == pytest.approx(3 * 4.05 / 2)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e200])
def test_non_finite_rotor_speeds_count_as_zero(bad):
    bat = battery()
    state = bat.update(0.01, (bad, OMEGA_HOVER_RAD_S, OMEGA_HOVER_RAD_S, OMEGA_HOVER_RAD_S), D_NMS2)
    assert all(math.isfinite(x) for x in state)
    assert bat.nonfinite_inputs == 1
    assert bat.power_w == pytest.approx(3 * D_NMS2 * OMEGA_HOVER_RAD_S ** 3 / 0.7)


@pytest.mark.parametrize("dt_s, drag", [(math.nan, D_NMS2), (-0.01, D_NMS2), (0.01, math.nan), (0.01, -1.0)])
def test_bad_step_or_drag_factor_draws_nothing(dt_s, drag):
    bat = battery()
    state = bat.update(dt_s, HOVER, drag)
    assert all(math.isfinite(x) for x in state) and bat.nonfinite_inputs == 1
    assert state.remaining == 1.0 and state.used_mah == 0.0
