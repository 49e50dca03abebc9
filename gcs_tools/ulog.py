"""A small ULog writer (PX4's log format, ``.ulg``): topics of numeric columns, logged strings,
info and parameters (pure: builds bytes, the caller writes them).

It follows the ULog file format spec (PX4 docs, "ULog File Format", file version 1 with the
flag-bits message): a 16-byte header (magic, version, start time), the definitions section
(``B`` flag bits first, ``F`` formats, ``I`` info, ``P`` parameters, ``Q`` default parameters),
then the data section: one ``A`` subscription per topic (all of them before any data, so that
readers which end the definitions at the first ``A`` see every format), ``D`` data messages and
``L`` logged strings in time order. All little endian. Every topic's format starts with
``uint64_t timestamp`` [us], followed by its columns: ``float``, ``double``, ``bool`` or an
integer type, each a value or a fixed-size array (``float[4] q``, PX4's topics); the messages are
packed as their format lists the fields, with no padding (ULog readers read the fields in order).

Why not pyulog's writer: ``ULog.write_ulog`` (pyulog 1.3.0) re-serialises a log that pyulog has
parsed (its data and format objects are built from a file's bytes); a log made from arrays would
have to fill its private attributes. pyulog stays the reader that tests this writer. The data
messages here are packed with numpy, a block of rows at a time, not a ``struct.pack`` per value.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import IO, Iterator, Mapping, NamedTuple, Sequence

import numpy as np

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1
HEADER_LEN = 3                                   # uint16 msg_size, uint8 msg_type
MAX_MSG_SIZE = 0xFFFF
COMPAT_DEFAULT_PARAMETERS = 0x01                 # compat_flags[0] bit 0: the log has 'Q' messages
DEFAULT_SYSTEM = 1 << 0                          # 'Q' default_types: system-wide default
BLOCK_ROWS = 4096                                # data rows packed per block

#: Linux kernel log levels, as ULog writes them ('0' emergency .. '7' debug); MAVLink's
#: MAV_SEVERITY uses the same numbers 0..7
LOG_LEVELS = tuple(ord("0") + i for i in range(8))

FIELD_TYPES = {np.dtype("<f4"): "float", np.dtype("<f8"): "double", np.dtype("bool"): "bool",
               np.dtype("i1"): "int8_t", np.dtype("u1"): "uint8_t", np.dtype("<i2"): "int16_t",
               np.dtype("<u2"): "uint16_t", np.dtype("<i4"): "int32_t", np.dtype("<u4"): "uint32_t",
               np.dtype("<i8"): "int64_t", np.dtype("<u8"): "uint64_t"}
PARAM_TYPES = {int: ("int32_t", "<i"), float: ("float", "<f")}


class LoggedString(NamedTuple):
    """A logged string message (``L``): a MAVLink STATUSTEXT becomes one."""

    time_us: int
    severity: int                    # 0 emergency .. 7 debug (MAV_SEVERITY and the ULog level alike)
    text: str


@dataclass
class Topic:
    """A subscribed topic: its timestamps [us] and its columns, one value per row (a 1-D array) or a
    fixed-size array per row (2-D, ``(rows, n)``: the ULog field ``type[n] name``, which readers
    such as pyulog expand to ``name[0]`` .. ``name[n-1]``); numeric types and bool."""

    name: str
    timestamp_us: np.ndarray
    columns: Mapping[str, np.ndarray]
    multi_id: int = 0
    _dtype: np.dtype = field(init=False, repr=False)

    def __post_init__(self) -> None:
        check_name(self.name, "topic")
        if not self.columns:
            raise ValueError(f"topic {self.name!r} has no columns")
        n = len(self.timestamp_us)
        fields: list[tuple] = []                      # (name, dtype) or (name, dtype, (n,))
        for name, col in self.columns.items():
            check_name(name, f"field of {self.name!r}")
            if name == "timestamp" or name.startswith("_padding"):
                raise ValueError(f"topic {self.name!r}: {name!r} is a reserved ULog field name")
            if col.dtype not in FIELD_TYPES or col.ndim not in (1, 2):
                raise ValueError(f"topic {self.name!r}: column {name!r} is {col.dtype} ({col.ndim}-D), not a "
                                 "1-D or 2-D array of a ULog type (float32, float64, bool, integers)")
            if len(col) != n:
                raise ValueError(f"topic {self.name!r}: column {name!r} has {len(col)} rows, the timestamps {n}")
            fields.append((name, col.dtype) if col.ndim == 1 else (name, col.dtype, (col.shape[1],)))
        if n and (np.any(np.diff(self.timestamp_us.astype(np.int64)) < 0) or self.timestamp_us[0] < 0):
            raise ValueError(f"topic {self.name!r}: timestamps must be non-negative and non-decreasing")
        self._dtype = np.dtype([("timestamp", "<u8"), *fields])
        if 2 + self._dtype.itemsize > MAX_MSG_SIZE:
            raise ValueError(f"topic {self.name!r}: a message of {self._dtype.itemsize} bytes exceeds ULog's limit")

    @property
    def format(self) -> str:
        """The ``F`` message's text: ``name:uint64_t timestamp;float a;double b;``."""
        def field(name: str) -> str:
            dt = self._dtype[name]
            if dt.subdtype is None:
                return f"{FIELD_TYPES[dt]} {name};"
            base, shape = dt.subdtype
            return f"{FIELD_TYPES[base]}[{shape[0]}] {name};"
        return f"{self.name}:" + "".join(field(name) for name in self._dtype.names or ())

    @property
    def message_dtype(self) -> np.dtype:
        """One ``D`` message, packed: header (size, type), msg_id, then the format's fields."""
        return np.dtype([("msg_size", "<u2"), ("msg_type", "u1"), ("msg_id", "<u2"), ("data", self._dtype)])

    def data_messages(self, msg_id: int, start: int, stop: int) -> np.ndarray:
        """The ``D`` messages of rows ``start:stop``, one structured record per row."""
        out = np.empty(stop - start, self.message_dtype)
        out["msg_size"] = 2 + self._dtype.itemsize
        out["msg_type"] = ord("D")
        out["msg_id"] = msg_id
        out["data"]["timestamp"] = self.timestamp_us[start:stop]
        for name, col in self.columns.items():
            out["data"][name] = col[start:stop]
        return out


