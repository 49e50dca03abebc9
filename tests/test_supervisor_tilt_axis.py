"""Supervisor verdicts and the flight controller's mode handling (pure, no processes)."""
import math

import pytest

from fc_firmware.vehicle.inner_loop import InnerLoop, Sample
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.control.supervisor import Supervisor


def test_supervisor_trips_only_after_the_trip_time():
    s = Supervisor(True, math.radians(10), 5)
    for _ in range(5):
        assert s.check(math.radians(12), True, True) is None
    assert "tracking error 12.0 deg" in s.check(math.radians(12), True, True)
    s.reset()
    assert s.check(0.0, True, False) == "non-finite gains or output"
    for _ in range(6):
        s.check(0.0, False, True, "bound")
    assert s.check(0.0, False, True, "bound") == "bound"
    assert Supervisor(False, 0.1, 0).check(1.0, False, False) is None


def hover_sample(k):
    return Sample(k * 10_000, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)


def test_apply_inertia_estimates_sets_design_parameters():
    p = make_param_table()
    p.update({"VEH_ARM_START": 1})
    fc = InnerLoop(p)
    fc.step(hover_sample(0))
    fc.roll.estimator.rls.theta[:] = [0.25 * 1e-4 / 0.06, 0.25 * 1e-4 / 0.06]      # J_hat = 0.03
    fc.roll.estimator.raw_inertia = fc.roll.estimator._inertia_of(fc.roll.estimator.rls.theta)
    jx, jy = fc.apply_inertia_estimates()
    assert jx == pytest.approx(0.03) and p["ATT_J_X"] == pytest.approx(0.03)
    assert p["ATT_J_Y"] == pytest.approx(1e-3)
    assert any("applied" in e for e in fc.take_events())
    fc.step(hover_sample(1))
    assert fc.roll.isc.gains.k_i == pytest.approx(0.03 * 1e-3 / (0.25 * 1e-4))   # fixed law redesigned


def test_freeze_parameter_freezes_both_estimators_in_flight():
    p = make_param_table()
    p.update({"VEH_ARM_START": 1, "MIAC_FREEZE": 1})
    fc = InnerLoop(p)
    assert fc.roll.estimator.frozen and fc.pitch.estimator.frozen
    p.set("MIAC_FREEZE", 0)
    fc.step(hover_sample(0))
    assert not fc.roll.estimator.frozen


def test_mode_request_clears_a_latched_fallback():
    p = make_param_table()
    p.update({"VEH_ARM_START": 1, "ATT_MODE": 2})
    fc = InnerLoop(p)
    fc.fallback = True
    assert fc.active_mode == 0
    p.set("ATT_MODE", 1)
    fc.step(hover_sample(0))
    assert fc.active_mode == 1 and not fc.fallback


def test_supervisor_trips_on_a_growing_oscillation_before_the_tilt_limit():
    """A tracking error oscillating with a growing amplitude crosses back under the limit every half
    period: the trip time is counted net, so it falls back while the error is still below 35 deg."""
    s = Supervisor(True, math.radians(10), 20)          # SUP_ERR_DEG 10, SUP_TRIP_S 0.2 at 100 Hz
    for k in range(2000):
        amp_deg = 5.0 * 1.002 ** k                       # 5 deg, growing ~22 %/s
        err = math.radians(amp_deg * math.sin(2 * math.pi * 2.0 * k * 0.01))   # 2 Hz
        if s.check(err, True, True) is not None:
            break
    else:
        pytest.fail("no fallback")
    assert amp_deg < 35.0
