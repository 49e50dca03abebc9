"""Paper Figs. 7 (MIAC) and 9 (MRAC) through the real processes, against the issue's numbers."""
import numpy as np
import pytest

from gcs_tools.logread import read_log

NEW_J = {"roll": 0.04, "pitch": 0.03}


def settled_within(t, j, target, t0, t1, rel=0.02):
    """First time in [t0, t1) after which j stays within rel of target until t1 (None if never)."""
    sel = (t >= t0) & (t < t1)
    ok = np.abs(j[sel] / target - 1.0) <= rel
    if ok.all():
        return t[sel][0]
    last_bad = np.where(~ok)[0][-1]
    return t[sel][last_bad + 1] if last_bad + 1 < ok.size else None


def edge_overshoots(d, axis, t0, t1):
    """Overshoot [%] of each square-wave edge in [t0, t1), relative to the 10 deg jump."""
    t, a, r = d.t, np.degrees(d[f"{axis}_rad"]), np.degrees(d[f"{axis}_ref_rad"])
    edges = [k for k in np.where(np.diff(r) != 0)[0] + 1 if t0 <= t[k] < t1 and k + 100 <= len(t)]
    assert edges, "no edges in the window"
    out = []
    for k in edges:
        step = r[k] - r[k - 1]
        out.append(((a[k:k + 100] - r[k]) * np.sign(step)).max() / abs(step) * 100.0)
    return np.array(out)


@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_fig7_miac_estimates_converge_and_track_the_load_change(flown, axis):
    d = read_log(flown("fig7"))
    t, j = d.t, d[f"{axis}_j_hat"]
    assert j[0] == pytest.approx(1e-3, rel=1e-6)         # b_hat(0): 10 % of the true inertia
    t_nominal = settled_within(t, j, 0.01, 0.0, 5.0)
    assert t_nominal is not None and t_nominal <= 3.0, f"{axis}: within 2 % of 0.01 only from {t_nominal}"
    t_new = settled_within(t, j, NEW_J[axis], 5.0, t[-1] + 1)
    assert t_new is not None and t_new <= 8.0, f"{axis}: within 2 % of {NEW_J[axis]} only from {t_new}"
    assert np.all(d[f"{axis}_mode"] == 1)              # MIAC all along (no fallback)
    ov = np.r_[edge_overshoots(d, axis, 3.0, 5.0), edge_overshoots(d, axis, 8.0, 12.0)]
    assert ov.max() <= 2.0, f"{axis}: MIAC edge overshoot {ov.max():.2f} %"


def test_fig7_fixed_controller_overshoots_after_the_load_change(flown):
    d = read_log(flown("fig7_fixed"))
    roll = edge_overshoots(d, "roll", 5.0, 12.0)      # Jx = 4 x design
    assert roll.min() >= 8.0, f"fixed roll overshoot {roll.min():.2f} %"
    # pitch sees 3 x its design inertia: between Fig. 5's 2x (no overshoot) and 4x
    pitch = edge_overshoots(d, "pitch", 5.0, 12.0)
    assert 3.0 <= pitch.min() and pitch.max() < roll.min()


@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_fig9_mrac_follows_its_reference_model(flown, axis):
    d = read_log(flown("fig9"))
    t = d.t
    err = np.degrees(np.abs(d[f"{axis}_rad"] - d[f"{axis}_xg_angle"]))
    assert err[(t >= 8) & (t < 10)].max() <= 0.3
    assert err[(t >= 18) & (t < 20)].max() <= 0.8
    assert err[(t >= 10) & (t < 12)].max() > err[(t >= 18) & (t < 20)].max()   # it adapted to the step
    assert np.all(d[f"{axis}_mode"] == 2)
    assert d[f"{axis}_mrac_k_angle"][-1] > d[f"{axis}_mrac_k_angle"][999]       # gains grew with the inertia
