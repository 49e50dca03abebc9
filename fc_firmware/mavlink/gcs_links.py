"""The firmware's ground-station side: its UDP links and the protocol they feed (link shell).

Reads the links within a wall-time budget per loop iteration
(:class:`~fc_firmware.mavlink.rx_budget.RxBudget`, GCS_RX_BUDGET_US; one datagram from each link
in turn, so a flood on one link does not starve the other), hands each message to
:class:`~fc_firmware.mavlink.protocol.GroundStationProtocol` and sends the replies (to the
sender, or to every peer of every link); sends the telemetry the protocol says is due. A fault in
the protocol is counted and logged (rate-limited), never raised: the flight loop goes on.
"""
from __future__ import annotations

import time
from typing import Callable, Iterator

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.logger.loop_stats import report_due
from fc_firmware.mavlink import signing
from fc_firmware.mavlink.link import UdpLink, first_message_id
from fc_firmware.mavlink.protocol import GroundStationProtocol, addressed_to
from fc_firmware.mavlink.rx_budget import Admission, RxBudget, admit
SETPOINT_MESSAGES = ("SET_ATTITUDE_TARGET", "MANUAL_CONTROL")
LOGGED_COMMANDS = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE")   # into the onboard log, with the acks sent
#: the requests answered later for one client (file transfers): where that client was last heard is kept
ROUTED = ("FILE_TRANSFER_PROTOCOL", "LOG_REQUEST_LIST", "LOG_REQUEST_DATA")
MAX_ROUTES = 16
UNSIGNED_REPORT_EVERY = 100


