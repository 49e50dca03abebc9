"""The mission microservice against pymavlink, without sockets, on synthetic simulation time:
upload / download round trips, clear, set current, every invalid item class with its
MAV_MISSION_RESULT, interrupted uploads (the stored mission intact), retries and timeouts,
out-of-sequence and duplicate messages, two ground stations, and a fuzz of 1000 messages."""
import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission import transfer, validation
from fc_firmware.navigator.mission.items import f32

from mission_gcs import REL, Gcs, as_tuples, item_message, texts, vehicle, waypoint

SQUARE = [waypoint(0.0, 0.0, 5.0, command=it.TAKEOFF), waypoint(20.0, 0.0, 5.0, 1.0), waypoint(20.0, 20.0, 5.0),
          waypoint(0.0, 0.0, 5.0, command=it.LAND)]
OTHER = [waypoint(-10.0, 5.0, 8.0), waypoint(-10.0, -5.0, 8.0, 2.0), it.make(it.RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION)]


def acks(msgs) -> list[int]:
    return [m.type for m in msgs if m.get_type() == "MISSION_ACK"]


def requests(msgs) -> list[int]:
    return [m.seq for m in msgs if m.get_type() == "MISSION_REQUEST_INT"]


def test_upload_download_clear_round_trip_and_the_capability_bit():
    g = vehicle()
    gcs = Gcs(g)
    result, seen = gcs.upload(SQUARE)
    assert result == M.MAV_MISSION_ACCEPTED
    assert requests(seen) == [0, 1, 2, 3]                 # each item asked for once, in order
    assert gcs.stored() == as_tuples(SQUARE)
    assert [m.current for m in gcs.download()] == [1, 0, 0, 0]
    # the legacy MISSION_REQUEST is answered with MISSION_ITEM_INT (the spec, PX4)
    assert [(m.x, m.y) for m in gcs.download(legacy=True)] == [(i.x, i.y) for i in SQUARE]
    assert acks(gcs.send(M.MAVLink_mission_clear_all_message(1, 1, it.MISSION))) == [M.MAV_MISSION_ACCEPTED]
    assert gcs.download() == []
    caps = g.message_by_id(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).capabilities
    assert caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT and caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE


def test_an_empty_upload_clears_and_clear_all_clears_every_type():
    g = vehicle()
    gcs = Gcs(g)
    gcs.upload(SQUARE)
    fence = [waypoint(0.0, 0.0, 0.0, command=it.CIRCLE_INCLUSION)._replace(param1=100.0)]
    assert gcs.upload(fence, it.FENCE)[0] == M.MAV_MISSION_ACCEPTED
    assert gcs.upload([waypoint(30.0, 0.0, 10.0, command=it.RALLY_POINT)], it.RALLY)[0] == M.MAV_MISSION_ACCEPTED
    assert [len(gcs.download(t)) for t in (it.MISSION, it.FENCE, it.RALLY)] == [4, 1, 1]
    assert gcs.upload([], it.FENCE)[0] == M.MAV_MISSION_ACCEPTED
    assert [len(gcs.download(t)) for t in (it.MISSION, it.FENCE, it.RALLY)] == [4, 0, 1]
    assert acks(gcs.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_ALL))) == [
        M.MAV_MISSION_ACCEPTED]
    assert [len(gcs.download(t)) for t in (it.MISSION, it.FENCE, it.RALLY)] == [0, 0, 0]


# -- a property: any valid mission comes back bit for bit --------------------------------------
finite_f32 = st.floats(-1e6, 1e6, width=32)
nan_or = lambda s: st.one_of(st.just(math.nan), s)  # noqa: E731
position = st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000), st.floats(1.0, 400.0, width=32))
frames = st.sampled_from([M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT])


