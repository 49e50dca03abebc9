"""The PX4 cascade (ATT_MODE 3) and INDI (ATT_MODE 4) against independent linear models (scipy).

Each model is the discrete closed loop written from the law's equations (docs/control.md) around
the plant's linearisation (J phi'' = L u, the zero-order hold of scipy's cont2discrete; for a pure
roll the nonlinear plant is this double integrator exactly), simulated by scipy's dlsim on the
flight's own reference. The firmware flies the nonlinear plant in lockstep.
"""
from __future__ import annotations

import argparse
import math

import numpy as np
import pytest
from scipy import signal

from fc_firmware.control import cascade, indi
from fc_firmware.control.filters import SecondOrderLowPass
from fc_firmware.control.tilt_axis import CASCADE, FIXED, INDI, MODE_NAMES, AxisConfig, TiltAxis
from fc_firmware.parameters.param_table import make_param_table
from gcs_tools import expectations
from gcs_tools.engine import fly_to_memory
from gcs_tools.logread import FlightData
from sitl_plant import scenario

STEP_DEG, STEP_S = 10.0, 0.5
#: the wire carries float32 (~1e-8 rad): the flights follow the models this closely (deg)
TRAJECTORY_DEG = 1e-5
#: INDI's 10 deg step changes by less than this (per cent of the step, at any sample) from 1x to
#: 4x the design inertia: the linear model's change (11.75 % with the 20 Hz filter; the first
#: samples of the step, where the increment reaches a quarter of the acceleration asked for)
#: rounded up to the next 0.5 %. The fixed law's response moves by 20.7 %, the cascade's by 23 %.
INDI_INSENSITIVITY_PCT = 12.0


def plant(period_s: float, lever_m: float, inertia: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of J phi'' = L u, x = (phi, rate), held over the period (scipy's ZOH)."""
    a, b, *_ = signal.cont2discrete((np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [lever_m / inertia]]),
                                     np.eye(2), np.zeros((2, 1))), period_s)
    return a, b[:, 0]


def closed(a_open: np.ndarray, b_plant: np.ndarray, u_x: np.ndarray, u_r: float, b_r: np.ndarray) -> signal.dlti:
    """The closed loop x+ = A x + b_plant u + b_r r with u = u_x . x + u_r r (b_plant padded to x),
    output the angle (x[0])."""
    n = a_open.shape[0]
    b_u = np.zeros(n)
    b_u[:len(b_plant)] = b_plant
    a = a_open + np.outer(b_u, u_x)
    b = b_r + b_u * u_r
    c = np.zeros((1, n))
    c[0, 0] = 1.0
    return signal.dlti(a, b[:, None], c, np.zeros((1, 1)), dt=None)


def cascade_model(p, inertia: float) -> tuple[signal.dlti, float]:
    """x = (angle, rate, last rate, rate integrator); the gains from the parameter table (roll's)."""
    T, L, u_max = p["VEH_PERIOD_US"] * 1e-6, p["VEH_ARM_L"], p["ATT_U_MAX"]
    k = p["MC_ROLLRATE_K"] * u_max
    kp, rp, ri, rd, ff = (p["MC_ROLL_P"], k * p["MC_ROLLRATE_P"], k * p["MC_ROLLRATE_I"], k * p["MC_ROLLRATE_D"],
                          u_max * p["MC_ROLLRATE_FF"])
    ap, bp = plant(T, L, inertia)
    a = np.zeros((4, 4))
    a[:2, :2] = ap
    a[2, 1] = 1.0                                         # last rate
    a[3] = [-ri * T * kp, -ri * T, 0.0, 1.0]              # integrator += I T (Kp (r - phi) - rate)
    u_x = np.array([-(rp + ff) * kp, -rp - rd / T, rd / T, 1.0])
    return closed(a, bp, u_x, (rp + ff) * kp, np.array([0.0, 0.0, 0.0, ri * T * kp])), T


