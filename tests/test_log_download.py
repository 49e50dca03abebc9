"""Log download and MAVLink FTP against a running vehicle (``quadsitl up``, lockstep at 1x): pymavlink
as the client, and MAVProxy's ``param ftp``, ``log list`` and ``log download`` (MAVProxy driven
through its console; reliable here, with generous timeouts for a loaded machine)."""
from __future__ import annotations

import importlib.util
import struct
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from conftest import SCENARIOS, ensure_stopped
from gcs_fixtures import gcs_connection, start_vehicle, wait_for
from test_stock_clients import Console
from fc_firmware.mavlink import ftp
from fc_firmware.mavlink.ftp import Err, Op, Packet

#: a client session on a 1x vehicle (``quadsitl up``, lockstep paced at real time) that mostly waits:
#: it runs beside the lockstep part (tests/run_suite.py)
pytestmark = pytest.mark.waits

pyulog = pytest.importorskip("pyulog")
LIST_TIMEOUT_S = 120.0        # the conversion runs niced beside the flight: slow on a loaded machine


def log_list(conn):
    conn.mav.log_request_list_send(conn.target_system, 1, 0, 0xFFFF)
    m = conn.recv_match(type="LOG_ENTRY", blocking=True, timeout=LIST_TIMEOUT_S)
    assert m is not None, "no LOG_ENTRY"
    return m


