"""Estimator health: sensor timeouts, the ESTIMATOR_STATUS flags and test ratios, the SYS_STATUS
sensor health bits, and the failsafe decision on a lost estimate (pure, simulation time).

Timeouts: a sensor is lost when none of its samples was accepted within its timeout (the
validators' decision, :mod:`fc_firmware.estimation.inputs`); each is short enough that a lost
sensor is reported within 0.5 s.

Failsafe (PX4's mode fallback, ``Failsafe::checkModeFallback``, and its mode requirements): in the
air, a mode that needs a horizontal position without one falls back as PX4's does. Only the
operator's POSCTL, with ``COM_POSCTL_NAVL`` = 0 and a manual control signal (ALTCTL, like
STABILIZED, needs one to run), falls back to altitude hold: the operator flies on. Every other
mode that needs the position (the auto modes: take-off, hold, mission, RTL, orbit, follow; an
offboard position or velocity stream), and POSCTL with ``COM_POSCTL_NAVL`` = 1 or without sticks,
falls back to PX4's RTL, which cannot run without a position either, and so to LAND: a descent at
MPC_LAND_SPEED on the height estimate without horizontal control (an altitude hold without
anyone on the sticks would keep the vehicle in the air, drifting, with nothing to stop it). A
mode that needs the height (every mode but an offboard attitude stream with its own thrust:
STABILIZED flies the paper's height loop on it) without it falls back to DESCEND whatever the
parameter (PX4's Descend: a thrust below hover, level, until the land detector confirms the
landing; the vertical velocity loop at MPC_LAND_SPEED while a vertical velocity is known,
:mod:`fc_firmware.setpoints.descend`). Without an attitude estimate nothing can be held: DESCEND too.
"""
from __future__ import annotations

from enum import Enum
from typing import NamedTuple

from pymavlink.dialects.v20 import common as M

from fc_firmware.estimation.attitude import AttitudeEstimate
from fc_firmware.estimation.position import PositionEstimate, timed_out
from fc_firmware.parameters.params import Param, ParamGroup

PARAMS = ParamGroup("COM", [
    Param("COM_POSCTL_NAVL", 0, 0, 1, "", "position estimate loss in POSCTL: 0 altitude hold (with manual control; "
          "without: land), 1 land; the auto and offboard modes land (without a height estimate: DESCEND, "
          "whatever this parameter)", integer=True),
])

IMU_TIMEOUT_US = 200_000             # gyro, accelerometer
MAG_TIMEOUT_US = 300_000
BARO_TIMEOUT_US = 200_000            # EKF2's barometer timeout
GPS_TIMEOUT_US = 400_000             # one lost message at 5 Hz is not a loss, two are
ACCEL_ERROR_HOLD_US = 500_000        # a rejected accelerometer sample (or a height reset for a bad vertical
#                                      acceleration) flags an accelerometer error this long
BARO_REJECT_REPORT_US = 100_000      # the barometer rejected this long: reported (not one noisy sample)


class LastAccepted(NamedTuple):
    """When each sensor last gave a usable sample (-1: never)."""

    gyro_us: int = -1
    accel_us: int = -1
    mag_us: int = -1
    baro_us: int = -1
    gps_us: int = -1                 # a usable fix (message valid and EKF2's GPS checks passed)
    accel_rejected_us: int = -1      # last accelerometer sample rejected by its validator


class SensorTimeouts(NamedTuple):
    gyro: bool
    accel: bool
    mag: bool
    baro: bool
    gps: bool

    @classmethod
    def at(cls, now_us: int, last: LastAccepted) -> "SensorTimeouts":
        return cls(timed_out(now_us, last.gyro_us, IMU_TIMEOUT_US), timed_out(now_us, last.accel_us, IMU_TIMEOUT_US),
                   timed_out(now_us, last.mag_us, MAG_TIMEOUT_US), timed_out(now_us, last.baro_us, BARO_TIMEOUT_US),
                   timed_out(now_us, last.gps_us, GPS_TIMEOUT_US))


class EstimatorStatus(NamedTuple):
    """ESTIMATOR_STATUS, field for field (``MAVLink_estimator_status_message(*status)``)."""

    time_usec: int
    flags: int                       # ESTIMATOR_STATUS_FLAGS
    vel_ratio: float
    pos_horiz_ratio: float
    pos_vert_ratio: float
    mag_ratio: float
    hagl_ratio: float                # no range finder: 0
    tas_ratio: float                 # no airspeed: 0
    pos_horiz_accuracy: float        # m, 1 sigma
    pos_vert_accuracy: float


class SensorHealth(NamedTuple):
    """What SYS_STATUS's health bits should say for the estimator's sensors."""

    gyro: bool
    accel: bool
    mag: bool
    baro: bool
    gps: bool
    ahrs: bool

    def bits(self) -> tuple[int, int]:
        """(the bits this covers, those of them that are healthy) as MAV_SYS_STATUS_SENSOR masks."""
        mask = healthy = 0
        for ok, bit in zip(self, (M.MAV_SYS_STATUS_SENSOR_3D_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                                  M.MAV_SYS_STATUS_SENSOR_3D_MAG, M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
                                  M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_AHRS)):
            mask |= bit
            if ok:
                healthy |= bit
        return mask, healthy


