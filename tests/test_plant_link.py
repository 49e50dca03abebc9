"""The plant's lockstep wait: only a real timeout resends a sample; other firmware messages are consumed.

A stand-in firmware in the test talks to the real plant process, sending what PX4 sends besides its
answers (HEARTBEAT, COMMAND_LONG SET_MESSAGE_INTERVAL at connect).
"""
import json
import socket
import subprocess
import sys
import time
from collections import Counter
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from simlink.framing import LinkClosed, MavStream
from simlink.hil import LOCKSTEP_FLAG
from sitl_plant.lockstep import LockstepWait

from conftest import ROOT, SCENARIOS, ensure_stopped

PERIOD_US = 10_000     # fig4's sample period


def heartbeat():
    return mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)


def set_message_interval():
    return mavlink2.MAVLink_command_long_message(1, 51, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                 mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, 4000, 0, 0, 0, 0, 0)


def answer(t_us):
    return mavlink2.MAVLink_hil_actuator_controls_message(t_us, [0.0] * 16, 0, LOCKSTEP_FLAG)


def fly_stand_in(tmp_path, duration_s, heartbeats=True, skip_once=None):
    """Run the plant against a PX4-like stand-in firmware; returns (stats, stderr, exit code, sample times).

    The stand-in answers every HIL_STATE_QUATERNION (a repeated one, too); with ``heartbeats`` it sends a
    HEARTBEAT before every answer, as a separate write, so the plant reads it on its own. The first time
    it sees sample ``skip_once`` it does not answer (a lost frame; a heartbeat still goes out)."""
    stats = tmp_path / "plant.json"
    plant = subprocess.Popen([sys.executable, "-u", "-m", "sitl_plant.main", str(SCENARIOS / "fig4.toml"),
                              "--port", "0", "--duration", str(duration_s), "--stats", str(stats)],
                             cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    times = []
    try:
        host, port = plant.stdout.readline().split()[1].split(":")
        link = MavStream(socket.create_connection((host, int(port)), timeout=10), 1, 1)
        link.send(heartbeat())
        link.send(set_message_interval())
        deadline = time.monotonic() + 60
        try:
            while time.monotonic() < deadline:
                for m in link.receive(1.0):
                    if m.get_type() != "HIL_STATE_QUATERNION":
                        continue
                    t = m.time_usec
                    times.append(t)
                    if heartbeats:
                        link.send(heartbeat())
                        time.sleep(0.0005)       # the answer in a later read than the heartbeat
                    if t == skip_once and times.count(t) == 1:
                        continue
                    link.send(answer(t))
        except (LinkClosed, BrokenPipeError, ConnectionResetError):    # the plant ends the run
            pass
        link.close()
        _, err = plant.communicate(timeout=30)
    finally:
        ensure_stopped(plant)
    return json.loads(stats.read_text()), err, plant.returncode, times


def test_heartbeats_and_commands_from_the_firmware_cause_no_resends(tmp_path):
    s, err, rc, times = fly_stand_in(tmp_path, 3.0)
    assert rc == 0, err
    assert s["samples"] == 300
    assert s["resends"] == 0, err
    dup = [t for t, n in Counter(times).items() if n > 1]
    assert not dup, f"samples received more than once: {dup[:5]}"
    assert sorted(times) == [k * PERIOD_US for k in range(300)]
    assert "ignored" not in err


@pytest.mark.parametrize("heartbeats", [False, True])
def test_a_lost_answer_is_resent_once(tmp_path, heartbeats):
    lost = 20 * PERIOD_US
    s, err, rc, times = fly_stand_in(tmp_path, 0.5, heartbeats=heartbeats, skip_once=lost)
    assert rc == 0, err
    assert s["samples"] == 50
    assert s["resends"] == 1, err
    assert Counter(times)[lost] == 2
    assert sorted(set(times)) == [k * PERIOD_US for k in range(50)]
    assert len(times) == 51
    assert "ignored" not in err


# --- the wait alone (no sockets, no clocks) ---------------------------------------------------

def cmd(t_us):
    return SimpleNamespace(get_type=lambda: "HIL_ACTUATOR_CONTROLS", time_usec=t_us)


def msg(kind):
    return SimpleNamespace(get_type=lambda: kind)


def test_wait_answered_only_by_the_awaited_command():
    w = LockstepWait(resend_s=0.05)
    w.sent(20_000, now_s=100.0)
    assert w.take([msg("HEARTBEAT"), msg("COMMAND_LONG")]) == (None, [])
    assert w.heartbeats == 1 and w.other_messages == 1
    a = cmd(20_000)
    assert w.take([msg("HEARTBEAT"), a]) == (a, [])


def test_wait_resends_only_after_the_timeout():
    w = LockstepWait(resend_s=0.5)                 # times in binary fractions: exact sums
    w.sent(0, now_s=10.0)
    assert not w.resend_due(10.375) and w.remaining_s(10.375) == 0.125
    w.take([msg("HEARTBEAT")])                     # a message read does not restart or end the wait
    assert w.resend_due(10.5) and w.remaining_s(10.625) == 0.0
    w.resent(10.625)                               # the timeout restarts at the resend
    assert not w.resend_due(11.0) and w.resend_due(11.125)
    assert w.resends == 1 and w.waited_s(11.125) == 1.125


def test_second_answer_to_a_resent_sample_is_a_duplicate_not_a_warning():
    w = LockstepWait(resend_s=0.05)
    w.sent(0, now_s=0.0)
    w.resent(0.05)
    first = cmd(0)
    assert w.take([first, cmd(0)]) == (first, [])      # both answers in one read
    w.sent(10_000, now_s=0.1)
    assert w.take([cmd(0)]) == (None, [])              # or the second one late
    assert w.duplicate_answers == 2


def test_command_for_a_sample_not_resent_is_warned_about():
    w = LockstepWait(resend_s=0.05)
    w.sent(0, now_s=0.0)
    w.sent(10_000, now_s=0.01)
    answer_, warnings = w.take([cmd(0), cmd(30_000)])
    assert answer_ is None and len(warnings) == 2 and all("ignored" in t for t in warnings)


# -- PX4 on our plant: its start-up ------------------------------------------------------------------

def test_px4_start_up_runs_without_commands_then_locksteps(tmp_path):
    """A stand-in behaving as PX4 SITL at start-up: HEARTBEAT and SET_MESSAGE_INTERVAL first, no
    command for the first 25 samples (PX4's clock runs from HIL_SENSOR only), then one answer per
    HIL_SENSOR. The plant (--px4-start) steps on at real time meanwhile: no deadlock, no sample twice,
    the first sample above 0; heartbeats answered; lockstep from the first command on."""
    stats = tmp_path / "plant.json"
    plant = subprocess.Popen([sys.executable, "-u", "-m", "sitl_plant.main", str(SCENARIOS / "fig4.toml"),
                              "--port", "0", "--duration", "1.0", "--stats", str(stats), "--px4-start"],
                             cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    sensor_times, heartbeats, answered_from = [], 0, None
    try:
        host, port = plant.stdout.readline().split()[1].split(":")
        link = MavStream(socket.create_connection((host, int(port)), timeout=10), 1, 1)
        link.send(heartbeat())
        link.send(set_message_interval())
        deadline = time.monotonic() + 60
        try:
            while time.monotonic() < deadline:
                for m in link.receive(1.0):
                    kind = m.get_type()
                    heartbeats += kind == "HEARTBEAT"
                    if kind != "HIL_SENSOR":
                        continue
                    sensor_times.append(m.time_usec)
                    if len(sensor_times) > 25:           # PX4 has booted: it answers each sample now
                        answered_from = answered_from or m.time_usec
                        link.send(answer(m.time_usec))
        except (LinkClosed, BrokenPipeError, ConnectionResetError):    # the plant ends the run
            pass
        link.close()
        _, err = plant.communicate(timeout=30)
    finally:
        ensure_stopped(plant)
    assert plant.returncode == 0, err
    s = json.loads(stats.read_text())
    assert sensor_times[0] == PERIOD_US > 0
    assert sensor_times == [PERIOD_US * (k + 1) for k in range(len(sensor_times))]     # none twice, none skipped
    assert len(sensor_times) == 99 and s["resends"] == 0 and s["missed_commands"] == 0
    assert heartbeats >= 1                                   # the plant answered the stand-in's heartbeat
    assert "first command: lockstep from now on" in err and answered_from == 26 * PERIOD_US


def test_wait_takes_any_first_command_during_px4_start_up():
    wait = LockstepWait(0.05, free_start=True)
    wait.sent(20_000, 0.0)
    assert not wait.waits
    got, warnings = wait.take([answer(13_370)])             # PX4's own time stamp: taken all the same
    assert got is not None and not warnings and wait.commanded and wait.waits
    wait.sent(30_000, 0.0)
    got, warnings = wait.take([answer(13_370)])             # lockstep now: only the awaited sample's answer
    assert got is None and warnings