def indi_model(p, inertia: float, j_design: float) -> tuple[signal.dlti, float]:
    """x = (angle, rate, last u, rate filter (2), last filtered rate, actuator filter (2)); instantaneous
    actuators (INDI_ACT_TAU_S = 0), scipy's Butterworth design for both filters."""
    T, L = p["VEH_PERIOD_US"] * 1e-6, p["VEH_ARM_L"]
    g, ka, kr = L / j_design, p["INDI_ATT_K"], p["INDI_RATE_K"]
    af, bf, cf, df = signal.tf2ss(*signal.butter(2, p["INDI_FILT_HZ"], fs=1.0 / T))
    bf, cf, df = bf[:, 0], cf[0], float(df[0, 0])
    ap, bp = plant(T, L, inertia)
    n = 8
    a = np.zeros((n, n))
    a[:2, :2] = ap
    a[3:5, 3:5], a[3:5, 1] = af, bf                       # rate filter, input the rate
    a[5, 3:5], a[5, 1] = cf, df                           # last filtered rate
    a[6:8, 6:8], a[6:8, 2] = af, bf                       # actuator filter, input the last u
    rate_f = np.zeros(n)
    rate_f[3:5], rate_f[1] = cf, df
    u_f = np.zeros(n)
    u_f[6:8], u_f[2] = cf, df
    # u = u_f + (ka (r - phi) - kr rate - (rate_f - last rate_f) / T) / g
    u_x = u_f + (-ka * np.eye(n)[0] - kr * np.eye(n)[1] - (rate_f - np.eye(n)[5]) / T) / g
    a[2] = u_x                                            # last u (the next sample's)
    b_r = np.zeros(n)
    b_r[2] = ka / g
    return closed(a, bp, u_x, ka / g, b_r), T


def response(model: signal.dlti, period_s: float, ref: np.ndarray) -> np.ndarray:
    model.dt = period_s
    _, y, _ = signal.dlsim(model, ref)
    return y[:, 0]


def flight(name: str, mode: int, *params: str) -> tuple[FlightData, scenario.Scenario]:
    path = scenario.resolve(name)
    _, data = fly_to_memory(path, params=[f"ATT_MODE={mode}", *params])
    return data, scenario.load(path)


def overshoot_settling(data: FlightData, sc: scenario.Scenario, step_deg: float = STEP_DEG) -> tuple[float, float]:
    raw = [{"metric": "overshoot_pct", "column": "roll_rad", "unit": "deg", "reference": step_deg, "step_s": STEP_S,
            "max": 100.0},
           {"metric": "settling_time_s", "column": "roll_rad", "unit": "deg", "reference": step_deg,
            "step_s": STEP_S, "band_pct": 2.0, "max": 100.0}]
    found = expectations.evaluate(expectations.parse(raw, "<test>", sc.duration_s, sc.sample_period_us), data,
                                  sc.sample_period_us)
    return found[0].measured, found[1].measured


# -- the PX4 cascade --------------------------------------------------------------------------------

def test_the_cascade_defaults_are_its_pole_placement_on_the_papers_vehicle():
    p = make_param_table().values
    kp, rp, ri, rd = cascade.cascade_design(p["VEH_PERIOD_US"] * 1e-6, p["VEH_ARM_L"], p["ATT_J_X"])
    u = p["ATT_U_MAX"]
    for names in cascade.AXIS_PARAMS.values():
        got = (p[names.angle_p], u * p[names.rate_p], u * p[names.rate_i], u * p[names.rate_d])
        assert got == pytest.approx((kp, rp, ri, rd), rel=5e-4)
    exact = dict(p, MC_ROLL_P=kp, MC_ROLLRATE_P=rp / u, MC_ROLLRATE_I=ri / u, MC_ROLLRATE_D=rd / u)
    for values, tol in ((exact, 1e-6), (p, 1e-3)):       # the defaults are rounded: a double pole splits
        model, _ = cascade_model(values, p["ATT_J_X"])
        assert sorted(np.linalg.eigvals(model.A).real) == pytest.approx(sorted(cascade.DESIGN_POLES), abs=tol)


