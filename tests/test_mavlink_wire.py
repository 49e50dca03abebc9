"""The direct wire layout of the per-iteration messages is byte for byte pymavlink's."""
import math
import struct

import pytest
from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import common as M

from simlink.framing import Framer, new_mav, pack
from simlink.wire import LAYOUTS, PER_ITERATION
from fc_firmware.mavlink import signing

INT_RANGES = {"uint8_t": (0, 2**8 - 1), "uint16_t": (0, 2**16 - 1), "uint32_t": (0, 2**32 - 1),
              "uint64_t": (0, 2**64 - 1), "int8_t": (-2**7, 2**7 - 1), "int16_t": (-2**15, 2**15 - 1),
              "int32_t": (-2**31, 2**31 - 1), "int64_t": (-2**63, 2**63 - 1)}


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def field(ftype: str, n: int):
    """A value for one field: zeros are likely (they exercise MAVLink 2's trailing-zero truncation)."""
    if ftype == "char":
        return st.binary(min_size=0, max_size=n).filter(lambda b: b"\x00" not in b)
    if ftype in ("float", "double"):
        one = st.one_of(st.just(0.0), st.floats(width=32, allow_nan=False))
    else:
        one = st.one_of(st.just(0), st.integers(*INT_RANGES[ftype]))
    return st.lists(one, min_size=n, max_size=n) if n else one


def message(cls):
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    fields = [field(t, lengths[name]) for name, t in zip(cls.fieldnames, cls.fieldtypes)]
    return st.tuples(*fields).map(lambda args: cls(*args))


any_message = st.one_of(*(message(cls) for cls in PER_ITERATION))


def same_fields(a, b) -> bool:
    for name in a.get_fieldnames():
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and math.isnan(x):
            if not math.isnan(y):
                return False
        elif x != y:
            return False
    return True


@settings(max_examples=400, deadline=None)
@given(msgs=st.lists(any_message, min_size=1, max_size=6), seq=st.integers(0, 255),
       system=st.integers(1, 255), component=st.integers(0, 255))
def test_pack_is_pymavlink_byte_for_byte_and_advances_seq(msgs, seq, system, component):
    ours, theirs = M.MAVLink(None, system, component), M.MAVLink(None, system, component)
    ours.seq = theirs.seq = seq
    for msg in msgs:
        expected = msg.pack(theirs)
        theirs.seq = (theirs.seq + 1) % 256
        assert pack(msg, ours) == expected, msg.get_type()
        assert ours.seq == theirs.seq


@settings(max_examples=400, deadline=None)
@given(msgs=st.lists(any_message, min_size=1, max_size=6), garbage=st.binary(max_size=20))
def test_decode_gives_pymavlink_objects(msgs, garbage):
    tx, reference = new_mav(7, 51), new_mav(1, 1)
    frames = [pack(m, tx) for m in msgs]
    framer = Framer(new_mav(1, 1))
    got = framer.feed(garbage + b"".join(frames)) + framer.flush()   # flush: as on a quiet link, give up
    # on a garbage start byte whose length field promised more than arrived
    got = [m for m in got if m.get_msgId() in {c.id for c in PER_ITERATION}][-len(frames):]
    assert len(got) == len(frames)
    for frame, m in zip(frames, got):
        want = reference.decode(bytearray(frame))
        assert type(m) is type(want)
        assert same_fields(m, want)
        assert bytes(m.get_msgbuf()) == frame
        assert (m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) == (7, 51, want.get_seq())
        assert m.get_payload() == want.get_payload() and m.get_crc() == want.get_crc()


def test_float_values_round_trip_exactly():
    msg = M.MAVLink_hil_state_quaternion_message(123456789012, [f32(0.1), f32(-0.2), 0.0, f32(0.97)], f32(1e-3),
                                                 0.0, f32(-2.5), 473977420, 85455940, 488000, -5, 0, 7, 0, 0, 1, -2, -1000)
    (m,) = Framer(new_mav(1, 1)).feed(pack(msg, new_mav(1, 51)))
    assert same_fields(m, msg)


def test_bad_crc_is_counted_and_the_next_frame_still_found():
    tx = new_mav(1, 51)
    ctrl = M.MAVLink_hil_actuator_controls_message(5, [0.5] * 16, 128, 1)
    bad = bytearray(pack(ctrl, tx))
    bad[-1] ^= 0xFF
    good = pack(ctrl, tx)
    framer = Framer(new_mav(1, 1))
    got = framer.feed(bytes(bad) + good)
    assert [m.get_seq() for m in got] == [1]
    assert framer.bad >= 1


def test_signed_links_keep_pymavlinks_path():
    key = bytes(range(32))
    tx = new_mav(1, 1)
    signing.enable(tx, key, 0, sign_outgoing=True)
    msg = M.MAVLink_debug_float_array_message(1, b"ctl", 1, [0.25] * 58)
    frame = pack(msg, tx)
    assert frame[2] & 1 and len(frame) == 12 + frame[1] + 13       # signed: pymavlink framed it
    rx = new_mav(1, 51)
    signing.enable(rx, key, 0, sign_outgoing=False)
    (m,) = Framer(rx).feed(frame)
    assert same_fields(m, msg) and m.get_signed()


def test_every_per_iteration_message_has_a_layout():
    assert set(LAYOUTS) == set(PER_ITERATION)


def test_ignored_messages_are_crc_checked_and_counted_not_built():
    tx = new_mav(1, 51)
    sensor = M.MAVLink_hil_sensor_message(7, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0, 488, 15,
                                          0x1FFF, 0)
    state = M.MAVLink_hil_state_quaternion_message(7, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    bad = bytearray(pack(sensor, tx))
    bad[-2] ^= 0x55
    framer = Framer(new_mav(1, 1), ignore=frozenset({M.MAVLINK_MSG_ID_HIL_SENSOR}))
    got = framer.feed(pack(sensor, tx) + pack(state, tx) + bytes(bad) + pack(state, tx))
    assert [m.get_type() for m in got] == ["HIL_STATE_QUATERNION"] * 2
    assert framer.ignored == 1 and framer.bad >= 1


@pytest.mark.parametrize("control, adapt, nav, estimation", [
    (tuple(float(i) for i in range(29)), (0.5,) * 36, (1.0, float("nan")) + (2.0,) * 20, None),
    # values ending in zeros (MAVLink 2 truncates the payload's trailing zeros), all zeros, all 58 used
    ((1.0,) + (0.0,) * 28, (0.0,) * 36, (-0.0,) * 22, tuple(float(i) for i in range(1, 59)))])
def test_the_log_packs_its_arrays_as_pymavlink_does(tmp_path, control, adapt, nav, estimation):
    """FlightLog packs DEBUG_FLOAT_ARRAY straight from the values: the bytes are pymavlink's."""
    from fc_firmware.logger.flightlog import FlightLog
    log = FlightLog(str(tmp_path / "x.tlog"))
    log.record(123_456, control, adapt, nav, estimation)
    log.close()
    data = (tmp_path / "x.tlog").read_bytes()
    ref = M.MAVLink(None, srcSystem=1, srcComponent=1)
    expected = b""
    for array_id, values in ((1, control), (2, adapt), (3, nav), (4, estimation or ())):
        if not values:
            continue
        msg = M.MAVLink_debug_float_array_message(123_456, b"FC", array_id, list(values) + [0.0] * (58 - len(values)))
        expected += struct.pack(">Q", 123_456) + msg.pack(ref)
        ref.seq = (ref.seq + 1) % 256                     # the log's frames carry consecutive sequence numbers
    assert data == expected
