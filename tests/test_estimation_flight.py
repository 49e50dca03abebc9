"""The estimation accuracy requirements in closed loop: the firmware flying on its onboard estimate (EST_SOURCE 1) in
the plant, with the plant's own sensor models, judged against the plant's truth.

Flights are lockstep in the in-process engine (the same log, byte for byte, as two processes: one
two-process flight here shows it, tests/test_engine.py does it for every shipped scenario). Each
number is computed from the log with numpy against the truth columns (``*_true``: the plant's
HIL_STATE_QUATERNION), independently of the ``[[expect]]`` engine, which judges the same flights too.

* accuracy: attitude over the Fig. 7 square waves, height, horizontal position (0.5 m GPS noise)
  and velocity in hover and on goto legs, a 0.02 rad/s gyro bias step learnt;
* the figures on the estimate against the same figures on the truth (fig4 ... fig9);
* each sensor fault event: detected and reported (STATUSTEXT, counters) within 0.5 s, the
  documented failsafe taken, no exception, the log complete;
* bad sensor input (NaN, inf, absurd values, time going backwards in HIL_SENSOR and HIL_GPS) sent
  by a stand-in plant to a real firmware process: refused, counted, never fused, the vehicle sane.
"""
from __future__ import annotations

import contextlib
import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from conftest import ROOT, SCENARIOS, ensure_stopped, judge_shipped, run_sitl
from fc_firmware.commander.commander import MODE_HOLD, MODE_LAND
from fc_firmware.commander.modes import MODE_DESCEND
from fc_firmware.vehicle.inner_loop import GRAVITY_M_S2
from fc_firmware.parameters.param_table import make_param_table
from gcs_tools.engine import fly_inprocess
from gcs_tools.logread import FlightData, read_log
from simlink.framing import MavStream
from simlink.geo import PX4_SITL_HOME, to_global
from sitl_plant import atmosphere

PERIOD_US = 10_000
EST_SCENARIOS = ("fig4_est", "fig5_1x_est", "fig5_2x_est", "fig5_4x_est", "fig7_est", "fig9_est", "est_hover",
                 "est_goto")


def wrap(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2.0 * np.pi) - np.pi


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def window(d: FlightData, t0: float, t1: float) -> np.ndarray:
    return (d.t >= t0) & (d.t < t1)


def at(d: FlightData, t: float) -> int:
    return int(np.searchsorted(d.t, t - 1e-9))


@pytest.fixture(scope="module")
def fly(tmp_path_factory):
    """Fly a shipped scenario name or a scenario text in the in-process engine once; its log, read."""
    base = tmp_path_factory.mktemp("est_flights")
    cache: dict[str, tuple[FlightData, str]] = {}

    def run(name: str, text: str | None = None) -> FlightData:
        if name not in cache:
            path = SCENARIOS / f"{name}.toml"
            if text is not None:
                path = base / f"{name}.toml"
                path.write_text(text)
            log = str(base / f"{name}.tlog")
            fly_inprocess(path, log, progress_s=1e9)
            cache[name] = (read_log(log), log)
        return cache[name][0]

    run.logs = cache                                  # type: ignore[attr-defined]
    return run


def assert_complete(d: FlightData, duration_s: float) -> None:
    """Every sample from 0 to the end in the log, every array of the same length, the estimate's too."""
    n = round(duration_s * 1e6 / PERIOD_US)
    assert len(d.time_us) == n and d.time_us[0] == 0 and np.all(np.diff(d.time_us) == PERIOD_US)
    assert len(d["roll_est_rad"]) == n and len(d["north_m"]) == n


# ------------------------------------------------------------------ accuracy against the truth

def test_attitude_over_the_fig7_square_waves_within_0p3_deg_rms_and_1_deg_max(fly):
    d = fly("fig7_est")
    for axis in ("roll", "pitch"):
        e = np.degrees(wrap(d[f"{axis}_est_rad"] - d[f"{axis}_true_rad"]))
        assert rms(e) <= 0.3 and np.abs(e).max() <= 1.0, (axis, rms(e), np.abs(e).max())
    # the body rates the controllers get: gyro less the estimated bias, against the true rates
    for axis in ("p", "q", "r"):
        assert rms(d[f"{axis}_est_rad_s"] - d[f"{axis}_true_rad_s"]) <= 0.005
    assert d["att_valid"].min() == 1.0
    judge_shipped("fig7_est", fly.logs["fig7_est"][1])


