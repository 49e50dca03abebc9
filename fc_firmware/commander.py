"""Commander: flight modes, setpoint sources and failsafes (pure, simulation time).

As PX4's commander, one place decides which mode the vehicle is in and which failsafe is in
effect; inputs are flags and times (``now_us``), outputs are the mode, the setpoint for the
iteration and notices to report. No sockets, no clocks: unit-tested on synthetic time.

Modes (PX4's main modes, keyed ``main | sub << 8``):

============  ============================================================================
STABILIZED    tilt and yaw rate from MANUAL_CONTROL sticks (level when there are none)
OFFBOARD      SET_ATTITUDE_TARGET stream; entered only with a fresh stream
HOLD          AUTO.LOITER: level, hold height, no yaw rate
============  ============================================================================

Failsafes, each in effect until the vehicle is disarmed, the operator selects a mode, or (where
stated) the input returns:

* OFFBOARD setpoints silent for SP_LOSS_T: switch to HOLD (as PX4's COM_OF_LOSS_T).
* MANUAL_CONTROL silent for SP_LOSS_T in STABILIZED: level, hold height; ends when sticks return.
* GCS heartbeats silent for GCS_HB_LOSS_T (once a GCS has been heard): reported; with
  GCS_LOSS_ACT = 1 and armed, HOLD. Ends when heartbeats return.
"""
from __future__ import annotations

from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.params import Param, ParamGroup, ParamTable
from fc_firmware.setpoints import SetpointStream, TiltSetpoint

PARAMS = ParamGroup("GCS", [
    Param("GCS_HB_LOSS_T", 10.0, 0.5, 600.0, "s", "GCS heartbeat silence counted as a lost link (as COM_DL_LOSS_T)"),
    Param("GCS_LOSS_ACT", 0, 0, 1, "", "on GCS link loss: 0 report only (PX4's default), 1 HOLD", integer=True),
])

MODE_STABILIZED, MODE_OFFBOARD, MODE_AUTO = 7, 6, 4     # PX4 main modes
SUB_LOITER = 3                                            # PX4 AUTO sub mode: LOITER ("hold")
MODE_HOLD = MODE_AUTO | SUB_LOITER << 8                   # our key: main | sub << 8
MODE_NAMES_PX4 = {MODE_STABILIZED: "STABILIZED", MODE_OFFBOARD: "OFFBOARD", MODE_HOLD: "HOLD"}
HOLD_SETPOINT = TiltSetpoint()

INFO, WARNING, CRITICAL = mavlink2.MAV_SEVERITY_INFO, mavlink2.MAV_SEVERITY_WARNING, mavlink2.MAV_SEVERITY_CRITICAL


def px4_custom_mode(mode: int) -> int:
    """HEARTBEAT custom_mode of a mode key: main mode in bits 16-23, sub mode in bits 24-31."""
    return (mode & 0xFF) << 16 | (mode >> 8) << 24


def mode_key(main_mode: int, sub_mode: int) -> int:
    """The mode key of PX4's (main, sub) pair (the sub mode counts only for AUTO)."""
    return main_mode | (sub_mode << 8 if main_mode == MODE_AUTO else 0)


class Notice(NamedTuple):
    severity: int
    text: str


class ModeRequest(NamedTuple):
    accepted: bool
    reason: str = ""        # why not


class Commander:
    """Mode and failsafe state machine; the flight loop calls :meth:`update` once per iteration."""

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.nav_mode = MODE_STABILIZED
        self.offboard = SetpointStream()         # SET_ATTITUDE_TARGET: used in OFFBOARD
        self.sticks = SetpointStream()           # MANUAL_CONTROL: used in STABILIZED
        self.failsafe: str | None = None         # the failsafe in effect, if any
        self.last_gcs_heartbeat_us: int | None = None
        self.gcs_lost = False
        self._armed = False
        self._notices: list[Notice] = []

    # -- inputs --------------------------------------------------------------------------------
    def gcs_heartbeat(self, now_us: int) -> None:
        if self.gcs_lost:
            self.gcs_lost = False
            self._notify(INFO, "GCS link regained")
            if self.failsafe == "gcs":
                self.failsafe = None
        self.last_gcs_heartbeat_us = now_us

    def request_mode(self, mode: int, now_us: int) -> ModeRequest:
        """The operator asks for ``mode`` (a mode key)."""
        if mode not in MODE_NAMES_PX4:
            return ModeRequest(False, "unsupported mode")
        if mode == MODE_OFFBOARD and not self.offboard.fresh(now_us, self.params["SP_LOSS_T"]):
            return ModeRequest(False, "offboard: no setpoint stream")
        self.failsafe = None                     # the operator has taken over
        if self.nav_mode != mode:
            self.nav_mode = mode
            self._notify(INFO, f"mode {MODE_NAMES_PX4[mode]}")
        return ModeRequest(True)

    # -- once per iteration --------------------------------------------------------------------
    def update(self, now_us: int, armed: bool) -> TiltSetpoint:
        """Failsafe checks at ``now_us``; the setpoint for this iteration, by mode."""
        if self._armed and not armed:            # disarmed: nothing is failing any more
            self.failsafe = None
        self._armed = armed
        self._check_gcs_link(now_us, armed)
        timeout = self.params["SP_LOSS_T"]
        if self.nav_mode == MODE_OFFBOARD:
            if not self.offboard.check_loss(now_us, timeout):
                return self.offboard.setpoint
            self._notify(CRITICAL, f"setpoint stream lost for {timeout:g} s: failsafe HOLD (level, hold height)")
            self.nav_mode, self.failsafe = MODE_HOLD, "offboard"
        elif self.nav_mode == MODE_STABILIZED:
            if self.sticks.check_loss(now_us, timeout):
                self._notify(CRITICAL, f"manual control lost for {timeout:g} s: failsafe level, hold height")
                if armed:
                    self.failsafe = "sticks"
            elif self.failsafe == "sticks" and not self.sticks.lost:
                self.failsafe = None             # sticks are back
            return self.sticks.setpoint
        return HOLD_SETPOINT

    def _check_gcs_link(self, now_us: int, armed: bool) -> None:
        p = self.params
        last = self.last_gcs_heartbeat_us
        if last is None or self.gcs_lost or now_us - last <= p["GCS_HB_LOSS_T"] * 1e6:
            return
        self.gcs_lost = True
        if p["GCS_LOSS_ACT"] == 1 and armed:
            self.nav_mode, self.failsafe = MODE_HOLD, "gcs"
            self._notify(CRITICAL, f"GCS heartbeat lost for {p['GCS_HB_LOSS_T']:g} s: failsafe HOLD")
        else:
            self._notify(WARNING, f"GCS heartbeat lost for {p['GCS_HB_LOSS_T']:g} s")

    # -- outputs -------------------------------------------------------------------------------
    def critical(self, armed: bool, plant_ok: bool, fallback: bool) -> bool:
        """True while armed with something failing now (HEARTBEAT system_status CRITICAL)."""
        return armed and (not plant_ok or fallback or self.failsafe is not None)

    def take_notices(self) -> list[Notice]:
        notices, self._notices = self._notices, []
        return notices

    def _notify(self, severity: int, text: str) -> None:
        self._notices.append(Notice(severity, text))
