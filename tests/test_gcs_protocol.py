"""The ground-station protocol without sockets: addressing, rate-limited rejections, message
intervals, parameter types, the heartbeat's state (pure, synthetic simulation time)."""
import math

import pytest
from pymavlink.dialects.v20 import common as M

from fc_firmware.vehicle.autopilot import Autopilot
from fc_firmware.vehicle.inner_loop import Sample
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.mavlink.param_service import decode_param, encode_param
from fc_firmware.mavlink.protocol import GroundStationProtocol, addressed_to
from fc_firmware.mavlink.reporter import StatusReporter, reason_of
from mission_gcs import texts

GCS = M.MAVLink(None, srcSystem=255, srcComponent=190)


def wire(msg):
    """``msg`` as the firmware receives it: packed by a GCS and decoded."""
    return M.MAVLink(None).decode(bytearray(msg.pack(GCS)))


def protocol(**params) -> GroundStationProtocol:
    p = make_param_table()
    p.update(params)
    g = GroundStationProtocol(Autopilot(p))
    g.plant_ok = True
    return g


def level(t_us: int) -> Sample:
    return Sample(t_us, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)


def command(g, cmd, *params, target_component=1, now_us=0):
    p = list(params) + [0.0] * (7 - len(params))
    return g.handle(wire(M.MAVLink_command_long_message(1, target_component, cmd, 0, *p)), now_us)


def acks(replies):
    return [r.msg.result for r in replies if r.msg.get_type() == "COMMAND_ACK"]


