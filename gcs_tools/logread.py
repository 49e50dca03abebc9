"""Read the firmware's onboard .tlog back into arrays (for tests, plots and analysis)."""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from fc_firmware.flightlog import FIELDS, LOG_ARRAY_ID, LOG_NAME  # noqa: E402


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
    """All per-iteration records and STATUSTEXT events of a firmware .tlog."""
    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    times, rows, events = [], [], []
    try:
        while True:
            m = conn.recv_match(type=["DEBUG_FLOAT_ARRAY", "STATUSTEXT"])
            if m is None:
                break
            if m.get_type() == "STATUSTEXT":
                events.append((int(round(m._timestamp * 1e6)), m.text))
            elif m.name == LOG_NAME and m.array_id == LOG_ARRAY_ID:
                times.append(m.time_usec)
                rows.append(m.data[:len(FIELDS)])
    finally:
        conn.close()
    arr = np.array(rows, dtype=float).reshape(-1, len(FIELDS))
    return FlightData(np.array(times, dtype=np.int64), {n: arr[:, i] for i, n in enumerate(FIELDS)}, events)
