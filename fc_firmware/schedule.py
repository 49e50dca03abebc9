"""The scenario's onboard schedule: parameter changes and commands at simulation times (pure).

Run onboard, from the firmware's own clock, so lockstep runs reproduce them exactly
(``[[firmware.schedule]]`` in a scenario file; :mod:`fc_firmware.config` parses it).
"""
from __future__ import annotations

from fc_firmware.config import ScheduledAction
from fc_firmware.flight_controller import FlightController


class Schedule:
    def __init__(self, actions: list[ScheduledAction] | None = None) -> None:
        self._actions = sorted(actions or [], key=lambda a: a.time_us)

    def due(self, time_us: int) -> list[ScheduledAction]:
        """The actions due at ``time_us`` (each returned once, in time order)."""
        n = 0
        while n < len(self._actions) and self._actions[n].time_us <= time_us:
            n += 1
        due, self._actions = self._actions[:n], self._actions[n:]
        return due


def apply(action: ScheduledAction, fc: FlightController) -> list[str]:
    """Carry out ``action`` on ``fc``; the texts to report."""
    texts = []
    if action.params:
        fc.params.update(action.params)
        texts.append("schedule: " + " ".join(f"{k}={v:g}" for k, v in action.params.items()))
    if action.command == "apply_inertia":
        fc.apply_inertia_estimates()
    elif action.command == "arm":
        fc.arm()
    elif action.command == "disarm":
        fc.disarm()
    return texts