def test_hover_height_position_and_velocity_and_a_gyro_bias_step_learnt(fly):
    """60 s in HOLD: height RMS <= 0.1 m, horizontal position RMS <= 0.3 m with 0.5 m GPS noise,
    velocity RMS <= 0.1 m/s per axis; then 0.02 rad/s on every gyro axis, each estimated within
    0.002 rad/s in <= 30 s and from then on."""
    d = fly("est_hover")
    hold = window(d, 10.0, 70.0)
    assert np.all(d["nav_state"][hold] == MODE_HOLD)
    err = {c: d[f"{c}_est_m"][hold] - d[f"{c}_true_m"][hold] for c in ("north", "east", "down")}
    assert rms(err["down"]) <= 0.1
    assert rms(np.hypot(err["north"], err["east"])) <= 0.3
    for c in ("vn", "ve", "vd"):
        assert rms(d[f"{c}_est_m_s"][hold] - d[f"{c}_true_m_s"][hold]) <= 0.1, c
    step = at(d, 70.0)
    for axis in "xyz":
        b = d[f"gyro_bias_{axis}_rad_s"]
        assert abs(b[step - 1]) < 0.002                           # before the step: no bias to speak of
        outside = np.nonzero(np.abs(b[step:] - 0.02) > 0.002)[0]
        converged_s = (outside[-1] + 1) * PERIOD_US / 1e6 if len(outside) else 0.0
        assert converged_s <= 30.0, (axis, converged_s)
    assert_complete(d, 110.0)
    judge_shipped("est_hover", fly.logs["est_hover"][1])


def test_goto_legs_position_within_0p3_m_rms_with_0p5_m_gps_noise_then_landed(fly):
    d = fly("est_goto")
    legs = window(d, 5.0, 65.0)
    speed = np.hypot(d["vn_true_m_s"][legs], d["ve_true_m_s"][legs])
    assert speed.max() > 3.0                                     # the legs do move
    horiz = np.hypot(d["north_est_m"][legs] - d["north_true_m"][legs], d["east_est_m"][legs] - d["east_true_m"][legs])
    assert rms(horiz) <= 0.3
    assert rms(d["down_est_m"][legs] - d["down_true_m"][legs]) <= 0.1
    for c in ("vn", "ve", "vd"):
        assert rms(d[f"{c}_est_m_s"][legs] - d[f"{c}_true_m_s"][legs]) <= 0.1, c
    # landed by the land detector on the estimate, disarmed, on the ground
    assert any(s.text == "landed: auto-disarm" for s in d.statustexts)
    assert d["armed"][-1] == 0.0 and abs(d["down_true_m"][-1]) < 0.01
    judge_shipped("est_goto", fly.logs["est_goto"][1])


# ------------------------------------------------------------------ the figures: estimate vs truth

@pytest.mark.parametrize("name", ["fig5_1x_est", "fig5_2x_est", "fig5_4x_est", "fig7_est", "fig9_est"])
def test_a_figure_started_in_the_air_on_the_estimate_starts_its_height_loop_at_hover_thrust(fly, name):
    """The first second: the paper's height loop commands within 25 % of the weight (its start is
    bumpless from the first height, and that height, aligned before the start, is not one barometer
    sample 9 cm off), and the height estimate stays within 3 cm of the truth."""
    d = fly(name)
    first = window(d, 0.0, 1.0)
    hover_n = make_param_table()["VEH_MASS"] * GRAVITY_M_S2     # the scenarios keep the default mass
    thrust = d["u1_n"][first] / hover_n
    assert thrust.min() >= 0.75 and thrust.max() <= 1.25, (thrust.min(), thrust.max())
    err = np.abs(d["down_est_m"][first] - d["down_true_m"][first])
    assert err.max() <= 0.03, err.max()


def overshoot_pct(x_deg: np.ndarray, target_deg: float) -> float:
    return (x_deg.max() - target_deg) / target_deg * 100.0


