"""Onboard reference generator: values in simulation time against closed forms."""
import math

import numpy as np
import pytest

from fc_firmware.control.reference import OFF, SQUARE, STEP, SWEEP, ReferenceGenerator

A = math.radians(5)


def test_off_and_before_start_are_zero():
    assert ReferenceGenerator(mode=OFF).value(5_000_000) == 0.0
    assert ReferenceGenerator(mode=STEP, start_us=1_000_000, amplitude_rad=A).value(999_999) == 0.0


def test_step():
    g = ReferenceGenerator(mode=STEP, start_us=500_000, amplitude_rad=A)
    assert g.value(500_000) == A and g.value(10**9) == A


def test_square_wave_half_up_half_down_in_integer_time():
    g = ReferenceGenerator(mode=SQUARE, start_us=0, amplitude_rad=A, period_us=2_000_000)
    t = np.arange(0, 6_000_000, 10_000)
    v = np.array([g.value(int(k)) for k in t])
    expected = np.where((t % 2_000_000) < 1_000_000, A, -A)
    assert np.array_equal(v, expected)


def test_sweep_is_a_linear_chirp_and_stops():
    g = ReferenceGenerator(mode=SWEEP, start_us=1_000_000, amplitude_rad=A, f0_hz=0.5, f1_hz=4.5,
                           sweep_us=8_000_000)
    for t_s in (1.0, 1.37, 3.0, 6.123, 8.9):
        tau = t_s - 1.0
        expected = A * math.sin(2 * math.pi * (0.5 * tau + 0.5 * (4.0 / 8.0) * tau * tau))
        assert g.value(round(t_s * 1e6)) == pytest.approx(expected, abs=1e-12)
    assert g.value(9_000_000) == 0.0


def test_axes_selection():
    g = ReferenceGenerator(mode=STEP, amplitude_rad=A, axes=2)
    assert g.roll_pitch(0) == (0.0, A)
