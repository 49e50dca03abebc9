"""Read the firmware's onboard .tlog back into arrays (for tests, plots and analysis)."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from fc_firmware.flightlog import ARRAYS, CONTROL_ARRAY, LOG_NAME  # noqa: E402

STATUSTEXT_LEN = 50          # STATUSTEXT.text: a full chunk of a longer text has exactly this many bytes
PROGRESS_RECORDS = 10_000    # read_log's progress callback: every this many records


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
    :data:`PROGRESS_RECORDS` records."""
    # The reader mavlink_connection picks for an existing file, opened by itself: mavlink_connection
    # chooses by the name and would read a .tlog named *.log or *.bin as a DataFlash log, open a
    # socket for a name with a colon and execute a file whose path contains /bin/.
    mavutil.set_dialect("common")
    conn = mavutil.mavmmaplog(str(path))
    rows: dict[int, list] = {i: [] for i in ARRAYS}
    times: dict[int, list] = {i: [] for i in ARRAYS}
    events = []
    texts: list[StatusText] = []
    open_text: tuple[int, int] | None = None      # (id, chunk_seq) of a full chunk that a next one may continue
    plans: list[LoggedPlan] = []
    origin: tuple[float, float, float] | None = None
    commands: list[LoggedMessage] = []
    try:
        while True:
            m = conn.recv_match(type=["DEBUG_FLOAT_ARRAY", "STATUSTEXT", "MISSION_COUNT", "MISSION_ITEM_INT",
                                      "GPS_GLOBAL_ORIGIN", *COMMAND_TYPES])
            if m is None:
                break
            kind = m.get_type()
            if kind == "MISSION_COUNT":
                plans.append(LoggedPlan(int(round(m._timestamp * 1e6)), m.mission_type, []))
            elif kind == "MISSION_ITEM_INT":
                if plans and plans[-1].mission_type == m.mission_type:
                    plans[-1].items.append(m)
            elif kind == "GPS_GLOBAL_ORIGIN":
                origin = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
            elif kind in COMMAND_TYPES:
                commands.append(LoggedMessage(int(round(m._timestamp * 1e6)), m))
            elif kind == "STATUSTEXT":
                time_us = int(round(m._timestamp * 1e6))
                events.append((time_us, m.text))
                if open_text is not None and open_text == (m.id, m.chunk_seq - 1):
                    first = texts[-1]
                    texts[-1] = first._replace(text=first.text + m.text)
                else:
                    texts.append(StatusText(time_us, m.severity, m.text))
                full = m.id != 0 and len(m.text.encode(errors="replace")) >= STATUSTEXT_LEN
                open_text = (m.id, m.chunk_seq) if full else None
            elif m.name == LOG_NAME and m.array_id in ARRAYS:
                times[m.array_id].append(m.time_usec)
                rows[m.array_id].append(m.data[:len(ARRAYS[m.array_id])])
                if progress is not None and m.array_id == CONTROL_ARRAY and len(rows[CONTROL_ARRAY]) % PROGRESS_RECORDS == 0:
                    progress(len(rows[CONTROL_ARRAY]))
    finally:
        conn.close()
    present = {i: r for i, r in rows.items() if r}         # logs from before an array existed lack it
    n = min((len(r) for r in present.values()), default=0)   # a kill between two arrays leaves one row short
    columns = {}
    for array_id, fields in ARRAYS.items():
        if array_id not in present:
            continue
        arr = np.array(rows[array_id][:n], dtype=float).reshape(-1, len(fields))
        columns.update({name: arr[:, i] for i, name in enumerate(fields)})
    return FlightData(np.array(times[CONTROL_ARRAY][:n], dtype=np.int64), columns, events, texts, plans, origin, commands)
