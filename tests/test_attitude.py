"""Tilt-loop design (Ackermann on eq. 17 + integrator) and the integral state controller."""
import math

import numpy as np
import pytest
from scipy.signal import place_poles

from fc_firmware.control.attitude import IntegralStateController, TiltGains, augmented_model, tilt_gains


def closed_loop(T, L, J, g: TiltGains):
    A, b = augmented_model(T, L, J)
    K = np.array([g.k_angle, g.k_rate, -g.k_i])      # u = -K [phi, phi_dot, x_I]
    return np.array(A) - np.outer(b, K)


@pytest.mark.parametrize("T", [0.002, 0.005, 0.01, 0.02])
@pytest.mark.parametrize("J", [0.005, 0.01, 0.04, 0.3])
@pytest.mark.parametrize("pole", [0.8, 0.9, 0.95])
def test_triple_pole_placed(T, J, pole):
    Acl = closed_loop(T, 0.25, J, tilt_gains(T, 0.25, J, (pole,) * 3))
    # characteristic polynomial from trace / principal minors / determinant (no eigen-solver)
    c2 = -np.trace(Acl)
    c1 = sum(np.linalg.det(Acl[np.ix_(i, i)]) for i in ([0, 1], [0, 2], [1, 2]))
    c0 = -np.linalg.det(Acl)
    expected = np.poly([pole] * 3)[1:]
    assert np.allclose([c2, c1, c0], expected, atol=1e-9, rtol=0)


@pytest.mark.parametrize("T,J", [(0.01, 0.01), (0.005, 0.04), (0.02, 0.002)])
def test_distinct_poles_match_scipy_place_poles(T, J):
    poles = (0.85, 0.9, 0.95)
    g = tilt_gains(T, 0.25, J, poles)
    A, b = augmented_model(T, 0.25, J)
    K = place_poles(np.array(A), np.array(b).reshape(3, 1), poles).gain_matrix.ravel()
    assert np.allclose([g.k_angle, g.k_rate, -g.k_i], K, rtol=1e-9, atol=0)
    eig = np.sort(np.linalg.eigvals(closed_loop(T, 0.25, J, g)).real)
    assert np.allclose(eig, poles, atol=1e-9)


def test_paper_gains_at_defaults():
    g = tilt_gains(0.01, 0.25, 0.01, (0.9,) * 3)
    # independent hand evaluation of K = e3^T C^-1 p(A) for T = 0.01, L = 0.25, J = 0.01
    A, b = augmented_model(0.01, 0.25, 0.01)
    A, b = np.array(A), np.array(b)
    C = np.column_stack([b, A @ b, A @ A @ b])
    pA = np.linalg.matrix_power(A - 0.9 * np.eye(3), 3)
    K = np.linalg.solve(C.T, np.array([0, 0, 1.0])) @ pA
    assert np.allclose([g.k_angle, g.k_rate, -g.k_i], K, rtol=1e-9)
    assert g.k_i == pytest.approx(0.4)


def simulate(ctrl: IntegralStateController, T, L, J, ref, n, u_lim=math.inf, disturbance=0.0):
    """The discrete model (17) itself, with an input limit; returns angles."""
    x = np.zeros(2)
    out = []
    for _ in range(n):
        u = ctrl.update(ref, x[0], x[1])
        u = min(max(u, -u_lim), u_lim) + disturbance
        x = np.array([x[0] + T * x[1] + T * T * L / (2 * J) * u, x[1] + T * L / J * u])
        out.append(x[0])
    return np.array(out)


def test_step_on_design_model_has_no_overshoot_and_no_offset():
    ctrl = IntegralStateController(tilt_gains(0.01, 0.25, 0.01, (0.9,) * 3), 2.0)
    y = simulate(ctrl, 0.01, 0.25, 0.01, math.radians(10), 300)
    assert y.max() <= math.radians(10) * (1 + 1e-9)
    assert abs(y[-1] - math.radians(10)) < 1e-9


def test_integrator_rejects_constant_input_disturbance():
    ctrl = IntegralStateController(tilt_gains(0.01, 0.25, 0.01, (0.9,) * 3), 2.0)
    y = simulate(ctrl, 0.01, 0.25, 0.01, 0.0, 500, disturbance=1.0)
    assert abs(y[-1]) < 1e-9 and abs(y).max() > 0.01


def test_anti_windup_holds_integrator_while_saturated():
    ctrl = IntegralStateController(tilt_gains(0.01, 0.25, 0.01, (0.9,) * 3), 2.0)
    ctrl.update(math.radians(30), 0.0, 0.0, saturated=+1)    # limited upwards, error positive: hold
    assert ctrl.x_i == 0.0
    ctrl.update(math.radians(30), 0.0, 0.0, saturated=-1)    # limited downwards, error positive: integrate
    assert ctrl.x_i == pytest.approx(math.radians(30))
    ctrl.reset()
    u = ctrl.update(math.radians(80), -1.0, 0.0)              # huge error: own clamp sets the flag
    assert u == 2.0 and ctrl.saturated == 1 and ctrl.x_i == 0.0


def test_anti_windup_limits_overshoot_after_long_saturation():
    """A 60 deg step with a 0.5 N actuator: conditional integration keeps the overshoot small."""
    T, L, J = 0.01, 0.25, 0.01
    ref = math.radians(60)
    ctrl = IntegralStateController(tilt_gains(T, L, J, (0.9,) * 3), 0.5)
    y = simulate(ctrl, T, L, J, ref, 1000)
    assert abs(y[-1] - ref) < 1e-6
    assert y.max() < ref * 1.10