def test_fig4_peak_within_1_deg_of_the_truth_based_figure(fly):
    est, truth = fly("fig4_est"), fly("fig4")
    after = window(est, 1.2, 5.0)
    for axis in ("roll", "pitch"):
        peak_est = np.degrees(est[f"{axis}_true_rad"][after].max())
        peak_truth = np.degrees(truth[f"{axis}_rad"][after].max())
        assert abs(peak_est - peak_truth) <= 1.0, (axis, peak_est, peak_truth)
    judge_shipped("fig4_est", fly.logs["fig4_est"][1])


@pytest.mark.parametrize("mult", ["1x", "2x", "4x"])
def test_fig5_overshoot_within_3_points_of_the_truth_based_figure(fly, mult):
    est, truth = fly(f"fig5_{mult}_est"), fly(f"fig5_{mult}")
    step = window(est, 0.5, 3.0)
    os_est = overshoot_pct(np.degrees(est["roll_true_rad"][step]), 10.0)
    os_truth = overshoot_pct(np.degrees(truth["roll_rad"][step]), 10.0)
    assert abs(os_est - os_truth) <= 3.0, (os_est, os_truth)
    judge_shipped(f"fig5_{mult}_est", fly.logs[f"fig5_{mult}_est"][1])


def test_fig7_miac_inertia_within_5_pct_of_the_plants_3_s_after_the_step(fly):
    d = fly("fig7_est")
    after = window(d, 8.0, 12.0)                                 # the step is at 5 s
    for axis, j in (("roll", 0.04), ("pitch", 0.03)):
        dev = np.abs(d[f"{axis}_j_hat"][after] / j - 1.0)
        assert dev.max() <= 0.05, (axis, dev.max())
    assert np.all(d["roll_mode"] == 1) and np.all(d["pitch_mode"] == 1)


def test_fig9_mrac_errors_within_2x_the_truth_based_ones(fly):
    est, truth = fly("fig9_est"), fly("fig9")
    for t0, t1 in ((8.0, 10.0), (18.0, 20.0)):
        w = window(est, t0, t1)
        for axis in ("roll", "pitch"):
            e_est = np.abs(wrap(est[f"{axis}_rad"][w] - est[f"{axis}_xg_angle"][w])).max()
            e_truth = np.abs(wrap(truth[f"{axis}_rad"][w] - truth[f"{axis}_xg_angle"][w])).max()
            assert e_est <= 2.0 * e_truth, (axis, t0, np.degrees(e_est), np.degrees(e_truth))
    judge_shipped("fig9_est", fly.logs["fig9_est"][1])


# ------------------------------------------------------------------ sensor faults

FAULT_AT_S = 10.0
FAULT_FLIGHT_S = 22.0


def fault_scenario(name: str, event: str, navl: int = 0, back: str = "") -> str:
    """Take-off, HOLD, a sensor fault at FAULT_AT_S (and ``back``, the event that ends it)."""
    return f"""[scenario]
name = "{name}"
duration_s = {FAULT_FLIGHT_S}
[plant]
ground_z_m = 0.0
[sensors.imu]
gyro_turn_on_bias_sigma_rad_s = 0.0
accel_turn_on_bias_sigma_m_s2 = 0.0
[[events]]
t_s = {FAULT_AT_S}
{event}
{back}
[firmware.params]
EST_SOURCE = 1
EKF2_GPS_DELAY = 120
COM_POSCTL_NAVL = {navl}
[[firmware.schedule]]
t_s = 1.0
command = "arm"
[[firmware.schedule]]
t_s = 2.0
command = "takeoff"
"""


def first_text(d: FlightData, text: str, after_s: float = 0.0) -> float:
    """When the first STATUSTEXT holding ``text`` at or after ``after_s`` was logged [s]."""
    return next(s.time_us / 1e6 for s in d.statustexts if text in s.text and s.time_us >= after_s * 1e6 - 1)


def mode_after(d: FlightData, t_s: float) -> int:
    return int(d["nav_state"][at(d, t_s)])