@st.composite
def mission_item(draw, count: int, seq: int):
    kind = draw(st.sampled_from(["wp", "takeoff", "land", "loiter_time", "loiter_unlim", "rtl", "speed", "jump"]
                                if count > 1 else ["wp", "takeoff", "land", "loiter_time", "loiter_unlim", "rtl",
                                                   "speed"]))
    n, e, h = draw(position)
    base = waypoint(n, e, h)._replace(frame=draw(frames), autocontinue=draw(st.sampled_from([0, 1])),
                                      param3=draw(nan_or(finite_f32)))
    if kind == "wp":
        return base._replace(param1=draw(nan_or(st.floats(0, 3600, width=32))),
                             param2=draw(nan_or(st.floats(0, 1000, width=32))), param4=draw(nan_or(finite_f32)))
    if kind in ("takeoff", "land", "loiter_unlim"):
        cmd = {"takeoff": it.TAKEOFF, "land": it.LAND, "loiter_unlim": it.LOITER_UNLIM}[kind]
        return base._replace(command=cmd, param4=draw(nan_or(finite_f32)), param2=0.0)
    if kind == "loiter_time":
        return base._replace(command=it.LOITER_TIME, param1=draw(st.floats(0, 3600, width=32)))
    if kind == "rtl":
        return it.make(it.RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION, draw(finite_f32), z=draw(nan_or(finite_f32)))
    if kind == "speed":
        return it.make(it.DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, draw(st.sampled_from([0.0, 1.0, 2.0, 3.0])),
                       draw(st.one_of(st.sampled_from([-1.0, -2.0]), st.floats(0.125, 100, width=32))), -1.0, 0.0,
                       z=math.nan)
    target = draw(st.integers(0, count - 1).filter(lambda k: k != seq))
    return it.make(it.DO_JUMP, M.MAV_FRAME_MISSION, target, draw(st.integers(0, 10000)))


@st.composite
def missions(draw):
    count = draw(st.integers(1, 12))
    return [draw(mission_item(count, seq)) for seq in range(count)]


@settings(max_examples=80, deadline=None)
@given(missions())
def test_upload_then_download_is_lossless_for_every_supported_item_type(items):
    g = vehicle()
    gcs = Gcs(g)
    result, _ = gcs.upload(items)
    assert result == M.MAV_MISSION_ACCEPTED
    assert gcs.stored() == as_tuples(items)
    assert as_tuples(g.ap.missions.items(it.MISSION)) == as_tuples(items)


# -- every invalid item class: its MAV_MISSION_RESULT, the stored mission untouched -------------
def far(km: float):
    return waypoint(km * 1000.0, 0.0, 10.0)


BAD_ITEMS = {
    "unsupported command (NAV_SPLINE_WAYPOINT)": (waypoint(5, 5, 5, command=M.MAV_CMD_NAV_SPLINE_WAYPOINT),
                                                  M.MAV_MISSION_UNSUPPORTED),
    "a fence item in a mission": (waypoint(5, 5, 5, command=it.CIRCLE_INCLUSION)._replace(param1=10.0),
                                  M.MAV_MISSION_UNSUPPORTED),
    "waypoint in a local frame": (waypoint(5, 5, 5)._replace(frame=M.MAV_FRAME_LOCAL_NED),
                                  M.MAV_MISSION_UNSUPPORTED_FRAME),
    "waypoint in the terrain frame": (waypoint(5, 5, 5)._replace(frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT),
                                      M.MAV_MISSION_UNSUPPORTED_FRAME),
    "waypoint in MAV_FRAME_MISSION": (waypoint(5, 5, 5)._replace(frame=M.MAV_FRAME_MISSION),
                                      M.MAV_MISSION_UNSUPPORTED_FRAME),
    "jump in a body frame": (it.make(it.DO_JUMP, M.MAV_FRAME_BODY_FRD, 0, 1), M.MAV_MISSION_UNSUPPORTED_FRAME),
    "autocontinue 2": (waypoint(5, 5, 5)._replace(autocontinue=2), M.MAV_MISSION_INVALID),
    "negative hold time": (waypoint(5, 5, 5, -1.0), M.MAV_MISSION_INVALID_PARAM1),
    "infinite hold time": (waypoint(5, 5, 5, math.inf), M.MAV_MISSION_INVALID_PARAM1),
    "loiter time NaN": (waypoint(5, 5, 5, math.nan, command=it.LOITER_TIME), M.MAV_MISSION_INVALID_PARAM1),
    "negative acceptance radius": (waypoint(5, 5, 5)._replace(param2=-2.0), M.MAV_MISSION_INVALID_PARAM2),
    "precision landing": (waypoint(5, 5, 5, command=it.LAND)._replace(param2=2.0), M.MAV_MISSION_INVALID_PARAM2),
    "infinite yaw": (waypoint(5, 5, 5)._replace(param4=math.inf), M.MAV_MISSION_INVALID_PARAM4),
    "latitude beyond 90 deg": (waypoint(5, 5, 5)._replace(x=910_000_000), M.MAV_MISSION_INVALID_PARAM5_X),
    "longitude beyond 180 deg": (waypoint(5, 5, 5)._replace(y=1_810_000_000), M.MAV_MISSION_INVALID_PARAM6_Y),
    "20 km from home": (far(20.0), M.MAV_MISSION_INVALID_PARAM5_X),
    "altitude NaN": (waypoint(5, 5, math.nan), M.MAV_MISSION_INVALID_PARAM7),
    "altitude infinite": (waypoint(5, 5, math.inf), M.MAV_MISSION_INVALID_PARAM7),
    "on the ground (0.2 m)": (waypoint(5, 5, 0.2), M.MAV_MISSION_INVALID_PARAM7),
    "600 m above home": (waypoint(5, 5, 600.0), M.MAV_MISSION_INVALID_PARAM7),
    "AMSL altitude below home": (waypoint(5, 5, 20.0)._replace(frame=M.MAV_FRAME_GLOBAL_INT),
                                 M.MAV_MISSION_INVALID_PARAM7),
    "take-off altitude NaN": (waypoint(0, 0, math.nan, command=it.TAKEOFF), M.MAV_MISSION_INVALID_PARAM7),
    "jump to itself": (it.make(it.DO_JUMP, M.MAV_FRAME_MISSION, 1, 1), M.MAV_MISSION_INVALID_PARAM1),
    "jump beyond the mission": (it.make(it.DO_JUMP, M.MAV_FRAME_MISSION, 7, 1), M.MAV_MISSION_INVALID_PARAM1),
    "jump to item 0.5": (it.make(it.DO_JUMP, M.MAV_FRAME_MISSION, 0.5, 1), M.MAV_MISSION_INVALID_PARAM1),
    "negative repeat count": (it.make(it.DO_JUMP, M.MAV_FRAME_MISSION, 0, -1), M.MAV_MISSION_INVALID_PARAM2),
    "speed type 7": (it.make(it.DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, 7, 3), M.MAV_MISSION_INVALID_PARAM1),
    "speed 0": (it.make(it.DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, 1, 0), M.MAV_MISSION_INVALID_PARAM2),
    "speed NaN": (it.make(it.DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, 1, math.nan), M.MAV_MISSION_INVALID_PARAM2),
}


