"""The MAVLink FTP server (fc_firmware.mavlink.ftp) over the vehicle's file tree, on synthetic time."""
from __future__ import annotations

import struct

import pytest

ftp_param_decode = pytest.importorskip("MAVProxy.modules.lib.param_ftp").ftp_param_decode   # the reader to satisfy

from fc_firmware.mavlink import ftp, param_pack
from fc_firmware.mavlink.ftp import Err, FtpServer, Op, Packet
from fc_firmware.mavlink.vehicle_files import VehicleFiles
from fc_firmware.parameters.param_table import make_param_table

CLIENT = (255, 190)


class Log:
    def __init__(self, data: bytes, name: str = "vehicle1.ulg") -> None:
        self.data, self.name, self.size, self.time_utc_s = data, name, len(data), 1_700_000_000

    def read(self, offset: int, n: int) -> bytes:
        return self.data[offset:offset + n]


class Store:
    def __init__(self, files=(), busy_for: int = 0) -> None:
        self._files, self.busy_for, self.refreshes, self.prepared = list(files), busy_for, 0, 0

    def prepare(self) -> None:
        self.prepared += 1

    def refresh(self) -> None:
        self.refreshes += 1

    @property
    def busy(self) -> bool:
        if self.busy_for:
            self.busy_for -= 1
            return True
        return False

    def files(self):
        return self._files

    def erase(self) -> None:
        self._files = []


