"""The stability margins (gcs_tools/margins.py, docs/control.md) recomputed independently: the loop
models against the firmware's own controllers and a lockstep flight, the frequency-domain margins
against the closed loop's eigenvalues with the gain scaled and an explicit z^-N delay, and the
docs' tables against the computation."""
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from fc_firmware.control.attitude import IntegralStateController, TiltGains
from fc_firmware.control.position import PositionController, Setpoint, State
from fc_firmware.vehicle.inner_loop import GRAVITY_M_S2, InnerLoop
from fc_firmware.parameters.param_table import make_param_table
from gcs_tools import expectations, margins as mg
from gcs_tools.engine import fly_to_memory
from gcs_tools.logread import FlightData
from sitl_plant import scenario

DOC = Path(__file__).resolve().parents[1] / "docs" / "control.md"
RNG_SEED = 7


@lru_cache(maxsize=None)
def case(name):
    return mg.load_case(name)


@lru_cache(maxsize=None)
def loops(name):
    c = case(name)
    return mg.firmware_loops(c.params, c.plant)


@lru_cache(maxsize=None)
def rows(name):
    return dict(mg.case_rows(case(name)))


ALL = [(s, loop) for s in mg.SHIPPED for loop in (mg.TILT, mg.CASCADE_TILT, mg.INDI_TILT, mg.HEIGHT, mg.VERTICAL,
                                                  mg.HORIZONTAL, mg.HORIZONTAL_REF)]


