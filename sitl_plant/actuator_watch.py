"""Real time: how long the firmware has left the plant without an answer, and when the motors stop (pure).

The caller passes its monotonic clock [ns]; nothing here reads one.

The gap is timed from the first sample the firmware has not answered, not from the last command:
a stall of the plant itself (it sent nothing meanwhile) is not the firmware's gap, and the shell
drains its socket before it asks (an answer waiting in the buffer is an answer). Within the gap the
plant holds the last command (as PX4's simulator and a real ESC do while the signal is only late);
after ``timeout_ns`` it stops the motors (an ESC's signal-loss timeout), until commands return.
"""
from __future__ import annotations


class ActuatorWatch:
    def __init__(self, timeout_ns: int) -> None:
        self.timeout_ns = timeout_ns
        self.waiting_since_ns: int | None = None     # the first unanswered sample went out then
        self.stopped = False                         # motors stopped for this gap
        self.stops = 0
        self.longest_gap_ns = 0

    def sent(self, now_ns: int) -> None:
        """A sample went out at ``now_ns``."""
        if self.waiting_since_ns is None:
            self.waiting_since_ns = now_ns

    def answered(self, now_ns: int) -> None:
        """A command for the newest sample came at ``now_ns``: no gap."""
        if self.waiting_since_ns is not None:
            self.longest_gap_ns = max(self.longest_gap_ns, now_ns - self.waiting_since_ns)
        self.waiting_since_ns, self.stopped = None, False

    def gap_ns(self, now_ns: int) -> int:
        return 0 if self.waiting_since_ns is None else now_ns - self.waiting_since_ns

    def stop_due(self, now_ns: int) -> bool:
        """True once per gap, when it has lasted ``timeout_ns``: stop the motors now."""
        if self.stopped or self.gap_ns(now_ns) < self.timeout_ns:
            return False
        self.stopped = True
        self.stops += 1
        return True