LOG_BYTES = bytes((i * 7 + i // 251) & 0xFF for i in range(100_003))


def server(store=None, table=None):
    table = table or make_param_table()
    return FtpServer(VehicleFiles(table, store or Store([Log(LOG_BYTES)]))), table


class Client:
    def __init__(self, srv: FtpServer) -> None:
        self.srv, self.seq, self.now_us = srv, 10, 0

    def __call__(self, op: int, data: bytes = b"", session: int = 0, offset: int = 0, size: int | None = None):
        self.seq += 1
        req = Packet(self.seq, session, op, 0, 0, 0, offset, data)
        raw = bytearray(req.encode())
        raw[4] = len(data) if size is None else size
        replies = [ftp.decode(r) for r in self.srv.handle(bytes(raw), CLIENT, self.now_us)]
        for r in replies:
            assert r.seq == self.seq + 1 and r.req_opcode == op
        return replies[0] if replies else None


def nak(r) -> int:
    assert r.opcode == Op.NAK and r.size == 1, r
    return r.data[0]


def test_list_root_param_and_log_directories():
    c = Client(server()[0])
    assert c(Op.LIST_DIRECTORY, b"/").data == b"D@PARAM\0Dlog\0"
    entry = c(Op.LIST_DIRECTORY, b"/@PARAM\0").data
    assert entry.startswith(b"Fparam.pck\t") and entry.endswith(b"\0")
    assert c(Op.LIST_DIRECTORY, b"/log").data == f"Fvehicle1.ulg\t{len(LOG_BYTES)}\0".encode()
    assert nak(c(Op.LIST_DIRECTORY, b"/", offset=2)) == Err.EOF         # past the last entry
    assert nak(c(Op.LIST_DIRECTORY, b"/nothing")) == Err.FILE_NOT_FOUND
    assert c(Op.LIST_DIRECTORY, b"/fs/microsd/log").data.startswith(b"Fvehicle1.ulg")   # PX4's root


def test_empty_log_directory_is_eof_at_once():
    c = Client(server(Store([]))[0])
    assert nak(c(Op.LIST_DIRECTORY, b"/log")) == Err.EOF


@pytest.mark.parametrize("path", [b"/../", b"..", b"/log/../../etc/passwd", b"/@PARAM/../../../etc/passwd",
                                  b"/etc/passwd", b"/log/../@PARAM/param.pck", b"/fs/microsd/../log/vehicle1.ulg",
                                  b"log/vehicle1.ulg/..", b"/\xff\xfe"])
def test_no_path_leaves_the_tree(path):
    c = Client(server()[0])
    assert nak(c(Op.OPEN_FILE_RO, path)) == Err.FILE_NOT_FOUND
    assert nak(c(Op.LIST_DIRECTORY, path)) in (Err.FILE_NOT_FOUND, Err.EOF)
    assert nak(c(Op.CALC_FILE_CRC32, path)) == Err.FILE_NOT_FOUND


def test_open_read_and_eof():
    c = Client(server()[0])
    r = c(Op.OPEN_FILE_RO, b"/log/vehicle1.ulg\0", session=3)
    assert r.opcode == Op.ACK and r.session == 3 and struct.unpack("<I", r.data)[0] == len(LOG_BYTES)
    got = c(Op.READ_FILE, session=3, offset=1000, size=239)
    assert got.data == LOG_BYTES[1000:1239] and got.offset == 1000
    assert c(Op.READ_FILE, session=3, offset=len(LOG_BYTES) - 3, size=239).data == LOG_BYTES[-3:]
    assert nak(c(Op.READ_FILE, session=3, offset=len(LOG_BYTES), size=239)) == Err.EOF
    assert nak(c(Op.READ_FILE, session=4, offset=0, size=239)) == Err.INVALID_SESSION
    assert c(Op.TERMINATE_SESSION, session=3).opcode == Op.ACK
    assert nak(c(Op.READ_FILE, session=3, offset=0, size=239)) == Err.INVALID_SESSION
    assert nak(c(Op.TERMINATE_SESSION, session=3)) == Err.INVALID_SESSION


def test_burst_streams_the_file_bounded_per_call():
    srv = server()[0]
    c = Client(srv)
    c(Op.OPEN_FILE_RO, b"/log/vehicle1.ulg", session=1)
    got, offset, calls, completes = bytearray(), 0, 0, 0
    assert c(Op.BURST_READ_FILE, session=1, offset=0, size=239) is None      # streamed, not answered
    seq = c.seq + 1
    while True:
        out = srv.transfers(1000, 0)
        calls += 1
        assert sum(len(ftp.decode(t.payload).data) for t in out) <= 1000 + 239
        for t in out:
            assert t.sender == CLIENT
            p = ftp.decode(t.payload)
            assert p.seq == seq and p.req_opcode == Op.BURST_READ_FILE and p.session == 1
            seq += 1
            if p.opcode == Op.NAK:
                assert p.data[0] == Err.EOF and p.offset == len(LOG_BYTES)
                assert bytes(got) == LOG_BYTES and completes == len(LOG_BYTES) // 35_000
                return
            assert p.offset == offset
            got += p.data
            offset += len(p.data)
            if p.burst_complete:             # the client asks for the rest (MAVProxy, MAVSDK)
                completes += 1
                assert srv.transfers(1000, 0) == []
                assert c(Op.BURST_READ_FILE, session=1, offset=offset, size=239) is None
                seq = c.seq + 1
        assert calls < 1000


def test_crc32_as_px4_computes_it_bounded_per_call():
    srv = server(Store([Log(LOG_BYTES * 4)]))[0]
    c = Client(srv)
    assert c(Op.CALC_FILE_CRC32, b"/log/vehicle1.ulg") is None
    crc = 0                                  # the reflected CRC-32 from 0, no final inversion (bitwise)
    for byte in LOG_BYTES * 4:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    calls, replies = 0, []
    while not replies:
        replies = srv.transfers(0, 0)
        calls += 1
    assert calls == -(-len(LOG_BYTES) * 4 // ftp.CRC_BYTES_PER_CALL)       # never the whole file at once
    r = ftp.decode(replies[0].payload)
    assert r.opcode == Op.ACK and r.req_opcode == Op.CALC_FILE_CRC32 and struct.unpack("<I", r.data)[0] == crc


def test_param_pck_as_mavproxy_reads_it():
    srv, table = server()
    table.set("GCS_RX_BUDGET_US", 6000)
    table.set("MPC_XY_CRUISE", 3.5)
    c = Client(srv)
    for query, with_defaults in ((b"", False), (b"?withdefaults=1", True)):
        size = struct.unpack("<I", c(Op.OPEN_FILE_RO, b"@PARAM/param.pck" + query, session=2).data)[0]
        data = b""
        while len(data) < size:
            data += c(Op.READ_FILE, session=2, offset=len(data), size=239).data
        decoded = ftp_param_decode(data)
        assert decoded is not None
        values = {n.decode(): v for n, v, _ in decoded.params}
        assert set(values) == {p.name for p in table}
        for p in table:
            assert values[p.name] == pytest.approx(table[p.name], rel=1e-6), p.name
        assert values["GCS_RX_BUDGET_US"] == 6000
        if with_defaults:
            defaults = {n.decode(): v for n, v, _ in decoded.defaults}
            assert defaults["GCS_RX_BUDGET_US"] == 5000 and defaults["MPC_XY_CRUISE"] != 3.5
            assert defaults["VEH_MASS"] == pytest.approx(table["VEH_MASS"])
        else:
            assert decoded.defaults is None
        assert len(data) < len(table) * 22          # names share prefixes: smaller than one entry per name


def test_param_pack_types():
    table = make_param_table()
    data = param_pack.pack(table)
    types = {n.decode(): t for n, _, t in ftp_param_decode(data).params}
    for p in table:
        assert types[p.name] == (param_pack.TYPE_INT32 if p.integer else param_pack.TYPE_FLOAT)


def test_sessions_table_full_idle_reset():
    srv = server()[0]
    c = Client(srv)
    for s in range(ftp.MAX_SESSIONS):
        assert c(Op.OPEN_FILE_RO, b"/log/vehicle1.ulg", session=s).opcode == Op.ACK
    assert nak(c(Op.OPEN_FILE_RO, b"/log/vehicle1.ulg", session=9)) == Err.NO_SESSIONS_AVAILABLE
    assert c(Op.OPEN_FILE_RO, b"/log/vehicle1.ulg", session=0).opcode == Op.ACK    # a retry of an open one
    c.now_us = ftp.SESSION_IDLE_US - 1
    c(Op.READ_FILE, session=1, offset=0, size=10)             # session 1 in use
    c.now_us = ftp.SESSION_IDLE_US
    assert c(Op.OPEN_FILE_RO, b"/log/vehicle1.ulg", session=9).opcode == Op.ACK     # an idle one gave way
    assert 1 in srv.sessions and 9 in srv.sessions and len(srv.sessions) == ftp.MAX_SESSIONS
    assert c(Op.RESET_SESSIONS).opcode == Op.ACK and not srv.sessions


@pytest.mark.parametrize("op", sorted(ftp.WRITING))
def test_read_only(op):
    c = Client(server()[0])
    assert nak(c(op, b"/log/vehicle1.ulg")) == Err.FILE_PROTECTED


def test_unknown_opcode_and_bad_size():
    c = Client(server()[0])
    assert nak(c(16, b"/")) == Err.UNKNOWN_COMMAND          # ListDirectoryWithTime: MAVProxy falls back
    assert nak(c(Op.LIST_DIRECTORY, b"/", size=240)) == Err.INVALID_DATA_SIZE
    assert server()[0].handle(b"\x01\x02", CLIENT, 0) == []             # no header: nothing to answer
    assert c(Op.NONE).opcode == Op.ACK


def test_listing_deferred_while_the_first_log_is_made():
    store = Store([], busy_for=3)
    srv = server(store)[0]
    c = Client(srv)
    assert c(Op.LIST_DIRECTORY, b"/log") is None and store.refreshes == 1
    answers = []
    for _ in range(5):
        answers += srv.transfers(1000, 0)
        if not store.busy_for:
            store._files = [Log(LOG_BYTES)]
    assert store.refreshes == 1                          # looked at again, not remade
    assert len(answers) == 1 and ftp.decode(answers[0].payload).data.startswith(b"Fvehicle1.ulg")


def test_listing_answered_at_once_with_the_snapshot_there_is_and_not_remade():
    """With a snapshot there, an FTP listing serves it unchanged (a client's list, read and CRC see
    one file); only the first listing, or a LOG_REQUEST_LIST, makes one."""
    store = Store([Log(LOG_BYTES)])
    c = Client(server(store)[0])
    for _ in range(2):
        assert c(Op.LIST_DIRECTORY, b"/log").data == f"Fvehicle1.ulg\t{len(LOG_BYTES)}\0".encode()
    assert store.refreshes == 0