def test_unreachable_cascade_poles_are_refused():
    """The paper's triple pole at 0.9 needs more integral action than a P-into-PI cascade can give."""
    with pytest.raises(ValueError, match="not reachable"):
        cascade.cascade_design(0.01, 0.25, 0.01, (0.9, 0.9, 0.9, -0.1))


@pytest.mark.parametrize("name,ratio,bound_deg", [("fig5_1x", 1.0, 0.01), ("fig5_4x", 4.0, 0.03)])
def test_the_cascades_step_response_is_scipys_model_of_the_same_discrete_cascade(name, ratio, bound_deg):
    """The one nonlinearity the linear model leaves out is PX4's attenuation of the integration,
    1 - (e / 400 deg/s)^2: 2.7 % at the 10 deg step's largest rate error (66 deg/s), which moves the
    response by 0.0065 deg at 1x (bound 0.01 deg), 0.019 deg at 4x (bound 0.03 deg); it shrinks with the cube of the step, so a 0.5 deg step
    follows the model within the wire's float32 (TRAJECTORY_DEG)."""
    p = make_param_table().values
    model, T = cascade_model(p, p["ATT_J_X"] * ratio)
    small, sc = flight(name, CASCADE, "REF_AMP_DEG=0.5")
    y = response(model, T, small["roll_ref_rad"])
    assert np.max(np.abs(np.degrees(small["roll_rad"] - y))) < TRAJECTORY_DEG
    (os_m, ts_m), (os_f, ts_f) = (overshoot_settling(d, sc, 0.5) for d in (FlightData(small.time_us, {"roll_rad": y}),
                                                                          small))
    assert os_f == pytest.approx(os_m, abs=0.01) and ts_f == pytest.approx(ts_m, abs=T + 1e-9)
    assert math.isfinite(ts_m) and ts_m > 0.2          # a real transient, not the reference itself
    data, _ = flight(name, CASCADE)
    assert np.max(np.abs(np.degrees(data["roll_rad"] - response(model, T, data["roll_ref_rad"])))) < bound_deg
    assert data["roll_mode"].min() == data["roll_mode"].max() == CASCADE      # the log says which law ran
    assert data["fallback"].max() == 0.0


def _axis(**params) -> TiltAxis:
    table = make_param_table()
    table.update(params)
    return TiltAxis(AxisConfig.from_params(table.values, "ATT_J_X"))


def test_the_cascades_integrator_holds_while_saturated_in_the_errors_direction():
    axis = _axis(ATT_MODE=CASCADE)
    axis.set_mode(CASCADE, 0.0, 0.0)
    axis.update(0.1, 0.0, 0.0, 0.0, 0)
    held = axis.cascade.x_i
    assert held > 0.0
    axis.update(0.1, 0.0, 0.0, 0.0, +1)       # the mixer limited the last output upwards: hold
    assert axis.cascade.x_i == held
    axis.update(0.1, 0.0, 0.0, 0.0, -1)       # limited downwards: the error may still push it up
    assert axis.cascade.x_i > held
    for _ in range(10_000):
        axis.update(0.1, 0.0, 0.0, 0.0, 0)
    assert axis.cascade.x_i == pytest.approx(axis.cfg.cascade.int_lim_n)    # MC_RR_INT_LIM


def test_the_rate_setpoint_is_limited_to_mc_rollrate_max():
    axis = _axis(MC_ROLLRATE_MAX=30.0)
    axis.set_mode(CASCADE, 0.0, 0.0)
    axis.update(math.radians(80.0), 0.0, 0.0, 0.0, 0)
    assert axis.cascade.rate_sp == pytest.approx(math.radians(30.0))


def test_the_roll_and_pitch_axes_read_their_own_parameters():
    table = make_param_table()
    table.update({"MC_PITCH_P": 3.0, "MC_PR_INT_LIM": 0.1})
    roll, pitch = (AxisConfig.from_params(table.values, j) for j in ("ATT_J_X", "ATT_J_Y"))
    assert roll.cascade.angle_p == pytest.approx(6.579) and pitch.cascade.angle_p == 3.0
    assert pitch.cascade.int_lim_n == pytest.approx(0.1 * table.values["ATT_U_MAX"])


