"""MAVLink FTP server, read-only (FILE_TRANSFER_PROTOCOL, message 110; pure).

The protocol as PX4's ``mavlink_ftp.cpp`` serves it, over a virtual file tree instead of an SD
card (:class:`FileTree`: the vehicle's parameters and its logs, nothing else; a path that names
no node of the tree is not found, so no path leaves it, ``..`` included). No sockets and no
clocks: :meth:`FtpServer.handle` takes one request's payload and returns the replies;
:meth:`FtpServer.transfers` returns what is streamed (burst reads) or was deferred (a CRC over a
large file, a listing whose content is still being made), at most ``max_bytes`` of file data per
call, so a download never takes more than its share of a loop iteration.

Payload: ``uint16 seq, uint8 session, uint8 opcode, uint8 size, uint8 req_opcode, uint8
burst_complete, uint8 padding, uint32 offset, uint8 data[239]``. A reply carries the request's
opcode in ``req_opcode``, ``seq`` + 1, ACK (128) or NAK (129) with the error code in ``data[0]``.

As PX4: ListDirectory (``F<name>\\t<size>``, ``D<name>`` entries from the entry index ``offset``;
past the last entry NAK EOF), OpenFileRO (ACK with the size as uint32), ReadFile (NAK EOF at or
past the end), BurstReadFile (ACKs of successive chunks; after about 35 000 bytes one with
``burst_complete`` 1, the client asks for the rest; at the end NAK EOF), CalcFileCRC32 (CRC-32
from a zero seed without final inversion, PX4's ``crc32part``), TerminateSession, ResetSessions.
Unlike PX4 (one session, id 0) the session table holds :data:`MAX_SESSIONS`, keyed by the id the
client sends (ArduPilot's rule, which MAVProxy 1.8's concurrent FTP relies on); a session idle for
:data:`SESSION_IDLE_US` gives its slot to a new open. Writing opcodes are refused with
FileProtected (the tree is read-only); an unknown opcode NAK UnknownCommand (MAVProxy then falls
back from ListDirectoryWithTime). An empty listing is NAK EOF at once (PX4 ACKs it with no entry,
on which MAVProxy asks again forever).
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum
from typing import Callable, NamedTuple, Protocol

MAX_DATA = 239                        # payload bytes after the 12-byte header
PAYLOAD_LEN = 251
HEADER = struct.Struct("<HBBBBBBI")
MAX_SESSIONS = 4
SESSION_IDLE_US = 5_000_000           # a session unused this long may be taken by a new open
BURST_CHUNK_BYTES = 35_000            # a burst ends (burst_complete) after this much, as PX4's
CRC_BYTES_PER_CALL = 1 << 18          # CRC work per transfers() call
PX4_ROOT = ("fs", "microsd")          # PX4's FTP paths start there: accepted as the root


class Op(IntEnum):
    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class Err(IntEnum):
    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


WRITING = frozenset({Op.CREATE_FILE, Op.WRITE_FILE, Op.REMOVE_FILE, Op.CREATE_DIRECTORY, Op.REMOVE_DIRECTORY,
                     Op.OPEN_FILE_WO, Op.TRUNCATE_FILE, Op.RENAME})


class Packet(NamedTuple):
    """One FTP payload, decoded."""

    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes

    def encode(self) -> bytes:
        body = HEADER.pack(self.seq, self.session, self.opcode, len(self.data), self.req_opcode,
                           self.burst_complete, 0, self.offset) + self.data
        return body + bytes(PAYLOAD_LEN - len(body))


def decode(payload: bytes) -> Packet | None:
    """The packet in a FILE_TRANSFER_PROTOCOL payload, or None if it is too short for the header."""
    if len(payload) < HEADER.size:
        return None
    seq, session, opcode, size, req, burst, _, offset = HEADER.unpack_from(payload)
    return Packet(seq, session, opcode, size, req, burst, offset, bytes(payload[HEADER.size:HEADER.size + size]))


class DirEntry(NamedTuple):
    name: str
    size: int | None = None           # None: a directory


class FileNode(Protocol):
    """An open file: its size and a reader of ``n`` bytes at ``offset``."""

    size: int

    def read(self, offset: int, n: int) -> bytes: ...


class BytesNode:
    """A file held in memory (the parameter file)."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.size = len(data)

    def read(self, offset: int, n: int) -> bytes:
        return self.data[offset:offset + n]


NOT_READY = "not ready"               # a listing or file still being made: answered later


