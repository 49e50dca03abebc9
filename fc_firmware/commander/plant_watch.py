"""Plant samples silent: a stall to ride out or a loss, and what to do about it (pure).

The shell asks only after it has drained the plant's socket (a sample waiting in the buffer is
not silence) and passes its own monotonic clock [s]; nothing here reads a clock.

In real time a host stalls now and then (a process descheduled, a page fault, a busy machine:
tens of ms, sometimes more); a short gap is ridden out: reported, the last command stays at the
rotors (the plant holds it), no mode change. A gap of COM_PLANT_LOSS_T counts as a loss of the
sensors: in the air the failsafe COM_PLANT_ACT (HOLD or LAND) is taken and flown as soon as
samples return, never a disarm (PX4's commander: a sensor or estimator loss in the air falls back
to a mode that can still fly, down to descending; only flight termination, when enabled, stops
the rotors). On the ground an armed vehicle is disarmed (it is landed: PX4 may disarm there).
In lockstep the simulation's time stands still while the plant is silent: only reported.
When the samples come back, :func:`batch_roles` decides what each of those queued meanwhile does.

Before a session's first sample the firmware waits calmly, however long (a fleet's plants are held
at their start gate until every vehicle is built): reported every FIRST_SAMPLE_REPORT_S, never a
stall nor a loss (PX4's simulator_mavlink, once the simulator's TCP connection is up, only waits
for its first message; the vehicle's time starts with it). From the first sample on the rules above.
"""
from __future__ import annotations

from enum import Enum
from typing import NamedTuple

from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("COM", [
    Param("COM_PLANT_LOSS_T", 1.0, 0.05, 30.0, "s", "real time: plant samples silent this long (after draining the "
          "link) count as lost: failsafe COM_PLANT_ACT in the air, disarm on the ground; shorter gaps are ridden out"),
    Param("COM_PLANT_ACT", 2, 0, 2, "", "plant samples lost in the air: 0 warn only, 1 HOLD, 2 LAND (never a "
          "disarm in the air)", integer=True),
])

REPORT_EVERY = 10        # after the first report, every 10th report interval of one gap
FIRST_SAMPLE_REPORT_S = 5.0    # waiting for a session's first sample: one line this often at most


class Gap(Enum):
    NONE = "none"            # a sample within the report time
    FIRST = "first"          # no sample yet this session: waiting for the first, neither stall nor loss
    STALL = "stall"          # silent longer than the report time: ride it out
    LOST = "lost"            # silent for COM_PLANT_LOSS_T


class WatchStep(NamedTuple):
    gap: Gap
    silent_s: float
    report: bool = False     # report the gap now (first report interval, then every REPORT_EVERY-th)
    lost_now: bool = False   # the gap became a loss at this check: the action is due (once per gap)


class LossAction(Enum):
    NONE = "none"
    WARN = "warn"
    HOLD = "hold"
    LAND = "land"
    DISARM = "disarm"        # only on the ground