@pytest.mark.parametrize("mode", [CASCADE, INDI])
def test_switching_into_the_new_laws_and_back_does_not_bump_u(mode):
    axis = _axis()
    u0, _ = axis.update(0.05, 0.02, 0.1, 0.0, 0)
    axis.set_mode(mode, 0.02, 0.1, 0.05)
    u1, _ = axis.update(0.05, 0.02, 0.1, u0, 0)
    axis.set_mode(FIXED, 0.02, 0.1)
    u2, _ = axis.update(0.05, 0.02, 0.1, u1, 0)
    assert abs(u1 - u0) < 0.05 and abs(u2 - u1) < 1e-12


@pytest.mark.parametrize("mode", [CASCADE, INDI])
def test_a_non_finite_output_falls_back_to_the_fixed_law(mode):
    axis = _axis()
    axis.set_mode(mode, 0.0, 0.0)
    u, reason = axis.update(0.0, math.nan, 0.0, 0.0, 0)
    assert reason == "non-finite gains or output" and axis.mode == FIXED and math.isfinite(u)


# -- INDI -----------------------------------------------------------------------------------------

def test_the_filter_is_scipys_butterworth():
    f = SecondOrderLowPass(20.0, 0.01)
    b, a = signal.butter(2, 20.0, fs=100.0)
    assert f.b == pytest.approx(tuple(b), abs=1e-14) and f.a == pytest.approx(tuple(a[1:]), abs=1e-14)
    x = np.random.default_rng(1).normal(size=200)
    assert [f.update(v) for v in x] == pytest.approx(signal.lfilter(b, a, x), abs=1e-12)


def test_with_the_right_effectiveness_the_filter_cancels_and_u_is_nu_over_g():
    """On the held double integrator the synchronised filters cancel: u = nu / G at every sample."""
    T, L, J = 0.01, 0.25, 0.01
    law = indi.IndiController(indi.IndiConfig(T, L / J, 100.0, 19.5, 0.0, 20.0, 10.0))
    phi = rate = u = 0.0
    for k in range(300):
        ref = 0.1 if k >= 10 else 0.0
        u_new = law.update(ref, phi, rate, u)
        assert u_new == pytest.approx(law.nu * J / L, abs=1e-12)
        u = u_new
        phi, rate = phi + T * rate + T * T * L / (2 * J) * u, rate + T * L / J * u


@pytest.mark.parametrize("name,ratio", [("fig5_1x", 1.0), ("fig5_4x", 4.0)])
def test_indis_step_response_is_scipys_model(name, ratio):
    data, sc = flight(name, INDI)
    p = make_param_table().values
    model, T = indi_model(p, p["ATT_J_X"] * ratio, p["ATT_J_X"])
    y = response(model, T, data["roll_ref_rad"])
    assert np.max(np.abs(np.degrees(data["roll_rad"] - y))) < TRAJECTORY_DEG
    assert data["roll_mode"].max() == INDI and data["fallback"].max() == 0.0


def test_indi_is_insensitive_to_a_4x_inertia_the_fixed_law_is_not():
    """The 10 deg step at 1x and 4x the design inertia: INDI's response moves by less than
    INDI_INSENSITIVITY_PCT of the step at any sample, and overshoots by less than 1 % at 4x (model:
    0.34 %); the fixed law's response moves by more than 1.5x as much (it overshoots by 14 %)."""
    p = make_param_table().values
    T = p["VEH_PERIOD_US"] * 1e-6
    flights = {r: flight(name, INDI)[0] for r, name in ((1.0, "fig5_1x"), (4.0, "fig5_4x"))}
    ref = flights[1.0]["roll_ref_rad"]
    models = {r: response(indi_model(p, p["ATT_J_X"] * r, p["ATT_J_X"])[0], T, ref) for r in flights}
    change_model = np.max(np.abs(models[4.0] - models[1.0])) / math.radians(STEP_DEG) * 100.0
    change = np.max(np.abs(flights[4.0]["roll_rad"] - flights[1.0]["roll_rad"])) / math.radians(STEP_DEG) * 100.0
    assert change_model < INDI_INSENSITIVITY_PCT and math.ceil(change_model * 2) / 2 == INDI_INSENSITIVITY_PCT
    assert change < INDI_INSENSITIVITY_PCT and change == pytest.approx(change_model, abs=1e-3)
    fixed = [flight(name, FIXED)[0]["roll_rad"] for name in ("fig5_1x", "fig5_4x")]
    change_fixed = np.max(np.abs(fixed[1] - fixed[0])) / math.radians(STEP_DEG) * 100.0
    assert change_fixed > 1.5 * change
    assert (np.max(flights[4.0]["roll_rad"]) / math.radians(STEP_DEG) - 1.0) * 100.0 < 1.0