def simulate(c: mg.Controller, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The controller's outputs for measurements y[k] and references r[k]."""
    x = np.zeros((c.Ac.shape[0], 1))
    out = []
    for yk, rk in zip(y, r):
        yk = yk.reshape(-1, 1)
        out.append(float((c.Cc @ x + c.Dc @ yk)[0, 0] + c.Dr * rk))
        x = c.Ac @ x + c.Bc @ yk + c.Rc * rk
    return np.array(out)


# -- the models are the firmware's controllers ---------------------------------------------------
def test_the_tilt_controller_model_is_the_firmwares_integral_state_controller():
    rng = np.random.default_rng(RNG_SEED)
    gains = TiltGains(11.8, 1.141, 0.4)
    isc = IntegralStateController(gains, u_max_n=1e9)
    y, r = rng.normal(0.0, 0.05, (200, 2)), rng.normal(0.0, 0.1, 200)
    firmware = [isc.update(rk, yk[0], yk[1]) for yk, rk in zip(y, r)]
    assert np.allclose(simulate(mg.tilt_controller(*gains), y, r), firmware, rtol=0, atol=1e-12)


def _tilt_axis(name: str, mode: int):
    from fc_firmware.control.tilt_axis import AxisConfig, TiltAxis

    axis = TiltAxis(AxisConfig.from_params(case(name).params, "ATT_J_X"))
    axis.set_mode(mode, 0.0, 0.0)
    return axis


@pytest.mark.parametrize("name", mg.SHIPPED)
@pytest.mark.parametrize("law", ["cascade", "indi"])
def test_the_new_tilt_law_models_are_the_firmwares_controllers(name, law):
    """PX4's cascade and INDI as the firmware flies them on each shipped airframe (its table: INDI's
    actuator model the airframe's motor lag), fed from rest with small signals (the cascade's
    integrator attenuation, 1 - (e / 400 deg/s)^2, is then 1 within 1e-9), INDI its own last output
    as the achieved input: the margins' controller model sample by sample."""
    from fc_firmware.control.tilt_axis import CASCADE, INDI

    mode = CASCADE if law == "cascade" else INDI
    axis = _tilt_axis(name, mode)
    cfg = axis.cfg
    model = mg.px4_cascade_controller(cfg.cascade, cfg.period_s) if law == "cascade" else mg.indi_controller(cfg.indi)
    if law == "indi":
        assert cfg.indi.act_tau_s == case(name).plant.motor_tau_s
    rng = np.random.default_rng(RNG_SEED)
    y, r = rng.normal(0.0, 1e-6, (300, 2)), rng.normal(0.0, 1e-6, 300)
    y[0] = 0.0                   # at rest first: the firmware has no last rate before (the model's 0)
    firmware, u = [], 0.0
    for yk, rk in zip(y, r):
        u, reason = axis.update(rk, yk[0], yk[1], u, 0)
        assert reason is None and axis.mode == mode
        firmware.append(u)
    scale = np.max(np.abs(firmware))
    assert scale > 1e-6                         # a real signal
    assert np.allclose(simulate(model, y, r), firmware, rtol=0, atol=1e-9 * scale)     # rounding only


def test_without_motor_lag_the_cascades_loop_has_its_designed_poles():
    """paper_plus (no lag): the PX4 cascade's closed loop has the four poles its defaults were placed at
    (to their rounding, as tests/test_tilt_laws.py), with the controller's own states."""
    from fc_firmware.control.cascade import DESIGN_POLES

    loop = loops("fig5_1x")[mg.CASCADE_TILT]
    assert sorted(np.linalg.eigvals(loop.closed()).real) == pytest.approx(sorted(DESIGN_POLES), abs=1e-3)


def test_with_the_right_inertia_and_no_lag_indis_loop_is_its_outer_design():
    """paper_plus (no lag, the design inertia): INDI's inversion is exact, so the closed loop's poles are
    the outer loop's double pole (indi.outer_gains) and the filters' and actuator model's own, which
    the loop does not excite: the reference's response is the inverted double integrator's."""
    from scipy import signal
    loop = loops("fig5_1x")[mg.INDI_TILT]
    p = case("fig5_1x").params
    T = p["VEH_PERIOD_US"] * 1e-6
    ka, kr = p["INDI_ATT_K"], p["INDI_RATE_K"]
    a = np.array([[1.0, T], [0.0, 1.0]]) - np.outer([T * T / 2, T], [ka, kr])
    outer = signal.dlti(a, np.array([[T * T / 2 * ka], [T * ka]]), np.array([[1.0, 0.0]]), np.zeros((1, 1)), dt=T)
    ref = np.where(np.arange(200) >= 20, 0.1, 0.0)
    _, expected, _ = signal.dlsim(outer, ref)
    assert np.allclose(mg.response(loop, ref), expected[:, 0], atol=1e-12)


def test_the_height_model_is_the_firmwares_height_controller():
    fc = InnerLoop(make_param_table())
    h = fc.height.controller
    z = np.random.default_rng(RNG_SEED).normal(0.0, 0.01, (200, 1))
    firmware = [fc.height.update(0.0, float(zk[0])) - fc.height.weight_n for zk in z]
    assert np.allclose(simulate(mg.pdt1_controller(h.b0, h.b1, h.pole), z, np.zeros(200)), firmware, atol=1e-9)


@pytest.mark.parametrize("d_gain", [0.0, 0.3])
def test_the_cascade_models_are_the_firmwares_position_controller(monkeypatch, d_gain):
    """Small signals (the linearisation: atan, 1/cos and the limits inactive), the trajectory generator
    bypassed (it runs open loop: it shapes the reference, not the feedback)."""
    table = make_param_table()
    table.update({"MPC_XY_VEL_D_ACC": d_gain, "MPC_Z_VEL_D_ACC": d_gain})
    p = table.values
    T = p["VEH_PERIOD_US"] * 1e-6
    rng = np.random.default_rng(RNG_SEED)
    n, scale = 150, 1e-6

    def fly(north, east, down):
        """(roll, pitch, u1 - m g) of a fresh controller (the channels apart: their coupling through
        the lift g - a_z is second order, not in the model)."""
        pc = PositionController(table)
        monkeypatch.setattr(pc, "_smoothed", lambda s, sp, lim, dt: sp)
        out = [pc.update(State((north[k, 0], east[k, 0], down[k, 0]), (north[k, 1], east[k, 1], down[k, 1]), 0.0),
                         Setpoint(position_m=(0.0, 0.0, 0.0)), T) for k in range(n)]
        return (np.array([o.roll_rad for o in out]), np.array([o.pitch_rad for o in out]),
                np.array([o.thrust_n for o in out]) - p["VEH_MASS"] * GRAVITY_M_S2)
    north, east, down = (rng.normal(0.0, scale, (n, 2)) for _ in range(3))
    for x in (north, east, down):
        x[0] = 0.0          # at rest first: the firmware's derivative has no last velocity before (the model's 0)
    still = np.zeros((n, 2))
    roll, pitch, _ = fly(north, east, still)
    _, _, thrust = fly(still, still, down)
    g = GRAVITY_M_S2
    horizontal = mg.velocity_cascade(p["MPC_XY_P"], p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"],
                                     p["MPC_XY_VEL_D_ACC"], T, 1.0 / g)
    vertical = mg.velocity_cascade(p["MPC_Z_P"], p["MPC_Z_VEL_P_ACC"], p["MPC_Z_VEL_I_ACC"], p["MPC_Z_VEL_D_ACC"], T,
                                   -p["VEH_MASS"])
    zero = np.zeros(n)
    assert np.allclose(simulate(horizontal, east, zero), roll, rtol=1e-9, atol=1e-18)
    assert np.allclose(-simulate(horizontal, north, zero), pitch, rtol=1e-9, atol=1e-18)   # nose down: north
    assert np.allclose(simulate(vertical, down, zero), thrust, rtol=1e-6, atol=1e-12)


def test_without_motor_lag_the_tilt_loop_has_the_designed_poles():
    """paper_plus (no lag): the closed loop's poles are the three ATT_POLE of the pole placement."""
    loop = loops("fig5_1x")[mg.TILT]
    assert np.allclose(np.sort_complex(np.linalg.eigvals(loop.closed())), [0.9] * 3, atol=2e-4)  # a triple root
    assert np.allclose(np.poly(loop.closed()), np.poly([0.9] * 3), atol=1e-12)


def test_scipys_frequency_response_is_the_loop_gain():
    """The zeros-poles-gain form scipy evaluates agrees with L = -C (zI - A)^-1 B solved directly."""
    from scipy import signal
    for name, loop_name in ALL:
        loop = loops(name)[loop_name]
        w = np.geomspace(0.01, math.pi / loop.period_s * 0.99, 50)
        _, h = signal.dfreqresp(loop.dlti(), w * loop.period_s)
        direct = np.array([loop.gain(x) for x in w])
        assert np.allclose(h, direct, rtol=1e-6), (name, loop_name)


# -- margins against the closed loop -------------------------------------------------------------
def closed_with_delay(loop: mg.Loop, n: int) -> np.ndarray:
    """x(k+1) = A x + B d_n,  d_1(k+1) = C x,  d_i(k+1) = d_(i-1): the delay line, built here."""
    a, b, c = loop.A, loop.B, loop.C
    shift = np.eye(n, k=-1)
    top = np.hstack([a, b @ np.eye(1, n, n - 1)])
    bottom = np.hstack([np.eye(n, 1) @ c, shift])
    return np.vstack([top, bottom])


def radius(a: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(a))))