@pytest.mark.parametrize("name", list(BAD_ITEMS))
def test_each_invalid_item_gets_its_result_and_a_reason_and_the_old_mission_stays(name):
    bad, expected = BAD_ITEMS[name]
    g = vehicle(GF_MAX_VER_DIST=0.0)
    gcs = Gcs(g)
    gcs.upload(SQUARE)
    new = [waypoint(1, 1, 5), bad, waypoint(2, 2, 5)]
    result, seen = gcs.upload(new)
    assert result == expected, (name, result)
    assert requests(seen) == [0, 1]                          # refused at the bad item, nothing asked after it
    assert len(texts(seen)) == 1 and "item 1" in texts(seen)[0] and "kept" in texts(seen)[0]
    assert gcs.stored() == as_tuples(SQUARE)
    assert g.counters.rejected_commands >= 1


def test_geofence_limits_bound_the_items():
    g = vehicle(GF_MAX_VER_DIST=30.0, GF_MAX_HOR_DIST=100.0)
    gcs = Gcs(g)
    assert gcs.upload([waypoint(50, 0, 35.0)])[0] == M.MAV_MISSION_INVALID_PARAM7
    assert gcs.upload([waypoint(150, 0, 10.0)])[0] == M.MAV_MISSION_INVALID_PARAM5_X
    assert gcs.upload([waypoint(50, 50, 29.0)])[0] == M.MAV_MISSION_ACCEPTED


def test_a_legacy_mission_item_with_a_latitude_not_finite_is_refused():
    g = vehicle()
    gcs = Gcs(g)
    gcs.send(M.MAVLink_mission_count_message(1, 1, 1, it.MISSION))
    replies = gcs.send(M.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, it.WAYPOINT, 0, 1,
                                                      0, 0, 0, 0, math.nan, 8.5, 10.0, it.MISSION))
    assert acks(replies) == [M.MAV_MISSION_INVALID_PARAM5_X]
    # a legacy item with finite degrees is stored in degE7
    gcs.send(M.MAVLink_mission_count_message(1, 1, 1, it.MISSION))
    replies = gcs.send(M.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, it.WAYPOINT, 0, 1,
                                                      0, 0, 0, 0, 47.3978, 8.5456, 10.0, it.MISSION))
    assert acks(replies) == [M.MAV_MISSION_ACCEPTED]
    stored = g.ap.missions.items(it.MISSION)[0]
    assert (stored.x, stored.y) == (round(f32(47.3978) * 1e7), round(f32(8.5456) * 1e7))