def log_download(conn, entry) -> bytes:
    """LOG_REQUEST_DATA for the whole log, then the gaps (UDP may drop some)."""
    buf, have = bytearray(entry.size), set()
    conn.mav.log_request_data_send(conn.target_system, 1, entry.id, 0, 0xFFFFFFFF)
    deadline = time.monotonic() + 120
    while len(have) < -(-entry.size // 90) and time.monotonic() < deadline:
        m = conn.recv_match(type="LOG_DATA", blocking=True, timeout=2)
        if m is None:
            missing = sorted(set(range(-(-entry.size // 90))) - have)
            conn.mav.log_request_data_send(conn.target_system, 1, entry.id, missing[0] * 90, 90 * 20)
            continue
        if m.count:
            buf[m.ofs:m.ofs + m.count] = bytes(m.data[:m.count])
            have.add(m.ofs // 90)
    conn.mav.log_request_end_send(conn.target_system, 1)
    assert len(have) == -(-entry.size // 90), "download incomplete"
    return bytes(buf)


class FtpClient:
    def __init__(self, conn) -> None:
        self.conn, self.seq = conn, 100

    def send(self, op, data=b"", session=0, offset=0, size=None):
        self.seq = (self.seq + 1) & 0xFFFF
        raw = bytearray(Packet(self.seq, session, op, 0, 0, 0, offset, data).encode())
        raw[4] = len(data) if size is None else size
        self.conn.mav.file_transfer_protocol_send(0, self.conn.target_system, 1, list(raw))

    def reply(self, seq, timeout=LIST_TIMEOUT_S):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=1)
            if m is not None and m.target_system == 255:
                p = ftp.decode(bytes(m.payload))
                if p.seq == seq:
                    return p
        raise AssertionError(f"no FTP reply {seq}")

    def __call__(self, op, data=b"", **kw):
        self.send(op, data, **kw)
        return self.reply((self.seq + 1) & 0xFFFF)

    def get(self, path: bytes, session=1) -> bytes:
        r = self(Op.OPEN_FILE_RO, path, session=session)
        assert r.opcode == Op.ACK, r
        size, out = struct.unpack("<I", r.data)[0], bytearray()
        while len(out) < size:
            self.send(Op.BURST_READ_FILE, session=session, offset=len(out), size=239)
            seq = (self.seq + 1) & 0xFFFF
            while True:
                p = self.reply(seq, timeout=5)
                seq = (seq + 1) & 0xFFFF
                if p.opcode == Op.NAK or p.offset != len(out):
                    break                   # the end, or a lost packet: ask again from there
                out += p.data
                if p.burst_complete:
                    break
        assert self(Op.TERMINATE_SESSION, session=session).opcode == Op.ACK
        return bytes(out)


@pytest.mark.parametrize("up_options", [(), ("--inprocess",)], ids=["two-process", "inprocess"])
def test_log_download_and_ftp_with_pymavlink(tmp_path, up_options):
    v = start_vehicle(SCENARIOS / "hover.toml", tmp_path, *up_options)
    try:
        conn = gcs_connection(v, timeout=60)
        wait_for(conn, "ATTITUDE", lambda m: m.time_boot_ms >= 6000, timeout=60)   # 6 s flown: > 100 records below
        entry = log_list(conn)
        assert entry.num_logs == 1 and entry.id == 0 and entry.size > 10_000
        data = log_download(conn, entry)
        path = tmp_path / "downloaded.ulg"
        path.write_bytes(data)
        u = pyulog.ULog(str(path))
        names = {d.name for d in u.data_list}
        assert {"fc_control", "fc_nav", "vehicle_attitude", "vehicle_local_position"} <= names
        assert u.initial_parameters["GCS_RX_BUDGET_US"] == 5000 and len(u.initial_parameters) > 100
        att = u.get_dataset("vehicle_attitude").data
        assert len(att["timestamp"]) > 100
        norm = np.sqrt(sum(att[f"q[{i}]"] ** 2 for i in range(4)))
        assert np.allclose(norm, 1.0, atol=1e-5)

        f = FtpClient(conn)
        listing = f(Op.LIST_DIRECTORY, b"/log")
        assert listing.opcode == Op.ACK and listing.data.startswith(b"Fvehicle1.ulg\t"), listing
        served = f.get(b"/log/vehicle1.ulg")
        assert len(served) == int(listing.data[len(b"Fvehicle1.ulg\t"):-1])
        pyulog.ULog(str(_write(tmp_path / "ftp.ulg", served)))
        crc = f(Op.CALC_FILE_CRC32, b"/log/vehicle1.ulg")
        assert struct.unpack("<I", crc.data)[0] == zlib.crc32(served, 0xFFFFFFFF) ^ 0xFFFFFFFF
        pck = f.get(b"/@PARAM/param.pck", session=7)
        assert struct.unpack("<HHH", pck[:6])[0] == 0x671B and struct.unpack("<HHH", pck[:6])[1] > 100
        for path in (b"/../../../etc/passwd", b"/log/../../" + str(tmp_path).encode() + b"/vehicle1.tlog",
                     b"/" + str(tmp_path / "vehicle1.tlog").encode()):
            r = f(Op.OPEN_FILE_RO, path, session=2)
            assert r.opcode == Op.NAK and r.data[0] == Err.FILE_NOT_FOUND, path
    finally:
        v.stop()
        ensure_stopped(v.proc)
        print(v.proc.stderr.read()[-3000:])          # shown when the test fails


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


@pytest.mark.skipif(importlib.util.find_spec("MAVProxy") is None, reason="MAVProxy not installed (see README)")
def test_mavproxy_param_ftp_log_list_and_download(tmp_path):
    v = start_vehicle(SCENARIOS / "hover.toml", tmp_path)
    state = tmp_path / "mavproxy"
    state.mkdir()
    mp = Console(v.gcs_url, state, param_ftp=True)
    try:
        line = mp.expect("parameters (ftp)", 90)            # its start-up fetch: param ftp
        assert int(line.split()[1]) > 100
        mp.send("param ftp")
        mp.expect("parameters (ftp)", 60)
        mp.send("log list")
        entry = mp.expect("numLogs 1", LIST_TIMEOUT_S)
        assert entry.startswith("Log 0") or "Log 0" in entry
        out = tmp_path / "mp.ulg"
        mp.send(f"log download 0 {out}")
        done = mp.expect("Finished downloading", 120)
        assert " 0 bytes" not in done
        u = pyulog.ULog(str(out))
        assert "vehicle_attitude" in {d.name for d in u.data_list}
    finally:
        mp.close()
        v.stop()
        ensure_stopped(v.proc)
