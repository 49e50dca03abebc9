"""Seeded generators of malformed, truncated, mutated and valid-but-hostile MAVLink frames."""
from __future__ import annotations

import random

from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2


def _valid_messages(rng: random.Random):
    M = mavlink2
    nan = float("nan")
    return [
        M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
        M.MAVLink_param_request_read_message(1, 1, b"ATT_POLE", -1),
        M.MAVLink_param_request_read_message(1, 1, b"", rng.randint(-5, 500)),
        M.MAVLink_param_set_message(1, 1, b"ATT_POLE", rng.choice([nan, 1e30, -3.0, 0.5]), rng.randint(0, 12)),
        M.MAVLink_param_set_message(1, 1, bytes(rng.randrange(256) for _ in range(16)), 1.0, 9),
        M.MAVLink_command_long_message(1, 1, rng.randint(0, 65535), 0, *[rng.choice([nan, 0.0, 1.0, 1e9])] * 7),
        M.MAVLink_set_attitude_target_message(0, 1, 1, rng.randint(0, 255), [rng.uniform(-2, 2) for _ in range(4)],
                                              nan, nan, rng.choice([nan, 100.0, 0.1]), rng.choice([nan, 5.0, 0.5])),
        M.MAVLink_manual_control_message(1, rng.randint(-32768, 32767), rng.randint(-32768, 32767),
                                         rng.randint(-32768, 32767), rng.randint(-32768, 32767), 0),
        M.MAVLink_mission_request_list_message(1, 1, rng.randint(0, 255)),
        M.MAVLink_hil_actuator_controls_message(rng.randint(0, 2**63), [rng.choice([nan, 1e9, 0.4])] * 16,
                                                rng.randint(0, 255), rng.randint(0, 2**63)),
        M.MAVLink_hil_state_quaternion_message(rng.randint(0, 2**63), [rng.choice([nan, 0.0, 3.0])] * 4, nan, 0, 0,
                                               0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
    ]


def frames(seed: int, count: int, sysid: int = 255):
    """``count`` byte strings, each one frame (or garbage) to send as a datagram or stream chunk."""
    rng = random.Random(seed)
    mav2 = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
    mav1 = mavlink1.MAVLink(None, srcSystem=sysid, srcComponent=190)
    for _ in range(count):
        kind = rng.random()
        if kind < 0.15:                                 # random bytes
            yield bytes(rng.randrange(256) for _ in range(rng.randint(0, 300)))
            continue
        msg = rng.choice(_valid_messages(rng))
        if kind < 0.25:                                 # MAVLink 1 framing of a v1-encodable message
            try:
                yield mavlink1.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav1)
            except Exception:
                yield b"\xfe\x00"
            continue
        data = bytearray(msg.pack(mav2))
        if kind < 0.40:                                 # valid but hostile content
            yield bytes(data)
        elif kind < 0.55:                               # bit flips
            for _ in range(rng.randint(1, 4)):
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
            yield bytes(data)
        elif kind < 0.65:                               # bad CRC
            data[-1] ^= 0xFF
            yield bytes(data)
        elif kind < 0.75:                               # truncated
            yield bytes(data[:rng.randint(0, len(data) - 1)])
        elif kind < 0.82:                               # wrong length byte
            data[1] = rng.randrange(256)
            yield bytes(data)
        elif kind < 0.90:                               # unknown message id
            data[7:10] = bytes(rng.randrange(256) for _ in range(3))
            yield bytes(data)
        elif kind < 0.95:                               # huge: many frames glued, plus junk
            yield bytes(data) * rng.randint(2, 40) + bytes(rng.randrange(256) for _ in range(rng.randint(0, 64)))
        else:                                           # signed-looking frame (incompat flag set)
            data[2] |= 0x01
            yield bytes(data) + bytes(13)