def _ratio(x: float) -> float:
    return 0.0 if x != x else x         # NaN (never computed) reports as 0, as EKF2 does before fusing


def estimator_status(now_us: int, att: AttitudeEstimate, pos: PositionEstimate, timeouts: SensorTimeouts,
                     last: LastAccepted, origin_known: bool) -> EstimatorStatus:
    """ESTIMATOR_STATUS from the two estimates and the sensor timeouts."""
    attitude = att.valid and not timeouts.gyro
    flags = 0
    if attitude:
        flags |= M.ESTIMATOR_ATTITUDE
    if attitude and pos.xy_valid:
        flags |= M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_POS_HORIZ_REL
        if origin_known:
            flags |= M.ESTIMATOR_POS_HORIZ_ABS
    else:
        flags |= M.ESTIMATOR_CONST_POS_MODE
    if attitude and pos.z_valid:
        flags |= M.ESTIMATOR_VELOCITY_VERT | M.ESTIMATOR_POS_VERT_ABS
    if pos.gps_pos_rejected or pos.gps_vel_rejected:
        flags |= M.ESTIMATOR_GPS_GLITCH
    if accel_error(now_us, last, timeouts) or not timed_out(now_us, pos.bad_vert_accel_us, ACCEL_ERROR_HOLD_US):
        flags |= M.ESTIMATOR_ACCEL_ERROR
    return EstimatorStatus(now_us, flags, _ratio(pos.gps_vel_test_ratio), _ratio(pos.gps_pos_test_ratio),
                           _ratio(pos.baro_test_ratio), _ratio(att.mag_test_ratio), 0.0, 0.0,
                           pos.pos_horiz_accuracy_m, pos.pos_vert_accuracy_m)


def height_innovations_failing(now_us: int, pos: PositionEstimate) -> bool:
    """The barometer has been rejected by its innovation check for BARO_REJECT_REPORT_US or longer
    (the height estimate and the barometer disagree: one of them is wrong)."""
    return pos.baro_reject_since_us >= 0 and now_us - pos.baro_reject_since_us >= BARO_REJECT_REPORT_US


def accel_error(now_us: int, last: LastAccepted, timeouts: SensorTimeouts) -> bool:
    """The accelerometer is lost, or one of its samples was rejected within ACCEL_ERROR_HOLD_US."""
    return timeouts.accel or not timed_out(now_us, last.accel_rejected_us, ACCEL_ERROR_HOLD_US)


def sensor_health(now_us: int, att: AttitudeEstimate, pos: PositionEstimate, timeouts: SensorTimeouts,
                  last: LastAccepted) -> SensorHealth:
    """Healthy: the sensor delivers usable samples and its measurements pass their checks."""
    mag_ok = not timeouts.mag and not att.mag_test_ratio > 1.0
    gps_ok = not timeouts.gps and not (pos.gps_pos_rejected and pos.gps_vel_rejected)
    return SensorHealth(not timeouts.gyro, not accel_error(now_us, last, timeouts), mag_ok,
                        not timeouts.baro and not pos.baro_rejected, gps_ok, att.valid and not timeouts.gyro)


class EstimateAction(Enum):
    NONE = "none"
    ALTITUDE = "altitude hold"       # ALTCTL: height held, tilt from the sticks (or level)
    LAND = "land"                    # PX4's LAND: descend at MPC_LAND_SPEED on the height estimate
    DESCEND = "descend"              # PX4's Descend: level, a thrust below hover (no height known)


class ModeNeeds(NamedTuple):
    """What the flight mode flown needs from the estimator."""

    position: bool                   # POSCTL, auto modes, offboard position / velocity
    altitude: bool                   # ALTCTL and every mode that needs position
    manual: bool = False             # flown on the sticks (POSCTL): may fall back to ALTCTL, also on the sticks


class EstimateFailsafe(NamedTuple):
    action: EstimateAction
    reason: str                      # for the STATUSTEXT; "" with NONE


def estimate_failsafe(in_air: bool, needs: ModeNeeds, attitude_ok: bool, xy_ok: bool, z_ok: bool,
                      navl: int, manual_control: bool) -> EstimateFailsafe:
    """The fallback on a lost estimate (module docstring); ``navl``: COM_POSCTL_NAVL;
    ``manual_control``: a MANUAL_CONTROL signal is present (ALTCTL can run)."""
    if not in_air:
        return EstimateFailsafe(EstimateAction.NONE, "")
    if not attitude_ok:
        return EstimateFailsafe(EstimateAction.DESCEND, "attitude estimate lost")
    if needs.position and not xy_ok:
        if not z_ok:
            return EstimateFailsafe(EstimateAction.DESCEND, "position and height estimate lost")
        altitude_hold = needs.manual and navl == 0 and manual_control
        return EstimateFailsafe(EstimateAction.ALTITUDE if altitude_hold else EstimateAction.LAND,
                                "position estimate lost")
    if needs.altitude and not z_ok:
        return EstimateFailsafe(EstimateAction.DESCEND, "height estimate lost")
    return EstimateFailsafe(EstimateAction.NONE, "")
