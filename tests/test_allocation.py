"""Control allocation from the rotor geometry: against numpy's pseudo-inverse, and for the paper's '+'
bit for bit against the mixer it replaces (kept here as the reference)."""
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fc_firmware.control.mixer import PLUS, Allocation, AllocationError, MixerOutput, mix
from fc_firmware.vehicle.inner_loop import InnerLoop, Sample
from fc_firmware.parameters.param_table import make_param_table
from simlink import airframe

B, D, WMAX = 1.55e-5, 2.82e-7, 600.0


# -- the '+' mixer as it was before the allocation matrix (the reference, unchanged) ---------------------
def _sign(x):
    return 1 if x > 0.0 else -1 if x < 0.0 else 0


def old_forward(omega_sq, b, d):
    w1, w2, w3, w4 = omega_sq
    return (b * (w1 + w2 + w3 + w4), b * (w2 - w4), b * (w1 - w3), d * (w1 - w2 + w3 - w4))


def old_mix(u1, u2, u3, u4, b, d, omega_max_rad_s):
    f_max = b * omega_max_rad_s * omega_max_rad_s
    lim2 = lim3 = lim1 = lim4 = 0
    half_span = 0.5 * max(abs(u2), abs(u3))
    if 2.0 * half_span > f_max:
        scale = f_max / (2.0 * half_span)
        lim2, lim3 = _sign(u2), _sign(u3)
        u2, u3 = u2 * scale, u3 * scale
        half_span = 0.5 * f_max
    a = (0.5 * u3, 0.5 * u2, -0.5 * u3, -0.5 * u2)
    a_min, a_max = min(a), max(a)
    col = 0.25 * u1
    col_lo, col_hi = -a_min, f_max - a_max
    if col > col_hi:
        col, lim1 = col_hi, 1
    elif col < col_lo:
        col, lim1 = col_lo, -1
    c = 0.25 * u4 * b / d
    y = (c, -c, c, -c)
    alpha = 1.0
    for ai, yi in zip(a, y):
        base = col + ai
        if yi > 0.0:
            alpha = min(alpha, (f_max - base) / yi)
        elif yi < 0.0:
            alpha = min(alpha, base / -yi)
    alpha = max(alpha, 0.0)
    if alpha < 1.0:
        lim4 = _sign(u4)
    f = [min(max(col + ai + alpha * yi, 0.0), f_max) for ai, yi in zip(a, y)]
    omega_sq = (f[0] / b, f[1] / b, f[2] / b, f[3] / b)
    omega = tuple(math.sqrt(v) for v in omega_sq)
    return MixerOutput(omega, old_forward(omega_sq, b, d), (lim1, lim2, lim3, lim4))


def bits(out: MixerOutput) -> tuple:
    """Every float as its 8 bytes (so -0.0 and 0.0 differ), the flags as they are."""
    return (tuple(struct.pack("<d", v) for v in (*out.omega_rad_s, *out.u_achieved)), out.limit)


def test_plus_mixer_bit_identical_to_the_paper_formulas_on_random_inputs():
    rng = np.random.default_rng(13)
    n = 0
    for scale in (0.01, 1.0, 5.0, 30.0):           # unsaturated to every kind of saturation
        for u in rng.normal(0.0, 1.0, (5000, 4)) * np.array([4 * scale, scale, scale, 0.01 * scale]):
            args = (float(u[0]) + 5.69, float(u[1]), float(u[2]), float(u[3]), B, D, WMAX)
            assert bits(mix(*args)) == bits(old_mix(*args)), args
            n += 1
    # exact zeros and signed zeros, where a 0 * x term would flip a zero's sign
    for u in [(0.0, 0.0, 0.0, 0.0), (0.0, -0.0, -0.0, -0.0), (5.69, -0.0, 0.0, -0.0), (-1.0, 0.0, -0.0, 0.0),
              (100.0, 0.0, 0.0, 0.0), (5.69, 2.0, -2.0, 0.05), (1e-300, -1e-300, 1e-300, -1e-300)]:
        assert bits(mix(*u, B, D, WMAX)) == bits(old_mix(*u, B, D, WMAX)), u
    assert n == 20000


@given(st.floats(-50, 50), st.floats(-20, 20), st.floats(-20, 20), st.floats(-1, 1),
       st.floats(1e-6, 1e-4), st.floats(1e-8, 1e-6), st.floats(100.0, 3000.0))
@settings(max_examples=500)
def test_plus_mixer_bit_identical_for_any_motor_constants(u1, u2, u3, u4, b, d, wmax):
    assert bits(mix(u1, u2, u3, u4, b, d, wmax)) == bits(old_mix(u1, u2, u3, u4, b, d, wmax))


def numpy_effectiveness(af: airframe.Airframe) -> np.ndarray:
    """B of an airframe, from its rotor table (independent of the firmware's parameters)."""
    L = af.lever_m
    return np.array([[1.0] * 4, [-r.y_m / L for r in af.rotors], [r.x_m / L for r in af.rotors],
                     [float(r.spin) for r in af.rotors]])


def params_of(af: airframe.Airframe):
    from fc_firmware.parameters.config import airframe_params
    t = make_param_table()
    t.update(airframe_params(af))
    return t


