"""MAVLink parameter protocol over the firmware's parameter table (pure).

PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET in, PARAM_VALUE out. Integer parameters are
encoded bytewise in ``param_value`` as INT32 (PX4's MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE);
floats as REAL32. A set of the wrong type, an unknown name or a value out of range is refused with
the reason, and the current value is sent back so the ground station shows what is in effect.
"""
from __future__ import annotations

import struct
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.parameters.params import ParamError, ParamTable

M = mavlink2
INT_TYPES = (M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT16, M.MAV_PARAM_TYPE_INT16,
             M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT32)


def encode_param(value: float, integer: bool) -> tuple[float, int]:
    """(param_value, param_type): floats as REAL32, integers bytewise as INT32 (PX4 convention)."""
    if integer:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], M.MAV_PARAM_TYPE_INT32
    return float(value), M.MAV_PARAM_TYPE_REAL32


def decode_param(raw: float, param_type: int) -> float:
    """The value of a received ``param_value``: an ``int`` for the integer types, else the float."""
    if param_type in INT_TYPES:
        return struct.unpack("<i", struct.pack("<f", raw))[0]
    return raw


class ParamAnswer(NamedTuple):
    """PARAM_VALUE messages to send, whether to every peer (a change) or the asker, and a refusal."""

    values: list[Any]
    broadcast: bool = False
    refused: str = ""


class ParamService:
    def __init__(self, table: ParamTable) -> None:
        self.table = table

    def value_message(self, index: int) -> Any:
        table = self.table
        name = table.name_at(index)
        value, ptype = encode_param(table[name], table.spec(name).integer)
        return M.MAVLink_param_value_message(name.encode(), value, ptype, len(table), index)

    def request_list(self) -> ParamAnswer:
        return ParamAnswer([self.value_message(i) for i in range(len(self.table))])

    def request_read(self, param_id: str, param_index: int) -> ParamAnswer:
        try:
            index = param_index if param_index >= 0 else self.table.index(param_id)
            return ParamAnswer([self.value_message(index)])
        except ParamError as exc:
            return ParamAnswer([], refused=f"param read: {exc}")

    def set(self, name: str, raw_value: float, param_type: int) -> ParamAnswer:
        table = self.table
        if name not in table:
            return ParamAnswer([], refused=f"param set: unknown parameter {name!r}")
        spec = table.spec(name)
        current = [self.value_message(table.index(name))]
        expected = M.MAV_PARAM_TYPE_INT32 if spec.integer else M.MAV_PARAM_TYPE_REAL32
        if (param_type in INT_TYPES) != spec.integer or param_type not in (*INT_TYPES, M.MAV_PARAM_TYPE_REAL32):
            return ParamAnswer(current, refused=f"{name}: wrong type {param_type}, expected {expected}")
        try:
            table.set(name, decode_param(raw_value, param_type))
        except ParamError as exc:
            return ParamAnswer(current, refused=str(exc))
        return ParamAnswer([self.value_message(table.index(name))], broadcast=True)
