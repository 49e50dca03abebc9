"""Airframes (simlink/airframe.py): the plant built from one against an independent vector-form model, the
motor lag against its closed form and scipy, the firmware's parameters from the scenario's airframe."""
import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.spatial.transform import Rotation

from fc_firmware.parameters.config import ConfigError, airframe_params, load_firmware_table
from fc_firmware.control.motors import MotorModel
from fc_firmware.parameters.param_table import make_param_table
from simlink import airframe
from sitl_plant import scenario as scenario_mod
from sitl_plant.model import PlantParams, derivative, virtual_inputs
from sitl_plant.vehicle import Vehicle


def test_paper_plus_is_table_one_and_the_default():
    assert PlantParams.from_airframe(airframe.PAPER_PLUS) == PlantParams()
    assert scenario_mod.parse({}).plant == PlantParams()
    assert airframe.PAPER_PLUS.lever_m == 0.25 and airframe.DEFAULT == "paper_plus"
    t = make_param_table()
    defaults = {p.name: p.default for p in t}
    for name, value in airframe_params(airframe.PAPER_PLUS).items():      # every factor is exactly 1
        assert value == defaults[name] and type(value) is type(defaults[name]) or float(value) == defaults[name], name


def test_rotorpy_x_is_rotorpys_preset():
    rp = pytest.importorskip("rotorpy.vehicles.px4_sihsim_quadx_params",
                             reason="rotorpy not installed: python3 -m pip install --no-deps 'rotorpy==3.0.0'")
    q = rp.quad_params
    af = airframe.ROTORPY_X
    assert (af.mass_kg, af.jx_kg_m2, af.jy_kg_m2, af.jz_kg_m2) == (q["mass"], q["Ixx"], q["Iyy"], q["Izz"])
    assert (af.thrust_b_ns2, af.drag_d_nms2, af.omega_max_rad_s, af.motor_tau_s) == (
        q["k_eta"], q["k_m"], q["rotor_speed_max"], q["tau_m"])
    for rotor, key, sign in zip(af.rotors, ("r1", "r2", "r3", "r4"), q["rotor_directions"]):
        x, y_flu, _ = q["rotor_pos"][key]
        assert (rotor.x_m, rotor.y_m) == pytest.approx((x, -y_flu), abs=1e-15)     # FLU -> FRD
        # RotorPy: +1 = its yaw moment positive in FLU (CW rotor); here +1 = CCW (moment + z in FRD)
        assert rotor.spin == -sign


def body_wrench(af: airframe.Airframe, omega: np.ndarray, rates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Force and torque on the body (FRD) from the rotor table, in vector form: r_i x f_i, the drag torques,
    and the rotors' gyroscopic torque -w x h with h their angular momentum (CCW rotor: up, -z)."""
    f = af.thrust_b_ns2 * omega ** 2
    F = np.array([0.0, 0.0, -f.sum()])
    M = np.zeros(3)
    h = np.zeros(3)
    for r, fi, wi in zip(af.rotors, f, omega):
        M += np.cross([r.x_m, r.y_m, 0.0], [0.0, 0.0, -fi])
        M += np.array([0.0, 0.0, r.spin * af.drag_d_nms2 * wi ** 2])
        h += af.jr_kg_m2 * wi * np.array([0.0, 0.0, -float(r.spin)])
    if af.gyroscopic == "physical":
        M += -np.cross(rates, h)
    else:          # the paper's eq. (12): the opposite sign
        M += np.cross(rates, h)
    return F, M


@pytest.mark.parametrize("name", list(airframe.AIRFRAMES))
def test_plant_rotational_dynamics_match_the_vector_form(name):
    af = airframe.get(name)
    p = PlantParams.from_airframe(af)
    rng = np.random.default_rng(7)
    J = np.diag([af.jx_kg_m2, af.jy_kg_m2, af.jz_kg_m2])
    for _ in range(50):
        omega = rng.uniform(0.2, 1.0, 4) * af.omega_max_rad_s
        rates = rng.normal(0.0, 2.0, 3)
        x = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, *rates, 0.0, 0.0, 0.0]
        dx = derivative(x, virtual_inputs(omega, p), p)
        F, M = body_wrench(af, omega, rates)
        wdot = np.linalg.solve(J, M - np.cross(rates, J @ rates))
        assert np.allclose(dx[7:10], wdot, rtol=1e-9, atol=1e-9 * np.abs(wdot).max())
        assert dx[2] == pytest.approx(9.81 + F[2] / af.mass_kg, rel=1e-12)


