"""The commands stock clients send beyond flying: DO_CHANGE_SPEED (MAVSDK set_current_speed),
DO_SET_HOME, DO_FENCE_ENABLE (MAVProxy fence enable / disable), NAV_LOITER_UNLIM, DO_LAND_START
(MAVProxy land), DO_MOTOR_TEST, an unknown command, and a fence with a zero-radius circle
(MAVSDK's geofence example). Semantics on the firmware's protocol at synthetic time; what the
flight does in the in-process lockstep engine (the plant's physics, deterministic), commands
handed to the firmware's own protocol object between iterations."""
import math

import pytest
from pymavlink.dialects.v20 import common as M

from fc_firmware.commander.commander import MODE_HOLD, MODE_LAND, MODE_MISSION
from fc_firmware.navigator.mission import items as it
from gcs_tools import engine
from mission_gcs import HOME, Gcs, texts, waypoint
from simlink.geo import to_global
from test_command_int import acks, armed, in_air, long_, on_ground
from test_mode_gate import level

NAN = math.nan


def queued(gcs: Gcs) -> list[str]:
    """The STATUSTEXTs the vehicle queued for its next telemetry (events, not the sender's replies)."""
    return [n.text for n in gcs.g.commander.take_notices()] + [t.text for t in gcs.g.reporter.take()]


def global_of(north_m: float, east_m: float):
    return to_global(HOME, north_m, east_m, 0.0)


# -- an unknown command ---------------------------------------------------------------------------
def test_an_unknown_command_is_unsupported_and_named_once_per_second():
    gcs = on_ground()
    first = gcs.send(long_(M.MAV_CMD_DO_SET_ROI_NONE))
    assert acks(first) == [M.MAV_RESULT_UNSUPPORTED]
    assert any("MAV_CMD_DO_SET_ROI_NONE" in t for t in texts(first))
    again = gcs.send(long_(M.MAV_CMD_DO_SET_ROI_NONE))
    assert acks(again) == [M.MAV_RESULT_UNSUPPORTED] and texts(again) == []        # rate-limited
    assert gcs.g.counters.rejected_commands == 2
    other = gcs.send(long_(M.MAV_CMD_DO_DIGICAM_CONTROL))                             # another command: its own text
    assert any("MAV_CMD_DO_DIGICAM_CONTROL" in t for t in texts(other))
    gcs.now_us = 1_500_000
    later = gcs.send(long_(M.MAV_CMD_DO_SET_ROI_NONE))
    assert any("MAV_CMD_DO_SET_ROI_NONE" in t and "+1 more" in t for t in texts(later))


# -- DO_CHANGE_SPEED --------------------------------------------------------------------------------
def test_change_speed_sets_the_cruise_speed_and_minus_one_restores_the_default():
    gcs = in_air()
    nav, p = gcs.g.ap.navigator, gcs.g.ap.params
    assert acks(gcs.send(long_(M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1))) == [M.MAV_RESULT_ACCEPTED]
    assert nav.limits().xy_m_s == 2.0
    assert acks(gcs.send(long_(M.MAV_CMD_DO_CHANGE_SPEED, 1, 50.0, -1))) == [M.MAV_RESULT_ACCEPTED]
    assert nav.limits().xy_m_s == p["MPC_XY_VEL_MAX"]                                 # at most the maximum
    assert acks(gcs.send(long_(M.MAV_CMD_DO_CHANGE_SPEED, 2, 1.0, -1))) == [M.MAV_RESULT_ACCEPTED]
    assert nav.limits().up_m_s == 1.0
    assert acks(gcs.send(long_(M.MAV_CMD_DO_CHANGE_SPEED, 1, -1, -1))) == [M.MAV_RESULT_ACCEPTED]
    assert nav.limits().xy_m_s == p["MPC_XY_CRUISE"]
    assert acks(gcs.send(long_(M.MAV_CMD_DO_CHANGE_SPEED, 7, 2.0, -1))) == [M.MAV_RESULT_DENIED]


# -- DO_SET_HOME ------------------------------------------------------------------------------------
def test_set_home_to_a_position_is_kept_through_arming_and_sent():
    gcs = on_ground()
    there = global_of(20.0, -10.0)
    replies = gcs.send(long_(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, NAN, there.lat_deg, there.lon_deg, HOME.alt_m + 1.0))
    assert acks(replies) == [M.MAV_RESULT_ACCEPTED]
    ap = gcs.g.ap
    # within COMMAND_LONG's float32 latitude (~0.4 m)
    assert (ap.home.north_m, ap.home.east_m, ap.home.down_m) == pytest.approx((20.0, -10.0, -1.0), abs=0.5)
    sent = [r for r in replies if r.get_type() == "HOME_POSITION"]
    assert len(sent) == 1 and sent[0].latitude == pytest.approx(there.lat_deg * 1e7, abs=50)
    assert acks(gcs.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]
    assert (ap.home.north_m, ap.home.east_m) == pytest.approx((20.0, -10.0), abs=0.5)      # arming kept it