@pytest.mark.parametrize("navl, mode", [(0, MODE_LAND), (1, MODE_LAND)])
@pytest.mark.parametrize("fault", ["lost", "no_fix"])
def test_gps_loss_is_reported_within_0p5_s_and_hold_falls_back_to_land(fly, fault, navl, mode):
    """GPS lost (or no fix) in HOLD: "GPS lost" within 0.5 s; dead reckoning for EKF2_NOAID_TOUT, then
    "position estimate lost" and the fallback: LAND whatever COM_POSCTL_NAVL (an auto mode: PX4's
    RTL, which cannot run, then Land; only POSCTL may fall back to ALTCTL); GPS back at 18 s:
    reported, the position estimate valid again."""
    name = f"gps_{fault}_{navl}"
    d = fly(name, fault_scenario(name, f'type = "gps_fault"\nfault = "{fault}"', navl,
                                 '[[events]]\nt_s = 18.0\ntype = "gps_fault"\nfault = "none"'))
    assert first_text(d, "plant event: gps fault") == FAULT_AT_S
    lost = first_text(d, "GPS lost")
    assert FAULT_AT_S < lost <= FAULT_AT_S + 0.5
    assert mode_after(d, lost + 0.1) == MODE_HOLD                 # dead reckoning, not yet a failsafe
    t_fs = first_text(d, "position estimate lost:")
    assert t_fs <= FAULT_AT_S + 5.5                               # EKF2_NOAID_TOUT 5 s after the last fix
    assert d["xy_valid"][at(d, t_fs)] == 0.0 and d["failsafe"][at(d, t_fs + 0.05)] == 5.0
    assert mode_after(d, t_fs + 0.05) == mode and mode_after(d, 17.9) == mode
    assert first_text(d, "GPS back", 18.0) <= 18.5
    assert first_text(d, "position estimate valid", 18.0) <= 18.5
    assert d["xy_valid"][at(d, 19.0)] == 1.0
    assert_complete(d, FAULT_FLIGHT_S)


@pytest.mark.parametrize("fault, reason", [("nan", "baro not finite"), ("freeze", "baro stale")])
def test_barometer_nan_or_frozen_is_refused_within_0p5_s_and_the_height_lost_falls_back(fly, fault, reason):
    """The refused samples are reported (rate-limited) and counted in the log, "barometer lost"
    follows within 0.5 s, dead reckoning for EKF2_NOAID_TOUT, then "height estimate lost" and
    DESCEND (HOLD needs the height, and so does every mode but DESCEND)."""
    name = f"baro_{fault}"
    d = fly(name, fault_scenario(name, f'type = "baro_fault"\nfault = "{fault}"'))
    refused = first_text(d, "sensor input refused, not fused: HIL_SENSOR")
    assert reason in next(s.text for s in d.statustexts if "sensor input refused" in s.text)
    lost = first_text(d, "barometer lost")
    assert FAULT_AT_S <= refused <= FAULT_AT_S + 0.5 and refused < lost <= FAULT_AT_S + 0.5
    rejects = d["sensor_rejects"]
    assert rejects[at(d, FAULT_AT_S) - 1] == 0 and rejects[-1] >= (FAULT_FLIGHT_S - FAULT_AT_S) / 0.01 - 20
    t_fs = first_text(d, "height estimate lost:")
    assert t_fs <= FAULT_AT_S + 5.5 and mode_after(d, t_fs + 0.05) == MODE_DESCEND
    assert d["xy_valid"][at(d, t_fs + 0.05)] == 1.0 and d["z_valid"][at(d, t_fs + 0.05)] == 0.0
    assert_complete(d, FAULT_FLIGHT_S)


