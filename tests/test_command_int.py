"""Commands as a GCS sends them (packed and decoded MAVLink to the firmware's protocol, synthetic
simulation time): COMMAND_INT answered as COMMAND_LONG (x, y by frame, INT32_MAX unset), exactly
one COMMAND_ACK for every command (a property test), take-off altitude AMSL, refused senders and
addressing, parameters out of range refused with a reason."""
import math

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from pymavlink.dialects.v20 import common as M

from fc_firmware.commander.commander import MODE_HOLD, MODE_STABILIZED, MODE_TAKEOFF
from fc_firmware.mavlink import commands
from fc_firmware.mavlink.param_service import encode_param
from mission_gcs import HOME, Gcs, texts, vehicle
from simlink.geo import to_global

NAN = math.nan
INT32_MAX = 2**31 - 1
GLOBAL, REL, LOCAL, MISSION = (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_LOCAL_NED,
                               M.MAV_FRAME_MISSION)
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
TARGET = to_global(HOME, 30.0, 40.0, 0.0)            # a goto target 50 m from home
LAT_E7, LON_E7 = round(TARGET.lat_deg * 1e7), round(TARGET.lon_deg * 1e7)


def long_(cmd, *p):
    p = list(p) + [0.0] * (7 - len(p))
    return M.MAVLink_command_long_message(1, 1, cmd, 0, *p)


def int_(cmd, frame, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0, target=(1, 1)):
    return M.MAVLink_command_int_message(*target, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z)


def acks(replies):
    return [r.result for r in replies if r.get_type() == "COMMAND_ACK"]


def on_ground() -> Gcs:
    return Gcs(vehicle())


def armed() -> Gcs:
    gcs = Gcs(vehicle())
    assert acks(gcs.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]
    return gcs


def in_air() -> Gcs:
    return Gcs(vehicle(VEH_ARM_START=1))


def outcome(gcs: Gcs, replies) -> tuple:
    """What a command did: its ACKs, the other replies, the mode, arming, the navigator's target."""
    ap = gcs.g.ap
    others = sorted(r.get_type() for r in replies if r.get_type() not in ("COMMAND_ACK", "STATUSTEXT"))
    return (acks(replies), others, gcs.g.commander.nav_mode, ap.fc.armed, ap.navigator.task,
            ap.params["REF_MODE"], gcs.g.streams.interval(M.MAVLINK_MSG_ID_ATTITUDE))


