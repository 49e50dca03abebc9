"""The parameter table as one packed file, ``@PARAM/param.pck`` (pure).

The packed format MAVProxy's ``param ftp`` and Mission Planner read over MAVLink FTP (the format
ArduPilot's ``@PARAM`` file system defines; PX4 has no such file, its ground stations use the
parameter protocol): a header ``uint16 magic, uint16 num_params, uint16 total_params``, then one
entry per parameter, names sorted so that they share prefixes: ``uint8 type | flags << 4``,
``uint8 (name_len - 1) << 4 | common_len`` (the bytes shared with the previous entry's name, at most
15), the name's remaining ``name_len`` bytes, the value, and with defaults (magic 0x671C, asked
for with ``?withdefaults=1``) the default after it when it differs from the value (flag bit 0).
Types: 1 int8, 2 int16, 3 int32, 4 float; this table's integer parameters are int32 (PX4's
parameter type), the others float.
"""
from __future__ import annotations

import struct

from fc_firmware.parameters.params import ParamTable

MAGIC, MAGIC_DEFAULTS = 0x671B, 0x671C
TYPE_INT32, TYPE_FLOAT = 3, 4
HAS_DEFAULT = 1 << 4
MAX_COMMON = 15
MAX_SUFFIX = 16


def _common(a: bytes, b: bytes) -> int:
    n = 0
    while n < min(len(a), len(b), MAX_COMMON) and a[n] == b[n]:
        n += 1
    return n


def pack(table: ParamTable, with_defaults: bool = False) -> bytes:
    """The table's current values (and defaults) in the packed format."""
    out, last = [b""], b""
    specs = sorted(table, key=lambda p: p.name)
    for p in specs:
        name = p.name.encode()
        common = min(_common(last, name), len(name) - 1)
        suffix = name[common:]
        assert 1 <= len(suffix) <= MAX_SUFFIX, p.name
        code, kind = ("<i", TYPE_INT32) if p.integer else ("<f", TYPE_FLOAT)
        value = int(table[p.name]) if p.integer else float(table[p.name])
        default = p.check(p.default)
        flags = HAS_DEFAULT if with_defaults and default != value else 0
        raw = struct.pack(code, value) + (struct.pack(code, default) if flags else b"")
        out.append(bytes([kind | flags, (len(suffix) - 1) << 4 | common]) + suffix + raw)
        last = name
    out[0] = struct.pack("<HHH", MAGIC_DEFAULTS if with_defaults else MAGIC, len(specs), len(specs))
    return b"".join(out)