def test_counts_fences_and_types_get_their_results():
    g = vehicle()
    gcs = Gcs(g)
    assert acks(gcs.send(M.MAVLink_mission_count_message(1, 1, 501, it.MISSION))) == [M.MAV_MISSION_NO_SPACE]
    assert acks(gcs.send(M.MAVLink_mission_count_message(1, 1, 3, 7))) == [M.MAV_MISSION_UNSUPPORTED]
    assert acks(gcs.send(M.MAVLink_mission_request_list_message(1, 1, 9))) == [M.MAV_MISSION_UNSUPPORTED]
    assert acks(gcs.send(M.MAVLink_mission_request_partial_list_message(1, 1, 0, 2, 0))) == [
        M.MAV_MISSION_UNSUPPORTED]
    vertex = waypoint(0, 0, 0, command=it.POLYGON_INCLUSION)._replace(param1=2.0)
    assert gcs.upload([vertex, vertex], it.FENCE)[0] == M.MAV_MISSION_INVALID_PARAM1          # < 3 vertices
    v4 = [waypoint(n, e, 0, command=it.POLYGON_INCLUSION)._replace(param1=4.0) for n, e in ((0, 0), (0, 9), (9, 9))]
    assert gcs.upload(v4, it.FENCE)[0] == M.MAV_MISSION_INVALID_PARAM1                        # ends short
    circle = waypoint(0, 0, 0, command=it.CIRCLE_EXCLUSION)._replace(param1=-1.0)
    assert gcs.upload([circle], it.FENCE)[0] == M.MAV_MISSION_INVALID_PARAM1                  # radius < 0
    assert gcs.upload([waypoint(5, 5, 5)], it.RALLY)[0] == M.MAV_MISSION_UNSUPPORTED          # not a rally point
    assert gcs.download(it.FENCE) == [] and gcs.download(it.RALLY) == []
    assert acks(gcs.send(M.MAVLink_mission_request_int_message(1, 1, 3, it.MISSION))) == [
        M.MAV_MISSION_INVALID_SEQUENCE]


# -- interruptions, retries, order -------------------------------------------------------------
def test_an_upload_abandoned_half_way_is_retried_then_cancelled_and_the_old_mission_keeps_flying():
    g = vehicle()
    gcs = Gcs(g)
    gcs.upload(SQUARE)
    g.ap.mission.sync(True)
    g.ap.mission.set_current(2)
    gcs.send(M.MAVLink_mission_count_message(1, 1, len(OTHER), it.MISSION))
    gcs.send(item_message(OTHER[0], 0))                       # then the ground station goes silent
    retries, cancelled, t = [], [], 0
    while t <= 3_000_000 and not cancelled:
        t += 10_000                                           # the firmware's loop period
        msgs = g.telemetry(t)
        retries += [(t, m.seq) for m in msgs if m.get_type() == "MISSION_REQUEST_INT"]
        cancelled = [m for m in msgs if m.get_type() == "MISSION_ACK"]
    assert [seq for _, seq in retries] == [1] * transfer.MAX_RETRIES
    gaps = [b - a for (a, _), (b, _) in zip([(0, 1)] + retries, retries)]
    assert all(gap == transfer.ITEM_TIMEOUT_US for gap in gaps)          # every 250 ms of simulation time
    assert cancelled[0].type == M.MAV_MISSION_OPERATION_CANCELLED
    assert any("timed out" in text and "kept" in text for text in texts(msgs))
    assert gcs.stored() == as_tuples(SQUARE)
    g.ap.mission.sync(True)
    assert g.ap.mission.items == tuple(SQUARE) and g.ap.mission.current == 2       # still flying the old one
    gcs.now_us = t
    assert gcs.upload(OTHER)[0] == M.MAV_MISSION_ACCEPTED                          # and the next upload works


