"""Quad-X airframes and motor lag in closed loop, lockstep (the in-process engine): attitude steps, MIAC's
inertia estimate with lagging motors, MRAC on the X, and loop rates other than 100 Hz."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import SCENARIOS, judge_shipped
from gcs_tools.engine import fly_inprocess
from gcs_tools.logread import read_log


def fly(tmp_path, name: str, text: str | None = None, *params: str):
    """Fly a shipped scenario (``text`` None) or the scenario ``text``, in process; its log."""
    path = SCENARIOS / f"{name}.toml"
    if text is not None:
        path = tmp_path / f"{name}.toml"
        path.write_text(text)
    log = tmp_path / f"{name}.tlog"
    fly_inprocess(path, str(log), params=params, progress_s=1000)
    return read_log(log)


def step_metrics(d, axis: str, t_step: float, amp_deg: float) -> tuple[float, float]:
    """(overshoot %, 2 % settling time s) of a step of ``amp_deg`` at ``t_step``."""
    x = np.degrees(d[f"{axis}_rad"])
    after = d.t >= t_step
    outside = np.nonzero(np.abs(x[after] - amp_deg) > 0.02 * amp_deg)[0]
    return (x[after].max() - amp_deg) / amp_deg * 100.0, (d.t[after][outside[-1]] - t_step) if len(outside) else 0.0


STEP = """[scenario]
duration_s = 3.0
[plant]
{plant}
[firmware.params]
VEH_ARM_START = 1
REF_MODE = 1
REF_AXES = {axes}
REF_AMP_DEG = 10.0
REF_START_S = 0.5
{params}
"""

SQUARE = """[scenario]
duration_s = {duration}
[plant]
{plant}
[firmware.params]
VEH_ARM_START = 1
ATT_MODE = {mode}
REF_MODE = 2
REF_AMP_DEG = 5.0
REF_PERIOD_S = 2.0
{params}
"""


@pytest.mark.parametrize("axis, axes", [("roll", 1), ("pitch", 2)])
def test_quad_x_10_deg_step_with_the_design_inertia(tmp_path, axis, axes):
    d = fly(tmp_path, f"x250_{axis}", STEP.format(plant='airframe = "x250"', axes=axes, params=""))
    over, settle = step_metrics(d, axis, 0.5, 10.0)
    other = "pitch" if axis == "roll" else "roll"
    print(f"x250 {axis}: 10 deg step overshoot {over:.3f} %, settling (2 %) {settle:.2f} s")
    assert over <= 1.0 and settle <= 0.8
    assert np.degrees(np.abs(d[f"{other}_rad"])).max() < 0.05      # the X's axes do not couple
    assert abs(np.degrees(d[f"{axis}_rad"][-1]) - 10.0) < 0.01


def test_shipped_quad_x_scenarios_meet_their_expectations(tmp_path):
    for name in ("x250_step", "x250_4x_miac", "rotorpy_x_fig7", "x250_step_250hz"):
        log = tmp_path / f"{name}.tlog"
        fly_inprocess(SCENARIOS / f"{name}.toml", str(log), progress_s=1000)
        judge_shipped(name, log)


def test_miac_is_unbiased_with_a_50_ms_motor_lag(tmp_path):
    """RotorPy's quad-X (tau = 50 ms): with the lag in the regression J_hat ends within 5 % (measured:
    0.1 %); the paper's regression (MOT_TAU_S = 0) reads the lag as inertia."""
    text = SQUARE.format(duration=8.0, plant='airframe = "rotorpy_x"', mode=1, params="")
    modelled = fly(tmp_path, "lag_modelled", text)
    ignored = fly(tmp_path, "lag_ignored", text, "MOT_TAU_S=0")
    for axis in ("roll", "pitch"):
        j_ok, j_biased = modelled[f"{axis}_j_hat"][-1], ignored[f"{axis}_j_hat"][-1]
        print(f"tau 50 ms, {axis}: J_hat {j_ok:.5f} with the lag modelled, {j_biased:.5f} without (true 0.025)")
        assert abs(j_ok / 0.025 - 1.0) < 0.05
        assert j_biased / 0.025 - 1.0 > 0.2


