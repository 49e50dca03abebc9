"""Eqs. (1), (6), (9), (13), (14) against scipy's independent rotation code."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from simlink.rotation import euler_rates, euler_to_quat, quat_to_euler, rotation_matrix

angles = st.tuples(st.floats(-math.pi + 1e-9, math.pi - 1e-9), st.floats(-math.pi / 2 + 1e-6, math.pi / 2 - 1e-6),
                   st.floats(-math.pi + 1e-9, math.pi - 1e-9))


@given(angles)
@settings(max_examples=300)
def test_euler_quat_round_trip(eul):
    phi, theta, psi = eul
    q = euler_to_quat(phi, theta, psi)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    back = quat_to_euler(*q)
    # compare as rotations (angles wrap at +-pi)
    r1 = Rotation.from_euler("ZYX", [psi, theta, phi])
    r2 = Rotation.from_euler("ZYX", [back[2], back[1], back[0]])
    assert (r1.inv() * r2).magnitude() < 1e-8
    assert abs(back[1] - theta) < 1e-6


@pytest.mark.parametrize("theta_deg", [89.0, 89.9, 89.999, -89.0, -89.999, 90.0, -90.0])
def test_round_trip_near_gimbal_lock(theta_deg):
    theta = math.radians(theta_deg)
    q = euler_to_quat(0.3, theta, -0.7)
    phi, th, psi = quat_to_euler(*q)
    assert all(math.isfinite(v) for v in (phi, th, psi))
    assert abs(th - theta) < 2e-4       # asin is ill-conditioned at +-90 deg: rotation still exact
    r1 = Rotation.from_euler("ZYX", [-0.7, theta, 0.3])
    r2 = Rotation.from_euler("ZYX", [psi, th, phi])
    assert (r1.inv() * r2).magnitude() < 1e-6


@given(angles)
def test_quaternion_matches_scipy(eul):
    phi, theta, psi = eul
    q = euler_to_quat(phi, theta, psi)
    x, y, z, w = Rotation.from_euler("ZYX", [psi, theta, phi]).as_quat()   # scipy: scalar last
    assert min(np.abs(np.subtract(q, (w, x, y, z))).max(), np.abs(np.add(q, (w, x, y, z))).max()) < 1e-12
    R = np.array(rotation_matrix(*q))
    assert np.allclose(R, Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix(), atol=1e-12)


def test_euler_rates_match_numerical_derivative():
    rng = np.random.default_rng(3)
    for _ in range(50):
        eul = rng.uniform([-1.0, -1.2, -3.0], [1.0, 1.2, 3.0])
        w = rng.normal(0, 2.0, 3)
        # rotate by the body rates over a short time (exact exponential) and difference the angles
        h = 1e-6
        r0 = Rotation.from_euler("ZYX", eul[::-1])
        r1 = r0 * Rotation.from_rotvec(w * h)
        e1 = r1.as_euler("ZYX")[::-1]
        numeric = (e1 - eul) / h
        assert np.allclose(euler_rates(eul[0], eul[1], *w), numeric, rtol=1e-4, atol=1e-4)