def test_set_home_here_and_a_missing_position():
    gcs = in_air()
    ap = gcs.g.ap
    ap.home = ap.home._replace(north_m=99.0)
    assert acks(gcs.send(long_(M.MAV_CMD_DO_SET_HOME, 1))) == [M.MAV_RESULT_ACCEPTED]
    assert (ap.home.north_m, ap.home.east_m, ap.home.down_m) == pytest.approx(ap.state.position_m)
    assert not ap.manual_home
    assert acks(gcs.send(long_(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, NAN, NAN, NAN, NAN))) == [M.MAV_RESULT_DENIED]


# -- DO_FENCE_ENABLE --------------------------------------------------------------------------------
def fence_away() -> list:
    """An inclusion polygon 100 m north of home: the vehicle at home is outside it."""
    return [waypoint(n, e, 0, command=it.POLYGON_INCLUSION)._replace(param1=4.0)
            for n, e in ((100, -10), (100, 10), (120, 10), (120, -10))]


def test_fence_disable_lets_the_vehicle_arm_outside_the_fence_and_enable_refuses_again():
    gcs = on_ground()
    assert gcs.upload(fence_away(), it.FENCE)[0] == M.MAV_MISSION_ACCEPTED
    gcs.g.ap.step(level(10_000))                                                  # the fence taken
    assert acks(gcs.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    assert acks(gcs.send(long_(M.MAV_CMD_DO_FENCE_ENABLE, 0))) == [M.MAV_RESULT_ACCEPTED]
    assert acks(gcs.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]
    assert acks(gcs.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))) == [M.MAV_RESULT_ACCEPTED]
    assert acks(gcs.send(long_(M.MAV_CMD_DO_FENCE_ENABLE, 1))) == [M.MAV_RESULT_ACCEPTED]
    assert acks(gcs.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    assert acks(gcs.send(long_(M.MAV_CMD_DO_FENCE_ENABLE, 2))) == [M.MAV_RESULT_UNSUPPORTED]
    assert gcs.download(it.FENCE)                                                     # the plan is kept


# -- a zero-radius circle (MAVSDK's geofence example) --------------------------------------------
def test_a_polygon_with_a_zero_radius_circle_is_stored_and_the_circle_encloses_nothing():
    gcs = on_ground()
    square = [waypoint(n, e, 0, command=it.POLYGON_INCLUSION)._replace(param1=4.0)
              for n, e in ((-11, -7), (11, -7), (11, 7), (-11, 7))]            # MAVSDK's +-0.0001 deg square
    circle = waypoint(0, 0, 0, command=it.CIRCLE_INCLUSION)._replace(param1=0.0)
    assert gcs.upload(square + [circle], it.FENCE)[0] == M.MAV_MISSION_ACCEPTED
    ap = gcs.g.ap
    ap.step(level(10_000))
    assert [z.inclusion and len(z.vertices) for z in ap.fence.zones] == [4]          # the polygon only
    assert any("radius 0" in t for t in queued(gcs))
    assert acks(gcs.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]   # inside it
    assert not ap.inside_fence((30.0, 0.0, -2.0))                                   # the polygon holds



def test_mavsdks_placeholder_circle_at_latitude_0_longitude_0_is_stored_and_ignored():
    """MAVSDK's geofence example sends its placeholder as Circle(Point(0, 0), 0): thousands of km
    from home, which is no matter for a circle that encloses nothing (PX4 stores the plan and drops
    a zone that does not contain home); a real zone that far is still refused."""
    gcs = on_ground()
    square = [waypoint(n, e, 0, command=it.POLYGON_INCLUSION)._replace(param1=4.0)
              for n, e in ((-11, -7), (11, -7), (11, 7), (-11, 7))]
    placeholder = waypoint(0, 0, 0, command=it.CIRCLE_INCLUSION)._replace(param1=0.0, x=0, y=0)
    assert gcs.upload(square + [placeholder], it.FENCE)[0] == M.MAV_MISSION_ACCEPTED
    gcs.g.ap.step(level(10_000))
    assert [z.inclusion and len(z.vertices) for z in gcs.g.ap.fence.zones] == [4]
    assert gcs.upload(square + [placeholder._replace(param1=10.0)], it.FENCE)[0] == M.MAV_MISSION_INVALID_PARAM5_X

# -- NAV_LOITER_UNLIM ---------------------------------------------------------------------------------
def test_loiter_unlimited_holds_here_or_flies_to_its_position():
    gcs = in_air()
    assert acks(gcs.send(long_(M.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, 0, NAN, NAN, NAN, NAN))) == [M.MAV_RESULT_ACCEPTED]
    assert gcs.g.commander.nav_mode == MODE_HOLD
    there = global_of(15.0, 5.0)
    assert acks(gcs.send(long_(M.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, 0, NAN, there.lat_deg, there.lon_deg,
                               HOME.alt_m + 6.0))) == [M.MAV_RESULT_ACCEPTED]
    assert gcs.g.ap.navigator.target_m == pytest.approx((15.0, 5.0, -6.0), abs=0.5)


# -- DO_LAND_START ------------------------------------------------------------------------------------
def landing_mission() -> list:
    return [waypoint(0, 0, 5, command=it.TAKEOFF), waypoint(40, 0, 8), waypoint(40, 40, 8),
            it.make(it.DO_LAND_START, M.MAV_FRAME_MISSION), waypoint(10, 10, 4), waypoint(10, 10, 0, command=it.LAND)]


def test_land_start_jumps_to_the_landing_sequence_or_lands_here():
    gcs = in_air()
    assert gcs.upload(landing_mission())[0] == M.MAV_MISSION_ACCEPTED
    assert acks(gcs.send(long_(M.MAV_CMD_DO_LAND_START))) == [M.MAV_RESULT_ACCEPTED]
    ap = gcs.g.ap
    assert gcs.g.commander.nav_mode == MODE_MISSION and ap.mission.current == 3
    plain = in_air()                                                               # no mission: land here
    assert acks(plain.send(long_(M.MAV_CMD_DO_LAND_START))) == [M.MAV_RESULT_ACCEPTED]
    assert plain.g.commander.nav_mode == MODE_LAND
    ground = armed()                                                               # on the ground: nothing to land
    assert acks(ground.send(long_(M.MAV_CMD_DO_LAND_START))) == [M.MAV_RESULT_TEMPORARILY_REJECTED]


# -- DO_MOTOR_TEST ------------------------------------------------------------------------------------
def test_motor_test_follows_px4s_rules():
    gcs = on_ground()
    ap = gcs.g.ap

    def test(*p):
        return acks(gcs.send(long_(M.MAV_CMD_DO_MOTOR_TEST, *p)))

    assert test(2, 1, 10, 1, 0) == [M.MAV_RESULT_UNSUPPORTED]           # throttle type 1 (PWM)
    assert test(2, 0, 10, 1, 4) == [M.MAV_RESULT_UNSUPPORTED]           # four motors at once
    assert test(5, 0, 10, 1, 0) == [M.MAV_RESULT_DENIED]                # no motor 5
    assert test(2, 0, 150, 0, 1) == [M.MAV_RESULT_ACCEPTED]             # clamped to 100 %, timeout 0: 3 s
    assert ap.motor_test.output(1_000_000) == (0.0, 1.0, 0.0, 0.0)
    assert ap.motor_test.output(3_000_000) is None                      # PX4's 3 s limit
    assert test(2, 0, 20, 10, 1) == [M.MAV_RESULT_ACCEPTED]             # 10 s asked: 3 s
    assert ap.motor_test.output(2_900_000) == (0.0, 0.2, 0.0, 0.0)
    assert test(2, 0, 0, 1, 1) == [M.MAV_RESULT_ACCEPTED]               # 0 %: stopped
    assert ap.motor_test.output(0) is None
    ap.params.set("COM_MOT_TEST_EN", 0)
    assert test(1, 0, 10, 1, 0) == [M.MAV_RESULT_DENIED]
    ap.params.set("COM_MOT_TEST_EN", 1)
    assert acks(gcs.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]
    assert test(1, 0, 10, 1, 0) == [M.MAV_RESULT_DENIED]                # armed


def test_arming_ends_a_motor_test():
    gcs = on_ground()
    assert acks(gcs.send(long_(M.MAV_CMD_DO_MOTOR_TEST, 3, 0, 30, 2, 0))) == [M.MAV_RESULT_ACCEPTED]
    assert acks(gcs.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]
    assert gcs.g.ap.motor_test.output(0) is None


# -- flown: the in-process lockstep engine ----------------------------------------------------------
GROUND = """
[scenario]
name = "commands"
duration_s = 1e6

[plant]
ground_z_m = 0.0
"""


class Flight:
    """A vehicle on the ground in the lockstep engine; a GCS's messages handed to its protocol."""

    def __init__(self, tmp_path, *params: str) -> None:
        path = tmp_path / "commands.toml"
        path.write_text(GROUND)
        self.flight = engine.InProcessFlight(path, str(tmp_path / "commands.tlog"), params, progress_s=1e9)
        self.fw = self.flight.fw
        self.ap = self.fw.ap
        self.gcs = Gcs(self.fw.gcs)
        self.period_us = self.flight.scenario.sample_period_us

    @property
    def now_us(self) -> int:
        return self.flight.sim.time_us

    def run(self, seconds: float, until=None) -> None:
        f = self.flight
        for _ in range(round(seconds * 1e6 / self.period_us)):
            answer = f.firmware(f.sample())
            self.answer = answer
            f.command(answer)
            f.step()
            if until is not None and until():
                return

    def send(self, msg) -> list:
        self.gcs.now_us = self.now_us
        return self.gcs.send(msg)

    def take_off(self, height_m: float = 5.0) -> None:
        self.run(0.5)
        assert acks(self.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]
        assert acks(self.send(long_(M.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN,
                                    HOME.alt_m + height_m))) == [M.MAV_RESULT_ACCEPTED]
        self.run(20.0, until=lambda: self.ap.commander.nav_mode == MODE_HOLD)
        assert self.ap.commander.nav_mode == MODE_HOLD

    def speed_m_s(self) -> float:
        v = self.ap.state.velocity_m_s
        return math.hypot(v[0], v[1])

    def close(self) -> None:
        self.fw.close()


@pytest.fixture
def flight(tmp_path):
    f = Flight(tmp_path)
    yield f
    f.close()


def test_flown_change_speed_slows_the_goto_being_flown(flight):
    flight.take_off()
    there = global_of(80.0, 0.0)
    assert acks(flight.send(long_(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, there.lat_deg, there.lon_deg,
                                  HOME.alt_m + 5.0))) == [M.MAV_RESULT_ACCEPTED]
    flight.run(8.0)
    cruise = flight.speed_m_s()
    assert cruise == pytest.approx(flight.ap.params["MPC_XY_CRUISE"], rel=0.15)
    assert acks(flight.send(long_(M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1))) == [M.MAV_RESULT_ACCEPTED]
    flight.run(5.0)
    assert flight.speed_m_s() == pytest.approx(2.0, rel=0.15)
    assert acks(flight.send(long_(M.MAV_CMD_DO_CHANGE_SPEED, 1, -1, -1))) == [M.MAV_RESULT_ACCEPTED]
    flight.run(4.0)
    assert flight.speed_m_s() == pytest.approx(cruise, rel=0.15)


def test_flown_land_start_lands_at_the_missions_landing_point(flight):
    assert flight.gcs.upload(landing_mission())[0] == M.MAV_MISSION_ACCEPTED
    flight.run(0.5)
    assert acks(flight.send(long_(M.MAV_CMD_MISSION_START, 0))) == [M.MAV_RESULT_ACCEPTED]
    flight.run(40.0, until=lambda: flight.ap.mission.current == 2)       # on the leg to the far corner
    assert flight.ap.mission.current == 2
    assert acks(flight.send(long_(M.MAV_CMD_DO_LAND_START))) == [M.MAV_RESULT_ACCEPTED]
    flight.run(60.0, until=lambda: not flight.ap.fc.armed)
    north, east, _ = flight.ap.state.position_m
    assert not flight.ap.fc.armed and math.hypot(north - 10.0, east - 10.0) < 1.5      # on the LAND item
    assert 2 not in flight.ap.mission.reached                                          # the corner was skipped


def test_flown_set_home_then_rtl_returns_to_the_new_home(flight):
    flight.take_off()
    there = global_of(25.0, 15.0)
    assert acks(flight.send(long_(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, NAN, there.lat_deg, there.lon_deg,
                                  HOME.alt_m))) == [M.MAV_RESULT_ACCEPTED]
    assert acks(flight.send(long_(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))) == [M.MAV_RESULT_ACCEPTED]
    flight.run(90.0, until=lambda: not flight.ap.fc.armed)
    north, east, _ = flight.ap.state.position_m
    assert not flight.ap.fc.armed and math.hypot(north - 25.0, east - 15.0) < 1.5


def test_flown_motor_test_spins_one_rotor_in_the_plant_and_stops_at_its_timeout(flight):
    flight.run(0.5)
    assert acks(flight.send(long_(M.MAV_CMD_DO_MOTOR_TEST, 2, 0, 30, 1.0, 0))) == [M.MAV_RESULT_ACCEPTED]
    flight.run(0.5)
    answer = flight.answer
    assert answer.mode & M.MAV_MODE_FLAG_SAFETY_ARMED and not flight.ap.fc.armed      # outputs live, disarmed
    assert list(answer.controls[:4]) == pytest.approx([0.0, 0.3, 0.0, 0.0])
    rotors = flight.flight.sim.vehicle.omega_rad_s
    w_max = flight.ap.params["MOT_OMEGA_MAX"]
    assert rotors[1] > 0.2 * w_max and max(rotors[0], rotors[2], rotors[3]) < 0.01 * w_max
    flight.run(0.6)                                                                     # past the 1 s timeout
    assert not flight.answer.mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert list(flight.answer.controls[:4]) == [0.0] * 4
