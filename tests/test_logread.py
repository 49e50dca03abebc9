"""The vectorised log reader (gcs_tools.logread.read_log_fast) against pymavlink's parser, the reference:
the same contents on real logs, value for value; a damaged or foreign log left to pymavlink, read whole."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from gcs_tools import logread
from gcs_tools.engine import fly_inprocess
from tests.conftest import SCENARIOS


def contents(d: logread.FlightData) -> tuple:
    """Everything a reader returns, comparable (messages by type, header and fields)."""
    def msg(m):
        return (m.get_type(), m.get_seq(), m.get_srcSystem(), m.get_srcComponent(), repr(m.to_dict()))   # NaN as text
    return (d.time_us.tolist(), sorted(d.columns), d.events, d.statustexts, d.origin, d.damage, d.frames,
            [(p.time_us, p.mission_type, [msg(m) for m in p.items]) for p in d.plans],
            [(c.time_us, msg(c.msg)) for c in d.commands])


def assert_same(fast: logread.FlightData, ref: logread.FlightData) -> None:
    assert contents(fast) == contents(ref)
    for name, column in ref.columns.items():
        assert np.array_equal(fast[name], column, equal_nan=True), name


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Logs of flights with every kind of record: estimator arrays, STATUSTEXTs, plans, their origin,
    commands and acks (the in-process engine writes the two-process lockstep's log, byte for byte)."""
    base = tmp_path_factory.mktemp("logread")
    out = {}
    for name, duration_s in (("mission_square", 8.0), ("est_goto", 4.0), ("fig4", 3.0)):
        log = base / f"{name}.tlog"
        fly_inprocess(SCENARIOS / f"{name}.toml", str(log), duration_s=duration_s, progress_s=1e9)
        out[name] = log
    out["written"] = written(base / "written.tlog")
    return out


def written(path):
    """A log written by the firmware's writer with what the flights above lack: commands received
    (COMMAND_LONG, COMMAND_INT, SET_MODE), the acks sent, a text of several chunks."""
    from pymavlink.dialects.v20 import common as M

    from fc_firmware.logger.flightlog import FlightLog
    from fc_firmware.logger.records import ADAPT_FIELDS, CONTROL_FIELDS, NAV_FIELDS

    log = FlightLog(str(path), system_id=3)
    for k in range(300):
        t = k * 10_000
        if k % 50 == 7:
            log.message(t, M.MAVLink_command_long_message(3, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            log.message(t, M.MAVLink_command_ack_message(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 255, 190))
            log.message(t, M.MAVLink_command_int_message(3, 1, 6, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, float("nan"),
                                                         473977418, 85455938, 5.0))
            log.message(t, M.MAVLink_set_mode_message(3, 1, 4 << 16))
            log.event(t, f"event {k}: " + "a text longer than one STATUSTEXT chunk holds, " * 2)
        log.record(t, tuple(float(k + i) for i in range(len(CONTROL_FIELDS))),
                   tuple(-0.5 * k * i for i in range(len(ADAPT_FIELDS))),
                   tuple(0.0 if i % 3 else 1e-3 * k for i in range(len(NAV_FIELDS))))
    log.close()
    return path


@pytest.mark.parametrize("name", ["mission_square", "est_goto", "fig4", "written"])
def test_the_fast_reader_reads_what_pymavlink_reads(logs, name):
    fast = logread.read_log_fast(str(logs[name]))
    assert fast is not None, "an intact log is read by the fast reader"
    ref = logread.read_log_pymavlink(str(logs[name]))
    assert len(ref.time_us) > 0 and ref.damage == (0, 0, 0, 0)
    assert_same(fast, ref)
    assert_same(logread.read_log(str(logs[name])), ref)


def test_the_logs_hold_every_kind_of_record(logs):
    """The comparison above covers plans, commands and texts (a test of nothing would pass too)."""
    mission, est, mine = (logread.read_log_pymavlink(str(logs[n])) for n in ("mission_square", "est_goto", "written"))
    assert mission.plans and mission.statustexts and mission.origin is not None
    assert len(est.columns) > len(mission.columns)         # the estimator's array
    assert {c.msg.get_type() for c in mine.commands} == set(logread.COMMAND_TYPES)
    assert len(mine.events) > len(mine.statustexts) > 0    # texts of several chunks, joined


def damage(raw: bytes, how: str) -> bytes:
    mid = len(raw) // 2
    if how == "flipped":
        return raw[:mid] + bytes((raw[mid] ^ 0x40,)) + raw[mid + 1:]
    if how == "lost":
        return raw[:mid] + raw[mid + 300:]
    if how == "inserted":
        return raw[:mid] + b"\xfd\x07garbage" + raw[mid:]
    if how == "cut":
        return raw[:-5]
    if how == "signed":           # a record whose frame claims a signature: not the firmware's layout
        return raw[:8] + raw[8:10] + bytes((raw[10] | 1,)) + raw[11:]
    raise ValueError(how)


@pytest.mark.parametrize("how", ["flipped", "lost", "inserted", "cut", "signed"])
def test_a_damaged_log_is_left_to_pymavlink_and_read_whole(logs, tmp_path, how):
    bad = tmp_path / f"{how}.tlog"
    bad.write_bytes(damage(logs["mission_square"].read_bytes(), how))
    assert logread.read_log_fast(str(bad)) is None
    ref = logread.read_log_pymavlink(str(bad))
    assert ref.damage.records_lost > 0
    assert_same(logread.read_log(str(bad)), ref)
    assert len(ref.time_us) > 0.9 * len(logread.read_log_pymavlink(str(logs["mission_square"])).time_us)


def test_a_payload_bit_flip_is_caught_by_the_checksum(logs, tmp_path):
    """A flipped bit inside a float keeps the framing whole: only the CRC tells it."""
    raw = bytearray(logs["fig4"].read_bytes())
    length = raw[9]
    raw[8 + 10 + length - 1] ^= 0x01          # the last payload byte of the first record
    bad = tmp_path / "bit.tlog"
    bad.write_bytes(bytes(raw))
    assert logread.read_log_fast(str(bad)) is None
    assert logread.read_log(str(bad)).damage.records_lost == 1


def test_not_a_log(tmp_path):
    for i, raw in enumerate((b"", b"\x00" * 7, struct.pack(">Q", 5) + b"\xfe\x01\x00\x00\x00\x00\x00\x00")):
        p = tmp_path / f"{i}.tlog"
        p.write_bytes(raw)
        assert logread.read_log_fast(str(p)) is None