@pytest.mark.parametrize("name,loop_name", ALL)
def test_the_delay_margin_is_where_the_closed_loop_with_a_delay_goes_unstable(name, loop_name):
    loop, m = loops(name)[loop_name], rows(name)[loop_name]
    n_star = m.delay_samples                      # PM / (omega_c T), from the frequency response
    assert abs(n_star - round(n_star)) > 1e-3     # not on the boundary: the integer answer is clear
    below = math.floor(n_star)
    assert radius(loop.A + loop.B @ loop.C) < 1.0 if below == 0 else radius(closed_with_delay(loop, below)) < 1.0
    assert radius(closed_with_delay(loop, below + 1)) > 1.0
    assert m.delay_samples_max == below
    # the phase condition: at omega_c the delayed loop passes through -1
    lag = np.exp(-1j * m.crossover_rad_s * m.delay_s)
    assert abs(loop.gain(m.crossover_rad_s) * lag + 1.0) < 1e-6


@pytest.mark.parametrize("name,loop_name", ALL)
def test_the_gain_margins_are_where_the_closed_loop_with_the_gain_scaled_goes_unstable(name, loop_name):
    loop, m = loops(name)[loop_name], rows(name)[loop_name]

    def r(k):
        return radius(loop.A + k * loop.B @ loop.C)
    assert r(1.0) < 1.0
    up = 10 ** (m.gain_up_db / 20)
    assert r(up * 0.999) < 1.0 < r(up * 1.001)
    if math.isinf(m.gain_down_db):                # no lower limit: any smaller gain is stable (no integrator)
        assert all(r(k) < 1.0 for k in (0.5, 0.1, 0.01))
    else:
        down = 10 ** (m.gain_down_db / 20)
        assert r(down * 1.001) < 1.0 < r(down * 0.999)


