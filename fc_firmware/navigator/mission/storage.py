"""The stored plans: one per mission type (mission, fence, rally), each replaced whole (pure).

A plan is an immutable tuple of items; an upload builds the new one aside (in
:mod:`.transfer`) and swaps it in with :meth:`MissionStore.replace` only once every item has
arrived and passed validation, so an upload that stops half-way, times out or is refused leaves
the stored plan exactly as it was (PX4 writes into its inactive dataman slot and switches slots
for the same reason). Readers (the executor, the geofence, downloads) hold a plan, never a list
that could change under them, and see a new one through :attr:`MissionStore.revision`.
"""
from __future__ import annotations

from typing import Any, NamedTuple, Sequence

from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission.items import MissionItem

TYPES = (it.MISSION, it.FENCE, it.RALLY)


class Plan(NamedTuple):
    items: tuple[MissionItem, ...] = ()
    current: int | None = 0        # the item flagged current in the upload (None: none flagged)
    problem: str = ""              # why the plan cannot be flown now ("": feasible; see validation.check_feasible)


EMPTY = Plan()


class MissionStore:
    def __init__(self) -> None:
        self._plans: dict[int, Plan] = {t: EMPTY for t in TYPES}
        #: per mission type, incremented on every replacement (a reader compares it to its own)
        self.revision: dict[int, int] = {t: 0 for t in TYPES}
        self.changes = 0               # replacements of any type (one int for the loop to compare)

    def plan(self, mission_type: int) -> Plan:
        return self._plans[mission_type]

    def items(self, mission_type: int) -> tuple[MissionItem, ...]:
        return self._plans[mission_type].items

    def replace(self, mission_type: int, items: Sequence[MissionItem], current: int | None = 0) -> Plan:
        """Store ``items`` as the new plan of ``mission_type`` in one step (the old one is dropped);
        ``current`` None: no item flagged current (the executor keeps its index, as PX4)."""
        plan = Plan(tuple(items), None if current is None else current if 0 <= current < len(items) else 0)
        self._plans[mission_type] = plan
        self.revision[mission_type] += 1
        self.changes += 1
        return plan

    def mark(self, mission_type: int, problem: str) -> None:
        """Record why the stored plan cannot be flown now ("": it can), e.g. a fence uploaded after
        the mission puts one of its waypoints outside. The items and the revision stay; ``changes``
        tells the readers to look."""
        plan = self._plans[mission_type]
        if plan.problem != problem:
            self._plans[mission_type] = plan._replace(problem=problem)
            self.changes += 1

    def clear(self, mission_type: int) -> None:
        """Drop a type's plan (MAV_MISSION_TYPE_ALL: every type)."""
        for t in (TYPES if mission_type == it.M.MAV_MISSION_TYPE_ALL else (mission_type,)):
            self.replace(t, ())


def log_messages(plan: Plan, mission_type: int) -> list[Any]:
    """A plan as the flight log keeps it: MISSION_COUNT, then each MISSION_ITEM_INT (targets 0)."""
    return ([it.M.MAVLink_mission_count_message(0, 0, len(plan.items), mission_type)]
            + [it.to_message(item, seq, mission_type, seq == plan.current, 0, 0) for seq, item in enumerate(plan.items)])
