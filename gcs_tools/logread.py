"""Read the firmware's onboard .tlog back into arrays (for tests, plots and analysis)."""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from fc_firmware.flightlog import ARRAYS, LOG_NAME  # noqa: E402


@dataclass
class FlightData:
    time_us: np.ndarray
    columns: dict[str, np.ndarray]
    events: list[tuple[int, str]] = field(default_factory=list)

    @property
    def t(self) -> np.ndarray:
        """Simulation time [s]."""
        return self.time_us / 1e6

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


def read_log(path: str) -> FlightData:
    """All per-iteration records (every array, by column name) and STATUSTEXT events of a firmware .tlog."""
    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    rows: dict[int, list] = {i: [] for i in ARRAYS}
    times: dict[int, list] = {i: [] for i in ARRAYS}
    events = []
    try:
        while True:
            m = conn.recv_match(type=["DEBUG_FLOAT_ARRAY", "STATUSTEXT"])
            if m is None:
                break
            if m.get_type() == "STATUSTEXT":
                events.append((int(round(m._timestamp * 1e6)), m.text))
            elif m.name == LOG_NAME and m.array_id in ARRAYS:
                times[m.array_id].append(m.time_usec)
                rows[m.array_id].append(m.data[:len(ARRAYS[m.array_id])])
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
    return FlightData(np.array(times[1][:n], dtype=np.int64), columns, events)
