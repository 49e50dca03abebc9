"""Multicopter land detector: landed or in the air, from speeds, thrust and the commanded motion (pure).

PX4's ``land_detector`` role, following the behaviour of its multicopter detector
(``MulticopterLandDetector``): three stages, each the previous one plus a tighter condition, each
confirmed by a hysteresis on the way *in* and left at once on the way *out* (so a take-off is never
delayed):

1. ground contact: low thrust, no vertical movement (|vertical speed| < LNDMC_Z_VEL_MAX), no
   horizontal movement (< LNDMC_XY_VEL_MAX), no commanded climb, and, while the position
   controller commands the thrust (PX4: climb-rate control enabled), a commanded descent, until
   maybe landed;
2. maybe landed: ground contact (confirmed) and minimal thrust;
3. landed: maybe landed (confirmed).

Low thrust is what tells touching down from descending. A commanded descent at a speed under
LNDMC_Z_VEL_MAX (MPC_LAND_SPEED 0.2 .. 0.5 m/s against 0.5 m/s) is "still" in the air all the way
down, so "descending and still" is never ground contact on its own, as in PX4: ground contact
needs the thrust to have fallen too, which only the ground does, by holding the vehicle while
the vertical velocity loop, still asked to descend, unwinds its thrust. The thresholds are PX4's,
as fractions of the hover thrust (our minimum thrust fraction is ~0): under the position
controller, which knows the hover thrust (PX4: a valid hover-thrust estimate), low is below
LOW_THRUST_HOVER_KNOWN = 0.6 of hover; in the attitude modes (the paper's height loop, PX4: no
climb-rate control, where the detector needs no commanded descent) below LNDMC_LOW_T_THR (0.3).
Minimal thrust (maybe landed) is below LNDMC_LOW_T_THR: the autopilot drops to its touchdown
thrust (0.2 of hover) once a commanded descent has ground contact (PX4's position controller
goes to zero thrust at ground contact while flying), so maybe landed follows one stage later. A
vehicle at 0.6 of its weight in thrust accelerates down at 0.4 g: from rest it leaves the speed
window in 0.13 s, well inside a stage, so the air cannot pass stage 1; free fall (thrust low,
speed growing at g) leaves it within ~50 ms.

As PX4's LNDMC_TRIG_TIME, the parameter is the *total* time through the three stages, split evenly:
each condition must hold for LNDMC_TRIG_TIME / 3 before its stage is confirmed, so a touchdown is
reported LNDMC_TRIG_TIME after the conditions first hold. The default, 0.9 s, gives 0.3 s stages
(PX4's historic fixed stages were 0.25..0.35 s; its present default total is 1.0 s) and keeps the
sum on the firmware's 10 ms iteration grid: a stage is confirmed at the first update at or after
its delay, so with iteration period h the landed instant is late by at most 3 h, and by none when
LNDMC_TRIG_TIME / 3 is a multiple of h.

Without a vertical speed (the height estimate invalid: DESCEND), as PX4's detector without
``v_z_valid``: the vertical movement is unknown, so the stages rest on the thrust and the rotation
alone, and for longer: ground contact while the thrust is minimal (below LNDMC_LOW_T_THR) and the
vehicle does not rotate (roll and pitch rate below LNDMC_ROT_MAX), maybe landed once that has held
for NO_VZ_LANDED_S (PX4's 8 s), landed a stage later. A vehicle already landed stays landed while it
holds. In the air only the ground takes the thrust that low (DESCEND's touchdown, see
:mod:`fc_firmware.setpoints.descend`).

Disarmed is landed, at once (all three stages).

A non-finite speed or thrust fails the landed conditions (as PX4 treats an invalid velocity as
movement): a glitch can make a landed vehicle "in the air", never a flying one "landed".
"""
from __future__ import annotations

import math
from typing import NamedTuple

from fc_firmware.parameters.params import Param, ParamGroup, ParamTable

PARAMS = ParamGroup("LNDMC", [
    Param("LNDMC_Z_VEL_MAX", 0.5, 0.01, 10.0, "m/s", "vertical speed below which the vehicle may be landed"),
    Param("LNDMC_XY_VEL_MAX", 1.5, 0.01, 20.0, "m/s", "horizontal speed below which the vehicle may be landed"),
    Param("LNDMC_TRIG_TIME", 0.9, 0.03, 10.0, "s",
          "total time through the three stages ground contact, maybe landed, landed (a third each)"),
    Param("LNDMC_ROT_MAX", 20.0, 0.1, 270.0, "deg/s",
          "roll and pitch rate above which the vehicle is rotating: not landed (used without a vertical speed)"),
    Param("LNDMC_LOW_T_THR", 0.3, 0.01, 0.9, "",
          "thrust below this fraction of the hover thrust is minimal (maybe landed), and low in the attitude "
          "modes (under the position controller low is below 0.6)"),
])

