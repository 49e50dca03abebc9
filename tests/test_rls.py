"""RLS with forgetting (eq. 19) against batch weighted least squares computed by numpy."""
import numpy as np
import pytest

from fc_firmware.control.rls import RecursiveLeastSquares2


def test_recovers_known_parameters_from_noisy_data():
    rng = np.random.default_rng(11)
    theta = np.array([1.3e-3, 1.2e-3])
    rls = RecursiveLeastSquares2((1e-2, 1e-2), 100.0, 1.0, 1e9)
    for _ in range(2000):
        psi = rng.normal(0, 1.0, 2)
        rls.update(psi[0], psi[1], psi @ theta + rng.normal(0, 1e-5))
    assert np.allclose(rls.theta, theta, rtol=2e-3)


def test_matches_weighted_batch_least_squares_with_forgetting():
    rng = np.random.default_rng(5)
    lam, p0, n = 0.97, 100.0, 200
    theta0 = np.array([0.5, -0.2])
    psis = rng.normal(0, 1, (n, 2))
    ys = psis @ np.array([2.0, 3.0]) + rng.normal(0, 0.1, n)
    rls = RecursiveLeastSquares2(tuple(theta0), p0, lam, 1e12)
    for psi, y in zip(psis, ys):
        rls.update(psi[0], psi[1], y)
    # closed form: minimise lam^n |theta - theta0|^2 / p0 + sum_k lam^(n-k) (y_k - psi_k theta)^2
    w = lam ** np.arange(n - 1, -1, -1)
    A = (lam ** n) / p0 * np.eye(2) + (psis * w[:, None]).T @ psis
    b = (lam ** n) / p0 * theta0 + (psis * w[:, None]).T @ ys
    assert np.allclose(rls.theta, np.linalg.solve(A, b), rtol=1e-9, atol=1e-12)
    assert np.allclose(rls.P, np.linalg.inv(A), rtol=1e-8)


def test_covariance_trace_stays_bounded_without_excitation():
    rls = RecursiveLeastSquares2((0.0, 0.0), 100.0, 0.99, 200.0)
    for _ in range(5000):
        rls.update(0.0, 0.0, 0.0)          # no information: P / lambda would grow as 0.99^-k
    assert rls.trace == pytest.approx(200.0)
    unbounded = RecursiveLeastSquares2((0.0, 0.0), 100.0, 0.99, 1e300)
    for _ in range(500):
        unbounded.update(0.0, 0.0, 0.0)
    assert unbounded.trace > 200.0 * 100
