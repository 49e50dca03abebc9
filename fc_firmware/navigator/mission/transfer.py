"""The mission transfer protocol, the vehicle's side (pure, simulation time).

https://mavlink.io/en/services/mission.html, for the three mission types (mission, fence,
rally), as PX4 answers it:

* **Upload** (GCS ``MISSION_COUNT``): the vehicle requests item 0, 1, ... with
  ``MISSION_REQUEST_INT`` and checks each ``MISSION_ITEM_INT`` (or legacy ``MISSION_ITEM``) as it
  arrives (:mod:`.validation`). The items are kept aside; only after the last one (and the
  whole-plan checks; for a mission also its feasibility against the stored fence and the
  GF_MAX_* limits, :func:`.validation.check_feasible`, refused with ``MAV_MISSION_ERROR``)
  does the new plan replace the stored one (:mod:`.storage`), and ``MISSION_ACK(ACCEPTED)``
  goes out. A refused item ends the upload at once with its
  ``MAV_MISSION_RESULT``; the stored plan is untouched. An item out of sequence (a duplicate, one
  from the future) is dropped and the expected one requested again (the spec: recoverable, not
  an error). A request not answered within :data:`ITEM_TIMEOUT_US` (250 ms) is sent again, at most
  :data:`MAX_RETRIES` (5) times; then the upload is cancelled (``MAV_MISSION_OPERATION_CANCELLED``),
  the stored plan untouched. A repeated ``MISSION_COUNT`` from the uploader re-requests the item
  it waits for (its first request was lost), with another count it starts over. ``MISSION_COUNT``
  0 clears the type. While one ground station uploads, another's upload is refused
  (``MAV_MISSION_ERROR``, busy).
* **Download** (GCS ``MISSION_REQUEST_LIST``): ``MISSION_COUNT``, then each requested item as
  ``MISSION_ITEM_INT``, also for a legacy ``MISSION_REQUEST`` (the spec; MAVLink deprecates
  ``MISSION_ITEM``), from a snapshot of the plan taken at the ``MISSION_REQUEST_LIST``, so an
  upload finishing meanwhile cannot mix two plans. The GCS's ``MISSION_ACK`` ends it; so does
  :data:`DOWNLOAD_IDLE_US` of silence. A request for an item outside the plan gets
  ``MAV_MISSION_INVALID_SEQUENCE``. Downloads never block uploads (they read an immutable plan).
* **Clear** (``MISSION_CLEAR_ALL``, any type or ``MAV_MISSION_TYPE_ALL``): ``MISSION_ACK(ACCEPTED)``.
* An unsupported mission type is answered ``MAV_MISSION_UNSUPPORTED``; partial lists
  (``MISSION_REQUEST_PARTIAL_LIST``, ``MISSION_WRITE_PARTIAL_LIST``) ``MAV_MISSION_UNSUPPORTED``.
  Nothing mission-related is met with silence, except an item or request from a ground station
  that has no transfer going (answered with ``MAV_MISSION_ERROR``, as PX4).

Every answer is addressed to the sender; :meth:`MissionTransfer.tick` returns the retries due.
"""
from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission import validation
from fc_firmware.navigator.mission.items import MissionItem
from fc_firmware.navigator.mission.storage import MissionStore, Plan
from fc_firmware.navigator.mission.validation import Limits, Rejection

M = mavlink2
ITEM_TIMEOUT_US = 250_000          # the spec's item timeout before a request is sent again
MAX_RETRIES = 5                    # the spec's retries, then the operation is cancelled
DOWNLOAD_IDLE_US = 5 * 1_500_000   # a download's partner silent this long (5 default timeouts): forgotten

Partner = tuple[int, int]          # (system id, component id)


class Answer(NamedTuple):
    """What one received message makes the vehicle do: replies to the sender, a refusal to report
    (STATUSTEXT, counted), news to report (STATUSTEXT)."""

    replies: list[Any]
    refused: str = ""
    info: str = ""


class _Upload:
    def __init__(self, partner: Partner, mission_type: int, count: int, now_us: int) -> None:
        self.partner = partner
        self.mission_type = mission_type
        self.count = count
        self.items: list[MissionItem] = []
        self.current: int | None = None
        self.sent_us = now_us
        self.retries = 0

    @property
    def expected(self) -> int:
        return len(self.items)


class _Download:
    def __init__(self, partner: Partner, mission_type: int, plan: Plan, now_us: int) -> None:
        self.partner = partner
        self.mission_type = mission_type
        self.plan = plan
        self.heard_us = now_us


def _partner(m: Any) -> Partner:
    return m.get_srcSystem(), m.get_srcComponent()


def _ack(partner: Partner, result: int, mission_type: int) -> Any:
    return M.MAVLink_mission_ack_message(partner[0], partner[1], result, mission_type)


