"""MAVLink 2 message signing for the GCS links: key loading and the accept policy (no I/O but the key file).

With a key configured, state-changing messages must carry a valid signature with a fresh
timestamp; unsigned, wrongly signed and replayed (old timestamp) ones are rejected by
pymavlink's signature check and counted. Telemetry requests and reads stay open, and outgoing
messages are signed, so any client can still read them.
"""
from __future__ import annotations

import hashlib
import time

from pymavlink.dialects.v20 import common as M

#: messages that change the vehicle's state: signature required when a key is set
STATE_CHANGING = frozenset({M.MAVLINK_MSG_ID_PARAM_SET, M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT,
                            M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_MANUAL_CONTROL,
                            M.MAVLINK_MSG_ID_SET_MODE})
MAVLINK_EPOCH_S = 1420070400     # 1 Jan 2015: signing timestamps count 10 us from there


class SigningError(ValueError):
    pass


def load_key(path: str) -> bytes:
    """32-byte key from a file: 64 hex digits, or a passphrase (SHA-256, as MAVProxy's `signing setup`)."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read().strip()
    except OSError as exc:
        raise SigningError(f"signing key file {path}: {exc.strerror}") from None
    if not text:
        raise SigningError(f"signing key file {path} is empty")
    if len(text) == 64 and all(c in "0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()


def allow_unsigned(mav, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: only state-changing messages need a signature."""
    return msg_id not in STATE_CHANGING


def enable(mav, key: bytes, link_id: int, sign_outgoing: bool) -> None:
    """Configure a pymavlink MAVLink object for signing (receive checks, optionally signed sends)."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = sign_outgoing
    mav.signing.allow_unsigned_callback = allow_unsigned
    mav.signing.timestamp = clock_timestamp(time.time())


def clock_timestamp(unix_s: float) -> int:
    """The signing timestamp of the clock reading ``unix_s``: 10 us units since MAVLINK_EPOCH_S."""
    return int((unix_s - MAVLINK_EPOCH_S) * 100_000)


def keep_up(mav, unix_s: float) -> None:
    """Before a signed send at clock reading ``unix_s``: the timestamp follows the clock, not only +1
    per message (MAVLink signing: a system that knows the time stamps with it), so a client that
    meets the stream late does not take it for old (pymavlink refuses a new stream whose timestamp
    is a minute behind its own, and then reads a heartbeat as unsigned)."""
    mav.signing.timestamp = max(mav.signing.timestamp, clock_timestamp(unix_s))
