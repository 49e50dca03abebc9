"""MAVLink log download: LOG_REQUEST_LIST / LOG_ENTRY / LOG_REQUEST_DATA / LOG_DATA / LOG_ERASE /
LOG_REQUEST_END over the vehicle's logs (pure).

As PX4's ``mavlink_log_handler.cpp``: the logs are numbered from 0 (``id``; ``last_log_num`` the
highest); LOG_REQUEST_LIST is answered with one LOG_ENTRY per log in ``start..end`` (``end``
0xFFFF: all), and with no log one LOG_ENTRY of zeros (``num_logs`` 0); LOG_REQUEST_DATA streams
LOG_DATA of 90 bytes from ``ofs`` for ``count`` bytes (0xFFFFFFFF: to the end), a short or empty
LOG_DATA (``count`` 0, when the end falls on a 90-byte boundary or the request starts past it)
marking the end; a new request replaces the running one (a client re-asks for the gaps it
lost); LOG_REQUEST_END stops it; LOG_ERASE erases the served logs.

The logs come from a :class:`LogStore` (the firmware's shell: ``fc_firmware.logger.log_store``):
asked to refresh when a list is requested, it may take a while to make a log ready (converting
the onboard log to ULog), so the list is answered by :meth:`LogService.transfers` once the store
is no longer busy. :meth:`LogService.transfers` also streams the data, at most ``max_bytes`` per
call: a download takes a bounded share of each loop iteration.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, Sequence

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
DATA_LEN = 90                          # LOG_DATA.data
ALL_LOGS = 0xFFFF
TO_THE_END = 0xFFFFFFFF
MESSAGES = ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_ERASE", "LOG_REQUEST_END")


class LogFile(Protocol):
    size: int
    time_utc_s: int

    def read(self, offset: int, n: int) -> bytes: ...


class LogStore(Protocol):
    def prepare(self) -> None:
        """A ground station is there: get ready to answer soon (the shell's converter starts)."""

    def refresh(self) -> None:
        """Bring the served logs up to date (may start work that makes :attr:`busy` true)."""

    @property
    def busy(self) -> bool: ...

    def files(self) -> Sequence[LogFile]: ...

    def erase(self) -> None: ...


class NoLogs:
    """A vehicle without an onboard log."""

    busy = False

    def prepare(self) -> None:
        pass

    def refresh(self) -> None:
        pass

    def files(self) -> Sequence[LogFile]:
        return ()

    def erase(self) -> None:
        pass


Sender = tuple[int, int]


class Directed(NamedTuple):
    """A message for one client: its (system, component)."""

    sender: Sender
    msg: Any


@dataclass
class Download:
    sender: Sender
    log_id: int
    file: LogFile
    offset: int
    end: int
    ended: bool = False


class LogService:
    def __init__(self, store: LogStore | None = None) -> None:
        self.store: LogStore = store if store is not None else NoLogs()
        self.list_request: tuple[Sender, int, int] | None = None
        self.download: Download | None = None
        self._unknown: Directed | None = None      # the empty LOG_DATA answering a request for no log

    def handle(self, m: Any, sender: Sender) -> None:
        kind = m.get_type()
        if kind == "LOG_REQUEST_LIST":
            self.store.refresh()
            self.list_request = (sender, m.start, m.end)
        elif kind == "LOG_REQUEST_DATA":
            files = self.store.files()
            if 0 <= m.id < len(files):
                f = files[m.id]
                end = f.size if m.count == TO_THE_END else min(f.size, m.ofs + m.count)
                self.download = Download(sender, m.id, f, m.ofs, end)
            else:                      # no such log: an empty LOG_DATA ends the client's wait
                self.download = None
                self._unknown = Directed(sender, self._data(m.id, m.ofs, b""))
                return
        elif kind == "LOG_REQUEST_END":
            self.download = None
        elif kind == "LOG_ERASE":
            self.download = None
            self.store.erase()
        self._unknown = None

    @staticmethod
    def _data(log_id: int, ofs: int, data: bytes) -> Any:
        return M.MAVLink_log_data_message(log_id, ofs, len(data), list(data.ljust(DATA_LEN, b"\0")))

    def entries(self) -> list[Any]:
        files = self.store.files()
        if not files:
            return [M.MAVLink_log_entry_message(0, 0, 0, 0, 0)]
        assert self.list_request is not None
        _, start, end = self.list_request
        last = len(files) - 1
        return [M.MAVLink_log_entry_message(i, len(files), last, f.time_utc_s, f.size)
                for i, f in enumerate(files) if start <= i <= end]

    def transfers(self, max_bytes: int) -> list[Directed]:
        """The answers now due: the list once the store is ready, then LOG_DATA up to ``max_bytes``."""
        out: list[Directed] = []
        if self._unknown is not None:
            out.append(self._unknown)
            self._unknown = None
        if self.list_request is not None and not self.store.busy:
            out += [Directed(self.list_request[0], e) for e in self.entries()]
            self.list_request = None
        d, budget = self.download, max_bytes
        while d is not None and budget > 0:
            n = min(DATA_LEN, d.end - d.offset)
            data = d.file.read(d.offset, n) if n > 0 else b""
            out.append(Directed(d.sender, self._data(d.log_id, d.offset, data)))
            d.offset += len(data)
            budget -= DATA_LEN
            if len(data) < DATA_LEN or d.end <= d.offset < d.file.size:   # the end: short, empty or asked for
                self.download = d = None
        return out