def test_the_phase_margin_is_the_phase_of_the_loop_gain_at_the_crossover():
    for name, loop_name in ALL:
        loop, m = loops(name)[loop_name], rows(name)[loop_name]
        h = loop.gain(m.crossover_rad_s)
        assert abs(abs(h) - 1.0) < 1e-9
        assert math.degrees(math.atan2(h.imag, h.real)) + 180.0 == pytest.approx(m.phase_deg, abs=1e-6)
        assert m.delay_s == pytest.approx(math.radians(m.phase_deg) / m.crossover_rad_s, rel=1e-9)


@pytest.mark.parametrize("name", mg.SHIPPED)
def test_the_shipped_tilt_pole_is_the_papers_or_the_fastest_that_tolerates_two_samples_of_delay(name):
    """Every shipped design tolerates 2 samples of extra delay with its motor lag (stable with 0, 1, 2
    samples, slowest mode's time constant <= DECAY_MAX_S, checked here on the closed loop with the
    delay line built by this test): the paper's pole where that suffices, else the fastest (to 1e-3)
    that does (rotorpy_x)."""
    c = case(name)
    shipped, paper = mg.shipped_pole(c), mg.paper_pole(c)
    assert mg.chosen_pole(c) == pytest.approx(shipped, abs=1e-12)

    def tolerates(pole):
        loop = mg.firmware_loops(c.params, c.plant, mg.tilt_gains_for_pole(c.params, pole))[mg.TILT]
        radii = [radius(loop.A + loop.B @ loop.C)] + [radius(closed_with_delay(loop, n)) for n in (1, 2)]
        return max(radii) <= math.exp(-loop.period_s / mg.DECAY_MAX_S)
    assert tolerates(shipped) and mg.tilt_delay_samples_max(c, shipped) >= mg.DELAY_REQUIRED
    assert shipped >= paper - 1e-12
    if shipped > paper + 1e-12:          # slower than the paper's: only because the paper's does not tolerate it
        assert not tolerates(paper) and not tolerates(round(shipped - 0.001, 3))
    assert (shipped > paper + 1e-12) == (c.airframe == "rotorpy_x")     # the one with the 50 ms lag


def test_merely_stable_with_two_samples_is_not_enough():
    """rotorpy_x's fastest pole stable with 2 samples (0.926) rings with them for ~23 s: not tolerated."""
    c = case("rotorpy_x_fig7")
    assert mg.tilt_delay_samples_max(c, 0.926) == 2 and mg.tilt_delay_samples_max(c, 0.925) < 2
    assert mg.time_constant_s(mg.firmware_loops(c.params, c.plant, mg.tilt_gains_for_pole(c.params, 0.926))[mg.TILT],
                              2) > 10.0
    assert not mg.tilt_tolerates(c, 0.926)


# -- the docs --------------------------------------------------------------------------------------
def _between(text: str, begin: str, end: str) -> str:
    return text.split(begin, 1)[1].split(end, 1)[0].strip()


def test_the_docs_tables_are_the_computed_ones():
    text = DOC.read_text()
    cases = [case(s) for s in mg.SHIPPED]
    assert _between(text, mg.BEGIN, mg.END) == mg.table_markdown(cases), "run: quadsitl margins --docs"
    assert _between(text, mg.BEGIN_LAWS, mg.END_LAWS) == mg.laws_markdown(cases)
    assert _between(text, mg.BEGIN_POLES, mg.END_POLES) == mg.poles_markdown(cases)