# (name, vehicle, COMMAND_LONG, COMMAND_INT, expected ACK): the same command both ways
SAME = [
    ("arm", on_ground, long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0),
     int_(M.MAV_CMD_COMPONENT_ARM_DISARM, GLOBAL, 1.0), M.MAV_RESULT_ACCEPTED),
    ("takeoff default", armed, long_(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7),
     int_(M.MAV_CMD_NAV_TAKEOFF, GLOBAL, NAN, NAN, NAN, NAN, INT32_MAX, INT32_MAX, NAN), M.MAV_RESULT_ACCEPTED),
    ("takeoff AMSL", armed, long_(M.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, HOME.alt_m + 7.0),
     int_(M.MAV_CMD_NAV_TAKEOFF, GLOBAL, NAN, 0, 0, NAN, INT32_MAX, INT32_MAX, HOME.alt_m + 7.0),
     M.MAV_RESULT_ACCEPTED),
    ("takeoff relative frame", armed, long_(M.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, HOME.alt_m + 7.0),
     int_(M.MAV_CMD_NAV_TAKEOFF, REL, NAN, 0, 0, NAN, INT32_MAX, INT32_MAX, 7.0), M.MAV_RESULT_ACCEPTED),
    ("land", in_air, long_(M.MAV_CMD_NAV_LAND), int_(M.MAV_CMD_NAV_LAND, GLOBAL, x=INT32_MAX, y=INT32_MAX, z=NAN),
     M.MAV_RESULT_ACCEPTED),
    ("rtl", in_air, long_(M.MAV_CMD_NAV_RETURN_TO_LAUNCH), int_(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, MISSION),
     M.MAV_RESULT_ACCEPTED),
    ("goto", in_air, long_(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, LAT_E7 * 1e-7, LON_E7 * 1e-7, HOME.alt_m + 5.0),
     int_(M.MAV_CMD_DO_REPOSITION, GLOBAL, -1, 1, 0, NAN, LAT_E7, LON_E7, HOME.alt_m + 5.0), M.MAV_RESULT_ACCEPTED),
    ("goto relative frame", in_air,
     long_(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, 90.0, LAT_E7 * 1e-7, LON_E7 * 1e-7, HOME.alt_m + 5.0),
     int_(M.MAV_CMD_DO_REPOSITION, REL, -1, 1, 0, 90.0, LAT_E7, LON_E7, 5.0), M.MAV_RESULT_ACCEPTED),
    ("orbit (MAVSDK's do_orbit)", in_air,
     long_(M.MAV_CMD_DO_ORBIT, 10.0, 2.0, 0, NAN, LAT_E7 * 1e-7, LON_E7 * 1e-7, HOME.alt_m + 5.0),
     int_(M.MAV_CMD_DO_ORBIT, GLOBAL, 10.0, 2.0, 0, NAN, LAT_E7, LON_E7, HOME.alt_m + 5.0), M.MAV_RESULT_ACCEPTED),
    ("goto here (lat, lon unset)", in_air, long_(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, HOME.alt_m + 5.0),
     int_(M.MAV_CMD_DO_REPOSITION, GLOBAL, -1, 1, 0, NAN, INT32_MAX, INT32_MAX, HOME.alt_m + 5.0),
     M.MAV_RESULT_ACCEPTED),
    ("set mode HOLD", in_air, long_(M.MAV_CMD_DO_SET_MODE, CUSTOM, 4, 3),
     int_(M.MAV_CMD_DO_SET_MODE, REL, CUSTOM, 4, 3), M.MAV_RESULT_ACCEPTED),
    ("set mode unsupported", in_air, long_(M.MAV_CMD_DO_SET_MODE, CUSTOM, 9, 0),
     int_(M.MAV_CMD_DO_SET_MODE, MISSION, CUSTOM, 9, 0), M.MAV_RESULT_UNSUPPORTED),
    ("mission start without a mission", on_ground, long_(M.MAV_CMD_MISSION_START, 0),
     int_(M.MAV_CMD_MISSION_START, MISSION, 0), M.MAV_RESULT_DENIED),
    ("set mission current without a mission", on_ground, long_(M.MAV_CMD_DO_SET_MISSION_CURRENT, 0),
     int_(M.MAV_CMD_DO_SET_MISSION_CURRENT, MISSION, 0), M.MAV_RESULT_DENIED),
    ("pause", in_air, long_(M.MAV_CMD_DO_PAUSE_CONTINUE, 0), int_(M.MAV_CMD_DO_PAUSE_CONTINUE, MISSION, 0),
     M.MAV_RESULT_ACCEPTED),
    ("set message interval", on_ground, long_(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 50_000),
     int_(M.MAV_CMD_SET_MESSAGE_INTERVAL, MISSION, M.MAVLINK_MSG_ID_ATTITUDE, 50_000), M.MAV_RESULT_ACCEPTED),
    ("get message interval", on_ground, long_(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE),
     int_(M.MAV_CMD_GET_MESSAGE_INTERVAL, LOCAL, M.MAVLINK_MSG_ID_ATTITUDE), M.MAV_RESULT_ACCEPTED),
    ("request message", on_ground, long_(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
     int_(M.MAV_CMD_REQUEST_MESSAGE, GLOBAL, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION), M.MAV_RESULT_ACCEPTED),
    ("inject failure, SYS_FAILURE_EN 0", on_ground, long_(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, 1, 0),
     int_(M.MAV_CMD_INJECT_FAILURE, MISSION, M.FAILURE_UNIT_SENSOR_GPS, 1, 0), M.MAV_RESULT_DENIED),
    ("capabilities", on_ground, long_(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1),
     int_(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, GLOBAL, 1), M.MAV_RESULT_ACCEPTED),
    ("home", on_ground, long_(M.MAV_CMD_GET_HOME_POSITION), int_(M.MAV_CMD_GET_HOME_POSITION, GLOBAL),
     M.MAV_RESULT_ACCEPTED),
    ("apply inertia", in_air, long_(commands.CMD_APPLY_INERTIA), int_(commands.CMD_APPLY_INERTIA, MISSION),
     M.MAV_RESULT_ACCEPTED),
    ("excite", in_air, long_(commands.CMD_EXCITE, 1), int_(commands.CMD_EXCITE, MISSION, 1), M.MAV_RESULT_ACCEPTED),
    ("change speed", in_air, long_(M.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0, -1), int_(M.MAV_CMD_DO_CHANGE_SPEED, MISSION, 1, 3.0, -1),
     M.MAV_RESULT_ACCEPTED),
    ("set home there", on_ground, long_(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, NAN, LAT_E7 * 1e-7, LON_E7 * 1e-7, HOME.alt_m),
     int_(M.MAV_CMD_DO_SET_HOME, GLOBAL, 0, 0, 0, NAN, LAT_E7, LON_E7, HOME.alt_m), M.MAV_RESULT_ACCEPTED),
    ("fence disable", in_air, long_(M.MAV_CMD_DO_FENCE_ENABLE, 0), int_(M.MAV_CMD_DO_FENCE_ENABLE, MISSION, 0),
     M.MAV_RESULT_ACCEPTED),
    ("loiter unlimited here", in_air, long_(M.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, 0, NAN, NAN, NAN, NAN),
     int_(M.MAV_CMD_NAV_LOITER_UNLIM, GLOBAL, 0, 0, 0, NAN, INT32_MAX, INT32_MAX, NAN), M.MAV_RESULT_ACCEPTED),
    ("land start without a mission", in_air, long_(M.MAV_CMD_DO_LAND_START),
     int_(M.MAV_CMD_DO_LAND_START, GLOBAL, x=INT32_MAX, y=INT32_MAX, z=NAN), M.MAV_RESULT_ACCEPTED),
    ("motor test", on_ground, long_(M.MAV_CMD_DO_MOTOR_TEST, 1, 0, 10, 1, 0), int_(M.MAV_CMD_DO_MOTOR_TEST, MISSION,
     1, 0, 10, 1, x=0), M.MAV_RESULT_ACCEPTED),
]