class MissionTransfer:
    """Upload, download and clear on a :class:`MissionStore`.

    ``limits()``: what items are checked against now (home, GF_MAX_*); ``current()``: the
    executor's current item (flagged in downloads of the mission)."""

    def __init__(self, store: MissionStore, limits: Callable[[], Limits], current: Callable[[], int]) -> None:
        self.store = store
        self._limits = limits
        self._current = current
        self.upload: _Upload | None = None
        self.download: _Download | None = None
        self._last_upload: tuple[Partner, int, int] | None = None   # (partner, type, count) of the last accepted
        self.completed = 0                   # uploads accepted
        self.refused = 0                     # uploads refused or cancelled

    # -- received messages -------------------------------------------------------------------
    def handle(self, m: Any, now_us: int) -> Answer:
        handler = getattr(self, "_on_" + m.get_type().lower(), None)
        return handler(m, now_us) if handler else Answer([])

    def _on_mission_count(self, m: Any, now_us: int) -> Answer:
        who, mtype, count = _partner(m), m.mission_type, m.count
        up = self.upload
        if up is not None and up.partner != who:
            return Answer([_ack(who, M.MAV_MISSION_ERROR, mtype)],
                          refused=f"mission upload refused: busy with an upload from {up.partner[0]}/{up.partner[1]}")
        if up is not None and mtype == up.mission_type and count == up.count:
            up.sent_us, up.retries = now_us, 0          # our request was lost: ask again for what we wait for
            return Answer([self._request(up)])
        rejected = validation.check_count(mtype, count)
        if rejected:
            self.upload = None
            return self._refuse(who, mtype, rejected)
        name = it.TYPE_NAMES[mtype]
        if count == 0:
            self.upload = None
            self.store.clear(mtype)
            self._last_upload = None
            return Answer([_ack(who, M.MAV_MISSION_ACCEPTED, mtype)], info=f"{name} cleared (empty upload)")
        self.upload = up = _Upload(who, mtype, count, now_us)
        return Answer([self._request(up)])

    def _on_mission_item_int(self, m: Any, now_us: int) -> Answer:
        return self._item(m, now_us, it.from_item_int(m))

    def _on_mission_item(self, m: Any, now_us: int) -> Answer:
        xy = it.legacy_xy(m)
        if xy is None:                 # a global item with a latitude or longitude that is not finite
            up = self.upload
            if up is not None and up.partner == _partner(m) and m.seq == up.expected \
                    and m.mission_type == up.mission_type:
                name = it.COMMAND_NAMES.get(m.command, f"command {m.command}")
                bad = "longitude" if math.isfinite(m.x) else "latitude"
                result = M.MAV_MISSION_INVALID_PARAM5_X if bad == "latitude" else M.MAV_MISSION_INVALID_PARAM6_Y
                return self._abort(up, Rejection(result, f"{it.TYPE_NAMES[up.mission_type]} item {m.seq} ({name}): "
                                                         f"{bad} not finite"))
            xy = (0, 0)
        return self._item(m, now_us, it.from_item_legacy(m, xy))

    def _item(self, m: Any, now_us: int, item: MissionItem) -> Answer:
        who, up = _partner(m), self.upload
        if up is None or up.partner != who:
            last = self._last_upload
            if up is None and last is not None and last[0] == who and last[1] == m.mission_type \
                    and m.seq == last[2] - 1:
                # the last item again: our MISSION_ACK was lost, say it again
                return Answer([_ack(who, M.MAV_MISSION_ACCEPTED, m.mission_type)])
            return Answer([_ack(who, M.MAV_MISSION_ERROR, m.mission_type)],
                          refused=f"mission item {m.seq} ignored: no upload from {who[0]}/{who[1]} in progress")
        if m.mission_type != up.mission_type:
            return self._abort(up, Rejection(M.MAV_MISSION_ERROR, f"{it.TYPE_NAMES[up.mission_type]} upload: item "
                                                                  f"{m.seq} is of mission type {m.mission_type}"))
        if m.seq != up.expected:       # out of sequence: dropped, the expected one asked for again
            up.sent_us = now_us
            return Answer([self._request(up)])
        rejected = validation.check_item(item, m.seq, up.count, up.mission_type, self._limits(), up.items)
        if rejected:
            return self._abort(up, rejected)
        if m.current and up.current is None:
            up.current = m.seq             # the item the upload flags current (MAVSDK: the first)
        up.items.append(item)
        up.sent_us, up.retries = now_us, 0
        if up.expected < up.count:
            return Answer([self._request(up)])
        rejected = validation.check_plan(up.items, up.mission_type)
        if rejected is None and up.mission_type == it.MISSION:
            rejected = validation.check_feasible(up.items, self.store.items(it.FENCE), self._limits())
        if rejected:
            return self._abort(up, rejected)
        self.store.replace(up.mission_type, up.items, up.current)
        self.upload = None
        self.completed += 1
        self._last_upload = (who, up.mission_type, up.count)
        return Answer([_ack(who, M.MAV_MISSION_ACCEPTED, up.mission_type)],
                      info=f"{it.TYPE_NAMES[up.mission_type]}: {up.count} items stored")

    def _on_mission_request_list(self, m: Any, now_us: int) -> Answer:
        who, mtype = _partner(m), m.mission_type
        rejected = validation.check_type(mtype)
        if rejected:
            return self._refuse(who, mtype, rejected)
        self.download = d = _Download(who, mtype, self.store.plan(mtype), now_us)
        return Answer([M.MAVLink_mission_count_message(who[0], who[1], len(d.plan.items), mtype)])

    def _on_mission_request_int(self, m: Any, now_us: int) -> Answer:
        who, mtype, seq = _partner(m), m.mission_type, m.seq
        rejected = validation.check_type(mtype)
        if rejected:
            return self._refuse(who, mtype, rejected)
        d = self.download
        if d is not None and d.partner == who and d.mission_type == mtype:
            d.heard_us = now_us
            plan = d.plan
        else:                          # no download going: read the stored plan as it is
            plan = self.store.plan(mtype)
        if not 0 <= seq < len(plan.items):
            self.download = None if d is not None and d.partner == who else d
            return self._refuse(who, mtype, Rejection(M.MAV_MISSION_INVALID_SEQUENCE, f"{it.TYPE_NAMES[mtype]} "
                                                      f"download: item {seq} requested, the plan has "
                                                      f"{len(plan.items)}"))
        current = mtype == it.MISSION and seq == self._current()
        return Answer([it.to_message(plan.items[seq], seq, mtype, current, who[0], who[1])])

    _on_mission_request = _on_mission_request_int     # legacy request: answered with MISSION_ITEM_INT

    def _on_mission_ack(self, m: Any, now_us: int) -> Answer:
        who = _partner(m)
        d, up = self.download, self.upload
        if d is not None and d.partner == who and d.mission_type == m.mission_type:
            self.download = None       # the download is complete (or the GCS gave up)
        if up is not None and up.partner == who and m.mission_type == up.mission_type \
                and m.type == M.MAV_MISSION_OPERATION_CANCELLED:
            self.upload = None
            self.refused += 1
            return Answer([], info=f"{it.TYPE_NAMES[up.mission_type]} upload cancelled by the ground station: "
                                   "stored plan kept")
        return Answer([])

    def _on_mission_clear_all(self, m: Any, now_us: int) -> Answer:
        who, mtype = _partner(m), m.mission_type
        if mtype != M.MAV_MISSION_TYPE_ALL:
            rejected = validation.check_type(mtype)
            if rejected:
                return self._refuse(who, mtype, rejected)
        self.store.clear(mtype)
        self._last_upload = None
        name = "mission, fence and rally points" if mtype == M.MAV_MISSION_TYPE_ALL else it.TYPE_NAMES[mtype]
        return Answer([_ack(who, M.MAV_MISSION_ACCEPTED, mtype)], info=f"{name} cleared")

    def _on_mission_request_partial_list(self, m: Any, now_us: int) -> Answer:
        return self._refuse(_partner(m), m.mission_type, Rejection(M.MAV_MISSION_UNSUPPORTED,
                                                                   "partial mission download not supported"))

    def _on_mission_write_partial_list(self, m: Any, now_us: int) -> Answer:
        return self._refuse(_partner(m), m.mission_type, Rejection(M.MAV_MISSION_UNSUPPORTED,
                                                                   "partial mission upload not supported"))

    # -- time --------------------------------------------------------------------------------
    def tick(self, now_us: int) -> Answer:
        """Requests to send again (an unanswered one after ITEM_TIMEOUT_US), or the cancellation
        after MAX_RETRIES; a silent download forgotten."""
        d = self.download
        if d is not None and now_us - d.heard_us > DOWNLOAD_IDLE_US:
            self.download = None
        up = self.upload
        if up is None or now_us - up.sent_us < ITEM_TIMEOUT_US:
            return Answer([])
        if up.retries >= MAX_RETRIES:
            self.upload = None
            self.refused += 1
            name = it.TYPE_NAMES[up.mission_type]
            return Answer([_ack(up.partner, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)],
                          refused=f"{name} upload timed out waiting for item {up.expected} of {up.count} "
                                  f"({MAX_RETRIES} retries): stored {name} kept")
        up.retries += 1
        up.sent_us = now_us
        return Answer([self._request(up)])

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def _request(up: _Upload) -> Any:
        return M.MAVLink_mission_request_int_message(up.partner[0], up.partner[1], up.expected, up.mission_type)

    def _abort(self, up: _Upload, why: Rejection) -> Answer:
        self.upload = None
        self.refused += 1
        name = it.TYPE_NAMES.get(up.mission_type, "mission")
        return Answer([_ack(up.partner, why.result, up.mission_type)],
                      refused=f"{why.text}: upload refused, stored {name} kept")

    def _refuse(self, who: Partner, mission_type: int, why: Rejection) -> Answer:
        self.refused += 1
        return Answer([_ack(who, why.result, mission_type)], refused=why.text)