def test_paper_plus_keeps_the_papers_gyroscopic_sign():
    """paper_plus: w_x' = ... - (J_r/J_x) w_y (w1 - w2 + w3 - w4), eq. (12) with errata 2, unchanged."""
    p = PlantParams()
    omega = [500.0, 400.0, 300.0, 200.0]
    x = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    dx = derivative(x, virtual_inputs(omega, p), p)
    g = 500.0 - 400.0 + 300.0 - 200.0
    roll_torque = p.arm_length_m * p.thrust_b_ns2 * (400.0 ** 2 - 200.0 ** 2)
    assert dx[7] == pytest.approx(-(p.jr_kg_m2 / p.jx_kg_m2) * g + roll_torque / p.jx_kg_m2, rel=1e-12)


def motor_ode(af: airframe.Airframe, cmd: np.ndarray):
    """Rigid body plus rotor speeds as states (tau w' = c - w), vector form, for scipy."""
    J = np.diag([af.jx_kg_m2, af.jy_kg_m2, af.jz_kg_m2])

    def rhs(t, s):
        v, q, rates, omega = s[0:3], s[3:7], s[7:10], s[13:17]
        F, M = body_wrench(af, omega, rates)
        R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
        acc = np.array([0.0, 0.0, 9.81]) + R @ F / af.mass_kg
        q0, q1, q2, q3 = q
        w = rates
        qdot = 0.5 * np.array([-q1 * w[0] - q2 * w[1] - q3 * w[2], q0 * w[0] - q3 * w[1] + q2 * w[2],
                               q3 * w[0] + q0 * w[1] - q1 * w[2], -q2 * w[0] + q1 * w[1] + q0 * w[2]])
        wdot = np.linalg.solve(J, M - np.cross(w, J @ w))
        return np.concatenate([acc, qdot, wdot, v, (cmd - omega) / af.motor_tau_s])
    return rhs


@pytest.mark.parametrize("substeps", [1, 2, 4])
def test_motor_lag_step_response_is_the_closed_form(substeps):
    sc = scenario_mod.parse({"plant": {"airframe": "rotorpy_x", "substeps": substeps}})
    veh = Vehicle(sc)
    tau, T = airframe.ROTORPY_X.motor_tau_s, sc.sample_period_us * 1e-6
    cmd = [600.0, 650.0, 700.0, 750.0]
    for k in range(1, 31):
        veh.step(cmd)
        for c, w in zip(cmd, veh.omega_rad_s):
            assert w == pytest.approx(c * (1.0 - math.exp(-k * T / tau)), rel=1e-12)


def test_motor_lag_flight_matches_scipy():
    """From hover, a roll command on the X: our RK4 with each sub-step's exact mean thrust against
    scipy's DOP853 on the rigid body with the rotor speeds as states."""
    af = airframe.ROTORPY_X
    sc = scenario_mod.parse({"plant": {"airframe": "rotorpy_x"}})
    veh = Vehicle(sc)
    hover = math.sqrt(af.mass_kg * 9.81 / (4 * af.thrust_b_ns2))
    veh.motors.omega = [hover] * 4
    cmd = np.array([hover * 0.97, hover * 1.03, hover * 1.03, hover * 0.97])     # left motors faster: roll right
    s = np.array([*veh.x, *veh.motors.omega], dtype=float)
    T = sc.sample_period_us * 1e-6
    worst = 0.0
    for _ in range(50):
        veh.step(list(cmd))
        sol = solve_ivp(motor_ode(af, cmd), (0.0, T), s, method="DOP853", rtol=1e-12, atol=1e-12)
        s = sol.y[:, -1]
        s[3:7] /= np.linalg.norm(s[3:7])
        worst = max(worst, float(np.abs(np.array(veh.x[3:7]) - s[3:7]).max()))
        assert np.allclose(veh.omega_rad_s, s[13:17], rtol=1e-10)
    print(f"motor lag: worst quaternion difference to DOP853 over 0.5 s: {worst:.2e}")
    assert veh.x[7] > 1.0 and worst < 1e-7          # it rolls, and as scipy says


def test_firmware_motor_model_means_against_quadrature():
    """head = 2/T^2 int (T - s) w(s)^2 ds, tail = 2/T^2 int s w(s)^2 ds of the exact lag profile."""
    tau, T = 0.05, 0.01
    m = MotorModel(tau, T)
    m.omega = [100.0, 700.0, 400.0, 0.0]
    w0, cmd = list(m.omega), [700.0, 100.0, 400.0, 600.0]
    head, tail = m.interval(cmd)
    for i in range(4):
        w = lambda s: cmd[i] + (w0[i] - cmd[i]) * math.exp(-s / tau)         # noqa: E731
        h = 2 / T ** 2 * quad(lambda s: (T - s) * w(s) ** 2, 0.0, T, epsabs=1e-12)[0]
        t = 2 / T ** 2 * quad(lambda s: s * w(s) ** 2, 0.0, T, epsabs=1e-12)[0]
        assert head[i] == pytest.approx(h, rel=1e-10) and tail[i] == pytest.approx(t, rel=1e-10)
        assert m.omega[i] == pytest.approx(w(T), rel=1e-12)


