"""MRAC parts: Lyapunov equation (24), the matched reference model, the adaptive law and projection."""
import numpy as np
import pytest
from scipy.linalg import expm

from fc_firmware.control.mrac import MracController, lyapunov_p, matched_reference_model, reference_model

T, L = 0.01, 0.25


def test_lyapunov_solution_satisfies_eq24():
    a_g, b_g = reference_model(10.0)
    assert np.allclose(a_g, [[0, 1], [-100, -20]]) and np.allclose(b_g, [0, 100])
    P = lyapunov_p(a_g, 150.0)
    residual = P @ a_g + a_g.T @ P + 150.0 * np.eye(2)
    assert np.abs(residual).max() < 1e-9
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)


def test_matched_reference_model_has_the_papers_poles_and_unit_gain():
    ad, bd = map(np.array, matched_reference_model(T, 10.0))
    assert np.allclose(np.linalg.eigvals(ad), [np.exp(-10 * T)] * 2, atol=1e-6)
    assert np.allclose(np.linalg.eigvals(ad), np.linalg.eigvals(expm(reference_model(10.0)[0] * T)), atol=1e-6)
    dc = np.linalg.solve(np.eye(2) - ad, bd)
    assert dc == pytest.approx([1.0, 0.0], abs=1e-12)


def plant(J):
    return np.array([[1, T], [0, 1.0]]), np.array([T * T * L / (2 * J), T * L / J])


@pytest.mark.parametrize("J", [0.01, 0.04])
def test_ideal_gains_follow_the_reference_model_exactly(J):
    A, b = plant(J)
    ad, bd = map(np.array, matched_reference_model(T, 10.0))
    k = np.linalg.lstsq(b.reshape(2, 1), A - ad, rcond=None)[0].ravel()   # A - b k^T = A_gd
    m = MracController(T, L, 10.0, 150.0, 0.0, 0.0, False, 1.0, 0.01)
    m.k, m.v = list(k), k[0]
    x = np.zeros(2)
    for _ in range(300):
        u = m.update(np.radians(10), x[0], x[1])
        assert abs(m.error[0]) < 1e-12
        x = A @ x + b * u


def test_adaptation_self_tunes_on_the_linear_model():
    A, b = plant(0.01)
    m = MracController(T, L, 10.0, 150.0, 1.0, 0.0, True, 1.0, 0.01)
    x = np.zeros(2)
    err = []
    for k in range(2000):
        r = np.radians(5) if (k // 100) % 2 == 0 else -np.radians(5)
        u = np.clip(m.update(r, x[0], x[1]), -2, 2)
        err.append(abs(m.error[0]))
        x = A @ x + b * u
    assert max(err[1800:]) < 0.5 * max(err[:200])
    assert 0 < m.k[0] and 0 < m.v


def test_projection_bounds_gains_from_j_max():
    m = MracController(T, L, 10.0, 150.0, 1000.0, 0.0, True, 0.05, 0.01)
    for k in range(500):
        m.update(np.radians(5), np.radians(40) * (-1) ** k, 50.0 * (-1) ** (k // 2))
    hi = np.array([0.05 / L * 100, 0.05 / L * 20, 0.05 / L * 100])
    assert np.all(np.array([*m.k, m.v]) <= hi + 1e-12) and np.all(np.array([*m.k, m.v]) >= 0.0)
