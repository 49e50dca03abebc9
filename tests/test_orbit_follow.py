"""ORBIT and AUTO.FOLLOW_TARGET: the pure flight tasks on synthetic time against closed forms, and
lockstep flights of both through the scenario schedule (a moving target fed by the scenario)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import assert_safe
from fc_firmware.commander.modes import MODE_FOLLOW, MODE_ORBIT, mode_key, mode_of_custom, px4_custom_mode
from fc_firmware.control.position import Limits, State
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.setpoints import orbit
from fc_firmware.setpoints.follow import FollowTarget, TargetFix, smooth
from gcs_tools import engine
from gcs_tools.logread import read_log
from mission_gcs import HOME, Gcs, vehicle
from pymavlink.dialects.v20 import common as M
from simlink.geo import to_global

CRUISE = Limits(5.0, 3.0, 1.5)
DT = 0.004


def test_orbit_is_reported_as_px4_reports_it():
    """PX4: NAVIGATION_STATE_ORBIT is main mode POSCTL (3), sub mode ORBIT (1); follow: AUTO (4) / 8."""
    assert px4_custom_mode(MODE_ORBIT) == 3 << 16 | 1 << 24 and mode_of_custom(3 << 16 | 1 << 24) == MODE_ORBIT
    assert px4_custom_mode(MODE_FOLLOW) == 4 << 16 | 8 << 24 and mode_key(4, 8) == MODE_FOLLOW
    assert mode_key(3, 0) == 3                      # POSCTL itself stays POSCTL


def test_the_orbit_plan_reads_the_command_as_px4():
    p = make_param_table()
    s = State((1.0, 2.0, -5.0), (0.0, 0.0, 0.0), 0.3)
    o = orbit.plan(p, s, -10.0, 2.0, math.nan, None, math.nan, None)
    assert o == orbit.OrbitPlan((1.0, 2.0), -5.0, 10.0, -2.0, orbit.YAW_TO_CENTRE, 0.3)   # negative radius: counter-clockwise
    assert orbit.plan(p, s, 10.0, -2.0, 1, (0.0, 0.0), -8.0, None).speed_m_s == -2.0          # so is a negative speed
    kept = orbit.plan(p, s, math.nan, 3.0, math.nan, None, math.nan, o)
    assert kept.radius_m == 10.0 and kept.speed_m_s == -3.0 and kept.centre_ne_m == (1.0, 2.0)
    assert orbit.plan(p, s, 5000.0, 2.0, 0, None, math.nan, None).radius_m == p["MC_ORBIT_RAD_MAX"]
    assert orbit.plan(p, s, 0.2, 0.5, 0, None, math.nan, None).radius_m == orbit.RADIUS_MIN_M
    assert "MPC_ACC_HOR" in orbit.plan(p, s, 10.0, 5.0, 0, None, math.nan, None)       # 25 / 10 >= 2 m/s^2
    assert "MPC_XY_VEL_MAX" in orbit.plan(p, s, 1000.0, 13.0, 0, None, math.nan, None)
    assert "yaw behaviour" in orbit.plan(p, s, 10.0, 2.0, 7, None, math.nan, None)


def test_the_orbit_setpoints_fly_the_circle_in_closed_form():
    """A point mass flying the task's velocity setpoints from the circle stays on it and goes round
    at v / r (bearing atan2(east, north) = bearing0 + v t / r: clockwise seen from above)."""
    o = orbit.OrbitPlan((0.0, 0.0), -10.0, 10.0, 2.0, orbit.YAW_TO_CENTRE, 0.0)
    pos = [-10.0, 0.0]
    task = orbit.Orbit(o, State((pos[0], pos[1], -10.0), (0.0, 0.0, 0.0), 0.0))
    lap = 2 * math.pi * 10.0 / 2.0
    for k in range(int(lap / DT)):
        sp, limits = task.update(State((pos[0], pos[1], -10.0), (0.0, 0.0, 0.0), 0.0), CRUISE)
        assert not task.approaching and math.isnan(sp.position_m[0]) and sp.position_m[2] == -10.0
        assert math.hypot(sp.velocity_m_s[0], sp.velocity_m_s[1]) <= 2.0 + 1e-2
        assert abs(math.hypot(*sp.acceleration_m_s2[:2]) - 0.4) < 1e-9 and limits.xy_m_s >= 2.0
        t = k * DT
        angle = math.pi + 2.0 * t / 10.0                       # clockwise from south: south -> west -> north
        expected_yaw = math.atan2(-math.sin(angle), -math.cos(angle))   # front to the centre
        assert abs(math.remainder(sp.yaw_rad - expected_yaw, 2 * math.pi)) < 0.02
        assert abs(math.hypot(*pos) - 10.0) < 0.01
        assert abs(math.remainder(math.atan2(pos[1], pos[0]) - angle, 2 * math.pi)) < 0.02
        pos[0] += sp.velocity_m_s[0] * DT
        pos[1] += sp.velocity_m_s[1] * DT


def test_the_orbit_approaches_the_nearest_point_of_the_circle_first():
    o = orbit.OrbitPlan((20.0, 0.0), -10.0, 10.0, 2.0, orbit.YAW_TANGENT, 0.0)
    task = orbit.Orbit(o, State((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), 0.0))
    sp, limits = task.update(State((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), 0.0), CRUISE)
    assert task.approaching and sp.position_m == (10.0, 0.0, -10.0) and limits == CRUISE
    sp, _ = task.update(State((9.8, 0.0, -10.0), (0.0, 0.0, 0.0), 0.0), CRUISE)
    assert not task.approaching and math.isnan(sp.position_m[0])
    assert abs(sp.yaw_rad - (-math.pi / 2)) < 1e-9       # tangent, clockwise from the south: heading west


def test_do_orbit_as_mavsdk_sends_it_orbits_at_the_amsl_altitude():
    """MAVSDK's do_orbit: COMMAND_INT in its default frame GLOBAL_RELATIVE_ALT, z an altitude AMSL
    (its example: home + 10 m). PX4 reads no frame there: the orbit is 10 m above home, not 498 m."""
    gcs = Gcs(vehicle(VEH_ARM_START=1))
    centre = to_global(HOME, 30.0, -40.0, 0.0)
    for frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_INT):
        replies = gcs.send(M.MAVLink_command_int_message(1, 1, frame, M.MAV_CMD_DO_ORBIT, 0, 0, 10.0, 2.0, 0, math.nan,
                                                         round(centre.lat_deg * 1e7), round(centre.lon_deg * 1e7),
                                                         HOME.alt_m + 10.0))
        assert [r.result for r in replies if r.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED]
        o = gcs.g.ap.orbit_plan()
        assert o is not None and abs(o.down_m + 10.0) < 0.01, (frame, o)
        assert abs(o.centre_ne_m[0] - 30.0) < 0.05 and abs(o.centre_ne_m[1] + 40.0) < 0.05


def test_the_circle_is_checked_whole_against_the_fence():
    pts = orbit.circle_points(orbit.OrbitPlan((5.0, 0.0), -3.0, 10.0, 1.0, 0, 0.0))
    assert max(p[0] for p in pts) == 15.0 and min(p[1] for p in pts) < -9.9


def test_target_smoothing_in_closed_form():
    """FLW_TGT_RS = a: after n equal fixes of a step, the estimate has moved (1 - a^n) of it."""
    e, last = None, None
    a = 0.5
    for n in range(6):
        f = TargetFix(n * 1_000_000, (0.0 if n == 0 else 8.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        e, last = smooth(e, last, f, a), f
        if n:
            assert abs(e.position_m[0] - 8.0 * (1 - a ** n)) < 1e-9
    no_vel = smooth(None, TargetFix(0, (0.0, 0.0, 0.0), (math.nan,) * 3),
                    TargetFix(2_000_000, (4.0, -2.0, 0.0), (math.nan,) * 3), 0.0)
    assert no_vel.velocity_m_s == (2.0, -1.0, 0.0)         # from the motion between fixes


def test_follow_offset_in_closed_form():
    """A target moving steadily: the vehicle's point is FLW_TGT_DST behind it (FLW_TGT_FA 180), to its
    right at 90, and the setpoint's velocity is the target's once the vehicle is on its point."""
    for angle, side in ((180.0, (-1.0, 0.0)), (90.0, (0.0, 1.0)), (0.0, (1.0, 0.0))):
        p = make_param_table()
        p.update({"FLW_TGT_DST": 6.0, "FLW_TGT_FA": angle, "FLW_TGT_RS": 0.0, "FLW_TGT_MAX_VEL": 20.0})
        task = FollowTarget(p, State((-6.0, 0.0, -8.0), (0.0, 0.0, 0.0), 0.0), 0.0)
        for k in range(200):
            t_us = k * 100_000
            tgt = (2.0 * t_us * 1e-6, 0.0, math.nan)
            if k % 10 == 0:
                task.fix(TargetFix(t_us, tgt, (2.0, 0.0, 0.0)))
            here = (tgt[0] + 6.0 * side[0], 6.0 * side[1], -8.0)
            sp, _ = task.update(State(here, (2.0, 0.0, 0.0), 0.0), t_us, CRUISE)
        assert abs(sp.velocity_m_s[0] - 2.0) < 1e-6 and abs(sp.velocity_m_s[1]) < 1e-6, (angle, sp)
        assert sp.position_m[2] == -8.0


def test_follow_without_a_target_holds():
    p = make_param_table()
    task = FollowTarget(p, State((1.0, 1.0, -8.0), (0.0, 0.0, 0.0), 0.0), 0.0)
    sp, _ = task.update(State((1.5, 1.0, -8.0), (0.0, 0.0, 0.0), 0.0), 0, CRUISE)
    assert sp.position_m == (1.0, 1.0, -8.0)
    task.fix(TargetFix(0, (20.0, 0.0, math.nan), (0.0, 0.0, 0.0)))
    sp, _ = task.update(State((1.5, 1.0, -8.0), (0.0, 0.0, 0.0), 0.0), 100_000, CRUISE)
    away = np.array([1.5 - 20.0, 1.0]) / math.hypot(1.5 - 20.0, 1.0)   # not moving yet: its side is "behind"
    assert sp.position_m[:2] == pytest.approx(tuple(np.array([20.0, 0.0]) + 8.0 * away))   # FLW_TGT_DST from it
    sp, _ = task.update(State((2.5, 1.0, -8.0), (0.0, 0.0, 0.0), 0.0), 6_000_000, CRUISE)   # silent 6 s: lost
    assert sp.position_m == (2.5, 1.0, -8.0)


SCENARIO = """
[scenario]
name = "{name}"
duration_s = {duration_s}
[plant]
ground_z_m = 0.0
[firmware.params]
FLW_TGT_DST = 5.0
FLW_TGT_RS = 0.0
[[firmware.schedule]]
t_s = 0.5
command = "arm"
[[firmware.schedule]]
t_s = 1.0
command = "takeoff"
altitude_m = 8.0
[[firmware.schedule]]
t_s = 8.0
{command}
"""


def fly(tmp_path, name: str, duration_s: float, command: str):
    path = tmp_path / f"{name}.toml"
    path.write_text(SCENARIO.format(name=name, duration_s=duration_s, command=command))
    engine.fly_inprocess(path, str(tmp_path / f"{name}.tlog"), progress_s=1000.0)
    d = read_log(tmp_path / f"{name}.tlog")
    return d, np.asarray(d.t), np.asarray(d["north_m"]), np.asarray(d["east_m"])


def test_a_lockstep_orbit_circles_its_centre(tmp_path):
    d, t, n, e = fly(tmp_path, "orbit", 50.0, 'command = "orbit"\ncenter_m = [20.0, 0.0, -10.0]\n'
                     'radius_m = 10.0\nspeed_m_s = 2.0')
    assert set(d["nav_state"][t > 8.1]) == {MODE_ORBIT}
    on = t > 18.0                                   # after the approach (10 m at cruise) and the climb
    r = np.hypot(n[on] - 20.0, e[on])
    assert np.all(np.abs(r - 10.0) < 0.5), (r.min(), r.max())
    angle = np.unwrap(np.arctan2(e[on], n[on] - 20.0))
    rate = np.polyfit(t[on], angle, 1)[0]
    assert abs(rate - 2.0 / 10.0) < 0.02            # clockwise at v / r: the bearing from the centre grows
    assert np.all(np.abs(np.asarray(d["z_m"])[on] + 10.0) < 0.2)
    assert_safe(tmp_path / "orbit.toml", d)


def test_a_lockstep_follow_keeps_behind_a_moving_target(tmp_path):
    """A target at constant velocity, a fix a second: the task's point (the target carried on with its
    velocity, through a lag fed with its velocity's lead) is exact, and the controller flies it with
    the target's velocity as feed-forward and an integrator in its velocity loop: no steady-state
    error in this model. 0.5 m bounds what the plant's transients leave 8 s after the entry (7.5 m
    away); a loop that swings about the point (1-3 m) fails it."""
    d, t, n, e = fly(tmp_path, "follow", 40.0, 'command = "follow"\ntarget_m = [10.0, 0.0, 0.0]\n'
                     'target_velocity_m_s = [1.0, 1.0, 0.0]')
    assert set(d["nav_state"][t > 8.1]) == {MODE_FOLLOW}
    assert_safe(tmp_path / "follow.toml", d)
    late = t > 16.0
    tn, te = 10.0 + (t[late] - 8.0), t[late] - 8.0
    behind = np.array([-1.0, -1.0]) / math.sqrt(2.0) * 5.0
    err = np.hypot(n[late] - (tn + behind[0]), e[late] - (te + behind[1]))
    assert err.max() < 0.5, (np.median(err), err.max())
    assert math.hypot(n[-1], e[-1]) > 30.0          # it moved with the target


def test_the_follow_point_has_no_lag_behind_a_steady_target():
    """Closed form: fixes a second without a velocity (it comes from the motion), FLW_TGT_RS 0.1:
    once the course is known the setpoint is the exact point behind the target, with the target's
    velocity as feed-forward, flown as given (not through the position controller's trajectory)."""
    p = make_param_table()
    p.update({"FLW_TGT_DST": 5.0, "FLW_TGT_RS": 0.1})
    task = FollowTarget(p, State((-5.0, 0.0, -8.0), (0.0, 0.0, 0.0), 0.0), 0.0)
    v = (1.5, -0.5)
    course = np.array(v) / math.hypot(*v)
    for k in range(3000):                                  # 30 s at 100 Hz
        t_us = k * 10_000
        tgt = (v[0] * t_us * 1e-6, v[1] * t_us * 1e-6)
        if k % 100 == 0:
            task.fix(TargetFix(t_us, (tgt[0], tgt[1], math.nan), (math.nan,) * 3))
        here = (tgt[0] - 5.0 * course[0], tgt[1] - 5.0 * course[1], -8.0)
        sp, _ = task.update(State(here, (v[0], v[1], 0.0), 0.0), t_us, CRUISE)
    assert sp.direct_xy
    assert math.hypot(sp.position_m[0] - here[0], sp.position_m[1] - here[1]) < 1e-6, (sp, here)
    assert sp.velocity_m_s[:2] == pytest.approx(v, abs=1e-9)
