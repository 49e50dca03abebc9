"""Read the firmware's onboard .tlog back into arrays (for tests, plots and analysis).

A damaged log (bytes flipped, lost or inserted) is read whole: every record whose MAVLink CRC
holds is kept, in place (the arrays of an iteration are joined by their time stamp, so one lost
record costs its own columns of that iteration, NaN, not a shift of every later row), and the
damage is counted (:class:`LogDamage`: the records lost, from the bytes skipped and the MAVLink
sequence numbers, every frame of the log taking the next one). :func:`read_firmware_log` is the
commands' reader: it refuses a file that is not a quadsitl log with :class:`LogError`, and the
commands print :func:`damage_warning` on stderr.
"""
from __future__ import annotations

import binascii
import math
import os
import struct
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from fc_firmware.logger.flightlog import ARRAYS, CONTROL_ARRAY, LOG_NAME, MAX_FIELDS  # noqa: E402

STATUSTEXT_LEN = 50          # STATUSTEXT.text: a full chunk of a longer text has exactly this many bytes
PROGRESS_RECORDS = 10_000    # read_log's progress callback: every this many records
TIME_STAMP_LEN = 8           # a .tlog record: the time stamp, then one MAVLink frame
MAX_RECORD_LEN = TIME_STAMP_LEN + 10 + 255 + 2 + 13    # MAVLink 2: header, payload, CRC, signature
MIN_RECORD_LEN = TIME_STAMP_LEN + 6 + 1 + 2             # MAVLink 1, a one-byte payload
SEQ_MODULO = 256


class LogError(ValueError):
    """A file that is not a quadsitl onboard log (or cannot be read); the message names it."""


class LogDamage(NamedTuple):
    """What a damaged log lost (all 0 for an intact one)."""

    records_lost: int = 0            # records (frames) whose bytes were skipped: CRC failed, cut or garbled
    bytes_skipped: int = 0
    places: int = 0                  # damaged stretches of the file
    rows_incomplete: int = 0         # iterations with some arrays lost (their columns NaN there)


