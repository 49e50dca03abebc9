"""MAVLink 2 framing over a byte stream (TCP) or datagrams, with error counting (no policy).

A thin wrapper around pymavlink's parser in robust mode: a malformed frame
(bad CRC, bad length, garbage) is counted and skipped, never raised.
"""
from __future__ import annotations

import socket

from pymavlink.dialects.v20 import common as mavlink2


def new_mav(system_id: int, component_id: int) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def statustext(severity: int, text: str, text_id: int) -> list:
    """STATUSTEXT messages for ``text``: one if it fits in 50 characters, else MAVLink 2 chunks
    sharing ``text_id`` (chunk_seq 0, 1, ...; the last one shorter than 50 or NUL-terminated)."""
    data = text.encode(errors="replace")
    if len(data) <= 50:
        return [mavlink2.MAVLink_statustext_message(severity, data, 0, 0)]
    chunks = [data[i:i + 50] for i in range(0, len(data), 50)]
    return [mavlink2.MAVLink_statustext_message(severity, c, text_id, k) for k, c in enumerate(chunks)]



class LinkClosed(ConnectionError):
    """The peer closed the connection."""


class MavStream:
    """MAVLink messages in and out of a connected stream socket."""

    def __init__(self, sock: socket.socket, system_id: int, component_id: int) -> None:
        self.sock = sock
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = new_mav(system_id, component_id)
        self.bad_frames = 0
        self.bytes_in = 0

    def send(self, *msgs) -> None:
        self.sock.sendall(b"".join(m.pack(self.mav) for m in msgs))

    def receive(self, timeout_s: float | None) -> list:
        """Messages that arrive within ``timeout_s`` (at least one read); [] on timeout.

        Raises :class:`LinkClosed` when the peer has closed the connection.
        """
        self.sock.settimeout(timeout_s)
        try:
            data = self.sock.recv(65536)
        except (socket.timeout, BlockingIOError):
            return []
        except (ConnectionResetError, BrokenPipeError) as exc:
            raise LinkClosed(str(exc)) from None
        if not data:
            raise LinkClosed("peer closed the connection")
        self.bytes_in += len(data)
        return self.parse(data)

    def parse(self, data: bytes) -> list:
        out = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformations even in robust mode
            self.bad_frames += 1
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return out
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_frames += 1
            else:
                out.append(m)
        return out

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