def test_every_command_handled_has_a_command_int_case():
    assert {case[2].command for case in SAME} == set(commands.COMMANDS)


@pytest.mark.parametrize("name, make, as_long, as_int, result", SAME, ids=[case[0] for case in SAME])
def test_command_int_does_what_command_long_does(name, make, as_long, as_int, result):
    a, b = make(), make()
    done_long, done_int = outcome(a, a.send(as_long)), outcome(b, b.send(as_int))
    assert done_long[0] == [result]
    assert done_int == done_long
    # the same target, within COMMAND_LONG's float32 latitude (~0.4 m): what COMMAND_INT is for
    assert b.g.ap.navigator.target_m == pytest.approx(a.g.ap.navigator.target_m, abs=0.5, nan_ok=True)


def test_command_int_goto_flies_to_the_target_or_stays_when_lat_lon_are_unset():
    gcs = in_air()
    here = gcs.g.ap.state.position_m
    gcs.send(int_(M.MAV_CMD_DO_REPOSITION, GLOBAL, x=INT32_MAX, y=INT32_MAX, z=NAN, p4=NAN))
    assert gcs.g.ap.navigator.target_m == here                          # unset: where it is, not lat 214.7
    replies = gcs.send(int_(M.MAV_CMD_DO_REPOSITION, REL, p4=NAN, x=LAT_E7, y=LON_E7, z=5.0))
    assert acks(replies) == [M.MAV_RESULT_ACCEPTED] and gcs.g.commander.nav_mode == MODE_HOLD
    assert gcs.g.ap.navigator.target_m == pytest.approx((30.0, 40.0, -5.0), abs=0.02)