def test_a_ground_station_that_cancels_keeps_the_old_mission():
    g = vehicle()
    gcs = Gcs(g)
    gcs.upload(SQUARE)
    gcs.send(M.MAVLink_mission_count_message(1, 1, 3, it.MISSION))
    gcs.send(item_message(OTHER[0], 0))
    gcs.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, it.MISSION))
    assert g.telemetry(2_000_000) is not None and gcs.stored() == as_tuples(SQUARE)
    assert g.missions.transfer.upload is None


def test_out_of_sequence_and_duplicate_items_are_dropped_and_the_expected_one_asked_for_again():
    g = vehicle()
    gcs = Gcs(g)
    assert requests(gcs.send(M.MAVLink_mission_count_message(1, 1, 3, it.MISSION))) == [0]
    assert requests(gcs.send(M.MAVLink_mission_count_message(1, 1, 3, it.MISSION))) == [0]    # our request lost
    assert requests(gcs.send(item_message(OTHER[0], 0))) == [1]
    assert requests(gcs.send(item_message(OTHER[0], 0))) == [1]                                # duplicate
    assert requests(gcs.send(item_message(OTHER[2], 2))) == [1]                                # from the future
    assert requests(gcs.send(M.MAVLink_mission_count_message(1, 1, 3, it.MISSION))) == [1]    # count again
    assert requests(gcs.send(item_message(OTHER[1], 1))) == [2]
    last = gcs.send(item_message(OTHER[2], 2))
    assert acks(last) == [M.MAV_MISSION_ACCEPTED]
    # the ACK was lost: the ground station sends the last item again and hears it again
    assert acks(gcs.send(item_message(OTHER[2], 2))) == [M.MAV_MISSION_ACCEPTED]
    assert gcs.stored() == as_tuples(OTHER)
    # an item of another mission type mid-upload ends the upload (MAV_MISSION_ERROR), nothing stored
    gcs.send(M.MAVLink_mission_count_message(1, 1, 2, it.MISSION))
    assert acks(gcs.send(item_message(SQUARE[0], 0, it.FENCE))) == [M.MAV_MISSION_ERROR]
    assert gcs.stored() == as_tuples(OTHER)


def test_a_second_ground_station_is_refused_while_the_first_uploads():
    g = vehicle()
    a, b = Gcs(g, 255, 190), Gcs(g, 254, 1)
    a.send(M.MAVLink_mission_count_message(1, 1, 2, it.MISSION))
    assert acks(b.send(M.MAVLink_mission_count_message(1, 1, 3, it.MISSION))) == [M.MAV_MISSION_ERROR]
    assert acks(b.send(item_message(OTHER[0], 0))) == [M.MAV_MISSION_ERROR]
    a.send(item_message(OTHER[0], 0))
    assert acks(a.send(item_message(OTHER[1], 1))) == [M.MAV_MISSION_ACCEPTED]
    assert b.stored() == as_tuples(OTHER[:2])                # b may read while a uploads, and after


def test_a_download_reads_one_plan_even_if_an_upload_lands_meanwhile():
    g = vehicle()
    reader, writer = Gcs(g, 255, 190), Gcs(g, 254, 1)
    writer.upload(SQUARE)
    count = [m for m in reader.send(M.MAVLink_mission_request_list_message(1, 1, it.MISSION))
             if m.get_type() == "MISSION_COUNT"][0].count
    first = reader.send(M.MAVLink_mission_request_int_message(1, 1, 0, it.MISSION))[0]
    writer.upload(OTHER)
    rest = [reader.send(M.MAVLink_mission_request_int_message(1, 1, k, it.MISSION))[0] for k in range(1, count)]
    assert [(m.x, m.command) for m in [first] + rest] == [(i.x, i.command) for i in SQUARE]


def test_set_current_broadcasts_mission_current_and_refuses_a_missing_item_with_a_text():
    g = vehicle()
    gcs = Gcs(g)
    gcs.upload(SQUARE)
    g.ap.mission.sync(False)
    g.telemetry(0)                                           # the streams' first round
    assert gcs.send(M.MAVLink_mission_set_current_message(1, 1, 2)) == []
    current = [m for m in g.telemetry(10_000) if m.get_type() == "MISSION_CURRENT"]
    assert [(m.seq, m.total, m.mission_state) for m in current] == [(2, 4, M.MISSION_STATE_NOT_STARTED)]
    gcs.send(M.MAVLink_mission_set_current_message(1, 1, 9))
    assert any("no item 9" in text for text in texts(g.telemetry(20_000)))
    assert g.ap.mission.current == 2
    ack = [m for m in gcs.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 1, 0, 0,
                                                              0, 0, 0, 0)) if m.get_type() == "COMMAND_ACK"]
    assert ack[0].result == M.MAV_RESULT_ACCEPTED and g.ap.mission.current == 1
    ack = [m for m in gcs.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 4, 0, 0,
                                                              0, 0, 0, 0)) if m.get_type() == "COMMAND_ACK"]
    assert ack[0].result == M.MAV_RESULT_DENIED