def check_name(name: str, what: str) -> None:
    """ULog names: ``a-zA-Z0-9_`` (topics may also use ``-`` and ``/``)."""
    allowed = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")
    if what == "topic":
        allowed |= set("-/")
    if not name or not set(name) <= allowed:
        raise ValueError(f"{what} name {name!r}: ULog allows only letters, digits and _"
                         + (" - /" if what == "topic" else ""))


def message(msg_type: str, payload: bytes) -> bytes:
    if len(payload) > MAX_MSG_SIZE:
        raise ValueError(f"ULog {msg_type!r} message of {len(payload)} bytes exceeds {MAX_MSG_SIZE}")
    return struct.pack("<HB", len(payload), ord(msg_type)) + payload


def _key_value(value: str | int | float, name: str, param: bool) -> bytes:
    """``uint8 key_len, key ('type name'), value`` of an ``I``, ``P`` or ``Q`` message."""
    if param:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"parameter {name!r}: {value!r} is not an int or a float")
        type_name, code = PARAM_TYPES[type(value)]
        raw = struct.pack(code, value)
    elif isinstance(value, str):
        raw = value.encode()
        type_name = f"char[{len(raw)}]"
    elif isinstance(value, int) and not isinstance(value, bool):
        type_name, raw = "int32_t", struct.pack("<i", value)
    else:
        raise ValueError(f"info {name!r}: {value!r} is not a str or an int")
    key = f"{type_name} {name}".encode()
    if len(key) > 255:
        raise ValueError(f"ULog key {name!r} is too long")
    return bytes([len(key)]) + key + raw


def definitions(start_us: int, topics: Sequence[Topic], info: Mapping[str, str | int],
                params: Mapping[str, int | float], defaults: Mapping[str, int | float]) -> bytes:
    """Header and definitions section: flag bits, formats, info, parameters, default parameters."""
    compat = COMPAT_DEFAULT_PARAMETERS if defaults else 0
    out = [MAGIC, bytes([FILE_VERSION]), struct.pack("<Q", start_us),
           message("B", bytes([compat]) + bytes(7) + bytes(8) + struct.pack("<3Q", 0, 0, 0))]
    out += [message("F", t.format.encode()) for t in topics]
    out += [message("I", _key_value(v, k, param=False)) for k, v in info.items()]
    out += [message("P", _key_value(v, k, param=True)) for k, v in params.items()]
    out += [message("Q", bytes([DEFAULT_SYSTEM]) + _key_value(v, k, param=True)) for k, v in defaults.items()]
    return b"".join(out)