def test_the_actuator_model_is_the_first_order_lag_of_the_achieved_input():
    T, tau = 0.01, 0.02
    law = indi.IndiController(indi.IndiConfig(T, 25.0, 0.0, 0.0, tau, 0.0, 2.0))
    means = [law._actuator_mean(1.0) for _ in range(3)]
    exact = [1.0 - math.exp(-k * T / tau) * (tau / T) * (1.0 - math.exp(-T / tau)) for k in range(3)]
    assert means == pytest.approx(exact, abs=1e-12)
    assert law.actuator_n == pytest.approx(1.0 - math.exp(-3 * T / tau), abs=1e-12)


# -- every scenario with every law ----------------------------------------------------------------

def test_a_scenarios_expectations_hold_for_its_own_law_and_laws_tables_for_theirs():
    sc = scenario.load(scenario.resolve("fig5_4x"))           # the fixed law's figure
    own = expectations.for_scenario(sc)
    derived = {law: expectations.with_law({"scenario": {"name": "fig5_4x"}, "firmware": sc.firmware,
                                           "expect": list(sc.expect)}, law) for law in (0, 3, 4)}
    assert all(not ("laws" in t) or 0 in t["laws"] for t in derived[0]["expect"])
    assert len(derived[0]["expect"]) == len([e for e in own if e.metric != "safety"])
    for law in (3, 4):
        d = derived[law]
        assert d["firmware"]["params"]["ATT_MODE"] == law and d["scenario"]["name"] == f"fig5_4x-{MODE_NAMES[law]}"
        assert d["expect"] and all(law in t["laws"] for t in d["expect"])       # the paper's 8..25 % is gone


def test_a_bad_laws_key_is_refused_before_flying():
    raw = [{"metric": "max", "column": "roll_rad", "unit": "deg", "max": 1.0, "laws": [7]}]
    with pytest.raises(expectations.ExpectationError, match="laws = \\[7\\]: expected a list of tilt laws"):
        expectations.parse(raw, "f.toml", 3.0, 10000)


def test_check_parses_laws_by_number_name_or_all():
    from gcs_tools.check import parse_laws
    assert parse_laws("all") == (0, 1, 2, 3, 4)
    assert parse_laws("0, indi,PX4,4") == (0, 4, 3)
    with pytest.raises(argparse.ArgumentTypeError, match="'9': not a tilt law"):
        parse_laws("9")


def test_retuning_the_new_laws_in_flight_keeps_their_states():
    table = make_param_table()
    axis = TiltAxis(AxisConfig.from_params(table.values, "ATT_J_X"))
    for mode in (CASCADE, INDI):
        axis.set_mode(mode, 0.0, 0.0)
        for _ in range(20):
            u, _ = axis.update(0.1, 0.0, 0.0, axis.u_n, 0)
        x_i, act = axis.cascade.x_i, axis.indi.actuator_n
        table.update({"MC_ROLL_P": 5.0, "INDI_FILT_HZ": 30.0} if mode == CASCADE else {"INDI_FILT_HZ": 25.0})
        axis.retune(AxisConfig.from_params(table.values, "ATT_J_X"), False)
        assert axis.cascade.x_i == x_i and axis.indi.actuator_n == act
        assert axis.cfg.indi.filter_hz == table.values["INDI_FILT_HZ"]
        assert axis.indi.cfg.filter_hz == table.values["INDI_FILT_HZ"]
