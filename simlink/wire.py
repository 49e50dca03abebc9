"""MAVLink 2 wire layout of the messages sent every loop iteration: pack and decode directly.

pymavlink's generic path (``MAVLink_message._pack`` and ``MAVLink.decode``) builds headers,
CRC objects and signing checks per message; for the four messages of every iteration
(HIL_SENSOR, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS, DEBUG_FLOAT_ARRAY) that costs as much
as the control law. :class:`WireLayout` derives each message's layout from pymavlink's own
generated definition (field order, array lengths, ``crc_extra``, struct format), so nothing is
copied by hand, and produces the same bytes and the same message objects (tested byte for byte
against pymavlink). Unsigned frames only: a signing link takes pymavlink's path.
"""
from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import mcrf4xx as _fast_crc, x25crc

STX_V2 = 0xFD
HEADER_LEN_V2 = 10
_HEADER = struct.Struct("<BBBBBBBHB")


def _crc16(data, crc_extra: bytes) -> int:
    """CRC-16/MCRF4XX of ``data`` followed by the message's crc_extra byte (fastcrc when present)."""
    if _fast_crc is not None:
        return _fast_crc(crc_extra, _fast_crc(data, 0xFFFF))
    c = x25crc(bytes(data))
    c.accumulate(crc_extra)
    return c.crc


class WireLayout:
    """One message type's wire layout, from its pymavlink class."""

    def __init__(self, cls) -> None:
        self.cls = cls
        self.msg_id = cls.id
        self.crc_extra = bytes([cls.crc_extra])
        self.struct = cls.unpacker
        chars = {n for n, t in zip(cls.fieldnames, cls.fieldtypes) if t == "char"}
        # wire order (sorted by type size): the attribute holding each field and its array length (0: scalar)
        self._pack_fields = [(f"_{name}_raw", 0) if name in chars else (name, n)
                             for name, n in zip(cls.ordered_fieldnames, cls.array_lengths)]
        # declared (constructor) order: where each field starts in the unpacked tuple, its length, char or not
        starts, tip = [], 0
        for length in cls.lengths:
            starts.append(tip)
            tip += length
        self._unpack_fields = []
        for i, name in enumerate(cls.fieldnames):
            w = cls.orders[i]
            n = cls.lengths[w]
            self._unpack_fields.append((starts[w], n if n > 1 else 0, name in chars))

    @property
    def wire_fields(self) -> tuple[tuple[str, int], ...]:
        """The fields in wire order, each with its array length (0: scalar); ``_name_raw`` for chars."""
        return tuple(self._pack_fields)

    def values(self, msg) -> list:
        """The field values of ``msg`` flat in wire order (:attr:`wire_fields`)."""
        values = []
        for attr, n in self._pack_fields:
            v = getattr(msg, attr)
            if n:
                values.extend(v[:n])
            else:
                values.append(v)
        return values

    def pack(self, msg, mav) -> bytes:
        """The frame of ``msg`` with ``mav``'s system, component and current sequence number."""
        return self.pack_values(self.values(msg), mav)

    def through(self, msg):
        """``msg`` as its receiver decodes it, without a frame: every field packed to its wire type
        and unpacked (float fields rounded to float32, chars to bytes), a new message object.
        What the in-process engine hands over instead of a frame (same values, same types)."""
        return self.cls(*self._fields_of(self.struct.unpack(self.struct.pack(*self.values(msg)))))

    def _fields_of(self, t: tuple) -> list:
        """Constructor arguments (declared order) from the unpacked payload ``t`` (wire order)."""
        args = []
        for tip, n, char in self._unpack_fields:
            if n:
                args.append(list(t[tip:tip + n]))
            elif char:
                args.append(t[tip].rstrip(b"\x00"))
            else:
                args.append(t[tip])
        return args

    def pack_values(self, values, mav) -> bytes:
        """The frame of a message whose field values are given flat in wire order (:attr:`wire_fields`;
        arrays expanded, chars as bytes): no message object built."""
        return self.frame(self.struct.pack(*values), mav)

    def frame(self, payload: bytes, mav) -> bytes:
        """The frame of the packed ``payload`` (the whole payload, or any prefix of it whose rest is
        zeros: MAVLink 2 truncates trailing zeros) with ``mav``'s system, component and sequence number."""
        payload = payload.rstrip(b"\x00") or b"\x00"
        head = _HEADER.pack(STX_V2, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                            self.msg_id & 0xFFFF, self.msg_id >> 16)
        frame = head + payload
        return frame + struct.pack("<H", _crc16(memoryview(frame)[1:], self.crc_extra))

    def prefix_struct(self, last_array_length: int) -> struct.Struct:
        """The payload's struct cut after ``last_array_length`` elements of its last field, an array
        (DEBUG_FLOAT_ARRAY's data): what :meth:`frame` takes for a message whose array's rest is zeros
        (packs only the values given: the onboard log's hot path)."""
        field, n = self._pack_fields[-1]
        fmt = self.struct.format
        assert n and 0 <= last_array_length <= n and fmt.endswith(f"{n}f"), (field, n, fmt)
        return struct.Struct(fmt[:-len(f"{n}f")] + f"{last_array_length}f")

    def checked_crc(self, buf, start: int, total: int) -> int | None:
        """The CRC of the unsigned MAVLink 2 frame ``buf[start:start + total]`` if it is valid, else None."""
        end = start + total - 2
        crc = buf[end] | buf[end + 1] << 8
        return crc if _crc16(memoryview(buf)[start + 1:end], self.crc_extra) == crc else None

    def decode(self, buf, start: int, total: int):
        """The message in the unsigned MAVLink 2 frame ``buf[start:start + total]``, or None on a bad CRC."""
        crc = self.checked_crc(buf, start, total)
        if crc is None:
            return None
        end = start + total - 2
        size = self.struct.size
        payload = bytes(buf[start + HEADER_LEN_V2:end]).ljust(size, b"\x00")[:size]
        m = self.cls(*self._fields_of(self.struct.unpack(payload)))
        m._msgbuf = bytearray(buf[start:start + total])
        m._payload = m._msgbuf[6:-2]
        m._crc = crc
        _, mlen, incompat, compat, seq, system, component = buf[start:start + 7]
        m._header = mavlink2.MAVLink_header(self.msg_id, incompat, compat, mlen, seq, system, component)
        return m


#: the messages of every iteration: plant link both ways and the firmware's flight log
PER_ITERATION = (mavlink2.MAVLink_hil_sensor_message, mavlink2.MAVLink_hil_state_quaternion_message,
                 mavlink2.MAVLink_hil_actuator_controls_message, mavlink2.MAVLink_debug_float_array_message)
LAYOUTS = {cls: WireLayout(cls) for cls in PER_ITERATION}
LAYOUTS_BY_ID = {layout.msg_id: layout for layout in LAYOUTS.values()}


_OTHER_LAYOUTS: dict[type, WireLayout] = {}


def through_wire(msg):
    """``msg`` with exactly the values and types a MAVLink receiver decodes (see :meth:`WireLayout.through`)."""
    cls = type(msg)
    layout = LAYOUTS.get(cls) or _OTHER_LAYOUTS.get(cls)
    if layout is None:
        layout = _OTHER_LAYOUTS[cls] = WireLayout(cls)
    return layout.through(msg)
