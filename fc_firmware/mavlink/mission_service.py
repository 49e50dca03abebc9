"""The mission microservice on the GCS links: transfers, current item, progress (pure).

Routes the mission messages to :class:`~fc_firmware.navigator.mission.transfer.MissionTransfer` (upload,
download, clear for the mission, fence and rally plans of the autopilot's store), answers
``MISSION_SET_CURRENT``, and builds what a ground station watches: ``MISSION_CURRENT`` (streamed,
and broadcast whenever the current item changes), ``MISSION_ITEM_REACHED`` (broadcast for every
completed item), and the upload retries due on simulation time. It keeps the stored mission's
feasibility current: whenever the mission, the fence, home or a GF_MAX_* limit changes, the
mission is checked again (:func:`~fc_firmware.navigator.mission.validation.check_feasible`, as PX4's
navigator checks it again on a new fence or home) and marked infeasible with a WARNING, or
feasible again; the executor does not fly an infeasible mission (it holds, as PX4).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.commander.commander import INFO, MODE_MISSION, WARNING
from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission import validation
from fc_firmware.navigator.mission.transfer import Answer, MissionTransfer

if TYPE_CHECKING:
    from fc_firmware.vehicle.autopilot import Autopilot

M = mavlink2
UINT16_MAX = 65535
#: the messages routed here (the transfer protocol and MISSION_SET_CURRENT)
MESSAGES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                      "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                      "MISSION_SET_CURRENT", "MISSION_REQUEST_PARTIAL_LIST", "MISSION_WRITE_PARTIAL_LIST"})
STATES = {"no_mission": M.MISSION_STATE_NO_MISSION, "not_started": M.MISSION_STATE_NOT_STARTED,
          "active": M.MISSION_STATE_ACTIVE, "paused": M.MISSION_STATE_PAUSED, "complete": M.MISSION_STATE_COMPLETE}
IN_MISSION_MODE, SUSPENDED = 1, 2          # MISSION_CURRENT.mission_mode


class MissionService:
    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap
        self.transfer = MissionTransfer(ap.missions, self._limits, lambda: ap.mission.current)
        self._reached_sent = ap.mission.reached_count
        self._current_sent = ap.mission.current_changes
        self._checked: tuple[int, int, validation.Limits] | None = None   # (mission, fence revision, limits)

    def _limits(self) -> validation.Limits:
        p = self.ap.params.values
        return validation.limits_from(self.ap.home_global() or self.ap.origin, p["GF_MAX_VER_DIST"],
                                      p["GF_MAX_HOR_DIST"])

    def handle(self, m: Any, now_us: int) -> Answer:
        if m.get_type() == "MISSION_SET_CURRENT":
            return self.set_current(m.seq)
        answer = self.transfer.handle(m, now_us)
        self.check_feasible()
        if answer.info:                     # news for every ground station and the flight log
            self.ap.commander.notify(INFO, answer.info)
            answer = answer._replace(info="")
        return answer

    def check_feasible(self) -> None:
        """The stored mission checked again if the mission, the fence or the limits changed."""
        store, limits = self.ap.missions, self._limits()
        key = (store.revision[it.MISSION], store.revision[it.FENCE], limits)
        if key == self._checked:
            return
        self._checked = key
        rejected = validation.check_feasible(store.items(it.MISSION), store.items(it.FENCE), limits)
        problem = rejected.text if rejected else ""
        before = store.plan(it.MISSION).problem
        if problem == before:
            return
        store.mark(it.MISSION, problem)
        if problem:
            self.ap.commander.notify(WARNING, f"{problem}: mission marked infeasible")
        else:
            self.ap.commander.notify(INFO, "mission feasible again")

    def set_current(self, seq: int, reset_jumps: bool = False) -> Answer:
        """MISSION_SET_CURRENT: MISSION_CURRENT is broadcast on success (with the next telemetry),
        a STATUSTEXT on failure (the spec)."""
        self.ap.mission.sync(self.ap.fc.armed)            # a mission stored since the last iteration
        if self.ap.mission.set_current(seq, reset_jumps):
            return Answer([])
        self.ap.commander.notify(WARNING, f"mission: no item {seq} to make current "
                                          f"(the mission has {len(self.ap.mission.items)})")
        return Answer([])

    def current_message(self) -> Any:
        """MISSION_CURRENT now (PX4: total UINT16_MAX without a mission)."""
        ex = self.ap.mission
        total = len(ex.items) if ex.items else UINT16_MAX
        mode = IN_MISSION_MODE if self.ap.commander.nav_mode == MODE_MISSION else SUSPENDED
        return M.MAVLink_mission_current_message(ex.current, total, STATES[ex.state], mode)

    def telemetry(self, now_us: int) -> tuple[list[Any], list[str]]:
        """Messages for every peer (retries, MISSION_ITEM_REACHED, MISSION_CURRENT on a change) and
        refusals to report (a cancelled upload)."""
        out: list[Any] = []
        self.check_feasible()
        answer = self.transfer.tick(now_us)
        out.extend(answer.replies)
        ex = self.ap.mission
        new = ex.reached_count - self._reached_sent
        if new > 0:
            out.extend(M.MAVLink_mission_item_reached_message(seq) for seq in list(ex.reached)[-new:])
            self._reached_sent = ex.reached_count
        if ex.current_changes != self._current_sent:
            self._current_sent = ex.current_changes
            out.append(self.current_message())
        return out, [answer.refused] if answer.refused else []
