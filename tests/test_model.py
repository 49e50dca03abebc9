"""The plant against an independent vector-form model integrated by scipy (DOP853, rtol 1e-12)."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from simlink.rotation import euler_to_quat, quat_to_euler
from gcs_tools.logread import read_log
from sitl_plant.integrator import integrate
from sitl_plant.model import PlantParams, virtual_inputs
from sitl_plant.scenario import Scenario, load
from sitl_plant.vehicle import Vehicle

from conftest import SCENARIOS


def reference_rhs(p: PlantParams, omega, torque):
    """Newton-Euler in vector form, written independently of eq. (12): eqs. (2), (3), (4), (5 errata), (10)."""
    J = np.diag([p.jx_kg_m2, p.jy_kg_m2, p.jz_kg_m2])
    Jinv = np.linalg.inv(J)
    w_sq = np.square(omega)
    thrust = p.thrust_b_ns2 * w_sq.sum()
    M = np.array([p.arm_length_m * p.thrust_b_ns2 * (w_sq[1] - w_sq[3]),
                  p.arm_length_m * p.thrust_b_ns2 * (w_sq[0] - w_sq[2]),
                  p.drag_d_nms2 * (w_sq[0] - w_sq[1] + w_sq[2] - w_sq[3])]) + np.asarray(torque)
    g_u = omega[0] - omega[1] + omega[2] - omega[3]

    def rhs(t, x):
        v, q, w = x[0:3], x[3:7], x[7:10]
        R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
        acc = np.array([0.0, 0.0, p.gravity_m_s2]) + R @ np.array([0.0, 0.0, -thrust / p.mass_kg])
        M_G = np.cross(w, p.jr_kg_m2 * np.array([0.0, 0.0, 1.0]) * g_u)     # errata 1
        wdot = Jinv @ (M - np.cross(w, J @ w) - M_G)
        q0, q1, q2, q3 = q
        qdot = 0.5 * np.array([-q1 * w[0] - q2 * w[1] - q3 * w[2], q0 * w[0] - q3 * w[1] + q2 * w[2],
                               q3 * w[0] + q0 * w[1] - q1 * w[2], -q2 * w[0] + q1 * w[1] + q0 * w[2]])
        return np.concatenate([acc, qdot, wdot, v])
    return rhs


def test_plant_matches_dop853_along_fig4_closed_loop(flown):
    """Same motor commands (from the closed-loop Fig. 4 flight) into both: attitude error <= 1e-6 rad every sample."""
    d = read_log(flown("fig4"))
    sc = load(SCENARIOS / "fig4.toml")
    veh = Vehicle(sc)
    x_ref = np.array(veh.x)
    T = sc.sample_period_us * 1e-6
    omegas = np.column_stack([d[f"omega{i}_rad_s"] for i in range(1, 5)]).astype(float)
    worst = 0.0
    for k, omega in enumerate(omegas):
        veh.apply_events()
        torque = veh.torque_nm
        veh.step(omega)
        sol = solve_ivp(reference_rhs(veh.params, omega, torque), (0.0, T), x_ref, method="DOP853",
                        rtol=1e-12, atol=1e-12)
        x_ref = sol.y[:, -1]
        x_ref[3:7] /= np.linalg.norm(x_ref[3:7])
        e_ours = quat_to_euler(*veh.x[3:7])
        e_ref = quat_to_euler(*x_ref[3:7])
        r = Rotation.from_quat(np.r_[veh.x[4:7], veh.x[3]]).inv() * Rotation.from_quat(np.r_[x_ref[4:7], x_ref[3]])
        worst = max(worst, r.magnitude(), np.abs(np.subtract(e_ours, e_ref)).max())
    assert len(omegas) == 500
    assert omegas.max() > 0.0
    assert worst <= 1e-6, f"attitude error {worst:.3g} rad"


def test_hover_stays_put():
    p = PlantParams()
    w = math.sqrt(p.mass_kg * p.gravity_m_s2 / (4 * p.thrust_b_ns2))
    x = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    u = virtual_inputs([w] * 4, p)
    for _ in range(1000):   # 10 s
        x = integrate(x, 0.01, 4, u, p)
    assert np.abs(x).max() < 1e-9 + 1.0 and abs(x[3] - 1.0) < 1e-12
    assert np.abs(np.r_[x[0:3], x[4:13]]).max() < 1e-9


def test_free_fall_matches_closed_form():
    p = PlantParams()
    x = [0.0, 0.0, 0.0, *euler_to_quat(0.2, -0.1, 0.5), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    u = virtual_inputs([0.0] * 4, p)
    for _ in range(300):
        x = integrate(x, 0.01, 4, u, p)
    t = 3.0
    assert x[12] == pytest.approx(0.5 * p.gravity_m_s2 * t * t, rel=1e-12)
    assert x[2] == pytest.approx(p.gravity_m_s2 * t, rel=1e-12)
    assert abs(x[10]) < 1e-12 and abs(x[11]) < 1e-12


def test_torque_free_motion_conserves_momentum_and_energy():
    p = PlantParams(jx_kg_m2=0.01, jy_kg_m2=0.015, jz_kg_m2=0.02)
    x = [0.0] * 3 + list(euler_to_quat(0.1, 0.2, 0.3)) + [3.0, -2.0, 5.0] + [0.0] * 3
    J = np.diag([p.jx_kg_m2, p.jy_kg_m2, p.jz_kg_m2])
    u = virtual_inputs([0.0] * 4, p)

    def invariants(x):
        w = np.array(x[7:10])
        R = Rotation.from_quat([x[4], x[5], x[6], x[3]]).as_matrix()
        return R @ (J @ w), 0.5 * w @ J @ w
    H0, E0 = invariants(x)
    for _ in range(500):   # 5 s of tumbling
        x = integrate(x, 0.01, 4, u, p)
    H, E = invariants(x)
    assert np.linalg.norm(H - H0) / np.linalg.norm(H0) < 1e-7
    assert abs(E - E0) / E0 < 1e-7


def test_defaults_are_table_one():
    p = Scenario().plant
    assert (p.mass_kg, p.arm_length_m, p.jx_kg_m2, p.jy_kg_m2, p.jz_kg_m2, p.jr_kg_m2, p.drag_d_nms2,
            p.thrust_b_ns2) == (0.58, 0.25, 0.01, 0.01, 0.02, 3.8e-5, 2.82e-7, 1.55e-5)