class FileTree(Protocol):
    """The files the server exposes: paths are tuples of names below the root."""

    def listdir(self, path: tuple[str, ...], request: bool) -> list[DirEntry] | None | str:
        """The entries of a directory, None if there is none, or :data:`NOT_READY`; ``request``: a
        client's request (it may start making the content), not the look again at a deferred one."""

    def open(self, path: tuple[str, ...], query: str) -> FileNode | None: ...


def split_path(raw: bytes) -> tuple[tuple[str, ...], str] | None:
    """A request's path (NUL-terminated or not) as names below the root and its ``?query``, or None
    when it cannot name a node of the tree (``..``, not text)."""
    text = raw.split(b"\0", 1)[0]
    try:
        path = text.decode("ascii")
    except UnicodeDecodeError:
        return None
    path, _, query = path.partition("?")
    names = tuple(n for n in path.split("/") if n not in ("", "."))
    if ".." in names:
        return None
    if names[:2] == PX4_ROOT:
        names = names[2:]
    return names, query


def crc32_part(data: bytes, crc: int) -> int:
    """PX4's and ArduPilot's CRC-32: the reflected table, from ``crc`` without the final inversion."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


Sender = tuple[int, int]              # (system, component) a reply goes to


@dataclass
class Burst:
    offset: int
    seq: int
    chunk: int                        # bytes per packet
    sent: int = 0                     # bytes in this burst so far


@dataclass
class Session:
    node: FileNode
    sender: Sender
    last_us: int
    burst: Burst | None = None


@dataclass
class Deferred:
    """A request answered later: a CRC over a file (its progress), or a listing not ready yet."""

    sender: Sender
    request: Packet
    node: FileNode | None = None
    done: int = 0
    crc: int = 0


class Transfer(NamedTuple):
    sender: Sender
    payload: bytes


class FtpServer:
    def __init__(self, tree: FileTree) -> None:
        self.tree = tree
        self.sessions: dict[int, Session] = {}
        self.deferred: list[Deferred] = []
        self.naks = 0
        self._handlers: dict[int, Callable[[Packet, Sender, int], bytes | None]] = {
            Op.NONE: lambda r, s, t: self._ack(r, b""),
            Op.TERMINATE_SESSION: self._terminate, Op.RESET_SESSIONS: self._reset,
            Op.LIST_DIRECTORY: self._list, Op.OPEN_FILE_RO: self._open, Op.READ_FILE: self._read,
            Op.BURST_READ_FILE: self._burst, Op.CALC_FILE_CRC32: self._crc,
        }

    # -- requests ----------------------------------------------------------------------------
    def handle(self, payload: bytes, sender: Sender, now_us: int) -> list[bytes]:
        """The replies to one request (none when it is answered later or is no request)."""
        req = decode(payload)
        if req is None or req.opcode in (Op.ACK, Op.NAK):
            return []
        if req.size > MAX_DATA:
            return [self._nak(req, Err.INVALID_DATA_SIZE)]
        handler = self._handlers.get(req.opcode)
        if handler is None:
            return [self._nak(req, Err.FILE_PROTECTED if req.opcode in WRITING else Err.UNKNOWN_COMMAND)]
        reply = handler(req, sender, now_us)
        return [] if reply is None else [reply]

    def _reply(self, req: Packet, opcode: int, data: bytes, **kw: int) -> bytes:
        return req._replace(seq=(req.seq + 1) & 0xFFFF, opcode=opcode, req_opcode=req.opcode, data=data,
                            burst_complete=kw.get("burst_complete", 0), offset=kw.get("offset", req.offset)).encode()

    def _ack(self, req: Packet, data: bytes, **kw: int) -> bytes:
        return self._reply(req, Op.ACK, data, **kw)

    def _nak(self, req: Packet, err: Err, **kw: int) -> bytes:
        self.naks += 1
        return self._reply(req, Op.NAK, bytes([err]), **kw)

    def _terminate(self, req: Packet, sender: Sender, now_us: int) -> bytes:
        if self.sessions.pop(req.session, None) is None:
            return self._nak(req, Err.INVALID_SESSION)
        return self._ack(req, b"")

    def _reset(self, req: Packet, sender: Sender, now_us: int) -> bytes:
        self.sessions.clear()
        self.deferred.clear()
        return self._ack(req, b"")

    def _list(self, req: Packet, sender: Sender, now_us: int, request: bool = True) -> bytes | None:
        got = split_path(req.data)
        entries = self.tree.listdir(got[0], request) if got is not None else None
        if entries == NOT_READY:
            if request:
                self._defer(Deferred(sender, req))
            return None
        if entries is None or isinstance(entries, str):
            return self._nak(req, Err.FILE_NOT_FOUND)
        out = b""
        for e in entries[req.offset:]:
            item = (b"D" + e.name.encode() if e.size is None else b"F" + f"{e.name}\t{e.size}".encode()) + b"\0"
            if len(out) + len(item) > MAX_DATA:
                break
            out += item
        return self._ack(req, out) if out else self._nak(req, Err.EOF)

    def _node(self, req: Packet) -> FileNode | None:
        got = split_path(req.data)
        return self.tree.open(*got) if got is not None else None

    def _open(self, req: Packet, sender: Sender, now_us: int) -> bytes:
        node = self._node(req)
        if node is None:
            return self._nak(req, Err.FILE_NOT_FOUND)
        if req.session not in self.sessions and len(self.sessions) >= MAX_SESSIONS:
            idle = [k for k, s in self.sessions.items() if now_us - s.last_us >= SESSION_IDLE_US]
            if not idle:
                return self._nak(req, Err.NO_SESSIONS_AVAILABLE)
            del self.sessions[min(idle, key=lambda k: self.sessions[k].last_us)]
        self.sessions[req.session] = Session(node, sender, now_us)   # the same id again: a retry, reopened
        return self._ack(req, struct.pack("<I", node.size))

    def _session(self, req: Packet, now_us: int) -> Session | None:
        s = self.sessions.get(req.session)
        if s is not None:
            s.last_us = now_us
        return s

    def _read(self, req: Packet, sender: Sender, now_us: int) -> bytes:
        s = self._session(req, now_us)
        if s is None:
            return self._nak(req, Err.INVALID_SESSION)
        if req.offset >= s.node.size:
            return self._nak(req, Err.EOF)
        return self._ack(req, s.node.read(req.offset, req.size if 0 < req.size <= MAX_DATA else MAX_DATA))

    def _burst(self, req: Packet, sender: Sender, now_us: int) -> bytes | None:
        s = self._session(req, now_us)
        if s is None:
            return self._nak(req, Err.INVALID_SESSION)
        s.sender = sender
        s.burst = Burst(req.offset, (req.seq + 1) & 0xFFFF, req.size if 0 < req.size <= MAX_DATA else MAX_DATA)
        return None                   # streamed by transfers()

    def _crc(self, req: Packet, sender: Sender, now_us: int) -> bytes | None:
        node = self._node(req)
        if node is None:
            return self._nak(req, Err.FILE_NOT_FOUND)
        self._defer(Deferred(sender, req, node))
        return None

    def _defer(self, job: Deferred) -> None:
        """Remember a request answered later; a client's retry of it replaces the first."""
        self.deferred = [d for d in self.deferred if (d.sender, d.request.opcode) != (job.sender, job.request.opcode)]
        self.deferred.append(job)

    # -- streamed and deferred ---------------------------------------------------------------
    def transfers(self, max_bytes: int, now_us: int) -> list[Transfer]:
        """Burst packets (at most ``max_bytes`` of file data in all) and the deferred answers now due."""
        out = self._finish_deferred(now_us)
        budget = max_bytes
        for key, s in list(self.sessions.items()):
            b = s.burst
            while b is not None and budget > 0:
                s.last_us = now_us
                head = Packet(b.seq, key, Op.ACK, 0, Op.BURST_READ_FILE, 0, b.offset, b"")
                b.seq = (b.seq + 1) & 0xFFFF
                if b.offset >= s.node.size:
                    self.naks += 1
                    out.append(Transfer(s.sender, head._replace(opcode=Op.NAK, data=bytes([Err.EOF])).encode()))
                    s.burst = b = None
                    break
                data = s.node.read(b.offset, b.chunk)
                b.offset += len(data)
                b.sent += len(data)
                budget -= len(data)
                complete = b.sent > BURST_CHUNK_BYTES
                out.append(Transfer(s.sender, head._replace(data=data, burst_complete=int(complete)).encode()))
                if complete:
                    s.burst = b = None
        return out

    def _finish_deferred(self, now_us: int) -> list[Transfer]:
        out, waiting = [], []
        for job in self.deferred:
            req = job.request
            if job.node is None:                          # a listing: again, now
                reply = self._list(req, job.sender, now_us, request=False)
                if reply is None:
                    waiting.append(job)
                else:
                    out.append(Transfer(job.sender, reply))
                continue
            n = min(CRC_BYTES_PER_CALL, job.node.size - job.done)
            if n > 0:
                job.crc = crc32_part(job.node.read(job.done, n), job.crc)
                job.done += n
            if job.done >= job.node.size:
                out.append(Transfer(job.sender, self._ack(req, struct.pack("<I", job.crc))))
            else:
                waiting.append(job)
        self.deferred = waiting
        return out