def test_command_int_local_frames_are_metres_times_1e4(monkeypatch):
    seen = []

    def record(g, *p):
        seen.append(p)
        return commands.Outcome(M.MAV_RESULT_ACCEPTED, [])

    monkeypatch.setitem(commands.COMMANDS, 31099, commands.Command(record, tuple(range(7)), commands.ALL))
    gcs = on_ground()
    for frame in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                  M.MAV_FRAME_BODY_OFFSET_NED):
        assert acks(gcs.send(int_(31099, frame, 1, 2, 3, 4, 25_000, -12_345, -3.0))) == [M.MAV_RESULT_ACCEPTED]
    assert all(p[:4] == (1, 2, 3, 4) and p[4:6] == pytest.approx((2.5, -1.2345)) and p[6] == -3.0 for p in seen)
    gcs.send(int_(31099, GLOBAL, x=473_977_420, y=85_455_940, z=500.0))
    assert seen[-1][4:] == pytest.approx((47.397742, 8.545594, 500.0))
    gcs.send(int_(31099, MISSION, x=7, y=INT32_MAX))                    # only both INT32_MAX are unset
    assert seen[-1][4:6] == (7, INT32_MAX)


@pytest.mark.parametrize("msg, result, why", [
    (int_(M.MAV_CMD_DO_SET_MODE, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, CUSTOM, 4, 3), M.MAV_RESULT_UNSUPPORTED,
     "COMMAND_INT frame 11 not supported"),
    (int_(M.MAV_CMD_NAV_LAND, 99), M.MAV_RESULT_UNSUPPORTED, "COMMAND_INT frame 99 not supported"),
    (int_(M.MAV_CMD_DO_REPOSITION, LOCAL, p4=NAN, x=100_000, y=0, z=-5.0), M.MAV_RESULT_UNSUPPORTED,
     "a position in frame 1"),
    (int_(M.MAV_CMD_DO_REPOSITION, GLOBAL, p4=NAN, x=0x7FF80000, y=0x7FF80000, z=NAN), M.MAV_RESULT_DENIED,
     "a NaN sent as an integer"),
    (int_(M.MAV_CMD_DO_REPOSITION, GLOBAL, p4=NAN, x=INT32_MAX, y=LON_E7, z=NAN), M.MAV_RESULT_DENIED,
     "outside [-90, 90]"),
    (int_(M.MAV_CMD_DO_REPOSITION, GLOBAL, p4=math.inf, x=LAT_E7, y=LON_E7, z=NAN), M.MAV_RESULT_DENIED,
     "param4 not finite"),
    (long_(M.MAV_CMD_DO_REPOSITION, 0, 0, 0, NAN, 2**31, 2**31, NAN), M.MAV_RESULT_DENIED,
     "INT32_MAX in COMMAND_LONG"),
])
def test_bad_command_int_frames_and_coordinates_are_refused_with_a_reason(msg, result, why):
    gcs = in_air()
    replies = gcs.send(msg)
    assert acks(replies) == [result] and any(why in t for t in texts(replies))
    assert gcs.g.commander.nav_mode == MODE_STABILIZED and gcs.g.counters.rejected_commands == 1


