"""Paper Figs. 7 (MIAC) and 9 (MRAC) through the real processes, judged by the numbers the shipped
scenarios state in their [[expect]] tables (the issue's numbers, docs/figures.md)."""
import numpy as np
import pytest

from conftest import judge_shipped
from gcs_tools.logread import read_log


def test_fig7_miac_estimates_converge_and_track_the_load_change(flown):
    log = flown("fig7")
    # J_hat within 2 % of 0.01 <= 3 s, of the new inertia <= 3 s after the step; edges overshoot
    # <= 2 % after convergence; MIAC all along, no fallback
    judge_shipped("fig7", log)
    d = read_log(log)
    for axis in ("roll", "pitch"):
        assert d[f"{axis}_j_hat"][0] == pytest.approx(1e-3, rel=1e-6)    # b_hat(0): 10 % of the true inertia


def test_fig7_fixed_controller_overshoots_after_the_load_change(flown):
    # roll (Jx = 4 x design) every edge >= 8 %; pitch (3 x) between 3 % and that floor
    judge_shipped("fig7_fixed", flown("fig7_fixed"))


@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_fig9_mrac_follows_its_reference_model(flown, axis):
    log = flown("fig9")
    judge_shipped("fig9", log)       # |phi - phi_g| <= 0.3 deg over 8..10 s, <= 0.8 deg over 18..20 s; MRAC
    d = read_log(log)
    t = d.t
    err = np.degrees(np.abs(d[f"{axis}_rad"] - d[f"{axis}_xg_angle"]))
    assert err[(t >= 10) & (t < 12)].max() > err[(t >= 18) & (t < 20)].max()   # it adapted to the step
    assert d[f"{axis}_mrac_k_angle"][-1] > d[f"{axis}_mrac_k_angle"][999]       # gains grew with the inertia
