"""Paper Figs. 4 and 5 through the real processes (lockstep MAVLink), checked against the issue's numbers."""
import numpy as np
import pytest

from gcs_tools.logread import read_log


def test_fig4_recovery_and_disturbance_rejection(flown):
    d = read_log(flown("fig4"))
    t = d.t
    assert t[0] == 0.0 and len(t) == 500
    for axis in ("roll", "pitch"):
        a = np.degrees(d[f"{axis}_rad"])
        assert a[0] == pytest.approx(70.0, abs=1e-3)
        recovery = a[t < 1.2]
        assert recovery.min() > -15.0, f"{axis} overshoots to {recovery.min():.2f} deg"
        after = a[t >= 1.2]
        peak = after.max()
        assert 3.7 <= peak <= 4.4, f"{axis} disturbance peak {peak:.3f} deg"
        assert np.abs(a[t >= 3.0]).max() < 0.1
    assert any("armed" in text for _, text in d.events)


@pytest.mark.parametrize("factor,lo,hi", [(1, None, 1.0), (2, None, 3.0), (4, 8.0, 25.0)])
def test_fig5_step_response_with_inertia_mismatch(flown, factor, lo, hi):
    d = read_log(flown(f"fig5_{factor}x"))
    roll = np.degrees(d["roll_rad"])
    ref = np.degrees(d["roll_ref_rad"])
    assert ref.max() == pytest.approx(10.0, abs=1e-5)
    overshoot = (roll.max() - 10.0) / 10.0 * 100.0
    assert overshoot <= hi, f"{factor}x: overshoot {overshoot:.2f} %"
    if lo is not None:
        assert overshoot >= lo, f"{factor}x: overshoot {overshoot:.2f} %"
        # it oscillates: the error changes sign repeatedly after the step
        err = roll[d.t > 0.5] - 10.0
        assert np.count_nonzero(np.diff(np.sign(err[np.abs(err) > 0.05]))) >= 3
    assert abs(roll[-1] - 10.0) < 0.5