# -- take-off altitude: AMSL (PX4), NaN the default --------------------------------------------
@pytest.mark.parametrize("param7, result, climb_m", [
    (NAN, M.MAV_RESULT_ACCEPTED, 2.5),                       # MIS_TAKEOFF_ALT
    (HOME.alt_m + 7.0, M.MAV_RESULT_ACCEPTED, 7.0),
    (5.0, M.MAV_RESULT_ACCEPTED, 2.5),                        # 5 m AMSL, not "5 m above home": the minimum (PX4)
    (0.0, M.MAV_RESULT_ACCEPTED, 2.5),                        # 0 m AMSL: the minimum, MIS_TAKEOFF_ALT
    (HOME.alt_m + 0.2, M.MAV_RESULT_ACCEPTED, 2.5),
    (HOME.alt_m + 2.45, M.MAV_RESULT_ACCEPTED, 2.5),
    (HOME.alt_m + 600.0, M.MAV_RESULT_DENIED, None),
    (math.inf, M.MAV_RESULT_DENIED, None),
])
def test_take_off_altitude_is_amsl(param7, result, climb_m):
    """param7 is AMSL; below home + MIS_TAKEOFF_ALT the minimum is climbed, said when 0.1 m short (PX4's
    navigator), so a client sending the height above home (MAVProxy's ``takeoff 5``) still takes off."""
    gcs = armed()
    replies = gcs.send(long_(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, param7))
    assert acks(replies) == [result]
    minimum = any("using the minimum take-off altitude" in t.text for t in gcs.g.reporter.take())
    assert minimum == (math.isfinite(param7) and param7 - HOME.alt_m < 2.5 - 0.1)
    ap = gcs.g.ap
    if climb_m is None:
        assert gcs.g.commander.nav_mode != MODE_TAKEOFF and texts(replies)
        return
    assert gcs.g.commander.nav_mode == MODE_TAKEOFF
    assert ap.navigator.target_m[2] == pytest.approx(ap.home.down_m - climb_m)


# -- exactly one ACK ---------------------------------------------------------------------------
def test_apply_inertia_outside_att_j_x_s_range_is_denied_and_answered_once():
    g = vehicle(MIAC_J_MAX=5.0, VEH_ARM_START=1)
    g.fc.roll.estimator.raw_inertia = 3.0                    # ATT_J_X allows at most 1 kg m^2
    before = g.fc.params["ATT_J_X"], g.fc.params["ATT_J_Y"]
    replies = Gcs(g).send(long_(commands.CMD_APPLY_INERTIA))
    assert acks(replies) == [M.MAV_RESULT_DENIED] and any("ATT_J_X" in t for t in texts(replies))
    assert (g.fc.params["ATT_J_X"], g.fc.params["ATT_J_Y"]) == before


def test_a_fault_in_a_handler_is_answered_failed_counted_and_reported(monkeypatch):
    def broken(g):
        raise ZeroDivisionError("boom")

    monkeypatch.setitem(commands.COMMANDS, M.MAV_CMD_NAV_LAND, commands.Command(broken))
    gcs = in_air()
    replies = gcs.send(long_(M.MAV_CMD_NAV_LAND)) + gcs.send(long_(M.MAV_CMD_NAV_LAND))
    assert acks(replies) == [M.MAV_RESULT_FAILED] * 2
    assert len(texts(replies)) == 1 and "ZeroDivisionError" in texts(replies)[0]      # rate-limited
    assert gcs.g.counters.command_faults == 2 and gcs.g.counters.rejected_commands == 2


FLOATS = st.one_of(st.floats(width=32), st.sampled_from([NAN, math.inf, -math.inf, 0.0, 1.0, -1.0, 2.0**31]))
INTS = st.one_of(st.integers(-2**31, INT32_MAX), st.sampled_from([INT32_MAX, 0x7FF80000, 0]))
IDS = st.one_of(st.sampled_from(sorted(commands.COMMANDS)), st.integers(0, 65535))
FRAMES = st.one_of(st.sampled_from([GLOBAL, REL, LOCAL, MISSION, M.MAV_FRAME_GLOBAL, M.MAV_FRAME_BODY_NED]),
                   st.integers(0, 255))
START = st.sampled_from([on_ground, armed, in_air])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(START, st.lists(st.tuples(st.booleans(), IDS, FRAMES, st.lists(FLOATS, min_size=7, max_size=7),
                                 INTS, INTS), min_size=1, max_size=4))
