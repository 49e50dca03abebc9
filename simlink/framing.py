"""MAVLink 2 framing over a byte stream (TCP) or datagrams, with error counting (no policy).

:class:`Framer` is this project's own resynchronising framer (pymavlink's parser drops a failed
candidate frame whole, real frames inside it included): it finds each start byte, takes the
length from the header, and checks the CRC with pymavlink's ``decode`` (or, for the
per-iteration messages, :mod:`simlink.wire`). A malformed frame (bad CRC, bad length, garbage)
is counted and skipped, never raised; scanning resumes one byte after its start.
"""
from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import common as mavlink2

from simlink.wire import LAYOUTS, LAYOUTS_BY_ID, STX_V2


def pack(msg, mav) -> bytes:
    """The frame of ``msg`` from ``mav`` with the next sequence number (pymavlink's pack alone keeps it).

    The per-iteration messages of an unsigned link take the direct wire layout (same bytes)."""
    layout = LAYOUTS.get(type(msg))
    data = layout.pack(msg, mav) if layout is not None and not mav.signing.sign_outgoing else msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data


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



STX_V1 = 0xFE


class Framer:
    """Resynchronising MAVLink 1/2 framing of a byte stream.

    Finds a start byte, takes the frame length from the header and lets pymavlink's
    ``decode`` check the CRC. A candidate that fails is abandoned at its start byte only:
    scanning resumes at the next byte, so a real frame is never lost to garbage in front of
    it (pymavlink's own parser drops the failed candidate whole, real frames inside included).
    """

    def __init__(self, mav, ignore: frozenset[int] = frozenset()) -> None:
        self.mav = mav
        self.buf = bytearray()
        self.bad = 0                 # garbage spans and failed candidates
        self.unsigned = 0            # frames refused by the signature check (signing enabled)
        self.ignore = ignore         # per-iteration message ids the consumer does not use: CRC-checked only
        self.ignored = 0

    def feed(self, data: bytes) -> list:
        self.buf += data
        return self._scan(skip_pending=False)

    def flush(self) -> list:
        """Give up on a pending (incomplete) candidate: rescan the bytes after its start byte."""
        return self._scan(skip_pending=True) if self.buf else []

    def _scan(self, skip_pending: bool) -> list:
        buf, out, i = self.buf, [], 0
        while True:
            n = len(buf)
            j2, j1 = buf.find(STX_V2, i), buf.find(STX_V1, i)
            j = j2 if j1 < 0 else j1 if j2 < 0 else min(j1, j2)
            if j < 0:
                if i < n:
                    self.bad += 1
                i = n
                break
            if j > i:
                self.bad += 1
            if buf[j] == STX_V2:
                total = 12 + buf[j + 1] + (13 if buf[j + 2] & 1 else 0) if n - j >= 3 else None
            else:
                total = 8 + buf[j + 1] if n - j >= 2 else None
            if total is None or n - j < total:          # incomplete
                if skip_pending:     # quiet: real frames arrive whole, so every incomplete one is garbage
                    self.bad += 1
                    i = j + 1
                    continue
                i = j
                break
            layout = LAYOUTS_BY_ID.get(buf[j + 7] | buf[j + 8] << 8 | buf[j + 9] << 16) \
                if buf[j] == STX_V2 and buf[j + 2] == 0 and self.mav.signing.secret_key is None else None
            if layout is not None:         # a per-iteration message on an unsigned link: the direct layout
                if layout.msg_id in self.ignore:      # validated and counted, no object built
                    ok = layout.checked_crc(buf, j, total) is not None
                    self.ignored += ok
                else:
                    m = layout.decode(buf, j, total)
                    ok = m is not None
                    if ok:
                        out.append(m)
                if ok:
                    i = j + total
                else:
                    self.bad += 1
                    i = j + 1
                continue
            try:
                m = self.mav.decode(buf[j:j + total])
            except Exception as exc:        # bad CRC, bad length: not a frame at this byte
                if "signature" in str(exc):  # a whole, valid frame that the signing policy refuses
                    self.unsigned += 1
                    i = j + total
                    continue
                m = None
            if m is None or isinstance(m, mavlink2.MAVLink_unknown):   # unknown id: no CRC check possible
                self.bad += 1
                i = j + 1
            else:
                out.append(m)
                i = j + total
        del buf[:i]
        return out


class LinkClosed(ConnectionError):
    """The peer closed the connection."""


class MavStream:
    """MAVLink messages in and out of a connected stream socket."""

    def __init__(self, sock: socket.socket, system_id: int, component_id: int,
                 ignore: frozenset[int] = frozenset()) -> None:
        self.sock = sock
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.mav = new_mav(system_id, component_id)
        self.framer = Framer(self.mav, ignore)
        self.bytes_in = 0
        self._timeout_s: float | None = self.sock.gettimeout()

    @property
    def bad_frames(self) -> int:
        return self.framer.bad

    def send(self, *msgs) -> None:
        """Send ``msgs`` in one write. Raises :class:`LinkClosed` when the peer has gone (the write
        hit a closed connection: EPIPE or ECONNRESET), as :meth:`receive` does at the end of the stream."""
        try:
            self.sock.sendall(b"".join(pack(m, self.mav) for m in msgs))
        except (ConnectionResetError, BrokenPipeError) as exc:
            raise LinkClosed(str(exc)) from None

    def receive(self, timeout_s: float | None, spin_s: float = 0.0) -> list:
        """Messages that arrive within ``timeout_s`` (at least one read); on a quiet timeout, what a
        pending partial candidate was hiding. Raises :class:`LinkClosed` when the peer has closed.

        ``spin_s`` > 0 polls the socket for that long before blocking: a blocked process is woken
        tens of microseconds after its data arrives (more on a virtual machine), a polling one at
        once. Worth it only when the peer has a core of its own (lockstep, see docs/benchmarks.md).
        """
        try:
            data = self._read(timeout_s, spin_s)
        except (socket.timeout, BlockingIOError):
            return self.framer.flush() if timeout_s else []
        except (ConnectionResetError, BrokenPipeError) as exc:
            raise LinkClosed(str(exc)) from None
        if not data:
            raise LinkClosed("peer closed the connection")
        self.bytes_in += len(data)
        return self.framer.feed(data)

    def _read(self, timeout_s: float | None, spin_s: float) -> bytes:
        if spin_s > 0.0:
            self._set_timeout(0.0)
            end = time.perf_counter() + spin_s
            while True:
                try:
                    return self.sock.recv(65536)
                except BlockingIOError:
                    if time.perf_counter() >= end:
                        break
        self._set_timeout(timeout_s)
        return self.sock.recv(65536)

    def _set_timeout(self, timeout_s: float | None) -> None:
        if timeout_s != self._timeout_s:         # each settimeout is a system call
            self.sock.settimeout(timeout_s)
            self._timeout_s = timeout_s

    def flush_pending(self) -> list:
        """After a quiet interval: a pending partial frame is garbage; return what it hid."""
        return self.framer.flush()

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
