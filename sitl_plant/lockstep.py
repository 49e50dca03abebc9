"""Lockstep answer matching: which messages answer the awaited sample, and when to resend it.

Pure (no sockets, no clocks): the caller passes the wall time ``now_s`` [s] it reads.

After sending a sample the plant waits for the HIL_ACTUATOR_CONTROLS whose ``time_usec`` echoes it.
Everything else the firmware sends meanwhile is consumed and does not end the wait:
  HEARTBEAT                  ignored, as PX4's simulator_mavlink does
  other non-command messages ignored silently (e.g. COMMAND_LONG SET_MESSAGE_INTERVAL at connect)
  command for a resent sample the firmware's second answer to a sample resent after a timeout:
                             counted (``duplicate_answers``), no warning
  any other command          not for the awaited sample: ignored with a warning
Only a real timeout resends: no answer within ``resend_s`` of wall time since the sample was sent
or last resent.

PX4's start-up (``free_start``): PX4 sends no actuator output until its clock, which advances only
from HIL_SENSOR, has run for a while, so until the first command arrives no sample waits for an
answer (the shell paces them at real time, as Gazebo's plugin does) and whatever command comes is
taken; from the first command on, every sample waits for its answer as above.
"""
from __future__ import annotations

from collections import deque

COMMAND = "HIL_ACTUATOR_CONTROLS"
RESENT_REMEMBERED = 16    # samples whose late second answers are expected (and not warned about)


class LockstepWait:
    """The wait for the answer to one sample at a time (reused from sample to sample)."""

    def __init__(self, resend_s: float, free_start: bool = False) -> None:
        self.resend_s = resend_s
        self.free_start = free_start
        self.commanded = False          # a command has come: from now on each sample waits for its answer
        self.awaited_us = -1            # time_usec of the sample waited for [us]
        self.first_sent_s = 0.0         # wall time the awaited sample was first sent [s]
        self.deadline_s = 0.0           # resend when no answer has come by this wall time [s]
        self.resends = 0
        self.duplicate_answers = 0
        self.heartbeats = 0
        self.other_messages = 0
        self._resent_us: deque[int] = deque(maxlen=RESENT_REMEMBERED)

    def sent(self, time_us: int, now_s: float) -> None:
        """A new sample ``time_us`` went out at wall time ``now_s``: wait for its answer."""
        self.awaited_us = time_us
        self.first_sent_s = now_s
        self.deadline_s = now_s + self.resend_s

    @property
    def waits(self) -> bool:
        """Does the sample just sent wait for its answer? (Not during PX4's start-up.)"""
        return self.commanded or not self.free_start

    def remaining_s(self, now_s: float) -> float:
        """How long to keep reading before the sample is due to be resent [s] (0 when due)."""
        return max(0.0, self.deadline_s - now_s)

    def resend_due(self, now_s: float) -> bool:
        return now_s >= self.deadline_s

    def resent(self, now_s: float) -> None:
        """The awaited sample was sent again at ``now_s``: restart the timeout."""
        self.resends += 1
        if not self._resent_us or self._resent_us[-1] != self.awaited_us:
            self._resent_us.append(self.awaited_us)
        self.deadline_s = now_s + self.resend_s

    def waited_s(self, now_s: float) -> float:
        """Wall time since the awaited sample was first sent [s]."""
        return now_s - self.first_sent_s

    def take(self, msgs) -> tuple[object | None, list[str]]:
        """Consume the messages read: (the answering command or None, warning texts).

        At most one command answers a sample; a second one for the same sample (after a resend) is a
        duplicate."""
        answer, warnings = None, []
        for m in msgs:
            kind = m.get_type()
            if kind != COMMAND:
                if kind == "HEARTBEAT":
                    self.heartbeats += 1
                else:
                    self.other_messages += 1
                continue
            t = m.time_usec
            if not self.waits:          # PX4's start-up: its first command, whatever time it echoes
                answer = m
                continue
            if t == self.awaited_us and answer is None:
                answer = m
            elif t == self.awaited_us or t in self._resent_us:
                self.duplicate_answers += 1
            else:
                warnings.append(f"command for t={t} us while waiting for {self.awaited_us} us: ignored")
        if answer is not None:
            self.commanded = True
        return answer, warnings