# -- the model against a flight ------------------------------------------------------------------
STEP_DEG, STEP_S = 10.0, 0.5


def _step_metrics(data: FlightData, period_us: int, duration_s: float) -> tuple[float, float]:
    raw = [{"metric": "overshoot_pct", "column": "roll_rad", "unit": "deg", "reference": STEP_DEG, "step_s": STEP_S,
            "max": 100.0},
           {"metric": "settling_time_s", "column": "roll_rad", "unit": "deg", "reference": STEP_DEG,
            "step_s": STEP_S, "band_pct": 2.0, "max": 100.0}]
    found = expectations.evaluate(expectations.parse(raw, "<test>", duration_s, period_us), data, period_us)
    return found[0].measured, found[1].measured


@pytest.mark.parametrize("name,trajectory_deg", [("fig5_1x", 1e-5), ("x250_step", 2e-3)])
def test_the_tilt_model_flies_as_the_lockstep_flight(name, trajectory_deg):
    """The 10 deg roll step of the linear model (the loop the margins are computed on) against the
    firmware flying the nonlinear plant in lockstep. Without a lag (fig5_1x) the plant is the double
    integrator exactly for a pure roll; what is left is the wire's float32 (~1e-8 rad). With the
    lag (x250) the rotors lag in speed and the thrust is b omega^2: linear about hover, so the
    10 deg step deviates by a few 1e-4 deg. Overshoot within 0.01 percentage points (5x that
    deviation over the step), settling time within one sample."""
    path = scenario.resolve(name)
    sc = scenario.load(path)
    _, flight = fly_to_memory(path)
    t_us, y = mg.step_response(loops(name)[mg.TILT], math.radians(STEP_DEG), STEP_S, sc.duration_s)
    assert np.array_equal(flight.time_us, t_us)
    assert np.max(np.abs(np.degrees(flight["roll_rad"] - y))) < trajectory_deg
    model = FlightData(t_us, {"roll_rad": y})
    (os_model, ts_model), (os_flight, ts_flight) = (_step_metrics(d, sc.sample_period_us, sc.duration_s)
                                                    for d in (model, flight))
    assert os_model == pytest.approx(os_flight, abs=0.01)
    assert ts_model == pytest.approx(ts_flight, abs=sc.sample_period_us * 1e-6 + 1e-9)
    assert math.isfinite(ts_model) and ts_model > 0.3      # a response that settles, not the reference itself


def test_rotorpy_x_fig7s_settling_bounds_are_the_models():
    """rotorpy_x_fig7's bounds on the error after the last edge (the ones that depend on the pole's
    speed) are the closed-loop model's error on the same reference + 0.03 deg, rounded up to 0.01 deg
    (the scenario's comments); the model flies as the MIAC flight once J_hat has converged (0.01 deg)."""
    path = scenario.resolve("rotorpy_x_fig7")
    sc = scenario.load(path)
    _, flight = fly_to_memory(path)
    tilt = loops("rotorpy_x_fig7")[mg.TILT]            # the airframe's pole, roll and pitch alike
    columns = {}
    for axis in ("roll", "pitch"):
        ref = flight[f"{axis}_ref_rad"]
        columns.update({f"{axis}_rad": mg.response(tilt, ref), f"{axis}_ref_rad": ref})
    model = FlightData(flight.time_us, columns)
    found = [e for e in expectations.for_scenario(sc) if e.metric == "max_abs" and e.minus]   # its own law's
    assert len(found) == 2
    for e in found:
        (m,), (f,) = (expectations.evaluate([e], d, sc.sample_period_us) for d in (model, flight))
        assert f.passed and abs(f.measured - m.measured) < 0.01, (e.column, f.measured, m.measured)
        assert e.hi == pytest.approx(math.ceil((m.measured + 0.03) * 100) / 100, abs=1e-12), (e.column, m.measured)