class GcsLinks:
    def __init__(self, protocol: GroundStationProtocol, log: Callable[[str], None],
                 record: Callable[[int, object], None] | None = None) -> None:
        self.protocol = protocol
        self._record = record                      # (time_us, msg) into the onboard log
        self.links: list[UdpLink] = []
        self.faults = 0
        self.setpoint_read_ns: int | None = None    # when the first setpoint since the last take() was read
        self.budget = RxBudget()
        self._log = log
        self._dropped_reported = 0
        self._held: dict[UdpLink, tuple[bytes, tuple[str, int]]] = {}   # read when the budget ran out: first next time
        self.shed = 0                              # datagrams dropped under a flood (rx_budget.admit)
        self._shed_reported = 0
        self._routes: dict[tuple[int, int], tuple[UdpLink, tuple[str, int]]] = {}   # client -> its link, address

    def open(self, bind: str, endpoints: list[tuple[str, int, str]], system_id: int, key_file: str | None) -> None:
        """One link per ``(name, port, "host:port" remote)``; signed when ``key_file`` is given."""
        key = signing.load_key(key_file) if key_file else None
        for k, (name, port, remote) in enumerate(endpoints):
            host, _, rport = remote.rpartition(":")
            link = UdpLink(name, (bind, port), (host or "127.0.0.1", int(rport)), system_id, signing_key=key, link_id=k)
            self.links.append(link)
            self._log(f"{name} link on udp {link.address[0]}:{link.address[1]} -> {remote}"
                      + (" (signing required for state-changing messages)" if key else ""))

    def serve(self, now_us: int, budget_ns: int, period_ns: int) -> None:
        """Read and answer the links for what is left of this iteration's ``budget_ns`` (also while
        the plant is silent: the budget then reopens every ``period_ns``); the time is the loop's
        monotonic clock, read between datagrams. Under a flood, past part of the budget, input is shed: only
        heartbeats and setpoints are still handled (:func:`~fc_firmware.mavlink.rx_budget.admit`)."""
        if not self.links:
            return
        start = time.monotonic_ns()
        left = self.budget.remaining_ns(start, budget_ns, period_ns)
        input_left = False
        handled = 0
        for gl, data, addr in self._datagrams():
            action = admit(first_message_id(data), time.monotonic_ns() - start, left, self.budget.flooded)
            if action is Admission.STOP:
                self._held[gl] = (data, addr)      # read, not handled: first at the next call
                input_left = True
                break
            if action is Admission.SHED:
                self.shed += 1
                self.budget.note_shed()
                continue
            self._handle(gl, gl.parse(data, addr), now_us)
            handled += 1
        if (self.budget.charge(time.monotonic_ns() - start, input_left, handled)
                and report_due(self.budget.exhausted)):
            self._log(f"GCS input beyond GCS_RX_BUDGET_US ({budget_ns // 1000} us) this iteration: the rest waits "
                      f"(#{self.budget.exhausted})")
        if self.shed > self._shed_reported and report_due(self.shed):
            self._shed_reported = self.shed
            self._log(f"GCS flood: {self.shed} datagrams shed so far (only heartbeats and setpoints handled "
                      f"past half of GCS_RX_BUDGET_US)")
        self._count()

    def _datagrams(self) -> Iterator[tuple[UdpLink, bytes, tuple[str, int]]]:
        """One datagram from each link in turn while any has one (the caller stops when out of budget
        and holds the datagram it read then)."""
        pending = list(self.links)
        while pending:
            for gl in list(pending):
                got = self._held.pop(gl, None) if self._held else None
                if got is None:
                    got = gl.read_datagram()
                if got is None:
                    pending.remove(gl)
                    continue
                yield gl, got[0], got[1]

    def _handle(self, gl: UdpLink, got: list, now_us: int) -> None:
        g = self.protocol
        for m, addr in got:
            if self.setpoint_read_ns is None and m.get_type() in SETPOINT_MESSAGES:
                self.setpoint_read_ns = time.perf_counter_ns()
            if m.get_type() in ROUTED:
                self._route(m.get_srcSystem(), m.get_srcComponent(), gl, addr)
            record = self._record if m.get_type() in LOGGED_COMMANDS and addressed_to(
                m, g.system_id, g.component_id) else None
            if record is not None:
                record(now_us, m)
            try:
                replies = g.handle(m, now_us)
            except Exception as exc:     # a protocol fault must never take the flight loop down
                self._fault(f"{m.get_type()}: {exc!r}")
                continue
            for r in replies:
                if record is not None and r.msg.get_type() == "COMMAND_ACK":
                    record(now_us, r.msg)
                if r.to_sender:
                    gl.send(r.msg, addr)
                else:
                    self.send(r.msg)

    def _route(self, system: int, component: int, gl: UdpLink, addr: tuple[str, int]) -> None:
        key = (system, component)
        if key not in self._routes and len(self._routes) >= MAX_ROUTES:
            self._routes.pop(next(iter(self._routes)))          # the oldest client
        self._routes[key] = (gl, addr)

    def _count(self) -> None:
        g = self.protocol
        g.counters.bad_frames = sum(gl.bad_frames for gl in self.links)
        dropped = self.kernel_dropped
        g.counters.gcs_dropped = dropped + self.shed
        if dropped > 2 * self._dropped_reported:         # rate-limited: each time the count doubles
            self._dropped_reported = dropped
            self._log(f"GCS input dropped by the kernel, its buffer full: {dropped} datagrams so far")
        unsigned = sum(gl.unsigned_rejected for gl in self.links)
        if unsigned > g.counters.unsigned_rejected:
            g.counters.unsigned_rejected = unsigned
            if unsigned <= 10 or unsigned % UNSIGNED_REPORT_EVERY == 0:
                g.status_text(f"unsigned, wrongly signed or replayed command rejected (#{unsigned})",
                              mavlink2.MAV_SEVERITY_WARNING)

    @property
    def kernel_dropped(self) -> int:
        return sum(gl.kernel_dropped for gl in self.links)

    def take_setpoint_read_ns(self) -> int | None:
        """When the setpoint applied by this iteration was read (then forgotten), or None."""
        t, self.setpoint_read_ns = self.setpoint_read_ns, None
        return t

    def send(self, msg: object) -> None:
        for gl in self.links:
            gl.send(msg)

    def send_telemetry(self, now_us: int) -> None:
        if not self.links:
            return
        try:
            msgs = self.protocol.telemetry(now_us)
        except Exception as exc:
            self._fault(f"telemetry: {exc!r}")
            return
        for msg in msgs:
            self.send(msg)
        try:
            transfers = self.protocol.transfers(now_us)
        except Exception as exc:
            self._fault(f"transfers: {exc!r}")
            return
        for d in transfers:                 # to the client that asked, where it was last heard
            route = self._routes.get(d.sender)
            if route is not None:
                route[0].send(d.msg, route[1])

    def _fault(self, text: str) -> None:
        self.protocol.counters.rejected_commands += 1
        self.faults += 1
        if report_due(self.faults):
            self._log(f"GCS protocol fault #{self.faults} (ignored, flight continues): {text}")

    def summary(self) -> dict[str, int]:
        return {"gcs_datagrams": sum(gl.datagrams for gl in self.links),
                "gcs_budget_exhausted": self.budget.exhausted, "gcs_kernel_dropped": self.kernel_dropped,
                "gcs_shed": self.shed}

    def close(self) -> None:
        for gl in self.links:
            gl.close()
