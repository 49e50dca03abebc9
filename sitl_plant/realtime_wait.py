"""How the real-time plant waits for the end of its period: the next wait, from the time left (pure).

Each period the plant sends its sample, then waits for the firmware's answer and for the deadline
of the next sample. It never polls: a poll keeps a core busy for nothing on a machine where every
core is shared (a fleet of vehicles, a busy neighbour). The waits of a period:

* **socket**: more than ``FINE_WAIT_NS`` left: wait on the socket (woken by the answer, a
  heartbeat, an injection) until ``FINE_WAIT_NS`` before the deadline. The margin absorbs how
  late a long wait ends: socket timeouts are whole milliseconds (``poll``/``epoll`` round up),
  and on a virtual machine a vCPU idle for milliseconds now and then wakes milliseconds late
  (measured here: a 9 ms sleep ended 3.4 ms late at p99, a 1.3 ms one 0.1 ms late);
* **sleep**: ``FINE_WAIT_NS`` or less left: one short sleep to the deadline, then what the socket
  holds is read without waiting (an answer that came before the deadline counts);
* **step**: the deadline has come.

A short sleep ends some tens of microseconds late, about the same every period, so the spacing of
the samples (what the firmware's period error measures) hardly moves. Before, the plant polled
the last 0.2 ms instead of sleeping them. Sleeping the whole period instead of waiting on the
socket (two wake-ups a period instead of three: the answer would wake nothing) cost a fifth less
of the plant's CPU, but beside a CPU-bound process twice as many samples came late
(docs/benchmarks.md): the wake-up on the answer stays.
"""
from __future__ import annotations

from enum import Enum
from typing import NamedTuple

FINE_WAIT_NS = 1_500_000      # the last stretch before a deadline: one short sleep, not a socket wait


class WaitKind(Enum):
    SOCKET = "socket"       # wait on the socket up to ns (woken by what arrives)
    SLEEP = "sleep"         # sleep ns (to the deadline), then read what the socket holds without waiting
    STEP = "step"           # the deadline has come: step the physics, send the next sample


class Wait(NamedTuple):
    kind: WaitKind
    ns: int


def next_wait(remaining_ns: int) -> Wait:
    """The next wait with ``remaining_ns`` to the deadline."""
    if remaining_ns <= 0:
        return Wait(WaitKind.STEP, 0)
    if remaining_ns > FINE_WAIT_NS:
        return Wait(WaitKind.SOCKET, remaining_ns - FINE_WAIT_NS)
    return Wait(WaitKind.SLEEP, remaining_ns)
