"""MAVLink 2 signing on the GCS links: unsigned, wrongly signed and replayed state changes are refused."""
import hashlib
import os
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as M

from fc_firmware.mavlink import signing

from conftest import ROOT
from gcs_fixtures import gcs_connection, start_vehicle, wait_for, wait_text

#: a client session on a 1x vehicle (``quadsitl up``, lockstep paced at real time) that mostly waits:
#: it runs beside the lockstep part (tests/run_suite.py)
pytestmark = pytest.mark.waits

PASSPHRASE = "correct horse battery staple quadsitl"


@pytest.fixture(scope="module")
def signed_vehicle(tmp_path_factory):
    d = tmp_path_factory.mktemp("signed")
    key = d / "key.txt"
    key.write_text(PASSPHRASE + "\n")
    os.chmod(key, 0o600)
    scen = d / "s.toml"
    scen.write_text('[scenario]\nduration_s = 1e6\n[firmware.params]\nVEH_ARM_START = 1\n')
    v = start_vehicle(scen, d, "--signing-key", str(key))
    yield v, key, d
    v.stop()


def get_pole(conn):
    time.sleep(0.3)                       # let echoes of earlier sets arrive, then drop them
    while conn.recv_match(blocking=False):
        pass
    conn.mav.param_request_read_send(1, 1, b"ATT_POLE", -1)
    return wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "ATT_POLE").param_value


def test_telemetry_and_reads_stay_open_but_unsigned_changes_are_refused(signed_vehicle):
    v, _, _ = signed_vehicle
    conn = gcs_connection(v)                              # unsigned client: can read
    assert get_pole(conn) == pytest.approx(0.9)
    conn.mav.param_set_send(1, 1, b"ATT_POLE", 0.8, M.MAV_PARAM_TYPE_REAL32)
    assert "rejected" in wait_text(conn, lambda t: "unsigned" in t)
    assert get_pole(conn) == pytest.approx(0.9)
    conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    time.sleep(0.5)
    hb = wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED      # the unsigned disarm had no effect
    assert wait_for(conn, "SYS_STATUS", lambda m: m.errors_count4 >= 2).errors_count4 >= 2
    conn.close()


def test_signed_changes_work_wrong_key_and_replay_do_not(signed_vehicle):
    v, key, _ = signed_vehicle
    conn = gcs_connection(v)
    signing.enable(conn.mav, signing.load_key(str(key)), link_id=3, sign_outgoing=True)
    conn.mav.param_set_send(1, 1, b"ATT_POLE", 0.85, M.MAV_PARAM_TYPE_REAL32)
    assert get_pole(conn) == pytest.approx(0.85)
    first = M.MAVLink_param_set_message(1, 1, b"ATT_POLE", 0.82, M.MAV_PARAM_TYPE_REAL32).pack(conn.mav)
    conn.write(first)                                      # signed, accepted: 0.82
    assert get_pole(conn) == pytest.approx(0.82)
    conn.mav.param_set_send(1, 1, b"ATT_POLE", 0.88, M.MAV_PARAM_TYPE_REAL32)
    assert get_pole(conn) == pytest.approx(0.88)
    conn.write(first)                                      # replayed (old timestamp): refused
    time.sleep(0.5)
    assert get_pole(conn) == pytest.approx(0.88)
    from pymavlink import mavutil
    wrong = mavutil.mavlink_connection(f"udpout:127.0.0.1:{v.fw_gcs_port}", source_system=250, dialect="common")
    signing.enable(wrong.mav, hashlib.sha256(b"another passphrase").digest(), link_id=4, sign_outgoing=True)
    wrong.mav.param_set_send(1, 1, b"ATT_POLE", 0.7, M.MAV_PARAM_TYPE_REAL32)     # signed with the wrong key
    time.sleep(0.5)
    assert get_pole(conn) == pytest.approx(0.88)
    hb = wait_for(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
    assert hb.get_signed()                                # the vehicle signs what it sends
    conn.close()
    wrong.close()
    # the ground tools sign with --signing-key
    cli = [sys.executable, "-m", "gcs_tools.cli", "params", "set", "ATT_POLE", "0.9", "--url", v.gcs_url]
    assert subprocess.run(cli, capture_output=True, text=True, cwd=ROOT, timeout=60).returncode == 1
    res = subprocess.run(cli + ["--signing-key", str(key)], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert res.returncode == 0 and "ATT_POLE = 0.9" in res.stdout


def test_the_key_is_never_logged(signed_vehicle):
    v, key, d = signed_vehicle
    key_hex = signing.load_key(str(key)).hex()
    logs = b"".join(p.read_bytes() for p in d.glob("*.tlog"))
    assert logs and PASSPHRASE.encode() not in logs and bytes.fromhex(key_hex) not in logs
    v.stop()
    err = v.proc.stderr.read()
    assert "signing required" in err
    assert PASSPHRASE not in err and key_hex not in err


def test_a_stream_met_late_is_still_signed_by_the_clock():
    """A vehicle that has sent few messages for minutes: its signing timestamp follows the clock, so a
    client that enables signing now reads its heartbeat as signed (pymavlink refuses a new stream a
    minute behind its own timestamp and takes a heartbeat unsigned)."""
    key = hashlib.sha256(b"a passphrase").digest()
    start_s = 1.8e9
    for kept_up, signed in ((False, False), (True, True)):
        vehicle = M.MAVLink(None, srcSystem=1, srcComponent=1)
        signing.enable(vehicle, key, link_id=0, sign_outgoing=True)
        vehicle.signing.timestamp = signing.clock_timestamp(start_s)
        vehicle.heartbeat_encode(2, 12, 0, 0, 0).pack(vehicle)          # one message at the start
        if kept_up:
            signing.keep_up(vehicle, start_s + 120.0)
        frame = vehicle.heartbeat_encode(2, 12, 0, 0, 0).pack(vehicle)   # two minutes later
        client = M.MAVLink(None, srcSystem=255, srcComponent=190)
        signing.enable(client, key, link_id=3, sign_outgoing=True)
        client.signing.timestamp = signing.clock_timestamp(start_s + 120.0)
        assert client.decode(bytearray(frame)).get_signed() is signed