def test_mission_current_is_streamed_at_1_hz_with_the_total_and_state():
    g = vehicle()
    gcs = Gcs(g)
    streamed = [m for t in range(0, 3_000_000, 10_000) for m in g.telemetry(t) if m.get_type() == "MISSION_CURRENT"]
    assert len(streamed) == 3 and streamed[0].total == 65535 and streamed[0].mission_state == M.MISSION_STATE_NO_MISSION
    gcs.upload(SQUARE)
    g.ap.mission.sync(False)
    m = g.message_by_id(M.MAVLINK_MSG_ID_MISSION_CURRENT)
    assert (m.seq, m.total, m.mission_state, m.mission_mode) == (0, 4, M.MISSION_STATE_NOT_STARTED, 2)


def test_mission_start_and_the_mode_need_a_mission():
    g = vehicle()
    gcs = Gcs(g)
    def command(cmd, *p):
        p = list(p) + [0.0] * (7 - len(p))
        return [m.result for m in gcs.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
                if m.get_type() == "COMMAND_ACK"][0]
    assert command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_DENIED
    assert command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4) == M.MAV_RESULT_TEMPORARILY_REJECTED
    gcs.upload(SQUARE)
    assert command(M.MAV_CMD_MISSION_START, 9, 0) == M.MAV_RESULT_DENIED            # no item 9
    assert command(M.MAV_CMD_MISSION_START, 1, 0) == M.MAV_RESULT_ACCEPTED          # arms, AUTO.MISSION, item 1
    assert g.fc.armed and g.commander.nav_mode == (4 | 4 << 8) and g.ap.mission.current == 1


def fence_circle(radius_m: float) -> it.MissionItem:
    return waypoint(0.0, 0.0, 0.0, command=it.CIRCLE_INCLUSION)._replace(param1=radius_m, z=0.0)


def start(gcs) -> int:
    return [m.result for m in gcs.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0,
                                                                      0, 0, 0)) if m.get_type() == "COMMAND_ACK"][0]


def test_a_mission_leaving_the_fence_is_refused_at_upload_and_the_stored_one_stays():
    g = vehicle()
    gcs = Gcs(g)
    inside = [waypoint(0.0, 0.0, 5.0, command=it.TAKEOFF), waypoint(10.0, 0.0, 5.0)]
    assert gcs.upload([fence_circle(20.0)], it.FENCE)[0] == M.MAV_MISSION_ACCEPTED
    assert gcs.upload(inside)[0] == M.MAV_MISSION_ACCEPTED
    result, seen = gcs.upload(inside + [waypoint(220.0, 0.0, 5.0)])
    assert result == M.MAV_MISSION_ERROR
    assert texts(seen) == ["mission item 2 (NAV_WAYPOINT) not feasible: outside the inclusion circle of 20 m: "
                           "upload refused, stored mission kept"]
    assert gcs.stored() == as_tuples(inside)


def test_a_fence_that_puts_the_stored_mission_outside_marks_it_infeasible_and_mission_start_is_refused():
    g = vehicle()
    gcs = Gcs(g)
    mission = [waypoint(0.0, 0.0, 5.0, command=it.TAKEOFF), waypoint(50.0, 0.0, 5.0)]
    assert gcs.upload(mission)[0] == M.MAV_MISSION_ACCEPTED
    assert gcs.upload([fence_circle(20.0)], it.FENCE)[0] == M.MAV_MISSION_ACCEPTED      # PX4: the fence is taken
    said = texts(g.telemetry(gcs.now_us))
    assert "mission item 1 (NAV_WAYPOINT) not feasible: outside the inclusion circle of 20 m: mission marked " \
           "infeasible" in said
    assert start(gcs) == M.MAV_RESULT_TEMPORARILY_REJECTED and not g.fc.armed      # until the fence changes
    assert g.ap.mission.unflyable.startswith("mission item 1 (NAV_WAYPOINT) not feasible")
    assert gcs.stored() == as_tuples(mission)                                          # kept, only not flown
    gcs.send(M.MAVLink_mission_clear_all_message(1, 1, it.FENCE))
    assert "mission feasible again" in texts(g.telemetry(gcs.now_us))
    assert not g.fc.armed
    assert start(gcs) == M.MAV_RESULT_ACCEPTED and g.fc.armed