@pytest.mark.parametrize("name", list(airframe.AIRFRAMES))
def test_allocation_is_the_pseudo_inverse_of_the_geometry(name):
    af = airframe.get(name)
    alloc = Allocation.from_params(params_of(af).values)
    pinv = np.linalg.pinv(numpy_effectiveness(af))
    assert np.allclose(np.array(alloc.A), pinv, rtol=0, atol=1e-9 * np.abs(pinv).max())
    assert np.allclose(np.array(alloc.A) @ numpy_effectiveness(af), np.eye(4), atol=1e-6)


def test_plus_allocation_entries_are_exactly_quarters_and_halves():
    assert PLUS.A == ((0.25, 0.0, 0.5, 0.25), (0.25, 0.5, 0.0, -0.25), (0.25, 0.0, -0.5, 0.25),
                      (0.25, -0.5, 0.0, -0.25))
    assert Allocation.from_params(make_param_table().values).A == PLUS.A


def test_quad_x_allocation_drives_the_right_motors():
    """PX4's quad-X: a positive roll (right wing down) speeds up the left motors 2 and 3, a nose-up
    pitch the front motors 1 and 3, a positive yaw (to the right) the CCW motors 1 and 2."""
    alloc = Allocation.from_params(params_of(airframe.X250).values)
    col = [row[0] for row in alloc.A]
    roll = [row[1] for row in alloc.A]
    pitch = [row[2] for row in alloc.A]
    yaw = [row[3] for row in alloc.A]
    assert col == [0.25] * 4
    assert [v > 0 for v in roll] == [False, True, True, False]
    assert [v > 0 for v in pitch] == [True, False, True, False]
    assert [v > 0 for v in yaw] == [True, True, False, False]


@given(st.floats(2.0, 12.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.01, 0.01))
@settings(max_examples=300)
def test_quad_x_round_trip_against_numpy(u1, u2, u3, u4):
    af = airframe.ROTORPY_X
    b, d, wmax = af.thrust_b_ns2, af.drag_d_nms2, af.omega_max_rad_s
    alloc = Allocation.from_params(params_of(af).values)
    out = alloc.mix(u1, u2, u3, u4, b, d, wmax)
    if out.limit != (0, 0, 0, 0):
        return
    f = b * np.square(out.omega_rad_s)
    got = numpy_effectiveness(af) @ f
    assert np.allclose(got[:3], [u1, u2, u3], rtol=1e-9, atol=1e-9)
    assert got[3] * d / b == pytest.approx(u4, rel=1e-9, abs=1e-12)


def test_quad_x_saturation_keeps_roll_and_pitch_first():
    af = airframe.ROTORPY_X
    b, d, wmax = af.thrust_b_ns2, af.drag_d_nms2, af.omega_max_rad_s
    alloc = Allocation.from_params(params_of(af).values)
    out = alloc.mix(30.0, 2.0, -1.0, 0.0, b, d, wmax)       # more collective than the motors have
    assert out.limit[0] == 1 and out.limit[1:3] == (0, 0)
    assert out.u_achieved[1] == pytest.approx(2.0) and out.u_achieved[2] == pytest.approx(-1.0)
    assert max(out.omega_rad_s) == pytest.approx(wmax)
    out = alloc.mix(10.0, 40.0, 20.0, 0.0, b, d, wmax)      # roll/pitch spread beyond the range: scaled
    assert out.limit[1:3] == (1, 1)
    assert out.u_achieved[1] / out.u_achieved[2] == pytest.approx(2.0)
    out = alloc.mix(10.0, 1.0, 0.0, 1.0, b, d, wmax)        # yaw gives way
    assert out.limit[3] == 1 and out.u_achieved[1] == pytest.approx(1.0) and 0 < out.u_achieved[3] < 1.0


def test_bad_geometries_are_refused():
    with pytest.raises(AllocationError, match="singular"):
        Allocation((0.1, 0.1, -0.1, -0.1), (0.1, 0.1, -0.1, -0.1), (1, -1, 1, -1), 0.14)   # rotors on a line
    with pytest.raises(AllocationError, match="collective"):
        Allocation((0.3, 0.0, -0.1, 0.0), (0.0, -0.2, 0.0, 0.2), (1, -1, 1, -1), 0.2)     # off-centre mass
    with pytest.raises(AllocationError, match="spin"):
        Allocation((0.25, 0.0, -0.25, 0.0), (0.0, -0.25, 0.0, 0.25), (1, 0, 1, -1), 0.25)


def test_firmware_keeps_its_mixer_while_a_geometry_is_refused():
    fc = InnerLoop(make_param_table())
    fc.params.update({"VEH_ARM_START": 1, "CA_ROTOR1_DIR": 1, "CA_ROTOR3_DIR": 1})   # all CCW: no yaw authority
    out = fc.step(Sample(0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))
    assert fc.allocation is PLUS and any("rotor geometry refused" in e for e in out.events)
    fc.params.update({"CA_ROTOR0_DIR": -1, "CA_ROTOR2_DIR": -1})      # the mirrored '+': taken
    fc.step(Sample(10_000, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))
    assert fc.allocation.geometry[2] == (-1, 1, -1, 1)
    assert [row[3] for row in fc.allocation.A] == [-0.25, 0.25, -0.25, 0.25]
