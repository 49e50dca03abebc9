"""The logs the firmware serves over MAVLink (log download, FTP ``/log``): its onboard log as ULog (shell).

The onboard log is the project's ``.tlog`` (:mod:`fc_firmware.logger.flightlog`), written every
iteration. A ground station asks for ULog (PX4's format), so on request (a LOG_REQUEST_LIST, or
the first FTP listing of ``/log``) the current ``.tlog`` is converted, as it stands, into a ULog snapshot
beside it (``<log>.ulg``, ``quadsitl log export --format ulog``'s conversion with the parameters
in effect). The conversion reads the whole log (numpy, a second or more for a long flight), so it
runs in a child process (:mod:`gcs_tools.ulog_converter`, which lowers its own priority, started when the
first ground station's heartbeat comes, so that its imports are paid before the ground station
asks, and a vehicle no ground station talks to costs nothing), never in the loop: the loop
only looks whether the child has answered (a non-blocking read) and serves the finished file in bounded chunks per iteration
(:mod:`fc_firmware.mavlink.log_service`, :mod:`fc_firmware.mavlink.ftp`). A snapshot is made again
only when the ``.tlog`` has grown since the last; a download in progress keeps reading the
snapshot it started on (an open file survives its replacement). One converter serves every store
of its process (:class:`UlogConverter`: an in-process fleet's vehicles share one, answered in the
order they asked), so that sixteen vehicles do not start sixteen.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections import deque
from pathlib import Path
from typing import Callable

from fc_firmware.parameters.params import ParamTable


class SnapshotFile:
    """One finished ULog snapshot, open for reading."""

    def __init__(self, path: Path, time_utc_s: int) -> None:
        self.name = path.name
        self._f = open(path, "rb")
        self.size = os.fstat(self._f.fileno()).st_size
        self.time_utc_s = time_utc_s

    def read(self, offset: int, n: int) -> bytes:
        return os.pread(self._f.fileno(), n, offset)

    def close(self) -> None:
        self._f.close()


class UlogConverter:
    """The converter child (:mod:`gcs_tools.ulog_converter`) and the stores waiting for its answers,
    in the order they asked (it answers one request after the other)."""

    def __init__(self) -> None:
        self._proc: subprocess.Popen | None = None
        self._reply = b""
        self._waiting: deque[SnapshotStore] = deque()

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def start(self) -> str | None:
        """Start the child unless it runs; the reason when it cannot be started."""
        if self.running:
            return None
        self._lost()
        try:
            # no preexec_fn (the child lowers its own priority): with one, Python must fork the whole
            # firmware instead of vfork-ing, 6-12 ms inside the loop instead of under 1 ms (docs/benchmarks.md)
            self._proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.ulog_converter"], stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        except OSError as exc:
            self._proc = None
            return f"cannot start the ULog converter: {exc}"
        assert self._proc.stdout is not None
        os.set_blocking(self._proc.stdout.fileno(), False)
        self._reply = b""
        return None

    def ask(self, store: SnapshotStore, request: dict) -> str | None:
        """Send ``store``'s request (its answer goes to :meth:`SnapshotStore.answered`); the reason when
        it could not be sent (the child is then stopped: started again at the next request)."""
        error = self.start()
        if error:
            return error
        assert self._proc is not None and self._proc.stdin is not None
        try:
            self._proc.stdin.write(json.dumps(request).encode() + b"\n")
            self._proc.stdin.flush()
        except OSError as exc:
            self._lost()
            return f"cannot ask the ULog converter: {exc}"
        self._waiting.append(store)
        return None

    def poll(self) -> None:
        """Hand the answers that have come to the stores that asked (never blocks)."""
        proc = self._proc
        if not self._waiting or proc is None or proc.stdout is None:
            return
        try:
            chunk = proc.stdout.read()
        except OSError:
            chunk = None
        if chunk:
            self._reply += chunk
        elif chunk == b"" or proc.poll() is not None:    # end of its output: it died
            self._lost(f"the ULog converter stopped ({proc.poll()})")
            return
        while b"\n" in self._reply and self._waiting:
            line, _, self._reply = self._reply.partition(b"\n")
            self._waiting.popleft().answered(line.decode(errors="replace").strip())

    def _lost(self, why: str = "") -> None:
        """The child is gone (or given up: then killed), and reaped: every store still waiting gets
        ``why`` as its failure."""
        proc, self._proc = self._proc, None
        if proc is not None:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            for pipe in (proc.stdin, proc.stdout):
                if pipe is not None:
                    try:
                        pipe.close()
                    except OSError:       # a write into the dead child still buffered
                        pass
        waiting, self._waiting = self._waiting, deque()
        for store in waiting:
            store.lost(why or "the ULog converter stopped")

    def close(self) -> None:
        proc, self._proc = self._proc, None
        self._waiting.clear()
        if proc is not None:
            if proc.stdin is not None:
                proc.stdin.close()
            try:
                proc.wait(timeout=2)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()


class SnapshotStore:
    """The onboard log's ULog snapshot, remade on request (see the module docstring), by ``converter``
    (shared with other stores of the process) or a converter of its own."""

    def __init__(self, tlog: str, table: ParamTable, log: Callable[[str], None],
                 converter: UlogConverter | None = None) -> None:
        self.tlog = Path(tlog)
        self.ulog = self.tlog.with_suffix(".ulg")
        self._tmp = self.ulog.with_name(f".{self.ulog.name}.new")
        self._params = self.tlog.with_name(f".{self.tlog.stem}.params.json")
        self.table = table
        self._log = log
        self.converter = converter or UlogConverter()
        self._owns_converter = converter is None
        self._waiting = False                # a request sent, its answer not read yet
        self._made_from = -1                 # the .tlog's size when the current snapshot was started
        self._started_from = -1
        self.current: SnapshotFile | None = None
        self.failures = 0                    # the converter starts with the first GCS (prepare) or request

    def prepare(self) -> None:
        """A ground station is there: start the converter now (a second or more of imports on a busy
        machine), so that the first log list does not wait for it."""
        error = self.converter.start()
        if error:
            self._failed(error)

    def _write_params(self) -> None:
        values = dict(self.table.values)
        defaults = {p.name: p.check(p.default) for p in self.table if p.check(p.default) != values[p.name]}
        self._params.write_text(json.dumps({"values": values, "defaults": defaults}))

    def refresh(self) -> None:
        """A new snapshot when the .tlog has grown since the last (and none is being made)."""
        if self.busy:
            return
        try:
            size = self.tlog.stat().st_size
        except OSError:
            return
        if size == self._made_from or size == 0:
            return
        try:
            self._write_params()
        except OSError as exc:
            self._failed(f"cannot write the parameters for the ULog converter: {exc}")
            return
        error = self.converter.ask(self, {"log": str(self.tlog), "out": str(self._tmp), "params": str(self._params)})
        if error:
            self._failed(error)
            return
        self._waiting, self._started_from = True, size

    def _failed(self, text: str) -> None:
        self.failures += 1
        self._log(f"log download: {text}")

    def lost(self, why: str) -> None:
        """The converter went before it answered this store's request."""
        self._waiting = False
        self._failed(why)

    def answered(self, answer: str) -> None:
        """The converter's answer to this store's request: ``ok`` (the snapshot is made) or the error."""
        self._waiting = False
        self._made_from = self._started_from          # failed or not: not again until the log grows
        if answer != "ok":
            self._failed(f"ULog conversion: {answer}")
            return
        try:
            os.replace(self._tmp, self.ulog)
            self.current = SnapshotFile(self.ulog, int(time.time()))
        except OSError as exc:
            self._failed(f"cannot open the ULog snapshot: {exc}")

    @property
    def busy(self) -> bool:
        if self._waiting:
            self.converter.poll()
        return self._waiting

    def files(self) -> list[SnapshotFile]:
        if self._waiting:
            self.converter.poll()
        return [self.current] if self.current is not None else []

    def erase(self) -> None:
        """LOG_ERASE: the served snapshot goes (the .tlog, the vehicle's own record, stays)."""
        self.current = None
        self._made_from = -1
        try:
            self.ulog.unlink()
        except OSError:
            pass

    def close(self) -> None:
        """Close the converter if it is the store's own (a shared one is closed by its owner)."""
        if self._owns_converter:
            self.converter.close()