def test_addressing_follows_mavlink_rules():
    def cmd(sys_id, comp):
        return wire(M.MAVLink_command_long_message(sys_id, comp, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert addressed_to(cmd(1, 1), 1, 1) and addressed_to(cmd(0, 0), 1, 1) and addressed_to(cmd(1, 0), 1, 1)
    assert not addressed_to(cmd(1, 191), 1, 1) and not addressed_to(cmd(2, 1), 1, 1)
    assert addressed_to(wire(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), 1, 1)
    assert not addressed_to(wire(M.MAVLink_manual_control_message(2, 0, 0, 500, 0, 0)), 1, 1)


def test_a_command_for_another_component_is_not_accepted():
    g = protocol()
    assert command(g, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target_component=191) == []
    assert not g.fc.armed and g.ignored == 1
    assert acks(command(g, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target_component=0)) == [M.MAV_RESULT_ACCEPTED]
    assert g.fc.armed


def test_param_set_keeps_integers_int():
    g = protocol()
    raw, ptype = encode_param(4000, True)
    replies = g.handle(wire(M.MAVLink_param_set_message(1, 1, b"VEH_PERIOD_US", raw, ptype)), 0)
    assert type(g.fc.params["VEH_PERIOD_US"]) is int and g.fc.params["VEH_PERIOD_US"] == 4000
    value = [r.msg for r in replies if r.msg.get_type() == "PARAM_VALUE"][0]
    assert decode_param(value.param_value, value.param_type) == 4000 and not replies[0].to_sender
    assert type(decode_param(*encode_param(7, True))) is int


def test_repeated_setpoint_rejections_are_rate_limited_and_counted():
    """20 bad setpoints a second for 3 s: one text per second (the first says nothing held back,
    the next ones how many were), every one counted."""
    g = protocol()
    sent = []
    for k in range(60):
        bad = M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 1.5 + k / 100)
        sent += texts(r.msg for r in g.handle(wire(bad), k * 50_000))
    assert g.counters.rejected_setpoints == 60
    assert len(sent) == 3
    assert "(+" not in sent[0] and sent[1].endswith("(+19 more since the last report)")
    assert all("thrust" in t for t in sent)


def test_different_reasons_are_limited_separately():
    r = StatusReporter(1_000_000)
    assert r.limit("thrust 1.5 outside [0, 1]", 0) and r.limit("quaternion norm 2 is not 1", 1)
    assert r.limit("thrust 2 outside [0, 1]", 2) is None
    assert r.limit("thrust 3 outside [0, 1]", 1_000_000) == "thrust 3 outside [0, 1] (+1 more since the last report)"
    assert reason_of("tilt (40.0, -3.5) deg beyond 35 deg") == "tilt (#, #) deg beyond # deg"


def test_message_interval_faster_than_the_loop_is_clamped_and_said():
    g = protocol()
    replies = command(g, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 1000.0)
    assert acks(replies) == [M.MAV_RESULT_ACCEPTED]
    reported = [r.msg for r in replies if r.msg.get_type() == "MESSAGE_INTERVAL"]
    assert [(m.message_id, m.interval_us) for m in reported] == [(M.MAVLINK_MSG_ID_ATTITUDE, 10_000)]
    assert any("faster than the loop, set to 10000 us" in t for t in texts(g.telemetry(0)))
    get = command(g, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
    assert [(r.msg.get_type(), getattr(r.msg, "interval_us", None)) for r in get][1] == ("MESSAGE_INTERVAL", 10_000)
    command(g, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1.0)
    assert [r.msg.interval_us for r in command(g, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
            if r.msg.get_type() == "MESSAGE_INTERVAL"] == [-1]
    unknown = command(g, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_RC_CHANNELS)
    assert [r.msg.interval_us for r in unknown if r.msg.get_type() == "MESSAGE_INTERVAL"] == [0]


@pytest.mark.parametrize("interval_us, expected", [(0, 100_000), (25_000, 25_000), (10_000, 10_000)])
def test_streams_follow_their_interval_in_simulation_time(interval_us, expected):
    g = protocol()
    command(g, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, float(interval_us))
    g.ap.step(level(0))
    times = [t for t in range(0, 1_000_000, 10_000)
             if any(m.get_type() == "ATTITUDE" for m in g.telemetry(t))]
    assert len(times) == 1_000_000 // expected                         # the mean rate is the one asked for
    assert all(expected - 10_000 < b - a < expected + 10_000 for a, b in zip(times, times[1:]))


def heartbeat_state(g, now_us):
    g.ap.step(level(now_us))
    return g.heartbeat().system_status


def test_heartbeat_is_critical_only_while_a_failsafe_is_in_effect():
    """After a setpoint-loss failsafe, disarming and re-arming gives ACTIVE again (not sticky)."""
    g = protocol()
    command(g, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    for t in range(0, 500_000, 10_000):
        g.handle(wire(M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)), t)
        if t == 0:
            assert acks(command(g, M.MAV_CMD_DO_SET_MODE, 1.0, 6.0)) == [M.MAV_RESULT_ACCEPTED]
        assert heartbeat_state(g, t) == M.MAV_STATE_ACTIVE
    assert heartbeat_state(g, 2_000_000) == M.MAV_STATE_CRITICAL       # stream lost: HOLD
    command(g, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, now_us=2_100_000)
    assert heartbeat_state(g, 2_100_000) == M.MAV_STATE_STANDBY
    command(g, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, now_us=2_200_000)
    assert heartbeat_state(g, 2_200_000) == M.MAV_STATE_ACTIVE


def test_non_finite_command_parameters_are_denied_with_a_reason():
    g = protocol()
    replies = command(g, M.MAV_CMD_COMPONENT_ARM_DISARM, math.nan)
    assert acks(replies) == [M.MAV_RESULT_DENIED] and not g.fc.armed
    assert texts(r.msg for r in replies) == [f"command {M.MAV_CMD_COMPONENT_ARM_DISARM}: param1 not finite"]


def test_the_default_streams_start_staggered_at_their_own_rates():
    """No iteration carries every stream of a rate: over 10 s at 100 Hz at most 2 streams fall due in one
    iteration (started together, 19 did, every whole second), and each stream keeps its interval's rate."""
    from fc_firmware.mavlink.streams import DEFAULT_INTERVALS_US, StreamSchedule
    s = StreamSchedule()
    sent: dict[int, int] = {}
    most = 0
    for k in range(1000):
        due = s.due(k * 10_000)
        most = max(most, len(due))
        for msg_id in due:
            sent[msg_id] = sent.get(msg_id, 0) + 1
    assert most <= 2
    assert sent == {m: 10_000_000 // i for m, i in DEFAULT_INTERVALS_US.items() if i > 0}
