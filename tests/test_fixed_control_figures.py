"""Paper Figs. 4 and 5 through the real processes (lockstep MAVLink), judged by the numbers the
shipped scenarios state in their [[expect]] tables (the issue's numbers, docs/figures.md)."""
import numpy as np
import pytest

from conftest import judge_shipped
from gcs_tools.logread import read_log


def test_fig4_recovery_and_disturbance_rejection(flown):
    log = flown("fig4")
    judge_shipped("fig4", log)      # recovery >= -15 deg, peak 3.7..4.4 deg, < 0.1 deg from 3 s, armed
    d = read_log(log)
    t = d.t
    assert t[0] == 0.0 and len(t) == 500
    for axis in ("roll", "pitch"):
        assert np.degrees(d[f"{axis}_rad"][0]) == pytest.approx(70.0, abs=1e-3)


@pytest.mark.parametrize("factor", [1, 2, 4])
def test_fig5_step_response_with_inertia_mismatch(flown, factor):
    log = flown(f"fig5_{factor}x")
    judge_shipped(f"fig5_{factor}x", log)       # overshoot <= 1 %, <= 3 %, 8..25 %; ends within 0.5 deg
    d = read_log(log)
    roll = np.degrees(d["roll_rad"])
    ref = np.degrees(d["roll_ref_rad"])
    assert ref.max() == pytest.approx(10.0, abs=1e-5)
    if factor == 4:
        # it oscillates: the error changes sign repeatedly after the step
        err = roll[d.t > 0.5] - 10.0
        assert np.count_nonzero(np.diff(np.sign(err[np.abs(err) > 0.05]))) >= 3


def test_other_sample_period_is_picked_up_by_the_firmware(tmp_path):
    """A 5 ms plant period: the firmware designs for it (VEH_PERIOD_US from the scenario) and flies."""
    from conftest import run_sitl
    f = tmp_path / "t5ms.toml"
    f.write_text('[scenario]\nduration_s = 3.0\n[plant]\nsample_period_us = 5000\n'
                 '[firmware.params]\nVEH_ARM_START = 1\nREF_MODE = 1\nREF_AXES = 1\nREF_AMP_DEG = 10.0\n'
                 'REF_START_S = 0.5\n')
    log = tmp_path / "t5ms.tlog"
    res = run_sitl(f, log)
    assert res.returncode == 0, res.stderr
    assert "differs from VEH_PERIOD_US" not in res.stderr
    d = read_log(log)
    assert np.all(np.diff(d.time_us) == 5000)
    roll = np.degrees(d["roll_rad"])
    assert (roll.max() - 10.0) / 10.0 * 100.0 <= 1.0 and abs(roll[-1] - 10.0) < 0.01
    # the same poles per sample: 90 % rise after the same number of samples as the closed loop
    # A - bK of the discrete model (17) at T = 5 ms predicts (computed here with numpy)
    T, L, J, p = 0.005, 0.25, 0.01, 0.9
    g = J / (L * T * T)
    K = np.array([g * (5 - 9 * p + 3 * p * p + p ** 3) / 2, g * T * (7 - 3 * p - 3 * p * p - p ** 3) / 4,
                  -g * (1 - p) ** 3])
    A = np.array([[1, T, 0], [0, 1, 0], [-1, 0, 1.0]])
    b = np.array([T * T * L / (2 * J), T * L / J, 0.0])
    x, n90 = np.zeros(3), None
    for k in range(2000):
        if n90 is None and np.degrees(x[0]) >= 9.0:
            n90 = k
        x = (A - np.outer(b, K)) @ x + np.array([0, 0, np.radians(10)])
    k90 = int(np.argmax(roll >= 9.0)) - int(np.argmax(d.t >= 0.5))
    assert abs(k90 - n90) <= 1, f"90 % after {k90} samples, linear model {n90}"
