"""UDP links to ground stations (MAVLink 2): bind, learn peers, drain with a budget, send.

Each link binds its own port on loopback and sends to a default remote (PX4's SITL layout:
GCS link 18570+i -> 14550+i, offboard link 14580+i -> 14540+i) and to every address that has
sent to it (up to MAX_PEERS). Datagrams are parsed one at a time; a malformed one is counted
and dropped without disturbing the next.
"""
from __future__ import annotations

import socket
from typing import Any

from fc_firmware.mavlink import signing
from simlink.framing import Framer, new_mav, pack

MAX_PEERS = 8


class UdpLink:
    def __init__(self, name: str, bind: tuple[str, int], remote: tuple[str, int] | None,
                 system_id: int, component_id: int = 1, signing_key: bytes | None = None, link_id: int = 0) -> None:
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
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
        self.backlogged = 0          # polls that used up their budget (the rest waited for the next poll)

    @property
    def bad_frames(self) -> int:
        return self._rx.bad

    @property
    def unsigned_rejected(self) -> int:
        return self._rx.unsigned

    def fileno(self) -> int:
        return self.sock.fileno()

    def poll(self, budget: int) -> list[tuple[Any, tuple[str, int]]]:
        """Up to ``budget`` datagrams' messages, with their sender; never blocks."""
        out: list[tuple[Any, tuple[str, int]]] = []
        for _ in range(budget):
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:            # e.g. ICMP port unreachable reported on a later call
                continue
            self.datagrams += 1
            if addr not in self.peers and len(self.peers) < MAX_PEERS:
                self.peers.append(addr)
            out.extend((m, addr) for m in self._parse(data))
        else:
            self.backlogged += 1
        return out

    def _parse(self, data: bytes) -> list:
        """Every frame in one datagram; a datagram never continues into the next."""
        msgs = self._rx.feed(data)
        while self._rx.buf:
            msgs += self._rx.flush()
        return msgs

    def send(self, msg, to: tuple[str, int] | None = None) -> None:
        data = pack(msg, self.tx)
        for addr in ([to] if to else self.peers):
            try:
                self.sock.sendto(data, addr)
            except OSError:            # nobody listening there (yet): UDP, so no error to act on
                pass

    def close(self) -> None:
        self.sock.close()
