"""An ordinary user flight on RotorPy 3.0.0's PX4Multirotor, started as RotorPy's users start it
(its quad-X preset at rest on its ground, ground contact and aerodynamics on, its own integrator
and stepping), with the firmware in lockstep in this process (gcs_tools.rotorpy_peer.fly_lockstep:
deterministic): arm, take-off to 2.5 m, 14 m out and back, land and disarm, MIAC with the rates
from RotorPy's gyro. Flown with every answer consumed in time, and consumed 2 samples late (as
RotorPy consumes them once slow firmware iterations have put it behind: it never catches up).

The firmware's side is delay2_drag's (its airframe, parameters and schedule; its [plant] is this
project's plant and not used here). Skipped if rotorpy is not installed:
``python3 -m pip install --no-deps 'rotorpy==3.0.0'``.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import SCENARIOS

pytest.importorskip("rotorpy", reason="rotorpy not installed: python3 -m pip install --no-deps 'rotorpy==3.0.0'")

from gcs_tools.rotorpy_peer import fly_lockstep  # noqa: E402

DURATION_S = 40.0       # land commanded at 28 s; on RotorPy's ground the land detector disarms at ~38.3 s
STEPS = round(DURATION_S / 0.01)


@pytest.fixture(scope="module")
def j_true() -> tuple[float, float]:
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params
    return quad_params["Ixx"], quad_params["Iyy"]


@pytest.mark.parametrize("delay", [0, 2])
def test_user_flight_on_rotorpy_from_the_ground(delay, j_true):
    f = fly_lockstep(SCENARIOS / "delay2_drag.toml", DURATION_S, answer_delay_samples=delay)
    d, t = f.data, f.data.t
    print(f"rotorpy, answers {delay} samples late: {f.steps} steps in {f.wall_s:.1f} s wall")
    # RotorPy got an answer every step but the first ``delay`` (motors stopped, on the ground), each that late
    assert (f.steps, f.unanswered, f.stale) == (STEPS, delay, STEPS - delay if delay else 0)
    z = d["z_m"]
    take_off = z[(t >= 5) & (t < 8)].mean()
    legs = (t >= 8) & (t < 28)
    north = d["north_m"][legs]
    tilt = np.degrees(max(np.abs(d["roll_rad"]).max(), np.abs(d["pitch_rad"]).max()))
    texts = [s.text for s in d.statustexts]
    j_hat = d["roll_j_hat"][-1], d["pitch_j_hat"][-1]
    print(f"take-off {-take_off:.3f} m, legs {-z[legs].max():.3f}..{-z[legs].min():.3f} m, north max "
          f"{north.max():.2f} m, back {north[-1]:+.2f} m, tilt {tilt:.1f} deg, J_hat {j_hat[0]:.5f} {j_hat[1]:.5f}, "
          f"RotorPy at the end {np.round(f.final_state['x'], 3)}")
    assert abs(take_off + 2.5) <= 0.1                          # took off to 2.5 m +- 0.1 m
    assert np.abs(z[legs] + 2.5).max() <= 0.3                  # the height held within 0.3 m on the legs
    assert north.max() >= 13.5 and abs(north[-1]) <= 0.5       # both 14 m legs flown
    assert tilt <= 25.0
    assert "landed: auto-disarm" in texts and d["armed"][-1] == 0
    assert f.final_state["x"][2] <= 0.01                       # on RotorPy's ground (ENU z up)
    assert not any("fallback" in s for s in texts) and not d["fallback"].any()
    for j, truth in zip(j_hat, j_true):
        assert abs(j / truth - 1.0) <= 0.15