#: the three stages share LNDMC_TRIG_TIME evenly
STAGES = 3
#: low thrust (ground contact) under the position controller, as a fraction of hover (PX4 with a hover-thrust estimate)
LOW_THRUST_HOVER_KNOWN = 0.6
#: without a vertical speed: minimal thrust and no rotation this long before maybe landed (PX4's 8 s)
NO_VZ_LANDED_S = 8.0


class LandInput(NamedTuple):
    """One iteration's inputs to the land detector."""

    armed: bool
    vertical_speed_m_s: float        # NED, down positive
    horizontal_speed_m_s: float      # norm of the horizontal velocity
    thrust_ratio: float              # collective thrust / hover thrust (0 when disarmed)
    descending: bool                 # the controller commands a descent (e.g. LAND)
    climbing: bool                   # the controller commands a climb (e.g. take-off)
    climb_rate_control: bool = False  # the position controller commands the thrust (not an attitude mode)
    vertical_speed_valid: bool = True  # the vertical speed is known (the height estimate valid)
    tilt_rate_rad_s: float = 0.0     # norm of the roll and pitch rates (used without a vertical speed)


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
        self._quiet = _RisingHysteresis()      # without a vertical speed: minimal thrust, no rotation, NO_VZ_LANDED_S
        self.reset(landed=True)

    def reset(self, landed: bool) -> None:
        """Start over from ``landed`` (on the ground) or from the air (``landed=False``, a scenario
        that starts in flight); no stage timer runs."""
        for stage in (self._ground_contact, self._maybe_landed, self._landed, self._quiet):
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

    def still(self, vertical_speed_m_s: float, horizontal_speed_m_s: float) -> bool:
        """No vertical or horizontal movement (below LNDMC_Z_VEL_MAX, LNDMC_XY_VEL_MAX; NaN moves).
        Disarmed counts as landed at once, so arming asks this too: a vehicle falling after a forced
        disarm is not on the ground yet."""
        p = self.params.values
        return abs(vertical_speed_m_s) < p["LNDMC_Z_VEL_MAX"] and abs(horizontal_speed_m_s) < p["LNDMC_XY_VEL_MAX"]

    def update(self, now_us: int, inp: LandInput) -> bool:
        """Advance the stages to ``now_us`` (simulation time) with this iteration's inputs; return landed."""
        if not inp.armed:
            self.reset(landed=True)
            return True
        p = self.params.values
        stage_us = round(p["LNDMC_TRIG_TIME"] * 1e6 / STAGES)
        # comparisons written so that NaN fails them (see the module docstring)
        minimal_thrust = inp.thrust_ratio < p["LNDMC_LOW_T_THR"]
        if not inp.vertical_speed_valid:
            return self._update_without_vz(now_us, minimal_thrust, inp.tilt_rate_rad_s, stage_us)
        self._quiet.set(False)
        low_thrust = inp.thrust_ratio < LOW_THRUST_HOVER_KNOWN if inp.climb_rate_control else minimal_thrust
        still = self.still(inp.vertical_speed_m_s, inp.horizontal_speed_m_s)
        intent = inp.descending or not inp.climb_rate_control or self._maybe_landed.state or self._landed.state
        contact = low_thrust and still and intent and not inp.climbing
        self._ground_contact.update(now_us, contact, stage_us)
        self._maybe_landed.update(now_us, self._ground_contact.state and minimal_thrust, stage_us)
        return self._landed.update(now_us, self._maybe_landed.state, stage_us)

    def _update_without_vz(self, now_us: int, minimal_thrust: bool, tilt_rate_rad_s: float, stage_us: int) -> bool:
        """The stages without a vertical speed (module docstring)."""
        quiet = minimal_thrust and tilt_rate_rad_s < math.radians(self.params["LNDMC_ROT_MAX"])
        if quiet and self._maybe_landed.state:
            self._quiet.set(True)               # already down: stays while it holds
        self._ground_contact.update(now_us, quiet, stage_us)
        self._quiet.update(now_us, quiet, round(NO_VZ_LANDED_S * 1e6))
        self._maybe_landed.update(now_us, self._quiet.state, stage_us)
        return self._landed.update(now_us, self._maybe_landed.state, stage_us)
