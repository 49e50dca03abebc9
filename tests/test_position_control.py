"""Position controller, trajectory references, navigator, stick tasks and offboard position targets
(pure, synthetic time)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import common as M

from fc_firmware.control.position import GRAVITY_M_S2, PositionController, Setpoint, State
from fc_firmware.control.trajectory import Trajectory, VerticalTrajectory
from fc_firmware.setpoints.manual_tasks import altitude_task, position_task
from fc_firmware.navigator.navigator import Navigator, Task
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.setpoints.position_targets import from_global_int, from_local_ned
from fc_firmware.setpoints.types import SetpointRejected, TiltSetpoint
from simlink.rotation import rotation_matrix, euler_to_quat

P = make_param_table()
NAN = math.nan
DT = 0.01
HOVER = State((0.0, 0.0, -2.5), (0.0, 0.0, 0.0), 0.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0), st.floats(-3.0, 3.0), st.floats(-math.pi, math.pi))
def test_attitude_and_thrust_give_the_commanded_acceleration(ax, ay, az, yaw):
    """Independent check: rotate the thrust u1 along the body's -z axis (eq. 9's rotation matrix)
    and add gravity: the result is the commanded acceleration, whenever it is within the limits."""
    pc = PositionController(P)
    roll, pitch, thrust, saturated = pc._attitude(ax, ay, az, yaw)
    lift = GRAVITY_M_S2 - az
    if saturated or math.hypot(ax, ay) > lift * math.tan(math.radians(P["MPC_TILTMAX_AIR"])):
        return
    R = np.array(rotation_matrix(*euler_to_quat(roll, pitch, yaw)))
    a = -thrust / P["VEH_MASS"] * R @ np.array([0.0, 0.0, 1.0]) + np.array([0.0, 0.0, GRAVITY_M_S2])
    assert a == pytest.approx([ax, ay, az], abs=1e-9)


def test_tilt_is_limited_and_the_vertical_channel_has_priority():
    pc = PositionController(P)
    roll, pitch, thrust, _ = pc._attitude(30.0, 0.0, 0.0, 0.0)
    assert math.degrees(abs(pitch)) == pytest.approx(P["MPC_TILTMAX_AIR"], abs=1e-9) and roll == 0.0
    assert thrust * math.cos(pitch) == pytest.approx(P["VEH_MASS"] * GRAVITY_M_S2)     # still holds height


def fly(sp: Setpoint, seconds: float, state: State = HOVER, lag_s: float = 0.1):
    """The controller against a point mass whose tilt follows the reference with a first-order lag."""
    pc = PositionController(P)
    pos, vel = list(state.position_m), list(state.velocity_m_s)
    roll = pitch = 0.0
    a = math.exp(-DT / lag_s)
    trace = []
    for _ in range(round(seconds / DT)):
        out = pc.update(State(tuple(pos), tuple(vel), 0.0), sp, DT)
        roll, pitch = a * roll + (1 - a) * out.roll_rad, a * pitch + (1 - a) * out.pitch_rad
        acc = (-out.thrust_n / P["VEH_MASS"] * math.sin(pitch) * math.cos(roll),
               out.thrust_n / P["VEH_MASS"] * math.sin(roll),
               GRAVITY_M_S2 - out.thrust_n / P["VEH_MASS"] * math.cos(roll) * math.cos(pitch))
        for i in range(3):
            vel[i] += acc[i] * DT
            pos[i] += vel[i] * DT
        trace.append((tuple(pos), tuple(vel), out))
    return trace


def test_position_step_settles_without_overshoot_and_velocity_within_limits():
    trace = fly(Setpoint((10.0, 0.0, -2.5)), 20.0)
    north = np.array([p[0] for p, _, _ in trace])
    assert north[-1] == pytest.approx(10.0, abs=0.02) and north.max() <= 10.05
    assert max(abs(v[0]) for _, v, _ in trace) <= P["MPC_XY_VEL_MAX"]
    assert max(abs(p[2] + 2.5) for p, _, _ in trace) < 0.02                  # height held meanwhile


def test_velocity_setpoint_is_tracked_and_nan_channels_are_not_controlled():
    trace = fly(Setpoint((NAN, NAN, -2.5), (1.0, -0.5, NAN)), 10.0)
    _, v, _ = trace[-1]
    assert v[0] == pytest.approx(1.0, abs=0.01) and v[1] == pytest.approx(-0.5, abs=0.01)
    climb = fly(Setpoint((NAN, NAN, NAN), (0.0, 0.0, -1.0)), 6.0)
    assert climb[-1][1][2] == pytest.approx(-1.0, abs=0.01)


def test_vertical_integrator_holds_while_thrust_saturates():
    p = make_param_table()
    p.set("HGT_U1_MAX", 7.0)               # a weak vehicle: a 3 m/s climb command saturates it
    pc = PositionController(p)
    held = None                            # the integrator when the thrust first saturated
    for _ in range(300):                   # the climb rate's reference ramps up to 3 m/s
        out = pc.update(HOVER, Setpoint((NAN, NAN, NAN), (0.0, 0.0, -3.0)), DT)
        if held is None and out.thrust_n == p["HGT_U1_MAX"]:
            held = pc.integral_z
    assert out.thrust_n == p["HGT_U1_MAX"]
    assert held is not None and pc.integral_z == held     # never integrated while saturated upwards
    for _ in range(300):                   # asked to descend: integrates again
        pc.update(HOVER, Setpoint((NAN, NAN, NAN), (0.0, 0.0, 1.0)), DT)
    assert pc.integral_z > held


@pytest.mark.parametrize("distance", [0.5, 2.5, 10.0, 20.0, 50.0])
def test_trajectory_reaches_targets_without_overshoot_within_its_limits(distance):
    t = Trajectory()
    a_max, j_max = P["MPC_ACC_HOR"], P["MPC_JERK_MAX"]
    acc, jerk, pos = [], [], []
    last_a = (0.0, 0.0)
    for _ in range(6000):
        p, v, a = t.to_position((distance, 0.0), (0.0, 0.0), (0.0, 0.0), DT, 5.0, a_max, j_max)
        pos.append(p[0])
        acc.append(math.hypot(*a))
        jerk.append(math.hypot(a[0] - last_a[0], a[1] - last_a[1]) / DT)
        last_a = a
    assert pos[-1] == pytest.approx(distance, abs=1e-3) and max(pos) <= distance + 0.03
    assert max(acc) <= a_max + 1e-9 and max(jerk) <= j_max + 1e-6
    z = VerticalTrajectory()
    heights = [z.to_position(-distance, 0.0, 0.0, DT, 3.0, 1.5, 2.0, 8.0)[0] for _ in range(6000)]
    assert heights[-1] == pytest.approx(-distance, abs=1e-3) and min(heights) >= -distance - 0.05


def state_at(n, e, d, yaw=0.0):
    return State((n, e, d), (0.0, 0.0, 0.0), yaw)


def test_navigator_tasks():
    nav = Navigator(P)
    s = state_at(1.0, 2.0, 0.0, 0.3)
    nav.takeoff(s, 0.0)
    out = nav.update(s, True, 0.0)
    assert out.task is Task.TAKEOFF and out.setpoint.position_m == (1.0, 2.0, -P["MIS_TAKEOFF_ALT"])
    assert out.climbing and not out.done and out.setpoint.yaw_rad == 0.3
    assert nav.update(state_at(1.0, 2.0, -2.45), False, 0.0).done
    nav.land(state_at(5.0, 6.0, -20.0))
    high, low = nav.update(state_at(5.0, 6.0, -20.0), False, 0.0), nav.update(state_at(5.0, 6.0, -1.0), False, 0.0)
    assert high.setpoint.velocity_m_s[2] == P["MPC_Z_VEL_MAX_DN"] and low.setpoint.velocity_m_s[2] == P["MPC_LAND_SPEED"]
    assert high.setpoint.position_m[:2] == (5.0, 6.0) and high.descending
    nav.rtl(state_at(30.0, 0.0, -5.0), (0.0, 0.0, 0.0))
    climb = nav.update(state_at(30.0, 0.0, -5.0), False, 0.0)
    assert climb.task is Task.RTL_CLIMB and climb.setpoint.position_m == (30.0, 0.0, -P["RTL_RETURN_ALT"])
    ret = nav.update(state_at(30.0, 0.0, -P["RTL_RETURN_ALT"]), False, 0.0)
    assert ret.task is Task.RTL_RETURN and ret.setpoint.position_m[:2] == (0.0, 0.0)
    land = nav.update(state_at(0.1, 0.0, -P["RTL_RETURN_ALT"]), False, 0.0)
    assert land.task is Task.RTL_LAND and land.descending


def test_loiter_holds_where_braking_stops_as_px4s_navigator():
    """HOLD entered at speed: the point where braking at MPC_ACC_HOR, after the jerk-limited 0.6 s it
    takes to build up, comes to rest (PX4's navigator); at rest, where the vehicle is."""
    nav, a = Navigator(P), P["MPC_ACC_HOR"]
    nav.loiter(State((10.0, -5.0, -8.0), (3.0, 4.0, -1.0), 0.2))
    d = 0.6 * 5.0 + 5.0 ** 2 / (2.0 * a)              # 5 m/s: the delay's distance, then constant deceleration
    assert nav.target_m == pytest.approx((10.0 + 0.6 * d, -5.0 + 0.8 * d, -8.0)) and nav.yaw_rad == 0.2
    nav.loiter(State((1.0, 2.0, -3.0), (0.0, 0.0, 0.5), 0.0))
    assert nav.target_m == (1.0, 2.0, -3.0)
    nav.loiter(State((1.0, 2.0, -3.0), (2.0, 0.0, 0.0), 0.0), (7.0, 8.0, -9.0))   # a goto target is kept
    assert nav.target_m == (7.0, 8.0, -9.0)


def test_stick_tasks_hold_at_centre_and_fly_the_sticks_off_centre():
    s = state_at(3.0, 4.0, -2.0, math.pi / 2)          # facing east
    full_fwd = TiltSetpoint(pitch_rad=-math.radians(P["SP_MAN_TILT"]))
    sp, hold, tilt = position_task(P, s, full_fwd, (NAN, NAN, NAN))
    assert tilt is None and sp.velocity_m_s[1] == pytest.approx(P["MPC_VEL_MANUAL"]) and abs(sp.velocity_m_s[0]) < 1e-9
    sp, hold, _ = position_task(P, state_at(9.0, 9.0, -3.0), TiltSetpoint(), (3.0, 4.0, -2.0))
    assert sp.position_m == (3.0, 4.0, -2.0)           # released: holds where it was released
    climb = TiltSetpoint(roll_rad=0.1, climb_m_s=0.5)
    sp, hold, tilt = altitude_task(P, s, climb, (NAN, NAN, -2.0))
    assert tilt == (0.1, 0.0) and sp.velocity_m_s[2] == -0.5 and math.isnan(sp.position_m[2])


def target(frame=M.MAV_FRAME_LOCAL_NED, mask=0, x=1.0, y=2.0, z=-3.0, vx=0.5, vy=0.0, vz=0.0, yaw=0.0, yaw_rate=0.0):
    return M.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, x, y, z, vx, vy, vz,
                                                           0.0, 0.0, 0.0, yaw, yaw_rate)


