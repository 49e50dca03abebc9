"""Mixer: inverse of eq. (7) with saturation priorities, against eq. (7) evaluated independently."""
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from fc_firmware.control.mixer import mix

B, D, WMAX = 1.55e-5, 2.82e-7, 600.0
FMAX = B * WMAX ** 2


def eq7(omega):
    """Eq. (7) as the matrix the paper prints."""
    M = np.array([[B, B, B, B], [0, B, 0, -B], [B, 0, -B, 0], [D, -D, D, -D]])
    return M @ np.square(omega)


@given(st.floats(2.0, 12.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.02, 0.02))
def test_round_trip_unsaturated(u1, u2, u3, u4):
    out = mix(u1, u2, u3, u4, B, D, WMAX)
    assume(out.limit == (0, 0, 0, 0))       # the saturated cases have their own property below
    assert np.allclose(eq7(out.omega_rad_s), [u1, u2, u3, u4], rtol=1e-9, atol=1e-12)
    assert np.allclose(out.u_achieved, [u1, u2, u3, u4], rtol=1e-9, atol=1e-12)


def test_paper_operating_region_is_unsaturated():
    for u in [(15.0, 2.0, 2.0, 0.05), (15.0, -2.0, 2.0, -0.05), (5.69, 2.0, -2.0, 0.0)]:
        out = mix(*u, B, D, WMAX)
        assert out.limit == (0, 0, 0, 0), u
        assert np.allclose(eq7(out.omega_rad_s), u, rtol=1e-9)
    # at hover collective, full roll + pitch + yaw needs f4 = 1.42 - 1 - 0.69 < 0 N: yaw gives way
    out = mix(5.69, 2.0, -2.0, 0.05, B, D, WMAX)
    assert out.limit == (0, 0, 0, 1)
    assert np.allclose(out.u_achieved[:3], (5.69, 2.0, -2.0), rtol=1e-9) and 0 < out.u_achieved[3] < 0.05


@given(st.floats(-50, 50), st.floats(-20, 20), st.floats(-20, 20), st.floats(-1, 1))
@settings(max_examples=500)
def test_outputs_always_within_motor_range(u1, u2, u3, u4):
    out = mix(u1, u2, u3, u4, B, D, WMAX)
    assert all(0.0 <= w <= WMAX * (1 + 1e-12) and math.isfinite(w) for w in out.omega_rad_s)
    assert np.allclose(eq7(out.omega_rad_s), out.u_achieved, rtol=1e-9, atol=1e-9)


def test_collective_reduced_first_at_the_top():
    out = mix(30.0, 1.0, -0.5, 0.0, B, D, WMAX)
    u = out.u_achieved
    assert out.limit[0] == 1 and out.limit[1:3] == (0, 0)
    assert u[1] == pytest.approx(1.0) and u[2] == pytest.approx(-0.5)    # roll/pitch kept exactly
    assert u[0] < 30.0 and max(out.omega_rad_s) == pytest.approx(WMAX)


def test_collective_raised_at_the_bottom_no_negative_omega_squared():
    out = mix(1.0, 2.0, 0.0, 0.0, B, D, WMAX)     # f4 = 0.25 - 1 < 0 without the mixer's help
    u = out.u_achieved
    assert out.limit[0] == -1 and u[0] > 1.0
    assert u[1] == pytest.approx(2.0) and min(out.omega_rad_s) == pytest.approx(0.0, abs=1e-6)


def test_roll_pitch_scaled_only_when_their_spread_exceeds_range():
    out = mix(10.0, 8.0, -4.0, 0.0, B, D, WMAX)   # spread 8 N > f_max = 5.58 N
    u = out.u_achieved
    assert out.limit[1] == 1 and out.limit[2] == -1
    assert u[1] / u[2] == pytest.approx(8.0 / -4.0)       # direction kept
    assert u[1] == pytest.approx(FMAX)


def test_yaw_gives_way_before_roll_pitch_and_collective():
    out = mix(20.0, 1.5, 0.0, 0.5, B, D, WMAX)
    u = out.u_achieved
    assert out.limit[3] == 1
    assert u[1] == pytest.approx(1.5)
    assert abs(u[3]) < 0.5
    assert u[0] == pytest.approx(min(20.0, 4 * (FMAX - 0.75)), rel=1e-9)


def test_negative_saturation_flags():
    out = mix(20.0, -8.0, 0.0, -0.5, B, D, WMAX)
    assert out.limit[1] == -1 and out.limit[3] == -1
