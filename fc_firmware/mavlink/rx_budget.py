"""How much wall time the ground-station links may take per loop iteration (pure).

The control step always comes first: a sample is answered before any GCS input is read. What the
GCS links then read is bounded by GCS_RX_BUDGET_US of wall time per iteration (measured by the
shell with the loop's monotonic clock and charged here), not by a count: a flood of cheap or
costly messages takes the same share of the period. Input beyond the budget stays in the socket
for the next iteration (the kernel drops what overflows its buffer; the shell counts both). When
no sample comes for a whole period (the plant silent), the budget opens again at the period, so
the links stay served.

Under a flood the budget also sheds (:func:`admit`): while the link is flooded (the previous
window ran out with input still waiting after at least ``FLOOD_MIN_DATAGRAMS`` datagrams, or
shed), past ``SHED_FRACTION`` of the budget a datagram
is still read but handled only if it carries what must not wait (a heartbeat, a setpoint: their
header names them, no decoding needed); the others are dropped and counted. So a flood of
PARAM_SET or COMMAND_LONG on the link of the setpoints costs them at most a period of latency,
while the budget bounds the loop's work. Without a flood nothing is shed: a few commands whose
handling is slow on a busy machine wait for the next window instead (a command dropped without
its COMMAND_ACK would look to its client like a lost link). A window that ran out after only a
few datagrams was slowed, not flooded: the host descheduled the loop while it read (its wall time
is charged), or what it handled was costly; the next one sheds nothing.
"""
from __future__ import annotations

from enum import Enum

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("GCS", [
    Param("GCS_RX_BUDGET_US", 5000, 100, 100000, "us", "wall time the GCS links may take per loop iteration "
          "(read, handle, reply); the rest of a flood waits in the socket or is dropped by the kernel", integer=True),
])


class RxBudget:
    """The GCS links' share of one iteration's wall time; counts the iterations it ran out in."""

    def __init__(self) -> None:
        self.window_start_ns: int | None = None
        self.spent_ns = 0
        self.exhausted = 0               # windows whose budget ran out with input still waiting
        self._exhausted_now = False
        self._shed_now = False
        self._handled_now = 0            # datagrams handled in the current window
        self.flooded = False             # the previous window was flooded: shedding allowed (admit)

    def open(self, now_ns: int) -> None:
        """A new iteration (its sample answered) at ``now_ns``: a fresh budget."""
        if self.window_start_ns is not None:
            self.flooded = (self._exhausted_now and self._handled_now >= FLOOD_MIN_DATAGRAMS) or self._shed_now
        self.window_start_ns, self.spent_ns, self._exhausted_now, self._shed_now = now_ns, 0, False, False
        self._handled_now = 0

    def note_shed(self) -> None:
        """A datagram of this window was shed (the flood goes on into the next window)."""
        self._shed_now = True

    def remaining_ns(self, now_ns: int, budget_ns: int, period_ns: int) -> int:
        """What is left at ``now_ns`` [ns] (<= 0: nothing); a window older than a period reopens."""
        if self.window_start_ns is None or now_ns - self.window_start_ns >= period_ns:
            self.open(now_ns)
        return budget_ns - self.spent_ns

    def charge(self, spent_ns: int, input_left: bool, handled: int) -> bool:
        """``spent_ns`` of the budget used, ``handled`` datagrams handled meanwhile; ``input_left``: the
        links stopped with input still waiting. True when this is the first time the current window
        ran out (to count and report)."""
        self.spent_ns += spent_ns
        self._handled_now += handled
        first = input_left and not self._exhausted_now
        if first:
            self._exhausted_now = True
            self.exhausted += 1
        return first

    def reopens_in_ns(self, now_ns: int, period_ns: int) -> int:
        """How long until the current window reopens by itself (no sample for a period) [ns]."""
        start = now_ns if self.window_start_ns is None else self.window_start_ns
        return max(start + period_ns - now_ns, 0)

    @property
    def used_up(self) -> bool:
        """The current window's budget ran out (wait only for the plant until the next iteration)."""
        return self._exhausted_now


SHED_FRACTION = 0.5              # past this share of the budget only urgent datagrams are handled
FLOOD_MIN_DATAGRAMS = 8          # a window that ran out after fewer was slowed (host, costly input), not flooded
URGENT_IDS = frozenset({          # a datagram whose first message is one of these is never shed
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_MANUAL_CONTROL,
    mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
})


class Admission(Enum):
    HANDLE = "handle"            # decode it, hand it to the protocol, reply
    SHED = "shed"                # read and dropped (counted): a flood's surplus
    STOP = "stop"                # the budget is spent: leave the rest in the socket


def admit(message_id: int | None, spent_ns: int, budget_ns: int, flooded: bool) -> Admission:
    """What to do with the next datagram (its first message's id) with ``spent_ns`` of ``budget_ns``
    used; ``flooded``: the link was flooded in the previous window (:attr:`RxBudget.flooded`)."""
    if spent_ns >= budget_ns:
        return Admission.STOP
    if not flooded or spent_ns < SHED_FRACTION * budget_ns or message_id in URGENT_IDS:
        return Admission.HANDLE
    return Admission.SHED
