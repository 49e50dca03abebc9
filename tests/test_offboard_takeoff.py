"""Offboard from the ground, as MAVSDK-Python's offboard examples fly it: arm, start OFFBOARD with a
target at the vehicle, then a position target 5 m up (offboard_position_ned.py) or an upward
velocity (offboard_velocity_ned.py): the vehicle takes off (PX4's FlightTask::_checkTakeoff: a
position setpoint more than a little above, or a velocity setpoint upwards). A target at the
vehicle's height leaves it on the ground (auto-disarm, as PX4). The in-process lockstep engine."""
import pytest
from pymavlink.dialects.v20 import common as M

from fc_firmware.commander.commander import MODE_OFFBOARD
from test_client_commands import Flight, acks, long_
from test_offboard_intake import NO_ACC, NO_POS, NO_VEL, YAW, local

POSITION, VELOCITY = NO_VEL | NO_ACC | YAW, NO_POS | NO_ACC | YAW
AT_REST = local(POSITION, x=0.0, y=0.0, z=0.0)


@pytest.fixture
def flight(tmp_path):
    f = Flight(tmp_path)
    yield f
    f.close()


def stream(f: Flight, target, seconds: float) -> None:
    for _ in range(round(seconds / 0.05)):           # 20 Hz, as MAVSDK's offboard plugin
        f.send(target)
        f.run(0.05)


def start_offboard(f: Flight) -> None:
    f.run(0.5)
    stream(f, AT_REST, 0.5)
    assert acks(f.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]
    assert acks(f.send(long_(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6))) == [M.MAV_RESULT_ACCEPTED]


@pytest.mark.parametrize("target", [local(POSITION, x=0.0, y=0.0, z=-5.0),
                                    local(VELOCITY, vx=0.0, vy=0.0, vz=-2.0)], ids=["position-5m-up", "velocity-2m_s-up"])
def test_offboard_target_above_takes_off_from_the_ground(flight, target):
    start_offboard(flight)
    stream(flight, AT_REST, 1.0)
    stream(flight, target, 4.0)
    ap = flight.ap
    assert ap.commander.nav_mode == MODE_OFFBOARD and ap.fc.armed and not ap.land.landed
    assert ap.state.position_m[2] < -3.0, ap.state.position_m


def test_offboard_target_at_the_vehicle_stays_on_the_ground(flight):
    start_offboard(flight)
    stream(flight, AT_REST, 4.0)
    assert flight.ap.land.landed and abs(flight.ap.state.position_m[2]) < 0.1