def test_accel_clipping_is_refused_within_0p5_s_and_without_it_position_and_height_are_lost(fly):
    """A full scale of 8 m/s^2 in hover (|f| = g): the z axis reads -8 exactly, sample after sample
    (stale), refused within 0.1 s, "accelerometer lost" within 0.5 s; without it nothing propagates
    the position: lost at once, failsafe DESCEND (no height: whatever COM_POSCTL_NAVL)."""
    d = fly("clip", fault_scenario("clip", 'type = "accel_clipping"\nrange_m_s2 = 8.0'))
    refused = first_text(d, "sensor input refused")
    assert "accel stale" in next(s.text for s in d.statustexts if "sensor input refused" in s.text)
    lost = first_text(d, "accelerometer lost")
    assert FAULT_AT_S < refused < lost <= FAULT_AT_S + 0.5
    t_fs = first_text(d, "position and height estimate lost:")
    assert t_fs <= FAULT_AT_S + 0.5 and mode_after(d, t_fs + 0.05) == MODE_DESCEND
    assert d["att_valid"][at(d, 5.0):].min() == 1.0                                   # attitude from the gyro
    assert d["sensor_rejects"][-1] > 1000
    assert_complete(d, FAULT_FLIGHT_S)


def test_a_magnetometer_disturbance_is_reported_at_once_and_the_heading_held(fly):
    """0.3 gauss in the body frame (the field's strength +38 %): reported at its sample, the heading
    not corrected from it (held within 2 deg by the gyro), no failsafe; removed at 16 s: reported."""
    d = fly("mag", fault_scenario("mag", 'type = "mag_disturbance"\nfield_gauss = [0.3, 0.0, 0.0]', 0,
                                  '[[events]]\nt_s = 16.0\ntype = "mag_disturbance"\nfield_gauss = [0.0, 0.0, 0.0]'))
    assert FAULT_AT_S <= first_text(d, "magnetometer field disturbed") <= FAULT_AT_S + 0.5
    assert 16.0 <= first_text(d, "magnetometer field consistent again", 16.0) <= 16.5
    w = window(d, FAULT_AT_S, 16.0)
    assert np.degrees(np.abs(wrap(d["yaw_est_rad"][w] - d["yaw_true_rad"][w]))).max() < 2.0
    assert d["failsafe"].max() == 0.0 and np.all(d["nav_state"][at(d, 5.0):] == MODE_HOLD)
    assert_complete(d, FAULT_FLIGHT_S)


def test_a_gyro_bias_step_is_logged_at_its_sample_and_learnt_with_the_vehicle_holding(fly):
    """0.02 rad/s per axis in HOLD. Not a detectable fault within 0.5 s (0.6 deg of attitude error
    after 0.5 s, within the estimate's own error): the plant's event is in the log at its sample
    and the estimator learns the bias (est_hover: within 0.002 rad/s in <= 30 s); the vehicle
    holds, no failsafe, the attitude error bounded."""
    d = fly("gyro_step", fault_scenario("gyro_step", 'type = "gyro_bias_step"\nbias_rad_s = [0.02, 0.02, 0.02]'))
    assert first_text(d, "plant event: gyro bias step") == FAULT_AT_S
    after = window(d, FAULT_AT_S, FAULT_FLIGHT_S)
    for axis in ("roll", "pitch"):
        assert np.degrees(np.abs(wrap(d[f"{axis}_est_rad"][after] - d[f"{axis}_true_rad"][after]))).max() < 5.0
    for axis in "xyz":                                            # learning: half-way there within 12 s
        assert d[f"gyro_bias_{axis}_rad_s"][-1] > 0.01, axis
    assert d["failsafe"].max() == 0.0 and np.all(d["nav_state"][at(d, 5.0):] == MODE_HOLD)
    assert_complete(d, FAULT_FLIGHT_S)


# ------------------------------------------------------------------ two processes

def test_two_process_lockstep_with_est_source_1_gives_the_in_process_log(fly, tmp_path):
    """The link path: HIL_STATE_QUATERNION, HIL_GPS, HIL_SENSOR over TCP, the loop ticking on
    HIL_SENSOR; the onboard log byte for byte the in-process engine's."""
    fly("fig7_est")
    log = tmp_path / "fig7_est.tlog"
    res = run_sitl(SCENARIOS / "fig7_est.toml", log)
    assert res.returncode == 0, res.stderr[-2000:]
    assert log.read_bytes() == open(fly.logs["fig7_est"][1], "rb").read()


# ------------------------------------------------------------------ bad sensor input, real firmware

