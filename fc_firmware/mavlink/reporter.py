"""STATUSTEXT queue with a rate limit per reason (pure, simulation time).

Events (mode changes, failsafes) are always reported. Repeated rejections are not: a stream of
bad setpoints would otherwise send one text per message. As PX4's events, each reason is
reported at most once per :data:`REPEAT_US`; the ones held back are counted and the next text
for that reason says how many (``... (+12 more since the last report)``). The reason of a text is
its wording without its numbers, so "thrust 1.5 outside [0, 1]" and "thrust 2 outside [0, 1]"
are one reason.
"""
from __future__ import annotations

import re
from typing import NamedTuple

REPEAT_US = 1_000_000
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|inf", re.IGNORECASE)


def reason_of(text: str) -> str:
    """The reason key of ``text``: its wording with every number replaced by ``#``."""
    return _NUMBER.sub("#", text)


class Text(NamedTuple):
    severity: int
    text: str


class StatusReporter:
    def __init__(self, repeat_us: int = REPEAT_US) -> None:
        self.repeat_us = repeat_us
        self._queue: list[Text] = []
        self._last_us: dict[str, int] = {}
        self._held: dict[str, int] = {}
        self.suppressed = 0                      # texts held back, in total

    def say(self, severity: int, text: str) -> None:
        """Queue ``text`` (an event: never rate-limited)."""
        self._queue.append(Text(severity, text))

    def limit(self, text: str, now_us: int) -> str | None:
        """``text`` to send now (with the count held back since the last one), or None when its
        reason was reported less than ``repeat_us`` ago (then it is counted)."""
        key = reason_of(text)
        last = self._last_us.get(key)
        if last is not None and now_us - last < self.repeat_us:
            self._held[key] = self._held.get(key, 0) + 1
            self.suppressed += 1
            return None
        held = self._held.pop(key, 0)
        self._last_us[key] = now_us
        return text + (f" (+{held} more since the last report)" if held else "")

    def take(self) -> list[Text]:
        texts, self._queue = self._queue, []
        return texts