def test_paper_plus_with_a_20_ms_motor_lag(tmp_path):
    """The paper's vehicle behind a 20 ms lag: the fixed law (designed without it) still settles; MIAC
    with MOT_TAU_S = 0.02 finds J within 5 %."""
    d = fly(tmp_path, "plus_lag_fixed", STEP.format(plant="motor_tau_s = 0.02", axes=1, params=""))
    over, settle = step_metrics(d, "roll", 0.5, 10.0)
    print(f"paper_plus, tau 20 ms, fixed law: 10 deg step overshoot {over:.3f} %, settling {settle:.2f} s")
    assert over <= 5.0 and settle <= 1.0 and abs(np.degrees(d["roll_rad"][-1]) - 10.0) < 0.05
    d = fly(tmp_path, "plus_lag_miac", SQUARE.format(duration=8.0, plant="motor_tau_s = 0.02", mode=1,
                                                      params="MOT_TAU_S = 0.02"))
    for axis in ("roll", "pitch"):
        j = d[f"{axis}_j_hat"][-1]
        print(f"paper_plus, tau 20 ms, MIAC: {axis} J_hat {j:.5f} (true 0.01)")
        assert abs(j / 0.01 - 1.0) < 0.05
    assert set(d["roll_mode"]) == {1.0}


def test_mrac_flies_the_quad_x(tmp_path):
    """MRAC (the paper's law and reference model) on the X geometry, from k(0) = 0: after self-tuning it
    follows its reference model within 0.1 deg, with the gains of J/L of the X."""
    d = fly(tmp_path, "x250_mrac", SQUARE.format(duration=12.0, plant='airframe = "x250"\nmotor_tau_s = 0.0',
                                                  mode=2, params=""))
    late = d.t > 8.0
    for axis in ("roll", "pitch"):
        model_err = np.degrees(np.abs(d[f"{axis}_rad"] - d[f"{axis}_xg_angle"]))[late].max()
        print(f"x250 MRAC {axis}: |phi - phi_g| <= {model_err:.3f} deg over 8..12 s, "
              f"k_angle {d[f'{axis}_mrac_k_angle'][-1]:.3f} (ideal {3e-3 / 0.125 * 100:.3f})")
        assert model_err < 0.1
        assert d[f"{axis}_mrac_k_angle"][-1] == pytest.approx(3e-3 / 0.125 * 100.0, rel=0.2)   # (J/L) w^2
    assert set(d["roll_mode"]) == {2.0}


def test_250_hz_loop_is_the_100_hz_loop_in_continuous_time(tmp_path):
    """VEH_DESIGN_T_US = 10000 at VEH_PERIOD_US = 4000: the poles stated for 10 ms mapped to 4 ms
    (0.9 -> 0.9^0.4); the step response matches the 100 Hz one within 0.2 deg at every 100 Hz sample,
    and MIAC with the lag finds J within 5 % at 250 Hz."""
    d100 = fly(tmp_path, "x250_step")
    d250 = fly(tmp_path, "x250_step_250hz")
    assert np.all(np.diff(d250.time_us) == 4000)
    diff = np.degrees(np.abs(np.interp(d100.t, d250.t, d250["roll_rad"]) - d100["roll_rad"])).max()
    over, settle = step_metrics(d250, "roll", 0.5, 10.0)
    print(f"x250 at 250 Hz: overshoot {over:.3f} %, settling {settle:.2f} s, max difference to 100 Hz {diff:.3f} deg")
    assert diff < 0.2 and over <= 1.0
    raw = fly(tmp_path, "x250_raw_250", STEP.format(plant='airframe = "x250"\nsample_period_us = 4000', axes=1,
                                                   params=""))
    _, settle_raw = step_metrics(raw, "roll", 0.5, 10.0)
    assert settle_raw < 0.6 * settle          # the same poles per sample are a 2.5 x faster loop
    d = fly(tmp_path, "rp_250", SQUARE.format(duration=8.0, plant='airframe = "rotorpy_x"\nsample_period_us = 4000',
                                              mode=1, params="VEH_DESIGN_T_US = 10000"))
    for axis in ("roll", "pitch"):
        j = d[f"{axis}_j_hat"][-1]
        print(f"rotorpy_x at 250 Hz, MIAC: {axis} J_hat {j:.5f} (true 0.025)")
        assert abs(j / 0.025 - 1.0) < 0.05
