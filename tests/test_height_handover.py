"""Mode hand-overs are bumpless in height: the pure units (synthetic time) and lockstep flights.

A mode change in the air hands the height from one loop to another (the position loops, the
paper's height loop) or from one reference to another. It must not cut or kick the thrust: the new
reference starts from the vehicle's motion and the old reference's acceleration, and the paper's
loop takes over only once the vertical velocity loop has brought the vehicle to rest
(fc_firmware.control.height.HeightLock), as PX4's altitude task locks the altitude where its
velocity smoothing came to rest.
"""
import math

import pytest

from fc_firmware.commander.modes import MODE_ALTCTL, MODE_HOLD, MODE_LAND, MODE_POSCTL, MODE_STABILIZED
from fc_firmware.control.height import LOCK_SPEED_M_S, HeightLock
from fc_firmware.control.position import GRAVITY_M_S2, PositionController, Setpoint, State
from fc_firmware.control.trajectory import VerticalTrajectory
from fc_firmware.parameters.param_table import make_param_table

from test_stateful_gcs import SAFETY, GroundStationSession

NAN = math.nan


# -- the pure units ------------------------------------------------------------------------------------
def test_the_height_lock_waits_for_rest_after_the_position_loops_flew():
    lock = HeightLock()
    assert lock.update(-2.0, -2.0, 0.0, True)                    # the paper's flights: locked from the start
    lock.release()
    assert not lock.update(-2.0, -1.9, 0.0, True)                # still climbing: the velocity loop brakes
    assert not lock.update(0.5 * LOCK_SPEED_M_S, -2.0 * LOCK_SPEED_M_S, 0.0, True)   # the vehicle lags
    assert not lock.update(0.0, 0.0, 0.5, True)                  # a climb asked: the velocity loop flies it
    assert lock.update(0.5 * LOCK_SPEED_M_S, -0.5 * LOCK_SPEED_M_S, 0.0, True)
    assert lock.update(-3.0, -3.0, 0.0, True)                    # once locked, it stays locked
    lock.release()
    assert lock.update(-2.0, -2.0, 0.0, False)                   # no estimate or on the ground: at once


def test_a_new_kind_of_vertical_reference_starts_with_the_old_ones_acceleration():
    """Position target (RTL's climb, accelerating) to a climb rate (LAND, the sticks): the
    reference's acceleration carries over instead of stepping to zero (a thrust step)."""
    p = make_param_table()
    v = VerticalTrajectory()
    for _ in range(20):                                           # a 20 m climb starts: accelerating upwards
        v.to_position(-20.0, 0.0, 0.0, 0.01, 3.0, 1.5, p["MPC_ACC_UP_MAX"], 8.0)
    a_before = v.a
    assert a_before < -0.5
    _, a_after = v.to_velocity(0.0, v.v, 0.01, p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"], 8.0)
    assert abs(a_after - a_before) <= 8.0 * 0.01 + 1e-9          # one jerk-limited step from where it was


def test_after_release_the_position_loops_start_from_the_vehicles_height():
    """Flown at 5 m, then the paper's loop flew (the vehicle drifted to 8 m): the position loops
    take over at 8 m with hover thrust, not pulled towards the 5 m their reference was left at."""
    p = make_param_table()
    pc = PositionController(p)
    hover = p["VEH_MASS"] * GRAVITY_M_S2
    at_5 = State((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), 0.0)
    for _ in range(300):
        pc.update(at_5, Setpoint(position_m=(0.0, 0.0, -5.0)), 0.01)
    pc.release()
    at_8 = State((0.0, 0.0, -8.0), (0.0, 0.0, 0.0), 0.0)
    out = pc.update(at_8, Setpoint(position_m=(0.0, 0.0, -8.0)), 0.01)
    assert out.thrust_n == pytest.approx(hover, rel=0.02)


# -- lockstep flights ------------------------------------------------------------------------------------
def climbing_session() -> GroundStationSession:
    """In the air at 2 m, RTL climbing to its return altitude (accelerating, then at speed)."""
    session = GroundStationSession()
    session.start(start="air", height_m=2.0)
    session.rtl()
    session.v.iterate(100)
    assert session.v.flight.fw.ap.state.velocity_m_s[2] < -1.0, "RTL should climb here"
    return session


@pytest.mark.parametrize("mode", [MODE_STABILIZED, MODE_ALTCTL, MODE_POSCTL, MODE_HOLD, MODE_LAND],
                         ids=["STABILIZED", "ALTCTL", "POSCTL", "HOLD", "LAND"])
def test_a_mode_change_during_a_climb_brakes_within_the_acceleration_limit(mode):
    """The climb ends no harder than MPC_ACC_DOWN_MAX allows (thrust >= m (g - MPC_ACC_DOWN_MAX),
    less a margin for the velocity loop's error), and the new mode then holds a height."""
    session = climbing_session()
    i0 = len(session.v.memory.data().time_us)
    session.set_mode(mode=mode)
    session.wait(seconds=3.0)
    d = session.v.memory.data()
    u = d["u1_ach_n"][i0:]
    p = session.v.flight.fw.ap.params
    floor = 1.0 - p["MPC_ACC_DOWN_MAX"] / GRAVITY_M_S2 - 0.05
    assert u.min() >= floor * SAFETY.hover_thrust_n, f"thrust {u.min() / SAFETY.hover_thrust_n:.2f} x hover"
    if mode != MODE_LAND:
        session.wait(seconds=6.0)
        assert abs(session.v.memory.data()["vd_m_s"][-1]) < 0.1  # at rest again
    session.safe()
    if mode == MODE_STABILIZED:
        assert session.v.flight.fw.ap.height_lock.locked          # the paper's loop holds it now


def test_back_from_stabilized_the_position_loops_start_where_the_vehicle_is():
    """HOLD at 4 m, STABILIZED with a climb stick to 7 m, then ALTCTL: no pull back to 4 m."""
    session = climbing_session()
    session.set_mode(mode=MODE_HOLD)
    session.wait(seconds=6.0)
    session.set_mode(mode=MODE_STABILIZED)
    session.wait(seconds=1.0)
    ap = session.v.flight.fw.ap
    assert ap.height_lock.locked
    ap.fc.height_offset_m += 3.0                                  # the paper's loop climbs 3 m (as a climb stick)
    session.wait(seconds=6.0)
    z_before = ap.state.position_m[2]
    i0 = len(session.v.memory.data().time_us)
    session.set_mode(mode=MODE_ALTCTL)
    session.wait(seconds=3.0)
    d = session.v.memory.data()
    assert abs(d["z_m"][-1] - z_before) < 0.2
    u = d["u1_ach_n"][i0:] / SAFETY.hover_thrust_n
    assert 0.9 < u.min() and u.max() < 1.1
    session.safe()