def logged_string(s: LoggedString) -> bytes:
    if not 0 <= s.severity < len(LOG_LEVELS):
        raise ValueError(f"logged string at {s.time_us} us: severity {s.severity} outside 0..7")
    return message("L", struct.pack("<BQ", LOG_LEVELS[s.severity], s.time_us) + s.text.encode(errors="replace"))


def data_section(topics: Sequence[Topic], strings: Sequence[LoggedString]) -> Iterator[bytes]:
    """Subscriptions, then data and logged strings in time order, a block at a time.

    Each topic has its own timestamps (a topic logged at a lower rate has fewer rows, as PX4's
    logger writes a topic at its interval); at equal times the topics go in their order, and a
    string goes before the rows stamped at or after it (the firmware's .tlog has the same order)."""
    yield b"".join(message("A", struct.pack("<BH", topic.multi_id, msg_id) + topic.name.encode())
                   for msg_id, topic in enumerate(topics))
    strings = sorted(strings, key=lambda s: s.time_us)          # stable: equal times keep their order
    packed = [logged_string(s) for s in strings]
    string_t = np.array([s.time_us for s in strings], dtype=np.int64)
    stamps = [t.timestamp_us.astype(np.int64) for t in topics]
    longest = max(stamps, key=len) if stamps else np.zeros(0, np.int64)
    edges = [int(longest[i]) for i in range(BLOCK_ROWS, len(longest), BLOCK_ROWS)]
    lo: int | None = None
    for hi in [*edges, None]:                                  # blocks of time [lo, hi)
        parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []   # (times, keys, message bytes)
        for i, (topic, t) in enumerate(zip(topics, stamps)):
            a = 0 if lo is None else int(np.searchsorted(t, lo, side="left"))
            b = len(t) if hi is None else int(np.searchsorted(t, hi, side="left"))
            if b > a:
                raw = topic.data_messages(i, a, b).view(np.uint8).reshape(b - a, -1)
                parts.append((t[a:b], np.full(b - a, i), raw))
        sa = 0 if lo is None else int(np.searchsorted(string_t, lo, side="left"))
        sb = len(strings) if hi is None else int(np.searchsorted(string_t, hi, side="left"))
        yield _interleave(parts, string_t[sa:sb], packed[sa:sb])
        lo = hi


def _interleave(parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], string_t: np.ndarray,
                strings: list[bytes]) -> bytes:
    """The messages of ``parts`` (and the strings, before the rows of their time) in time order."""
    times = np.concatenate([p[0] for p in parts] + [string_t])
    keys = np.concatenate([p[1] for p in parts] + [np.full(len(strings), -1)])
    sizes = np.concatenate([np.full(len(p[0]), p[2].shape[1]) for p in parts] + [np.array([len(x) for x in strings],
                                                                                           dtype=np.int64)])
    if not len(times):
        return b""
    order = np.lexsort((keys, times))
    start = np.empty(len(order), np.int64)
    start[order] = np.concatenate([[0], np.cumsum(sizes[order])[:-1]])
    out = np.empty(int(sizes.sum()), np.uint8)
    k = 0
    for _, _, raw in parts:
        n, size = raw.shape
        out[start[k:k + n, None] + np.arange(size)] = raw
        k += n
    for j, text in enumerate(strings):
        out[start[k + j]:start[k + j] + len(text)] = np.frombuffer(text, np.uint8)
    return out.tobytes()


def write(out: IO[bytes], topics: Sequence[Topic], strings: Sequence[LoggedString] = (),
          info: Mapping[str, str | int] | None = None, params: Mapping[str, int | float] | None = None,
          defaults: Mapping[str, int | float] | None = None, start_us: int | None = None) -> int:
    """Write a ULog file to ``out``; returns the bytes written. ``start_us`` (the header's start
    time) defaults to the first row's timestamp."""
    if start_us is None:
        start_us = int(topics[0].timestamp_us[0]) if topics and len(topics[0].timestamp_us) else 0
    names = [t.name for t in topics]
    if len(set(names)) != len(names):
        raise ValueError(f"topic names repeat: {names}")
    size = out.write(definitions(start_us, topics, info or {}, params or {}, defaults or {}))
    for chunk in data_section(topics, strings):
        size += out.write(chunk)
    return size