def test_firmware_motor_model_keeps_the_last_command_over_skipped_intervals():
    """keep_command(n): the rotors kept the last command for n more intervals (samples the loop skipped): the
    exact lag profile at (n + 1) T from the interval's start, then the next interval starts from there."""
    tau, T, n = 0.05, 0.01, 3
    m = MotorModel(tau, T)
    m.omega = [100.0, 700.0, 400.0, 0.0]
    w0, cmd = list(m.omega), [700.0, 100.0, 400.0, 600.0]
    m.interval(cmd)
    m.keep_command(n)
    for i in range(4):
        assert m.omega[i] == pytest.approx(cmd[i] + (w0[i] - cmd[i]) * math.exp(-(n + 1) * T / tau), rel=1e-12)
    stepped = MotorModel(tau, T)
    stepped.omega = list(w0)
    for _ in range(n + 1):
        stepped.interval(cmd)
    head, tail = m.interval([0.0] * 4)
    head_s, tail_s = stepped.interval([0.0] * 4)
    assert head + tail == pytest.approx(head_s + tail_s, rel=1e-12)
    m.keep_command(0)                           # nothing skipped: nothing moves
    assert m.omega == pytest.approx(stepped.omega, rel=1e-12)


def test_scenario_airframe_reaches_the_firmware_as_parameters(tmp_path):
    f = tmp_path / "x.toml"
    f.write_text('[plant]\nairframe = "x250"\njx_kg_m2 = 0.012\n[firmware.params]\nATT_J_Y = 0.004\n')
    t = make_param_table()
    load_firmware_table(t, str(f))
    af = airframe.X250
    assert t["VEH_MASS"] == af.mass_kg and t["MOT_TAU_S"] == af.motor_tau_s and t["MOT_B"] == af.thrust_b_ns2
    assert t["ATT_J_X"] == af.jx_kg_m2          # the design: the airframe's, not the plant's 4x
    assert t["ATT_J_Y"] == 0.004               # the file's own parameters win
    for n, r in enumerate(af.rotors):
        assert (t[f"CA_ROTOR{n}_PX"], t[f"CA_ROTOR{n}_PY"], t[f"CA_ROTOR{n}_DIR"]) == (r.x_m, r.y_m, r.spin)
    assert scenario_mod.load(f).plant.jx_kg_m2 == 0.012     # the plant flies the file's value
    # the tilt limit keeps the paper's angular acceleration per newton: L u_max / J
    assert t["VEH_ARM_L"] * t["ATT_U_MAX"] / af.jx_kg_m2 == pytest.approx(0.25 * 2.0 / 0.01)


def test_unknown_airframe_is_refused_naming_the_choices(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[plant]\nairframe = "x500"\n')
    with pytest.raises(scenario_mod.ScenarioError, match="airframe = 'x500': expected one of paper_plus, x250, rotorpy_x"):
        scenario_mod.load(f)
    with pytest.raises(ConfigError, match="unknown airframe 'x500'; shipped: paper_plus, x250, rotorpy_x"):
        load_firmware_table(make_param_table(), str(f))
    f.write_text('[firmware.params]\nCA_ROTOR0_DIR = -1\n')         # three CW rotors
    with pytest.raises(ConfigError, match="CA_ROTOR"):
        load_firmware_table(make_param_table(), str(f))


def test_airframes_are_checked():
    with pytest.raises(airframe.AirframeError, match="spin"):
        airframe.Airframe("bad", "", (airframe.Rotor(0.1, 0.1, 2),) * 4, 1, 1, 1, 1, 0, 1, 1, 1)
    with pytest.raises(airframe.AirframeError, match="mass_kg"):
        airframe.Airframe("bad", "", airframe.quad_x(0.1), 0.0, 1, 1, 1, 0, 1, 1, 1)


def test_a_rotor_table_that_cannot_be_mixed_stops_the_start(tmp_path):
    """Before anything flies: from the scenario file, and from --param of ``quadsitl run`` and ``fc``."""
    import argparse
    from fc_firmware import main as fc_main
    from gcs_tools.run import validate
    f = tmp_path / "ok.toml"
    f.write_text('[plant]\nairframe = "x250"\n')
    with pytest.raises(ConfigError, match="--param: CA_ROTOR.*as many CCW rotors as CW"):
        validate(f, ["CA_ROTOR0_DIR=-1"])
    ap = argparse.ArgumentParser()
    fc_main.add_arguments(ap)
    with pytest.raises(ConfigError, match="--param: CA_ROTOR"):
        fc_main.build_controller(ap.parse_args(["--scenario", str(f), "--param", "CA_ROTOR1_PX=0.0884"]))
    fc_main.build_controller(ap.parse_args(["--scenario", str(f), "--param", "ATT_POLE=0.8"]))    # others pass
