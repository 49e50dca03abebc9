"""Onboard flight log: MAVLink telemetry log (.tlog) written every loop iteration.

A .tlog is a sequence of records ``[8-byte big-endian time in us][MAVLink packet]``,
as MAVProxy and QGroundControl write them; pymavlink's ``mavlogdump.py`` reads it.
The time stamp is simulation time, so lockstep logs are byte-identical run to run.

Each iteration writes ``DEBUG_FLOAT_ARRAY`` messages (name ``"FC"``): array_id 1 with
:class:`~fc_firmware.logger.records.ControlRecord`, array_id 2 with both axes'
:class:`~fc_firmware.logger.records.AxisTelemetry` (columns ``roll_*``, ``pitch_*``), array_id 3 with
:class:`~fc_firmware.logger.records.NavRecord` and, with the onboard estimator (EST_SOURCE 1), array_id 4
with :class:`~fc_firmware.logger.records.EstimationRecord`; plus ``STATUSTEXT`` for events and, whenever a
mission, fence or rally plan is stored, ``GPS_GLOBAL_ORIGIN`` (the local origin) and the plan as
``MISSION_COUNT`` + ``MISSION_ITEM_INT`` (:mod:`fc_firmware.navigator.mission.storage`). Every iteration's bytes go
to the file in one ``write`` without user-space buffering, so the log is complete
up to the last finished iteration whatever stops the process (even SIGKILL).
"""
from __future__ import annotations

import copy

import os
import struct
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from simlink.framing import pack, statustext
from simlink.wire import LAYOUTS
from fc_firmware.logger.records import ADAPT_FIELDS, CONTROL_FIELDS, ESTIMATION_FIELDS, NAV_FIELDS

LOG_NAME = "FC"
CONTROL_ARRAY, ADAPT_ARRAY, NAV_ARRAY, ESTIMATION_ARRAY = 1, 2, 3, 4

ARRAYS = {CONTROL_ARRAY: CONTROL_FIELDS, ADAPT_ARRAY: ADAPT_FIELDS, NAV_ARRAY: NAV_FIELDS,
          ESTIMATION_ARRAY: ESTIMATION_FIELDS}
MAX_FIELDS = 58  # DEBUG_FLOAT_ARRAY.data length
NAME_RAW = LOG_NAME.encode()
assert all(len(f) <= MAX_FIELDS for f in ARRAYS.values())


class LogSink(Protocol):
    """What the firmware writes its onboard log through: :class:`FlightLog` (the .tlog), or the
    in-process engine's stand-ins that keep the records in memory (``gcs_tools.engine``)."""

    def record(self, time_us: int, control: tuple[float, ...], adapt: tuple[float, ...],
               nav: tuple[float, ...] | None = None, estimation: tuple[float, ...] | None = None) -> None: ...

    def event(self, time_us: int, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None: ...

    def message(self, time_us: int, msg: Any) -> None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


class FlightLog:
    """Writes the firmware's .tlog (see module docstring)."""

    def __init__(self, path: str, system_id: int = 1) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self._pending: list[bytes] = []
        self.records = 0
        self._text_id = 0
        self._layout = LAYOUTS[mavlink2.MAVLink_debug_float_array_message]
        # DEBUG_FLOAT_ARRAY in wire order: time_usec, array_id, name, then data[58], an extension field
        assert self._layout.wire_fields == (("time_usec", 0), ("array_id", 0), ("_name_raw", 0),
                                            ("data", MAX_FIELDS))
        # by the number of values: the payload up to the last of them (the zeros after it are truncated)
        self._structs = [self._layout.prefix_struct(n) for n in range(MAX_FIELDS + 1)]

    def _add(self, time_us: int, msg) -> None:
        self._pending.append(struct.pack(">Q", time_us) + pack(msg, self._mav))

    def record(self, time_us: int, control: tuple[float, ...], adapt: tuple[float, ...],
               nav: tuple[float, ...] | None = None, estimation: tuple[float, ...] | None = None) -> None:
        """Write one iteration: the values of :data:`CONTROL_FIELDS`, :data:`ADAPT_FIELDS` and
        (when given) :data:`NAV_FIELDS` and :data:`ESTIMATION_FIELDS`."""
        arrays = ((CONTROL_ARRAY, control), (ADAPT_ARRAY, adapt)) + (((NAV_ARRAY, nav),) if nav is not None else ())
        if estimation is not None:
            arrays += ((ESTIMATION_ARRAY, estimation),)
        stamp, mav, layout, structs = struct.pack(">Q", time_us), self._mav, self._layout, self._structs
        for array_id, values in arrays:      # packed straight from the values (same bytes as pymavlink)
            frame = layout.frame(structs[len(values)].pack(time_us, array_id, NAME_RAW, *values), mav)
            mav.seq = (mav.seq + 1) % 256
            self._pending.append(stamp + frame)
        self.flush()
        self.records += 1

    def event(self, time_us: int, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT; it is written with the next record (or on flush)."""
        self._text_id = self._text_id % 65535 + 1
        for msg in statustext(severity, text, self._text_id):
            self._add(time_us, msg)

    def message(self, time_us: int, msg) -> None:
        """Queue any other message (the stored plans, the commands received and the acks sent);
        written with the next record. Packed from a copy: packing stamps the log's own system and
        component into a message's header, and a received command is still to be handled."""
        self._add(time_us, copy.copy(msg))

    def flush(self) -> None:
        if self._pending:
            os.write(self._fd, b"".join(self._pending))
            self._pending.clear()

    def close(self) -> None:
        if self._fd >= 0:
            self.flush()
            os.close(self._fd)
            self._fd = -1
