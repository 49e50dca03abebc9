"""The firmware's ground-station side: its UDP links and the protocol they feed (link shell).

Drains every link within a budget per call, hands each message to
:class:`~fc_firmware.mavlink.protocol.GroundStationProtocol` and sends the replies (to the
sender, or to every peer of every link); sends the telemetry the protocol says is due. A fault in
the protocol is counted and logged (rate-limited), never raised: the flight loop goes on.
"""
from __future__ import annotations

import time
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.loop_stats import report_due
from fc_firmware.mavlink import signing
from fc_firmware.mavlink.link import UdpLink
from fc_firmware.mavlink.protocol import GroundStationProtocol, addressed_to

BUDGET = 256                                   # datagrams drained per link and call
SETPOINT_MESSAGES = ("SET_ATTITUDE_TARGET", "MANUAL_CONTROL")
LOGGED_COMMANDS = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE")   # into the onboard log, with the acks sent
UNSIGNED_REPORT_EVERY = 100


class GcsLinks:
    def __init__(self, protocol: GroundStationProtocol, log: Callable[[str], None],
                 record: Callable[[int, object], None] | None = None) -> None:
        self.protocol = protocol
        self._record = record                      # (time_us, msg) into the onboard log
        self.links: list[UdpLink] = []
        self.faults = 0
        self.setpoint_read_ns: int | None = None    # when the first setpoint since the last take() was read
        self._log = log

    def open(self, bind: str, endpoints: list[tuple[str, int, str]], system_id: int, key_file: str | None) -> None:
        """One link per ``(name, port, "host:port" remote)``; signed when ``key_file`` is given."""
        key = signing.load_key(key_file) if key_file else None
        for k, (name, port, remote) in enumerate(endpoints):
            host, _, rport = remote.rpartition(":")
            link = UdpLink(name, (bind, port), (host or "127.0.0.1", int(rport)), system_id, signing_key=key, link_id=k)
            self.links.append(link)
            self._log(f"{name} link on udp {link.address[0]}:{link.address[1]} -> {remote}"
                      + (" (signing required for state-changing messages)" if key else ""))

    def serve(self, now_us: int) -> None:
        """Drain every link within its budget and answer (also while the plant is silent)."""
        g = self.protocol
        for gl in self.links:
            for m, addr in gl.poll(BUDGET):
                if self.setpoint_read_ns is None and m.get_type() in SETPOINT_MESSAGES:
                    self.setpoint_read_ns = time.perf_counter_ns()
                if self._record is not None and m.get_type() in LOGGED_COMMANDS \
                        and addressed_to(m, g.system_id, g.component_id):
                    self._record(now_us, m)
                try:
                    replies = g.handle(m, now_us)
                except Exception as exc:     # a protocol fault must never take the flight loop down
                    self._fault(f"{m.get_type()}: {exc!r}")
                    continue
                for r in replies:
                    if self._record is not None and r.msg.get_type() == "COMMAND_ACK":
                        self._record(now_us, r.msg)
                    if r.to_sender:
                        gl.send(r.msg, addr)
                    else:
                        self.send(r.msg)
        g.counters.bad_frames = sum(gl.bad_frames for gl in self.links)
        unsigned = sum(gl.unsigned_rejected for gl in self.links)
        if unsigned > g.counters.unsigned_rejected:
            g.counters.unsigned_rejected = unsigned
            if unsigned <= 10 or unsigned % UNSIGNED_REPORT_EVERY == 0:
                g.status_text(f"unsigned, wrongly signed or replayed command rejected (#{unsigned})",
                              mavlink2.MAV_SEVERITY_WARNING)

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

    def _fault(self, text: str) -> None:
        self.protocol.counters.rejected_commands += 1
        self.faults += 1
        if report_due(self.faults):
            self._log(f"GCS protocol fault #{self.faults} (ignored, flight continues): {text}")

    def summary(self) -> dict[str, int]:
        return {"gcs_datagrams": sum(gl.datagrams for gl in self.links),
                "gcs_backlogged_polls": sum(gl.backlogged for gl in self.links)}

    def close(self) -> None:
        for gl in self.links:
            gl.close()