@contextlib.contextmanager
def scripted_firmware(log: Path, stats: Path, *params: str) -> Iterator[tuple["StandInPlant", Callable[[], str]]]:
    """A real firmware process on the onboard estimator (EST_SOURCE 1, EKF2_GPS_DELAY 0, ``params``
    NAME=VALUE beside), connected to a :class:`StandInPlant` the test scripts sample by sample. Yields the
    plant and ``finish()``: closes the link, waits for the firmware's clean exit and returns its stderr.
    The firmware is stopped whatever happens."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    srv.settimeout(30)
    extra = [x for item in ("EST_SOURCE=1", "EKF2_GPS_DELAY=0", *params) for x in ("--param", item)]
    fc = subprocess.Popen([sys.executable, "-u", "-m", "fc_firmware.main", "--no-gcs", "--once",
                           "--plant", f"127.0.0.1:{srv.getsockname()[1]}", "--log", str(log), "--stats", str(stats),
                           *extra], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        conn, _ = srv.accept()

        def finish() -> str:
            conn.close()
            fc.wait(timeout=20)
            err = fc.stderr.read() if fc.stderr else ""
            assert fc.returncode == 0, err[-2000:]
            return err

        yield StandInPlant(conn), finish
    finally:
        ensure_stopped(fc)
        srv.close()


class StandInPlant:
    """A plant on a socket: a vehicle at rest at home, level, with sensor noise, one sample per
    answer, in the plant's order (HIL_STATE_QUATERNION, [HIL_GPS], HIL_SENSOR)."""

    def __init__(self, conn: socket.socket) -> None:
        self.link = MavStream(conn, 1, 200)
        self.rng = np.random.default_rng(4)
        self.gps_us = -1
        self.answers: list = []

    def truth(self, t_us: int):
        return M.MAVLink_hil_state_quaternion_message(t_us, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, round(PX4_SITL_HOME.lat_deg * 1e7),
                                                      round(PX4_SITL_HOME.lon_deg * 1e7), round(PX4_SITL_HOME.alt_m * 1000),
                                                      0, 0, 0, 0, 0, 0, 0, 0)

    def sensor(self, t_us: int, **bad):
        n = self.rng.normal(0.0, 1.0, 10)
        p_hpa = atmosphere.pressure_hpa(PX4_SITL_HOME.alt_m) + 0.01 * n[9]
        f = dict(xacc=0.02 * n[0], yacc=0.02 * n[1], zacc=-9.80665 + 0.02 * n[2], xgyro=0.002 * n[3],
                 ygyro=0.002 * n[4], zgyro=0.002 * n[5], xmag=0.21 + 0.001 * n[6], ymag=0.015 + 0.001 * n[7],
                 zmag=0.43 + 0.001 * n[8], abs_pressure=p_hpa, diff_pressure=0.0,
                 pressure_alt=atmosphere.altitude_amsl_m_from_pressure_hpa(p_hpa), temperature=15.0)
        f.update(bad)
        return M.MAVLink_hil_sensor_message(t_us, f["xacc"], f["yacc"], f["zacc"], f["xgyro"], f["ygyro"], f["zgyro"],
                                            f["xmag"], f["ymag"], f["zmag"], f["abs_pressure"], f["diff_pressure"],
                                            f["pressure_alt"], f["temperature"], 0x1FFF, 0)

    def gps(self, t_us: int, **bad):
        g = to_global(PX4_SITL_HOME, 0.0, 0.0, 0.0)
        f = dict(lat=round(g.lat_deg * 1e7), lon=round(g.lon_deg * 1e7), alt=round(g.alt_m * 1000))
        f.update(bad)
        return M.MAVLink_hil_gps_message(t_us, 3, f["lat"], f["lon"], f["alt"], 90, 178, 0, 0, 0, 0, 0, 10)

    def send(self, *msgs) -> None:
        self.link.send(*msgs)

    def answer(self, t_us: int, timeout_s: float = 10.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.link.receive(0.2):
                if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == t_us:
                    self.answers.append(m)
                    return m
        raise AssertionError(f"no answer to sample {t_us}")


#: sample index -> the bad HIL_SENSOR fields sent in that sample's HIL_SENSOR (instead of the good one)
BAD_SENSORS = {150: dict(xgyro=math.nan), 160: dict(zacc=math.inf), 170: dict(ymag=1e6),
               180: dict(abs_pressure=5000.0), 190: dict(pressure_alt=math.nan, xacc=-1e30)}
#: sample index -> a bad HIL_GPS sent before that sample's HIL_SENSOR (a good GPS is due every 10)
BAD_GPS = {205: dict(lat=950_000_000), 215: dict(alt=90_000_000)}


def test_bad_sensor_input_to_a_real_firmware_is_refused_counted_and_never_fused(tmp_path):
    """NaN, inf and absurd values in HIL_SENSOR, absurd HIL_GPS, HIL_SENSOR and HIL_GPS with time going
    backwards: each refused with a STATUSTEXT naming it, counted (log column sensor_rejects, the
    stats), the estimate unmoved by it, every good sample answered with finite commands."""
    log, stats = tmp_path / "fc.tlog", tmp_path / "fc.json"
    with scripted_firmware(log, stats, "VEH_ARM_START=1") as (plant, finish):
        expected_refusals = 0
        for k in range(300):
            t = k * PERIOD_US
            msgs = [plant.truth(t)]
            if k % 10 == 0:
                msgs.append(plant.gps(t))
                plant.gps_us = t
            if k in BAD_GPS:
                msgs.append(plant.gps(t - 5_000 + 1, **BAD_GPS[k]))     # after the last fix, absurd values
                expected_refusals += 1
            if k == 225:                                                 # a HIL_GPS older than the last one
                msgs.append(plant.gps(plant.gps_us - 30_000))
                expected_refusals += 1
            if k == 235:                                                 # a HIL_SENSOR from the past
                msgs.append(plant.sensor(t - 50_000))
            msgs.append(plant.sensor(t, **BAD_SENSORS.get(k, {})))
            expected_refusals += k in BAD_SENSORS
            plant.send(*msgs)
            plant.answer(t)
        finish()
    d = read_log(log)
    texts = [s.text for s in d.statustexts if "sensor input refused" in s.text]
    for k, fields in BAD_SENSORS.items():
        assert any(f"HIL_SENSOR t={k * PERIOD_US} us" in text for text in texts), (k, texts)
    assert any("gyro not finite" in text for text in texts) and any("accel not finite" in text for text in texts)
    assert any("mag out of range" in text for text in texts) and any("baro out of range" in text for text in texts)
    assert sum("HIL_GPS" in text and "out of range" in text for text in texts) == 2
    assert any("HIL_GPS" in text and "time went backwards" in text for text in texts)
    assert len(texts) == expected_refusals                          # one per refused message, nothing else
    # counted: the log's column and the firmware's statistics; the HIL_SENSOR from the past, read
    # together with the newer one, ran no iteration (only the newest of a read runs: a stale sample)
    assert d["sensor_rejects"][-1] == expected_refusals
    summary = json.loads(stats.read_text())
    assert summary["sensor_input_refused"] == expected_refusals
    assert summary["out_of_order"] + summary["stale_samples"] == 1
    # never fused: the estimate stays where a vehicle at rest at home is, finite throughout
    assert len(d.t) == 300 and np.all(np.diff(d.time_us) == PERIOD_US)
    est = ["roll_est_rad", "pitch_est_rad", "north_est_m", "east_est_m", "down_est_m", "vn_est_m_s", "vd_est_m_s"]
    assert all(np.isfinite(d[c][5:]).all() for c in est)
    assert np.degrees(np.abs(d["roll_est_rad"][20:])).max() < 0.5 and np.degrees(np.abs(d["pitch_est_rad"][20:])).max() < 0.5
    assert np.abs(d["down_est_m"][20:]).max() < 0.3 and np.abs(d["north_est_m"][20:]).max() < 0.3
    assert d["att_valid"][5:].min() == 1.0 and d["z_valid"][20:].min() == 1.0
    controls = np.array([m.controls[:4] for m in plant.answers])
    assert len(controls) == 300 and np.isfinite(controls).all() and controls.min() >= 0.0 and controls.max() <= 1.0


def test_every_est_scenario_is_shipped_with_expectations():
    from sitl_plant import scenario as scenario_mod
    assert set(EST_SCENARIOS) <= set(scenario_mod.shipped())
