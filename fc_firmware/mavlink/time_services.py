"""MAVLink time services: TIMESYNC and PING answers (pure; the caller passes simulation time).

TIMESYNC (https://mavlink.io/en/services/timesync.html): a request has ``tc1 == 0`` and the
requester's time in ``ts1``; the answer echoes ``ts1`` unchanged and puts the responder's time, in
nanoseconds, in ``tc1``. Anything with ``tc1 != 0`` is an answer and is not answered.

PING (https://mavlink.io/en/services/ping.html): a request has ``target_system == 0`` and
``target_component == 0`` (to everyone); the answer echoes ``seq`` and ``time_usec`` and is
addressed to the sender's system and component. A PING with a target is an answer.

Our time is simulation time (``now_us``), as in every other message the firmware sends, so a
requester's offset estimate follows the simulation (it drifts against the wall clock when the
simulation does not run at real-time speed).
"""
from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2


def timesync_reply(m: Any, now_us: int) -> Any:
    """The TIMESYNC answer to request ``m`` at ``now_us`` (simulation time), or None for an answer.

    ``tc1`` is at least 1 ns: at simulation time 0 an answer with ``tc1 == 0`` would read as a
    new request (MAVSDK takes only ``tc1 > 0`` as an answer)."""
    if m.tc1 != 0:
        return None
    return M.MAVLink_timesync_message(max(int(now_us) * 1000, 1), m.ts1)


def ping_reply(m: Any, now_us: int, system_id: int, component_id: int) -> Any:
    """The PING answer to request ``m`` (targets 0: sent to all), or None for an answer.

    ``now_us``, ``system_id`` and ``component_id`` are ours; the answer goes to the sender, so it
    reads the sender's ids from ``m`` (``get_srcSystem``, ``get_srcComponent``). Our ids are not
    in the PING payload (the frame header carries them); they are taken so that a request that
    is our own echo (a looped-back link) is not answered."""
    del now_us                       # the answer echoes the requester's time_usec (ping protocol)
    if m.target_system != 0 or m.target_component != 0:
        return None
    src_system, src_component = m.get_srcSystem(), m.get_srcComponent()
    if (src_system, src_component) == (system_id, component_id):
        return None
    return M.MAVLink_ping_message(m.time_usec, m.seq, src_system, src_component)