IGNORE_ACC = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
              | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
IGNORE_POS = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE | M.POSITION_TARGET_TYPEMASK_Z_IGNORE


def test_local_ned_targets_follow_type_mask_and_frames():
    s = state_at(10.0, 0.0, -2.0, math.pi / 2)
    sp = from_local_ned(target(mask=IGNORE_ACC | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE), P, s)
    assert sp.position_m == (1.0, 2.0, -3.0) and sp.velocity_m_s == (0.5, 0.0, 0.0) and math.isnan(sp.yaw_rate_rad_s)
    assert all(math.isnan(c) for c in sp.acceleration_m_s2)
    body = from_local_ned(target(M.MAV_FRAME_BODY_NED, IGNORE_POS | IGNORE_ACC, vx=1.0), P, s)
    assert body.velocity_m_s == pytest.approx((0.0, 1.0, 0.0))        # forward, facing east: east
    offset = from_local_ned(target(M.MAV_FRAME_LOCAL_OFFSET_NED, IGNORE_ACC), P, s)
    assert offset.position_m == (11.0, 2.0, -5.0)


@pytest.mark.parametrize("msg, why", [
    (target(x=math.nan), "position not finite"),
    (target(vx=20.0), "beyond MPC_XY_VEL_MAX"),
    (target(vz=-9.0), "vertical speed"),
    (target(x=2e4), "from the origin"),
    (target(yaw_rate=100.0), "SP_YAWR_MAX"),
    (target(mask=IGNORE_POS | M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
            | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | IGNORE_ACC), "nothing to control"),
    (target(mask=M.POSITION_TARGET_TYPEMASK_FORCE_SET), "force"),
    (target(frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT), "frame"),
])
def test_bad_local_targets_are_refused_with_the_reason(msg, why):
    with pytest.raises(SetpointRejected, match=why):
        from_local_ned(msg, P, HOVER)


def test_global_targets_use_the_origin_and_home_altitude():
    seen = []

    def to_local(lat, lon, alt):
        seen.append((lat, lon, alt))
        return (5.0, 6.0, -7.0)

    m = M.MAVLink_set_position_target_global_int_message(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, IGNORE_ACC,
                                                         473977420, 85455940, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                         0.0, 0.0)
    sp = from_global_int(m, P, HOVER, to_local, 488.0)
    assert seen == [(pytest.approx(47.397742), pytest.approx(8.545594), 498.0)] and sp.position_m == (5.0, 6.0, -7.0)
    with pytest.raises(SetpointRejected, match="no home"):
        from_global_int(m, P, HOVER, to_local, None)
