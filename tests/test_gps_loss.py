"""A GPS loss in the air with the onboard estimator (EST_SOURCE 1), lockstep flights in process.

GPS is switched off by failure injection in hover at 5 m. The position dead-reckons for
EKF2_NOAID_TOUT, then the estimate failsafe follows PX4's mode fallback:

* in HOLD, nobody on the sticks, the plant without drag (the accelerometer reads "level" whatever
  the tilt, so nothing observes the tilt): AUTO.LAND without horizontal control, touchdown,
  disarm, within the drift the tilt allows, the safety monitor passing;
* in POSCTL with centred MANUAL_CONTROL sticks, on a plant with RotorPy's drag: ALTCTL, the
  height held, the speed decaying under drag to the speed the tilt error allows, and the tilt
  estimate on the accelerometer within 2 degrees of the truth.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as M

from conftest import assert_safe
from fc_firmware.commander.modes import MODE_ALTCTL, MODE_LAND, MODE_POSCTL, px4_custom_mode
from fc_firmware.parameters.param_table import make_param_table
from gcs_tools.engine import NO_PROGRESS_S, InProcessFlight, MemoryLog
from gcs_tools.logread import FlightData
from mission_gcs import Gcs
from simlink.airframe import AIRFRAMES
from simlink.gravity import GRAVITY_M_S2

P = make_param_table()
LOSS_AT_S = 10.0
HEIGHT_M = 5.0
TILT_ERROR_MAX_DEG = 2.0          # the tilt estimate on the accelerometer, drag plant
LEVELLED_S = 2.0                  # ALTCTL has levelled the estimate from the tilt POSCTL flew this long after the fallback
BODY_DRAG_N_S2_M2 = 1e-2          # RotorPy's px4_sihsim_quadx c_D (sitl_plant/scenarios/delay2_drag.toml)
ROTOR_KD_N_S2_M = 1.19e-4         # RotorPy's hummingbird k_d
DRAG_PLANT = f"""airframe = "rotorpy_x"
body_drag_quad_n_s2_m2 = [{BODY_DRAG_N_S2_M2}, {BODY_DRAG_N_S2_M2}, {BODY_DRAG_N_S2_M2}]
rotor_drag_kd_n_s2_m = {ROTOR_KD_N_S2_M}
"""
# an accelerometer bias is not observable without GPS (with GPS the tilt hand-over absorbs it as tilt,
# on the accelerometer alone it tilts the estimate by bias / g): the drag flight's accelerometer has
# none, so its tilt error is the estimator's, not the sensor's
NO_ACCEL_BIAS = "[sensors.imu]\naccel_turn_on_bias_sigma_m_s2 = 0.0\n"
FLIGHT = """[scenario]
name = "{name}"
duration_s = {duration}
seed = 2
[plant]
ground_z_m = 0.0
{plant}
{sensors}
[firmware.params]
EST_SOURCE = 1
EKF2_GPS_DELAY = 120
SYS_FAILURE_EN = 1
{params}
[[firmware.schedule]]
t_s = 1.0
command = "arm"
[[firmware.schedule]]
t_s = 2.0
command = "takeoff"
altitude_m = {height}
[[firmware.schedule]]
t_s = {loss}
command = "inject_failure"
unit = "gps"
failure = "off"
"""


def fly(tmp_path: Path, name: str, duration_s: float, plant: str = "", sensors: str = "", params: str = "",
        posctl_at_s: float | None = None) -> tuple[Path, FlightData]:
    """Fly the GPS loss; with ``posctl_at_s``, a ground station sends centred MANUAL_CONTROL sticks
    at 20 Hz from the start and asks for POSCTL at that time (SET_MODE)."""
    path = tmp_path / f"{name}.toml"
    path.write_text(FLIGHT.format(name=name, duration=duration_s, plant=plant, sensors=sensors, params=params,
                                  height=HEIGHT_M, loss=LOSS_AT_S))
    flight = InProcessFlight(path, "", (), None, progress_s=NO_PROGRESS_S)
    memory = MemoryLog()
    flight.fw.flog = memory
    gcs = Gcs(flight.fw.gcs)
    period_us = flight.scenario.sample_period_us
    try:
        while not flight.done:
            now = gcs.now_us = flight.sim.time_us
            if posctl_at_s is not None:
                if now % 50_000 < period_us:
                    gcs.send(M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))     # centred, throttle mid
                if abs(now - posctl_at_s * 1e6) < period_us / 2:
                    gcs.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                        px4_custom_mode(MODE_POSCTL)))
            flight.command(flight.firmware(flight.sample()))
            flight.step()
    finally:
        flight.fw.close()
    return path, memory.data()


def text_s(d: FlightData, needle: str) -> float:
    return next(m.time_us / 1e6 for m in d.statustexts if needle in m.text)


def at(d: FlightData, t_s: float) -> int:
    return int(np.searchsorted(d.t, t_s - 1e-9))


def true_tilt_deg(d: FlightData) -> np.ndarray:
    return np.degrees(np.arccos(np.cos(d["roll_true_rad"]) * np.cos(d["pitch_true_rad"])))


def _thrust_axis(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """The body z axis in NED (R's third column)."""
    return np.stack([np.cos(yaw) * np.sin(pitch) * np.cos(roll) + np.sin(yaw) * np.sin(roll),
                     np.sin(yaw) * np.sin(pitch) * np.cos(roll) - np.cos(yaw) * np.sin(roll),
                     np.cos(pitch) * np.cos(roll)], axis=-1)


def tilt_error_deg(d: FlightData) -> np.ndarray:
    """The angle between the true and the estimated thrust axis."""
    true = _thrust_axis(d["roll_true_rad"], d["pitch_true_rad"], d["yaw_true_rad"])
    est = _thrust_axis(d["roll_est_rad"], d["pitch_est_rad"], d["yaw_est_rad"])
    return np.degrees(np.arccos(np.clip((true * est).sum(axis=-1), -1.0, 1.0)))


def distance_from_m(d: FlightData, k: int) -> np.ndarray:
    n, e = d["north_true_m"], d["east_true_m"]
    return np.hypot(n - n[k], e - e[k])


def test_gps_lost_in_hold_without_sticks_lands_and_disarms_near_the_loss(tmp_path):
    """No drag: nothing observes the tilt once GPS is gone, so the vehicle drifts; the fallback
    must bring it down. Bound: from the loss to the touchdown (T) the vehicle has its speed at the
    loss (v0) and accelerates at most g tan(tilt error) (no drag; a tilt error of at most
    TILT_ERROR_MAX_DEG; LAND commands level):
    d <= v0 T + g tan(2 deg) T^2 / 2. The old fallback (ALTCTL, level, nobody on the sticks)
    accelerated away without end (262 m at 40 s)."""
    path, d = fly(tmp_path, "gps_loss_land", 32.0)
    k = at(d, LOSS_AT_S)
    assert -d["down_true_m"][k] > HEIGHT_M - 0.3                                   # lost at 5 m, in hover
    lost = text_s(d, "position estimate lost: failsafe AUTO.LAND")
    assert lost <= LOSS_AT_S + P["EKF2_NOAID_TOUT"] * 1e-6 + 0.5
    j = at(d, lost + 0.05)
    air = -d["down_true_m"] > 0.3
    assert np.all(d["nav_state"][j:][air[j:]] == MODE_LAND)                      # LAND until the touchdown
    # without a horizontal position LAND commands level (PX4's Descend: zero horizontal acceleration), not
    # the velocity loop on a dead-reckoned velocity nor the trim its integrator learnt against the GPS
    ref = np.degrees(np.hypot(d["roll_ref_rad"], d["pitch_ref_rad"]))
    assert ref[j:][air[j:]].max() < 0.01
    assert "landed: auto-disarm" in [m.text for m in d.statustexts]
    assert d["armed"][-1] == 0.0 and -d["down_true_m"][-1] < 0.05
    touchdown_s = d.t[np.flatnonzero((d.t > lost) & ~air)[0]]
    span_s = touchdown_s - LOSS_AT_S
    v0 = math.hypot(d["vn_true_m_s"][k], d["ve_true_m_s"][k])
    bound_m = v0 * span_s + 0.5 * GRAVITY_M_S2 * math.tan(math.radians(TILT_ERROR_MAX_DEG)) * span_s ** 2
    assert distance_from_m(d, k)[k:].max() <= bound_m
    assert true_tilt_deg(d)[k:][air[k:]].max() <= P["MPC_TILTMAX_AIR"]
    assert_safe(path, d)


def drag_time_constant_s() -> float:
    """m / (k_d x the rotor speeds' sum in hover): the linear drag's speed decay (the quadratic only adds to it)."""
    af = AIRFRAMES["rotorpy_x"]
    omega_sum = 4.0 * math.sqrt(af.mass_kg * GRAVITY_M_S2 / (4.0 * af.thrust_b_ns2))
    return af.mass_kg / (ROTOR_KD_N_S2_M * omega_sum)


def test_gps_lost_in_posctl_with_sticks_falls_back_to_altctl_and_drag_bounds_the_speed(tmp_path):
    """With drag the accelerometer sees the tilt in steady flight. ALTCTL holds the estimate level,
    so the true tilt is the tilt error (at most TILT_ERROR_MAX_DEG, asserted): the speed decays
    once levelled (LEVELLED_S after the fallback) towards the terminal speed of that tilt
    with the linear drag's time constant: dv/dt <= g tan(tilt error) - v / tau (the quadratic body drag
    only adds to the deceleration), so v(t) <= v_t + (v1 - v_t) exp(-(t - t1) / tau) with
    v_t = g tan(tilt error) tau."""
    path, d = fly(tmp_path, "gps_loss_altctl", 30.0, DRAG_PLANT, NO_ACCEL_BIAS, "ATT_MODE = 1", posctl_at_s=8.0)
    assert d["nav_state"][at(d, LOSS_AT_S)] == MODE_POSCTL
    lost = text_s(d, "position estimate lost: failsafe ALTCTL")
    j = at(d, lost + 0.05)
    assert np.all(d["nav_state"][j:] == MODE_ALTCTL) and d["armed"][-1] == 1.0   # ALTCTL holds, on the sticks
    height = -d["down_true_m"][j:]
    assert np.abs(height - HEIGHT_M).max() < 0.5
    k = at(d, LOSS_AT_S)
    on_accel = slice(at(d, LOSS_AT_S + 1.0), None)      # the tilt from the accelerometer (GPS velocity stopped)
    assert tilt_error_deg(d)[on_accel].max() <= TILT_ERROR_MAX_DEG
    speed = np.hypot(d["vn_true_m_s"], d["ve_true_m_s"])
    i1 = at(d, lost + LEVELLED_S)
    t1 = d.t[i1]
    est_tilt = np.degrees(np.arccos(np.cos(d["roll_est_rad"]) * np.cos(d["pitch_est_rad"])))
    assert est_tilt[i1:].max() < 0.2                         # ALTCTL, centred sticks: the estimate held level
    tau = drag_time_constant_s()
    v_t = GRAVITY_M_S2 * math.tan(math.radians(TILT_ERROR_MAX_DEG)) * tau     # the linear drag's terminal speed
    v1 = max(speed[i1], v_t)
    bound = v_t + (v1 - v_t) * np.exp(-(d.t[i1:] - t1) / tau)
    over = np.flatnonzero(speed[i1:] > bound)
    assert over.size == 0, [(round(d.t[i1 + i], 2), round(speed[i1 + i], 3), round(bound[i], 3)) for i in over[::50]]
    assert true_tilt_deg(d)[k:].max() <= P["MPC_TILTMAX_AIR"]
    assert_safe(path, d)
