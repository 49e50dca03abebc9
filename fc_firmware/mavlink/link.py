"""UDP links to ground stations (MAVLink 2): bind, learn peers, drain with a budget, send.

Each link binds its own port on loopback and sends to a default remote (PX4's SITL layout:
GCS link 18570+i -> 14550+i, offboard link 14580+i -> 14540+i) and to every address that has
sent to it (up to MAX_PEERS). Datagrams are parsed one at a time; a malformed one is counted
and dropped without disturbing the next. On Linux the kernel reports (SO_RXQ_OVFL) how many
datagrams it dropped because the socket's buffer was full (a flood the loop did not read in time):
counted in ``kernel_dropped``.
"""
from __future__ import annotations

import socket
import struct
import sys
import time
from typing import Any

from fc_firmware.mavlink import signing
from simlink.framing import Framer, new_mav, pack

MAX_PEERS = 8
SO_RXQ_OVFL = 40                  # Linux: the drop counter as ancillary data of each datagram read
RX_BUFFER_BYTES = 1 << 20


class UdpLink:
    def __init__(self, name: str, bind: tuple[str, int], remote: tuple[str, int] | None,
                 system_id: int, component_id: int = 1, signing_key: bytes | None = None, link_id: int = 0) -> None:
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RX_BUFFER_BYTES)
        self._ovfl = sys.platform == "linux"
        if self._ovfl:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            except OSError:
                self._ovfl = False
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.peers: list[tuple[str, int]] = [remote] if remote else []
        self._rx = Framer(new_mav(system_id, component_id))
        self.tx = new_mav(system_id, component_id)
        if signing_key is not None:
            signing.enable(self._rx.mav, signing_key, link_id, sign_outgoing=False)
            signing.enable(self.tx, signing_key, link_id, sign_outgoing=True)
        self.datagrams = 0
        self.kernel_dropped = 0      # datagrams the kernel dropped, its buffer full (Linux)

    @property
    def bad_frames(self) -> int:
        return self._rx.bad

    @property
    def unsigned_rejected(self) -> int:
        return self._rx.unsigned

    def fileno(self) -> int:
        return self.sock.fileno()

    def read_one(self) -> list[tuple[Any, tuple[str, int]]] | None:
        """The messages of the next datagram, with their sender (maybe none: a malformed one), or
        None when no datagram is waiting; never blocks."""
        got = self.read_datagram()
        return None if got is None else self.parse(*got)

    def parse(self, data: bytes, addr: tuple[str, int]) -> list[tuple[Any, tuple[str, int]]]:
        """The messages of datagram ``data`` from ``addr``."""
        return [(m, addr) for m in self._parse(data)]

    def read_datagram(self) -> tuple[bytes, tuple[str, int]] | None:
        """The next datagram and its sender, unparsed, or None when none is waiting; never blocks."""
        while True:
            try:
                if self._ovfl:
                    data, anc, _, addr = self.sock.recvmsg(4096, socket.CMSG_SPACE(4))
                    for level, kind, value in anc:
                        if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(value) >= 4:
                            self.kernel_dropped = struct.unpack("=I", value[:4])[0]
                else:
                    data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:            # e.g. ICMP port unreachable reported on a later call
                continue
            break
        self.datagrams += 1
        if addr not in self.peers and len(self.peers) < MAX_PEERS:
            self.peers.append(addr)
        return data, addr

    def _parse(self, data: bytes) -> list:
        """Every frame in one datagram; a datagram never continues into the next."""
        msgs = self._rx.feed(data)
        while self._rx.buf:
            msgs += self._rx.flush()
        return msgs

    def send(self, msg, to: tuple[str, int] | None = None) -> None:
        if self.tx.signing.sign_outgoing:
            signing.keep_up(self.tx, time.time())
        data = pack(msg, self.tx)
        for addr in ([to] if to else self.peers):
            try:
                self.sock.sendto(data, addr)
            except OSError:            # nobody listening there (yet): UDP, so no error to act on
                pass

    def close(self) -> None:
        self.sock.close()


def first_message_id(data: bytes) -> int | None:
    """The message id of a datagram's first frame, read from its header without decoding it
    (MAVLink 2: 0xFD, id in bytes 7-9; MAVLink 1: 0xFE, id in byte 5), or None if it is no frame."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return None
