"""Multicopter land detector: landed or in the air, from speeds, thrust and the commanded motion (pure).

PX4's ``land_detector`` role in the shape of its multicopter detector: three stages, each the
previous one plus a tighter condition, each confirmed by a hysteresis on the way *in* and left at
once on the way *out* (so a take-off is never delayed):

1. ground contact: (low thrust, or a commanded descent) with |vertical speed| < LNDMC_Z_VEL_MAX,
   horizontal speed < LNDMC_XY_VEL_MAX and no commanded climb;
2. maybe landed: ground contact (confirmed) and low thrust;
3. landed: maybe landed (confirmed).

As PX4's LNDMC_TRIG_TIME, the parameter is the *total* time through the three stages, split evenly:
each condition must hold for LNDMC_TRIG_TIME / 3 before its stage is confirmed, so a touchdown is
reported LNDMC_TRIG_TIME after the conditions first hold. The default, 0.9 s, gives 0.3 s stages
(PX4's historic fixed stages were 0.25..0.35 s; its present default total is 1.0 s) and keeps the
sum on the firmware's 10 ms iteration grid: a stage is confirmed at the first update at or after
its delay, so with iteration period h the landed instant is late by at most 3 h, and by none when
LNDMC_TRIG_TIME / 3 is a multiple of h.

Disarmed is landed, at once (all three stages). Thrust is low below LNDMC_LOW_T_THR of the hover
thrust: 0.3, PX4's fraction of the (hover - minimum) thrust range, where our minimum is 0. A vehicle
at 0.3 of its weight in thrust accelerates down at 0.7 g, so low thrust without vertical motion for
0.3 s means the ground carries the weight, while a hovering vehicle (thrust ratio ~1) can never pass
stage 1 or 2 unless it is told to descend and still cannot pass stage 2. Free fall (thrust low,
vertical speed growing at g) leaves the speed window within ~50 ms, well inside the first stage.

A non-finite speed or thrust fails the landed conditions (as PX4 treats an invalid velocity as
movement): a glitch can make a landed vehicle "in the air", never a flying one "landed".
"""
from __future__ import annotations

from typing import NamedTuple

from fc_firmware.params import Param, ParamGroup, ParamTable

PARAMS = ParamGroup("LNDMC", [
    Param("LNDMC_Z_VEL_MAX", 0.5, 0.01, 10.0, "m/s", "vertical speed below which the vehicle may be landed"),
    Param("LNDMC_XY_VEL_MAX", 1.5, 0.01, 20.0, "m/s", "horizontal speed below which the vehicle may be landed"),
    Param("LNDMC_TRIG_TIME", 0.9, 0.03, 10.0, "s",
          "total time through the three stages ground contact, maybe landed, landed (a third each)"),
    Param("LNDMC_LOW_T_THR", 0.3, 0.01, 0.9, "",
          "thrust below this fraction of the hover thrust counts as low"),
])

#: the three stages share LNDMC_TRIG_TIME evenly
STAGES = 3


class LandInput(NamedTuple):
    """One iteration's inputs to the land detector."""

    armed: bool
    vertical_speed_m_s: float        # NED, down positive
    horizontal_speed_m_s: float      # norm of the horizontal velocity
    thrust_ratio: float              # collective thrust / hover thrust (0 when disarmed)
    descending: bool                 # the controller commands a descent (e.g. LAND)
    climbing: bool                   # the controller commands a climb (e.g. take-off)


class _RisingHysteresis:
    """A boolean that turns True only after its condition held for a delay, and False at once."""

    def __init__(self) -> None:
        self.state = False
        self._since_us: int | None = None     # when the condition started to hold (state still False)

    def set(self, state: bool) -> None:
        self.state = state
        self._since_us = None

    def update(self, now_us: int, condition: bool, delay_us: int) -> bool:
        if not condition:
            self.set(False)
        elif not self.state:
            if self._since_us is None or now_us < self._since_us:   # started, or time went back: restart
                self._since_us = now_us
            if now_us - self._since_us >= delay_us:
                self.set(True)
        return self.state


class LandDetector:
    """Ground contact, maybe landed and landed states; the flight loop calls :meth:`update` once per iteration.

    Parameters
    ----------
    params : ParamTable
        Holds the LNDMC group; read on every update, so a retune takes effect at once.
    """

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self._ground_contact = _RisingHysteresis()
        self._maybe_landed = _RisingHysteresis()
        self._landed = _RisingHysteresis()
        self.reset(landed=True)

    def reset(self, landed: bool) -> None:
        """Start over from ``landed`` (on the ground) or from the air (``landed=False``, a scenario
        that starts in flight); no stage timer runs."""
        for stage in (self._ground_contact, self._maybe_landed, self._landed):
            stage.set(landed)

    @property
    def landed(self) -> bool:
        return self._landed.state

    @property
    def maybe_landed(self) -> bool:
        return self._maybe_landed.state

    @property
    def ground_contact(self) -> bool:
        return self._ground_contact.state

    def update(self, now_us: int, inp: LandInput) -> bool:
        """Advance the stages to ``now_us`` (simulation time) with this iteration's inputs; return landed."""
        if not inp.armed:
            self.reset(landed=True)
            return True
        p = self.params.values
        stage_us = round(p["LNDMC_TRIG_TIME"] * 1e6 / STAGES)
        # comparisons written so that NaN fails them (see the module docstring)
        low_thrust = inp.thrust_ratio < p["LNDMC_LOW_T_THR"]
        still = (abs(inp.vertical_speed_m_s) < p["LNDMC_Z_VEL_MAX"]
                 and abs(inp.horizontal_speed_m_s) < p["LNDMC_XY_VEL_MAX"])
        contact = (low_thrust or inp.descending) and still and not inp.climbing
        self._ground_contact.update(now_us, contact, stage_us)
        self._maybe_landed.update(now_us, self._ground_contact.state and low_thrust, stage_us)
        return self._landed.update(now_us, self._maybe_landed.state, stage_us)