def test_every_command_gets_exactly_one_ack_and_nothing_raises(start, sent):
    gcs = start()
    for as_int, cmd, frame, p, x, y in sent:
        msg = (int_(cmd, frame, *p[:4], x=x, y=y, z=p[6]) if as_int else long_(cmd, *p))
        replies = gcs.send(msg)                       # the replies are packed too: every one can be sent
        got = [r for r in replies if r.get_type() == "COMMAND_ACK"]
        assert len(got) == 1 and got[0].command == cmd
        assert (got[0].target_system, got[0].target_component) == (255, 190)


# -- who may change anything, and to whom it is addressed ------------------------------------
def param_set(name: str, value: float, integer: bool = False, target=(1, 1)):
    return M.MAVLink_param_set_message(*target, name.encode(), *encode_param(value, integer))


@pytest.mark.parametrize("sender", [(0, 190), (0, 0), (1, 1)])
def test_param_set_and_commands_from_system_0_or_the_vehicle_itself_are_ignored(sender):
    g = vehicle()
    spoof = Gcs(g, *sender)
    before = g.fc.params["MIS_TAKEOFF_ALT"]
    replies = (spoof.send(param_set("MIS_TAKEOFF_ALT", 9.0)) + spoof.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
               + spoof.send(int_(M.MAV_CMD_COMPONENT_ARM_DISARM, GLOBAL, 1.0))
               + spoof.send(M.MAVLink_set_mode_message(1, CUSTOM, 0x03040000)))
    assert g.fc.params["MIS_TAKEOFF_ALT"] == before and not g.fc.armed and g.commander.nav_mode == MODE_STABILIZED
    assert {r.get_type() for r in replies} == {"STATUSTEXT"}           # no ACK, no PARAM_VALUE
    said = texts(replies)
    assert len(said) == 4 and all("ignored" in t for t in said)
    assert g.counters.rejected_senders == 4
    assert acks(Gcs(g).send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]    # a real GCS


def test_refused_senders_are_reported_to_every_peer_rate_limited():
    g = vehicle()
    spoof = Gcs(g, 0, 0)
    m = spoof.rx.decode(bytearray(param_set("MIS_TAKEOFF_ALT", 9.0).pack(spoof.mav)))
    replies = [r for k in range(5) for r in g.handle(m, k * 100_000)]
    assert replies and all(not r.to_sender for r in replies)
    said = texts(r.msg for r in replies)
    assert len(said) == 1 and "system 0" in said[0]
    assert g.counters.rejected_senders == 5 and g.fc.params["MIS_TAKEOFF_ALT"] != 9.0


def test_a_companion_computer_on_the_vehicle_s_system_may_send_commands():
    """System 1, component 191 (e.g. MAVROS onboard): PX4 accepts it; only 1/1 itself is refused."""
    g = vehicle()
    companion = Gcs(g, 1, 191)
    assert acks(companion.send(long_(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))) == [M.MAV_RESULT_ACCEPTED]
    assert g.fc.armed and g.counters.rejected_senders == 0


@pytest.mark.parametrize("target, applied", [((1, 1), True), ((0, 0), True), ((1, 0), True), ((2, 1), False),
                                             ((1, 191), False), ((2, 0), False)])
def test_param_set_and_commands_follow_their_target(target, applied):
    g = vehicle()
    gcs = Gcs(g)
    replies = gcs.send(param_set("MIS_TAKEOFF_ALT", 9.0, target=target))
    assert (g.fc.params["MIS_TAKEOFF_ALT"] == 9.0) == applied
    assert bool([r for r in replies if r.get_type() == "PARAM_VALUE"]) == applied
    replies = gcs.send(int_(M.MAV_CMD_COMPONENT_ARM_DISARM, GLOBAL, 1.0, target=target))
    assert g.fc.armed == applied and acks(replies) == ([M.MAV_RESULT_ACCEPTED] if applied else [])
