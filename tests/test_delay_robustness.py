"""Transport delays and RotorPy-like drag in the plant (pure, lockstep), and MIAC flown with them."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from conftest import SCENARIOS
from gcs_tools.engine import fly_inprocess
from gcs_tools.logread import read_log
from simlink.hil import ARMED_BIT
from sitl_plant import scenario as scenario_mod
from sitl_plant.integrator import integrate
from sitl_plant.model import VX, VZ, PlantParams, virtual_inputs
from sitl_plant.simulator import Simulator

J_TRUE = 0.025      # rotorpy_x


def _command(t_us: int, c: float):
    return mavlink2.MAVLink_hil_actuator_controls_message(t_us, [c] * 4 + [0.0] * 12, ARMED_BIT, 1)


@pytest.mark.parametrize("n", [0, 1, 2, 5])
def test_an_answer_is_applied_exactly_n_samples_later(n):
    sim = Simulator(scenario_mod.parse({"plant": {"answer_delay_samples": n}}))
    w_max = sim.vehicle.params.omega_max_rad_s
    sent = []
    for k in range(12):
        out = sim.sample(sensors=False)
        c = 0.1 + 0.05 * k
        sim.command(_command(out.time_us, c))
        sent.append(c)
        sim.step()
        applied = sent[k - n] * w_max if k >= n else 0.0      # the motors stopped before the first answer
        assert sim.vehicle.omega_rad_s == pytest.approx((applied,) * 4, rel=1e-6, abs=0.0)


@pytest.mark.parametrize("n", [1, 3])
def test_a_sample_carries_the_measurement_of_n_samples_earlier(n):
    plain, late = (Simulator(scenario_mod.parse({"plant": {"sample_delay_samples": d}})) for d in (0, n))
    seen = []
    for k in range(10):
        a, b = plain.sample(), late.sample()
        assert b.time_us == a.time_us and b.messages[0].time_usec == a.time_us     # stamped now
        seen.append(a.messages)
        want = seen[max(k - n, 0)]
        for got, ref in zip(b.messages, want):
            f = {x: getattr(got, x) for x in got.get_fieldnames() if x != "time_usec"}
            assert f == {x: getattr(ref, x) for x in ref.get_fieldnames() if x != "time_usec"}
        plain.step()
        late.step()      # disarmed: free fall, so every sample differs


def _fly_constant(p: PlantParams, pitch_rad: float, thrust_n: float, seconds: float) -> list[float]:
    """Level roll, pitch held (no rates, no torques), constant thrust; the state after ``seconds``."""
    w = math.sqrt(thrust_n / (4 * p.thrust_b_ns2))
    u = virtual_inputs([w] * 4, p)
    x = [0.0, 0.0, 0.0, math.cos(pitch_rad / 2), 0.0, math.sin(pitch_rad / 2), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    for _ in range(round(seconds / 0.01)):
        x = integrate(x, 0.01, 2, u, p)
    return x


def test_quadratic_body_drag_gives_the_terminal_velocity_of_the_closed_form():
    c, theta = 0.05, math.radians(-10.0)           # nose down: flies north
    p = PlantParams(body_drag_quad_n_s2_m2=(c, c, c))
    mg = p.mass_kg * p.gravity_m_s2
    x = _fly_constant(p, theta, mg / math.cos(theta), 60.0)     # isotropic: drag along -v, level flight
    assert x[VX] == pytest.approx(math.sqrt(mg * math.tan(-theta) / c), rel=1e-6)
    assert abs(x[VZ]) < 1e-9


def test_linear_body_drag_gives_the_terminal_velocity_of_the_closed_form():
    c, theta = 0.3, math.radians(-8.0)
    p = PlantParams(body_drag_lin_n_s_m=(c, c, c))
    mg = p.mass_kg * p.gravity_m_s2
    x = _fly_constant(p, theta, mg / math.cos(theta), 60.0)
    assert x[VX] == pytest.approx(mg * math.tan(-theta) / c, rel=1e-6)


def test_rotor_drag_follows_the_closed_form_along_the_rotor_plane():
    """Thrust m g cos(theta): no net force along the body z axis, so the speed along body x
    obeys m dv/dt = m g sin(-theta) - k_d (sum omega) v: v(t) = v_inf (1 - exp(-t k_d sum omega / m))."""
    kd, theta, t = 1.2e-4, math.radians(-10.0), 1.5
    p = PlantParams(rotor_drag_kd_n_s2_m=kd)
    mg = p.mass_kg * p.gravity_m_s2
    thrust = mg * math.cos(theta)
    w_sum = 4 * math.sqrt(thrust / (4 * p.thrust_b_ns2))
    x = _fly_constant(p, theta, thrust, t)
    rate = kd * w_sum / p.mass_kg
    v = mg * math.sin(-theta) / (kd * w_sum) * (1 - math.exp(-rate * t))
    speed = math.hypot(x[VX], x[VZ])
    assert speed == pytest.approx(v, rel=1e-6)
    assert math.atan2(x[VZ], x[VX]) == pytest.approx(-theta, abs=1e-9)   # along body x: nose down, descending


def test_explicit_zero_delays_and_drag_keep_a_shipped_log_byte_identical(tmp_path):
    text = (SCENARIOS / "fig7.toml").read_text()
    assert "[plant]" not in text
    zeros = ("[plant]\nanswer_delay_samples = 0\nsample_delay_samples = 0\nbody_drag_quad_n_s2_m2 = [0.0, 0.0, 0.0]\n"
             "body_drag_lin_n_s_m = [0.0, 0.0, 0.0]\nrotor_drag_kd_n_s2_m = 0.0\nrotor_drag_kz_n_s2_m = 0.0\n")
    explicit = tmp_path / "fig7.toml"
    explicit.write_text(text.replace("[firmware.params]", zeros + "\n[firmware.params]", 1))
    fly_inprocess(SCENARIOS / "fig7.toml", str(tmp_path / "a.tlog"), progress_s=1000)
    fly_inprocess(explicit, str(tmp_path / "b.tlog"), progress_s=1000)
    assert (tmp_path / "a.tlog").read_bytes() == (tmp_path / "b.tlog").read_bytes()
    # and a drag does change it (the keys are read)
    explicit.write_text(text.replace("[firmware.params]", "[plant]\nanswer_delay_samples = 1\n\n[firmware.params]", 1))
    fly_inprocess(explicit, str(tmp_path / "c.tlog"), progress_s=1000)
    assert (tmp_path / "a.tlog").read_bytes() != (tmp_path / "c.tlog").read_bytes()


@pytest.mark.parametrize("delay", [2, 0])
def test_miac_flies_the_legs_with_drag_and_a_late_answer(delay, tmp_path):
    path = SCENARIOS / "delay2_drag.toml"
    if delay != 2:
        path = tmp_path / "delay.toml"
        path.write_text((SCENARIOS / "delay2_drag.toml").read_text().replace(
            "answer_delay_samples = 2", f"answer_delay_samples = {delay}"))
    log = tmp_path / "d.tlog"
    fly_inprocess(path, str(log), progress_s=1000)
    d = read_log(str(log))
    t, z = d.t, d["z_m"]
    assert abs(z[(t >= 5) & (t < 8)].mean() + 2.5) <= 0.1          # take-off to 2.5 m
    legs = (t >= 8) & (t < 28)
    assert np.abs(z[legs] + 2.5).max() <= 0.3                       # height held on the legs
    assert d["north_m"][legs].max() >= 13.5 and abs(d["north_m"][legs][-1]) <= 0.5
    assert np.degrees(np.abs(d["roll_rad"]).max()) <= 25 and np.degrees(np.abs(d["pitch_rad"]).max()) <= 25
    texts = [s.text for s in d.statustexts]
    assert "landed: auto-disarm" in texts and d["armed"][-1] == 0
    assert not any("fallback" in s for s in texts)
    for axis in ("roll", "pitch"):
        assert abs(d[f"{axis}_j_hat"][-1] / J_TRUE - 1) <= 0.15