def test_a_limit_lowered_after_the_upload_makes_the_stored_mission_infeasible():
    g = vehicle()
    gcs = Gcs(g)
    assert gcs.upload([waypoint(0.0, 0.0, 25.0, command=it.TAKEOFF)])[0] == M.MAV_MISSION_ACCEPTED
    g.ap.params.update({"GF_MAX_VER_DIST": 20.0})
    said = texts(g.telemetry(gcs.now_us) + g.telemetry(gcs.now_us))      # checked, then said (the next call)
    assert any("NAV_TAKEOFF) not feasible: 25.0 m above home, more than GF_MAX_VER_DIST 20 m" in t for t in said)
    assert start(gcs) == M.MAV_RESULT_TEMPORARILY_REJECTED and not g.fc.armed


# -- fuzz ----------------------------------------------------------------------------------------
def fuzz_message(rng: random.Random):
    """A mission message that cannot complete an upload: wrong counts, sequence numbers out of
    order, duplicates, wrong mission types, refused items."""
    mtype = rng.choice([0, 0, 1, 2, 3, 7, 255])
    seq = rng.choice([0, 1, 2, 5, 499, 500, 65535])
    kind = rng.randrange(8)
    if kind == 0:
        return M.MAVLink_mission_count_message(1, 1, rng.choice([1, 2, 3, 500, 501, 65535]), mtype)
    if kind in (1, 2):            # an item no validator takes (a bad command, frame or value)
        bad = rng.choice(list(BAD_ITEMS.values()))[0]
        return item_message(bad, seq, mtype)
    if kind == 3:
        return M.MAVLink_mission_request_int_message(1, 1, seq, mtype)
    if kind == 4:
        return M.MAVLink_mission_request_message(1, 1, seq, mtype)
    if kind == 5:
        return M.MAVLink_mission_request_list_message(1, 1, mtype)
    if kind == 6:
        return M.MAVLink_mission_ack_message(1, 1, rng.randrange(16), mtype)
    return M.MAVLink_mission_item_message(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, it.WAYPOINT, 0, 1, 0, 0, 0, 0,
                                          rng.choice([math.nan, math.inf, 95.0]), 8.5, 10.0, mtype)


def test_1000_fuzzed_mission_messages_leave_the_firmware_answering_and_the_mission_intact():
    g = vehicle()
    good = Gcs(g, 255, 190)
    fuzzers = [Gcs(g, 255, 190), Gcs(g, 200, 1)]
    good.upload(SQUARE)
    rng = random.Random(15)
    unanswered = 0
    for k in range(1000):
        gcs = rng.choice(fuzzers)
        gcs.now_us = good.now_us = k * 20_000
        msg = fuzz_message(rng)
        replies = gcs.send(msg)
        g.telemetry(gcs.now_us)
        if msg.get_type() != "MISSION_ACK" and not replies:
            unanswered += 1
    assert unanswered == 0
    assert g.counters.rejected_commands > 100
    good.now_us += 10_000_000                                # any upload the fuzz left open has timed out
    g.telemetry(good.now_us - 5_000_000)
    g.telemetry(good.now_us)
    assert good.stored() == as_tuples(SQUARE)
    assert good.upload(OTHER)[0] == M.MAV_MISSION_ACCEPTED and good.stored() == as_tuples(OTHER)


def test_validation_names_the_limits_it_used():
    lim = validation.limits_from(None, 0.0, 0.0)
    assert (lim.max_height_m, lim.max_distance_m) == (validation.MAX_HEIGHT_M, validation.MAX_DISTANCE_M)
    item = waypoint(5, 5, 501.0)
    rejected = validation.check_item(item, 0, 1, it.MISSION, validation.Limits(None))
    assert rejected.result == M.MAV_MISSION_INVALID_PARAM7 and "500" in rejected.text
    assert validation.check_item(waypoint(5, 5, 10.0)._replace(frame=REL), 0, 1, it.MISSION,
                                 validation.Limits(None)) is None