class PlantWatch:
    """The time since the last plant sample and what it amounts to."""

    def __init__(self, report_s: float) -> None:
        self.report_s = report_s
        self.last_heard_s: float | None = None
        self.waiting_since_s: float | None = None     # the session's wait for its first sample began
        self.first_wait_s = 0.0          # how long the session waited for its first sample [s]
        self.first_wait_reported = False   # that wait was reported (then its end is worth a line too)
        self.reports = 0                 # report intervals of the current gap passed
        self.lost = False                # the current gap became a loss
        self.stalls = 0                  # gaps longer than the report time, ridden out or not
        self.losses = 0
        self.longest_gap_s = 0.0

    def heard(self, now_s: float) -> float | None:
        """A sample came at ``now_s``: the gap it ends [s] when that gap was reported, else None."""
        last, self.last_heard_s = self.last_heard_s, now_s
        if last is None:                       # the session's first sample: the wait for it is no gap
            self.first_wait_s = now_s - self.waiting_since_s if self.waiting_since_s is not None else 0.0
            self.first_wait_reported = self.reports > 0
            self.reports = 0
            return None
        gap = now_s - last
        self.longest_gap_s = max(self.longest_gap_s, gap)
        ended = gap if self.reports else None
        self.reports, self.lost = 0, False
        return ended

    def check(self, now_s: float, loss_s: float) -> WatchStep:
        """No sample read at ``now_s`` (the link drained): how long, and what it amounts to."""
        if self.last_heard_s is None:          # no sample yet this session: waiting for the first
            if self.waiting_since_s is None:
                self.waiting_since_s = now_s
            waited = now_s - self.waiting_since_s
            intervals = int(waited / FIRST_SAMPLE_REPORT_S)
            report = intervals > self.reports
            self.reports = max(self.reports, intervals)
            return WatchStep(Gap.FIRST, waited, report)
        silent = now_s - self.last_heard_s
        if silent < self.report_s:
            return WatchStep(Gap.NONE, silent)
        intervals = int(silent / self.report_s)
        report = intervals > self.reports and (self.reports == 0 or intervals // REPORT_EVERY > self.reports // REPORT_EVERY)
        if self.reports == 0:
            self.stalls += 1
        self.reports = max(self.reports, intervals)
        lost_now = silent >= loss_s and not self.lost
        if lost_now:
            self.lost = True
            self.losses += 1
        return WatchStep(Gap.LOST if self.lost else Gap.STALL, silent, report or lost_now, lost_now)

    def reset(self) -> None:
        """A new plant session: waiting for its first sample (from the first check on)."""
        self.last_heard_s = self.waiting_since_s = None
        self.first_wait_s, self.first_wait_reported = 0.0, False
        self.reports, self.lost = 0, False


def loss_action(armed: bool, landed: bool, act: int) -> LossAction:
    """What a loss of the plant's samples calls for (COM_PLANT_ACT ``act``)."""
    if not armed:
        return LossAction.NONE
    if landed:
        return LossAction.DISARM
    return {0: LossAction.WARN, 1: LossAction.HOLD}.get(act, LossAction.LAND)


class Queued(Enum):
    """What the loop does with one message of a read (:func:`batch_roles`)."""

    ANSWER = "answer"            # the newest tick: the full iteration (estimate, controllers), answered
    ESTIMATE = "estimate"        # an older tick: through the sample clock and the state input only
    DROP = "drop"                # a tick not after those before it (a resent copy, a sample from the past)
    MESSAGE = "message"          # not a tick (a GPS fix, the truth before a sensor tick, a text): handed on


def batch_roles(kinds: list[str], times_us: list[int], tick: str, last_us: int) -> list[Queued]:
    """What each message of one read does, in order (``last_us``: the sample clock's time before it).

    After a stall the samples queued meanwhile arrive together. As in PX4, where the estimator
    consumes every IMU sample queued for it (EKF2 runs its prediction on each vehicle_imu, and
    VehicleIMU integrates every queued sensor_gyro/sensor_accel sample) while the controllers run on
    the newest estimate, every tick of the read goes through the clock and the state input in order
    (the estimator predicts with it, fuses what it carries, the GPS fixes between the ticks in their
    place), but only the newest in time (the last of equals) runs the controllers and is answered:
    the plant applies the newest command anyway. A tick that is not after the clock and the ticks
    fed before it (a resent copy, a sample from the past, one behind the newest in the read) is
    dropped: it cannot be fed in order. The other messages are all handed on, in order."""
    ticks = [i for i, k in enumerate(kinds) if k == tick]
    if not ticks:
        return [Queued.MESSAGE] * len(kinds)
    newest = max(ticks, key=lambda i: (times_us[i], i))
    roles, fed_us = [], last_us
    for i, kind in enumerate(kinds):
        if kind != tick:
            roles.append(Queued.MESSAGE)
        elif i == newest:
            roles.append(Queued.ANSWER)
        elif i < newest and fed_us < times_us[i] < times_us[newest]:
            roles.append(Queued.ESTIMATE)
            fed_us = times_us[i]
        else:
            roles.append(Queued.DROP)
    return roles