def lost_records(seq_gap: int, gap_bytes: int) -> int:
    """How many records ``gap_bytes`` skipped bytes held, the sequence numbers jumping by
    ``seq_gap + 1`` across them: the fewest that fill the bytes and match the sequence numbers
    (modulo 256); at least one, and no more records than the bytes could hold."""
    if gap_bytes <= 0:
        return 0
    n = seq_gap % SEQ_MODULO
    fewest = max(1, math.ceil(gap_bytes / MAX_RECORD_LEN))
    if n < fewest:
        n += SEQ_MODULO * math.ceil((fewest - n) / SEQ_MODULO)
    return min(n, max(1, gap_bytes // MIN_RECORD_LEN))


class _DamageCounter:
    """Accumulates :class:`LogDamage` from the good frames in file order (their offset, length, seq)."""

    def __init__(self) -> None:
        self.end = 0                      # where the last good record ended
        self.seq: int | None = None
        self.lost = self.skipped = self.places = 0

    def frame(self, offset: int, length: int, seq: int) -> None:
        gap = offset - self.end
        if gap > 0:
            self._skip(gap, seq - (self.seq + 1) if self.seq is not None else seq)
        self.end, self.seq = offset + length, seq

    def _skip(self, gap: int, seq_gap: int) -> None:
        self.lost += lost_records(seq_gap, gap)
        self.skipped += gap
        self.places += 1

    def result(self, size: int, rows_incomplete: int) -> LogDamage:
        tail = size - self.end            # after the last good record: a cut record or garbage
        if tail > 0:
            self.lost += max(1, math.ceil(tail / MAX_RECORD_LEN))
            self.skipped += tail
            self.places += 1
        return LogDamage(self.lost, self.skipped, self.places, rows_incomplete)


class LoggedPlan(NamedTuple):
    """A mission, fence or rally plan as stored onboard at ``time_us`` (MISSION_ITEM_INT messages)."""

    time_us: int
    mission_type: int                # MAV_MISSION_TYPE: 0 mission, 1 fence, 2 rally
    items: list


class LoggedMessage(NamedTuple):
    """A command the vehicle received (COMMAND_LONG, COMMAND_INT, SET_MODE) or a COMMAND_ACK it sent."""

    time_us: int
    msg: Any


COMMAND_TYPES = ["COMMAND_LONG", "COMMAND_INT", "SET_MODE", "COMMAND_ACK"]


class StatusText(NamedTuple):
    """One STATUSTEXT event, its MAVLink 2 chunks joined (see :func:`read_log`)."""

    time_us: int                     # the log's time stamp of its first chunk
    severity: int                    # MAV_SEVERITY: 0 emergency .. 7 debug
    text: str


@dataclass
class FlightData:
    time_us: np.ndarray
    columns: dict[str, np.ndarray]
    events: list[tuple[int, str]] = field(default_factory=list)
    statustexts: list[StatusText] = field(default_factory=list)
    plans: list[LoggedPlan] = field(default_factory=list)     # every plan stored, in order
    origin: tuple[float, float, float] | None = None          # lat, lon [deg], alt [m]: the plans' local origin
    commands: list[LoggedMessage] = field(default_factory=list)  # commands received, acks sent, in order
    damage: LogDamage = LogDamage()                           # what a damaged log lost (see the module docstring)
    frames: int = 0                                           # valid MAVLink frames read (of any type)

    @property
    def t(self) -> np.ndarray:
        """Simulation time [s]."""
        return self.time_us / 1e6

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


def read_log(path: str, progress: Callable[[int], None] | None = None) -> FlightData:
    """All per-iteration records (every array, by column name) and STATUSTEXT events of a firmware .tlog.

    ``events`` has one ``(time_us, text)`` per STATUSTEXT message (a text longer than 50 bytes is
    several MAVLink 2 chunks, so several events); ``statustexts`` has one :class:`StatusText` per
    text, its chunks (same nonzero id, consecutive chunk_seq, all but the last 50 bytes long)
    joined. ``progress``, if given, is called with the number of records read so far every
    :data:`PROGRESS_RECORDS` records.

    An intact log of the firmware's own layout is read by :func:`read_log_fast` (the per-iteration
    frames as numpy arrays); any other file (damaged, MAVLink 1, signed or unknown frames) by
    :func:`read_log_pymavlink`, the reference: both give the same contents."""
    data = read_log_fast(path)
    if data is None:
        return read_log_pymavlink(path, progress)
    if progress is not None:
        for n in range(PROGRESS_RECORDS, len(data.time_us) + 1, PROGRESS_RECORDS):
            progress(n)
    return data


# ---------------------------------------------------------------- the fast reader of the firmware's layout

MAGIC_V2 = 0xFD
HEADER_LEN = 10                 # MAVLink 2: magic, len, incompat, compat, seq, sysid, compid, msgid[3]
CRC_LEN = 2
_REVERSED_BITS = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


def _chain(a: np.ndarray) -> np.ndarray | None:
    """The offsets of the records of ``a`` (the file's bytes), each following the last, if they tile the
    file from its first byte to its last as unsigned MAVLink 2 records; else None.

    Vectorised: every place whose byte 8 is the MAVLink 2 magic (with no incompat flags) is a
    candidate record, pointing at the candidate its length says comes next; the records are the
    candidates reached from offset 0, found by pointer doubling (each round doubles the reach)."""
    n = len(a)
    if n < TIME_STAMP_LEN + HEADER_LEN + CRC_LEN:
        return None
    cand = np.flatnonzero(a[TIME_STAMP_LEN:n - HEADER_LEN - CRC_LEN + 1] == MAGIC_V2)
    cand = cand[a[cand + TIME_STAMP_LEN + 2] == 0]
    if len(cand) == 0 or cand[0] != 0:
        return None
    k = len(cand)
    after = cand + (TIME_STAMP_LEN + HEADER_LEN + CRC_LEN) + a[cand + TIME_STAMP_LEN + 1]
    at = np.minimum(np.searchsorted(cand, after), k - 1)
    end, broken = k, k + 1                                   # two sentinels, each its own successor
    jump = np.where(cand[at] == after, at, np.where(after == n, end, broken))
    jump = np.append(jump, [end, broken])
    on = np.zeros(k + 2, dtype=bool)                         # on the path from offset 0 (so far)
    on[0] = True
    while jump[0] < end:                                     # the path's first 2**r nodes are marked
        on[jump[np.flatnonzero(on)]] = True
        jump = jump[jump]
    on[jump[np.flatnonzero(on)]] = True
    if on[broken] or not on[end]:
        return None
    return cand[on[:k]]


def read_log_fast(path: str) -> FlightData | None:
    """:func:`read_log` of an intact firmware log: the per-iteration frames (DEBUG_FLOAT_ARRAY, every
    one the same 252-byte payload before MAVLink 2 trims its trailing zeros) decoded at once with
    numpy, the few others (STATUSTEXT, plans, commands) by pymavlink. None for a file it does not
    read whole (a record that is not an unsigned MAVLink 2 frame of a known type with a valid
    checksum, or a cut one): :func:`read_log_pymavlink` reads those.

    The checksum (X.25, CRC-16/MCRF4XX) is :func:`binascii.crc_hqx` (the same polynomial
    unreflected, in C) on the bit-reversed bytes: a reflected CRC is the unreflected one of the
    bit-reversed input, its result bit-reversed."""
    with open(path, "rb") as f:
        buf = f.read()
    a = np.frombuffer(buf, dtype=np.uint8)
    offsets = _chain(a)
    if offsets is None:
        return None
    mavutil.set_dialect("common")
    dialect = mavutil.mavlink
    dfa = dialect.MAVLink_debug_float_array_message
    start = offsets + TIME_STAMP_LEN
    length = a[start + 1].astype(np.int64)
    msgid = a[start + 7].astype(np.int64) | a[start + 8].astype(np.int64) << 8 | a[start + 9].astype(np.int64) << 16
    end = start + HEADER_LEN + length                       # where the CRC is
    known = np.array(sorted(dialect.mavlink_map), dtype=np.int64)
    if not np.all(np.isin(msgid, known)):
        return None
    extra = np.zeros(known[-1] + 1, dtype=np.uint8)
    extra[known] = [_REVERSED_BITS[dialect.mavlink_map[int(i)].crc_extra] for i in known]
    rev = buf.translate(_REVERSED_BITS)
    ra = np.frombuffer(rev, dtype=np.uint8)
    crc_hqx, view = binascii.crc_hqx, memoryview(rev)
    body = np.array([crc_hqx(view[s:e], 0xFFFF) for s, e in zip((start + 1).tolist(), end.tolist())], dtype=np.int64)
    got = _CRC_BYTE[body >> 8 ^ extra[msgid]] ^ ((body << 8) & 0xFFFF)      # and the CRC_EXTRA byte
    want = ra[end].astype(np.int64) << 8 | ra[end + 1]
    if not np.array_equal(got, want):
        return None
    is_dfa = msgid == dfa.id
    dfa_size = dfa.unpacker.size
    payload = np.zeros((int(is_dfa.sum()), dfa_size), dtype=np.uint8)     # trimmed zeros put back
    first, size = start[is_dfa] + HEADER_LEN, length[is_dfa]
    for n in np.unique(size).tolist():
        rows = np.flatnonzero(size == n)
        payload[rows, :n] = a[first[rows, None] + np.arange(n)]
    others = list(zip(offsets[~is_dfa].tolist(), (end[~is_dfa] + CRC_LEN).tolist()))
    return _decode(buf, payload, others, len(offsets), dialect)


def _crc_table() -> np.ndarray:
    """One byte of the unreflected CRC-16 (polynomial 0x1021) as a table: the CRC of a byte ``b`` from 0,
    so that crc(state, byte) = table[(state >> 8) ^ byte] ^ (state << 8) & 0xFFFF."""
    return np.array([binascii.crc_hqx(bytes((b,)), 0) for b in range(256)], dtype=np.int64)


_CRC_BYTE = _crc_table()


def _decode(buf: bytes, payload: np.ndarray, others: list[tuple[int, int]], frames: int,
            dialect: Any) -> FlightData | None:
    """The per-iteration frames' payloads (joined, each padded to the full size) as columns, and the
    other frames decoded one by one, as :func:`read_log_pymavlink` keeps them."""
    layout = np.dtype([("time_usec", "<u8"), ("array_id", "<u2"), ("name", "S10"), ("data", "<f4", (MAX_FIELDS,))])
    records = payload.view(layout)[:, 0]
    ours = records["name"] == LOG_NAME.encode()
    rows: dict[int, Any] = {}
    times: dict[int, Any] = {}
    for array_id, fields in ARRAYS.items():
        mine = ours & (records["array_id"] == array_id)
        times[array_id] = records["time_usec"][mine].astype(np.int64)
        rows[array_id] = records["data"][mine, :len(fields)].astype(np.float64)
    logged = _Messages()
    mav = dialect.MAVLink(None)
    mav.robust_parsing = False
    for o, end in others:
        m = mav.decode(bytearray(buf[o + TIME_STAMP_LEN:end]))
        m._timestamp = struct.unpack(">Q", buf[o:o + TIME_STAMP_LEN])[0] * 1.0e-6
        logged.add(m)
    stamps_us, columns, incomplete = _rows(times, rows)
    return logged.flight(stamps_us, columns, LogDamage(0, 0, 0, incomplete), frames)


class _Messages:
    """The log's messages other than the records, as both readers collect them: the plans, the
    origin, the commands and acks, the STATUSTEXT chunks (each an event) joined into texts."""

    def __init__(self) -> None:
        self.events: list[tuple[int, str]] = []
        self.texts: list[StatusText] = []
        self.plans: list[LoggedPlan] = []
        self.origin: tuple[float, float, float] | None = None
        self.commands: list[LoggedMessage] = []
        self._open_text: tuple[int, int] | None = None   # (id, chunk_seq) of a full chunk a next one may continue

    def add(self, m: Any) -> None:
        kind = m.get_type()
        if kind == "MISSION_COUNT":
            self.plans.append(LoggedPlan(int(round(m._timestamp * 1e6)), m.mission_type, []))
        elif kind == "MISSION_ITEM_INT":
            if self.plans and self.plans[-1].mission_type == m.mission_type:
                self.plans[-1].items.append(m)
        elif kind == "GPS_GLOBAL_ORIGIN":
            self.origin = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
        elif kind in COMMAND_TYPES:
            self.commands.append(LoggedMessage(int(round(m._timestamp * 1e6)), m))
        elif kind == "STATUSTEXT":
            self._statustext(m)

    def _statustext(self, m: Any) -> None:
        """One STATUSTEXT chunk added to ``events`` and joined into ``texts``."""
        time_us = int(round(m._timestamp * 1e6))
        self.events.append((time_us, m.text))
        if self._open_text is not None and self._open_text == (m.id, m.chunk_seq - 1):
            first = self.texts[-1]
            self.texts[-1] = first._replace(text=first.text + m.text)
        else:
            self.texts.append(StatusText(time_us, m.severity, m.text))
        full = m.id != 0 and len(m.text.encode(errors="replace")) >= STATUSTEXT_LEN
        self._open_text = (m.id, m.chunk_seq) if full else None

    def flight(self, stamps_us: np.ndarray, columns: dict[str, np.ndarray], damage: LogDamage,
               frames: int) -> FlightData:
        return FlightData(stamps_us, columns, self.events, self.texts, self.plans, self.origin, self.commands,
                          damage, frames)


def read_log_pymavlink(path: str, progress: Callable[[int], None] | None = None) -> FlightData:
    """:func:`read_log` by pymavlink's generic parser, frame by frame: any .tlog, a damaged one read
    whole (see the module docstring)."""
    # The reader mavlink_connection picks for an existing file, opened by itself: mavlink_connection
    # chooses by the name and would read a .tlog named *.log or *.bin as a DataFlash log, open a
    # socket for a name with a colon and execute a file whose path contains /bin/.
    mavutil.set_dialect("common")
    conn = mavutil.mavmmaplog(str(path))
    rows: dict[int, list] = {i: [] for i in ARRAYS}
    times: dict[int, list] = {i: [] for i in ARRAYS}
    logged = _Messages()
    damage = _DamageCounter()
    frames = 0
    kinds = list(conn.name_to_id)                 # every type in the log: the sequence numbers count the lost ones
    try:
        while True:
            m = conn.recv_match(type=kinds) if kinds else None
            if m is None:
                break
            frames += 1
            damage.frame(conn.offset, TIME_STAMP_LEN + len(m.get_msgbuf()), m.get_seq())
            if m.get_type() == "DEBUG_FLOAT_ARRAY" and m.name == LOG_NAME and m.array_id in ARRAYS:
                times[m.array_id].append(m.time_usec)
                rows[m.array_id].append(m.data[:len(ARRAYS[m.array_id])])
                if progress is not None and m.array_id == CONTROL_ARRAY and len(rows[CONTROL_ARRAY]) % PROGRESS_RECORDS == 0:
                    progress(len(rows[CONTROL_ARRAY]))
            else:
                logged.add(m)
        size = conn.data_len
    finally:
        conn.close()
    stamps_us, columns, incomplete = _rows(times, rows)
    return logged.flight(stamps_us, columns, damage.result(size, incomplete), frames)


def _rows(times: dict[int, Any], rows: dict[int, Any]) -> tuple[np.ndarray, dict[str, np.ndarray], int]:
    """The iterations' time stamps, every column, and how many iterations lack some array.

    The arrays of one iteration share its time stamp: a record lost in the middle leaves NaN in
    its own columns there. The last iteration is kept only if complete (a kill between two arrays
    leaves it short); logs from before an array existed lack it."""
    present = [i for i in ARRAYS if len(rows[i])]
    stamps = {i: np.array(times[i], dtype=np.int64) for i in present}
    if not all(np.all(np.diff(t) > 0) for t in stamps.values()):     # time going back (logs joined): by position
        n = min(len(rows[i]) for i in present)
        columns: dict[str, np.ndarray] = {}
        for array_id in present:
            arr = np.array(rows[array_id][:n], dtype=float).reshape(-1, len(ARRAYS[array_id]))
            columns.update({name: arr[:, i] for i, name in enumerate(ARRAYS[array_id])})
        return stamps[CONTROL_ARRAY][:n] if CONTROL_ARRAY in stamps else np.zeros(0, np.int64), columns, 0
    last = min((t[-1] for t in stamps.values()), default=0)
    union = np.unique(np.concatenate([t[t <= last] for t in stamps.values()])) if present else np.zeros(0, np.int64)
    columns = {}
    missing = np.zeros(len(union), dtype=bool)
    for array_id in present:
        fields = ARRAYS[array_id]
        keep = stamps[array_id] <= last
        values = np.array(rows[array_id], dtype=float).reshape(-1, len(fields))[keep]
        at = np.searchsorted(union, stamps[array_id][keep])
        arr = np.full((len(union), len(fields)), np.nan)
        arr[at] = values
        has = np.zeros(len(union), dtype=bool)
        has[at] = True
        missing |= ~has
        columns.update({name: arr[:, i] for i, name in enumerate(fields)})
    return union, columns, int(missing.sum())


def read_firmware_log(path: str, progress: Callable[[int], None] | None = None) -> FlightData:
    """:func:`read_log` for the commands (plot, log export): :class:`LogError` with the reason if
    ``path`` is missing, empty, not MAVLink, or MAVLink without the firmware's records."""
    p = str(path)
    if not os.path.exists(p):
        raise LogError(f"{p}: no such file")
    if not os.path.isfile(p):
        raise LogError(f"{p}: not a file")
    size = os.path.getsize(p)
    if size == 0:
        raise LogError(f"{p}: empty file (no records)")
    try:
        data = read_log(p, progress)
    except Exception as exc:           # pymavlink's parsers raise many kinds on a file that is not a .tlog
        raise LogError(f"{p}: cannot read it as a MAVLink .tlog ({type(exc).__name__}: {exc})") from None
    if len(data.time_us) == 0:
        what = ("not a quadsitl log, not MAVLink (no valid MAVLink frame):" if data.frames == 0 else
                f"MAVLink ({data.frames} frames) but not a quadsitl onboard log:")
        raise LogError(f"{p}: {what} no firmware records (DEBUG_FLOAT_ARRAY named {LOG_NAME}) in {size} bytes")
    return data


def damage_warning(path: str, data: FlightData) -> str | None:
    """One line on what a damaged log lost, or None if it is intact."""
    d = data.damage
    if not (d.records_lost or d.rows_incomplete):
        return None
    where = f"{d.places} place{'s' if d.places != 1 else ''}"
    rows = (f"; {d.rows_incomplete} of {len(data.time_us)} iterations lack some columns (NaN there)"
            if d.rows_incomplete else "")
    return (f"warning: {path}: damaged log: {d.records_lost} corrupt record{'s' if d.records_lost != 1 else ''} "
            f"skipped ({d.bytes_skipped} bytes in {where}); the {len(data.time_us)} good iterations "
            f"around them are kept{rows}")


def warn_damage(command: str, path: str, data: FlightData) -> None:
    """:func:`damage_warning` on stderr, after ``quadsitl <command>:``."""
    text = damage_warning(path, data)
    if text is not None:
        print(f"quadsitl {command}: {text}", file=sys.stderr, flush=True)
