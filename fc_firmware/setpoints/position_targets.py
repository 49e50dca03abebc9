"""Offboard trajectory setpoints from SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT (pure).

As PX4 reads them: a field whose ``type_mask`` bit is set is ignored (NaN in the setpoint: not
controlled); position, velocity and acceleration each come whole or not at all per axis, and
their horizontal components in pairs: x and y (lat and lon) both used or both ignored. PX4's
``PositionControl::_inputValid`` finds a half pair invalid (the offboard setpoint then fails);
here it is refused at intake, so nothing of it reaches the controller.

Frames. LOCAL_NED: local NED from the origin. LOCAL_OFFSET_NED: position relative to the
vehicle's position now. BODY_NED: velocity and acceleration in the heading frame (forward,
right, down: rotated by the vehicle's yaw), position in local NED. BODY_OFFSET_NED: position
relative to the vehicle in the heading frame. GLOBAL_INT (lat, lon degE7, alt AMSL),
GLOBAL_RELATIVE_ALT_INT (alt above home), GLOBAL_TERRAIN_ALT_INT is refused (no terrain).

Refused whole, with the reason (nothing of it reaches the controller): a used field not
finite, a half horizontal pair, a latitude / longitude out of range, nothing to control, the
force bit with an acceleration used (with every acceleration ignored the bit means nothing), an
unknown frame, a target beyond MAX_DISTANCE_M, a speed beyond MPC_XY_VEL_MAX /
MPC_Z_VEL_MAX_UP / _DN, an acceleration beyond MAX_ACCELERATION_M_S2, a yaw rate beyond
SP_YAWR_MAX.
"""
from __future__ import annotations

import math
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.control.position import Setpoint, State
from fc_firmware.parameters.params import ParamTable
from fc_firmware.setpoints.types import SetpointRejected

M = mavlink2
MAX_DISTANCE_M = 10_000.0
MAX_ACCELERATION_M_S2 = 20.0
NAN = math.nan

POS_IGNORE = (M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
              M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
VEL_IGNORE = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE, M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
              M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
ACC_IGNORE = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE, M.POSITION_TARGET_TYPEMASK_AY_IGNORE,
              M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
FORCE_SET = M.POSITION_TARGET_TYPEMASK_FORCE_SET
YAW_IGNORE = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
YAW_RATE_IGNORE = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                M.MAV_FRAME_BODY_OFFSET_NED)
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT)

Vec = tuple[float, float, float]


def _check_pair(mask: int, bits: tuple[int, int, int], what: str) -> None:
    """x and y of ``what`` both used or both ignored (PX4: horizontal setpoints come in pairs)."""
    if bool(mask & bits[0]) != bool(mask & bits[1]):
        used, ignored = ("x", "y") if mask & bits[1] else ("y", "x")
        raise SetpointRejected(f"position target: {what} {used} used but {ignored} ignored (type_mask "
                               f"{mask}): horizontal {what} needs both or neither")


def _masked(mask: int, bits: tuple[int, int, int], values: Vec, what: str) -> Vec:
    _check_pair(mask, bits, what)
    out = tuple(NAN if mask & b else float(v) for b, v in zip(bits, values))
    used = [v for b, v in zip(bits, out) if not mask & b]
    if not all(math.isfinite(v) for v in used):
        raise SetpointRejected(f"position target: {what} not finite")
    return out  # type: ignore[return-value]


def _heading_to_ned(v: Vec, yaw_rad: float) -> Vec:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def _common(m: Any, p: ParamTable, position: Vec, state: State, frame: int) -> Setpoint:
    mask = m.type_mask
    vel = _masked(mask, VEL_IGNORE, (m.vx, m.vy, m.vz), "velocity")
    acc = _masked(mask, ACC_IGNORE, (m.afx, m.afy, m.afz), "acceleration")
    if mask & FORCE_SET and not all(math.isnan(c) for c in acc):
        # the bit only says how afx..afz are read: with them ignored it means nothing (MAVProxy's
        # `velocity` sends type_mask 4039, the bit set with every acceleration ignored)
        raise SetpointRejected("position target: force setpoints are not supported")
    if frame == M.MAV_FRAME_BODY_NED or frame == M.MAV_FRAME_BODY_OFFSET_NED:
        vel, acc = _heading_to_ned(vel, state.yaw_rad), _heading_to_ned(acc, state.yaw_rad)
    yaw = NAN if mask & YAW_IGNORE else float(m.yaw)
    yaw_rate = NAN if mask & YAW_RATE_IGNORE else float(m.yaw_rate)
    if not (mask & YAW_IGNORE or math.isfinite(yaw)) or not (mask & YAW_RATE_IGNORE or math.isfinite(yaw_rate)):
        raise SetpointRejected("position target: yaw or yaw rate not finite")
    if all(math.isnan(c) for c in (*position, *vel, *acc)):
        raise SetpointRejected("position target: nothing to control (every position, velocity and "
                               "acceleration field ignored)")
    _check_limits(p, position, vel, acc, yaw_rate, state)
    return Setpoint(position, vel, acc, yaw, yaw_rate)


def _check_limits(p: ParamTable, pos: Vec, vel: Vec, acc: Vec, yaw_rate: float, state: State) -> None:
    finite = [c for c in pos if math.isfinite(c)]
    if finite and max(abs(c) for c in finite) > MAX_DISTANCE_M:
        raise SetpointRejected(f"position target: more than {MAX_DISTANCE_M:g} m from the origin")
    if math.isfinite(vel[0]) and math.isfinite(vel[1]) and math.hypot(vel[0], vel[1]) > p["MPC_XY_VEL_MAX"]:
        raise SetpointRejected(f"position target: horizontal speed {math.hypot(vel[0], vel[1]):.1f} m/s "
                               f"beyond MPC_XY_VEL_MAX {p['MPC_XY_VEL_MAX']:g}")
    if math.isfinite(vel[2]) and not -p["MPC_Z_VEL_MAX_UP"] <= vel[2] <= p["MPC_Z_VEL_MAX_DN"]:
        raise SetpointRejected(f"position target: vertical speed {vel[2]:.1f} m/s beyond MPC_Z_VEL_MAX_UP "
                               f"{p['MPC_Z_VEL_MAX_UP']:g} / _DN {p['MPC_Z_VEL_MAX_DN']:g}")
    if any(math.isfinite(c) and abs(c) > MAX_ACCELERATION_M_S2 for c in acc):
        raise SetpointRejected(f"position target: acceleration beyond {MAX_ACCELERATION_M_S2:g} m/s^2")
    if math.isfinite(yaw_rate) and abs(yaw_rate) > math.radians(p["SP_YAWR_MAX"]):
        raise SetpointRejected(f"position target: yaw rate {math.degrees(yaw_rate):.1f} deg/s beyond "
                               f"SP_YAWR_MAX {p['SP_YAWR_MAX']:g}")


def from_local_ned(m: Any, p: ParamTable, state: State) -> Setpoint:
    """A validated trajectory setpoint from SET_POSITION_TARGET_LOCAL_NED, or SetpointRejected."""
    frame = m.coordinate_frame
    if frame not in LOCAL_FRAMES:
        raise SetpointRejected(f"position target: frame {frame} not supported (LOCAL_NED 1, LOCAL_OFFSET_NED 7, "
                               "BODY_NED 8, BODY_OFFSET_NED 9)")
    pos = _masked(m.type_mask, POS_IGNORE, (m.x, m.y, m.z), "position")
    here = state.position_m
    if frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
        pos = (pos[0] + here[0], pos[1] + here[1], pos[2] + here[2])
    elif frame == M.MAV_FRAME_BODY_OFFSET_NED:
        d = _heading_to_ned(pos, state.yaw_rad)
        pos = (d[0] + here[0], d[1] + here[1], d[2] + here[2])
    return _common(m, p, pos, state, frame)


def from_global_int(m: Any, p: ParamTable, state: State,
                    to_local: Callable[[float, float, float], Vec | None], home_amsl_m: float | None) -> Setpoint:
    """A validated trajectory setpoint from SET_POSITION_TARGET_GLOBAL_INT, or SetpointRejected.

    ``to_local(lat_deg, lon_deg, alt_amsl_m)``: NED of a geographic point (NaN keeps the current)."""
    frame = m.coordinate_frame
    if frame not in GLOBAL_FRAMES:
        raise SetpointRejected(f"position target: frame {frame} not supported (GLOBAL_INT 5, "
                               "GLOBAL_RELATIVE_ALT_INT 6)")
    mask = m.type_mask
    _check_pair(mask, POS_IGNORE, "position")
    lat = NAN if mask & POS_IGNORE[0] else m.lat_int * 1e-7
    lon = NAN if mask & POS_IGNORE[1] else m.lon_int * 1e-7
    alt = NAN if mask & POS_IGNORE[2] else float(m.alt)
    if math.isfinite(lat) and not (abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise SetpointRejected(f"position target: lat {lat:.7f} / lon {lon:.7f} deg outside [-90, 90] / [-180, 180]")
    if not math.isfinite(alt) and not mask & POS_IGNORE[2]:
        raise SetpointRejected("position target: altitude not finite")
    if frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT) and math.isfinite(alt):
        if home_amsl_m is None:
            raise SetpointRejected("position target: no home for a relative altitude")
        alt += home_amsl_m
    local = to_local(lat, lon, alt)
    if local is None:
        raise SetpointRejected("position target: no position yet")
    pos = tuple(NAN if math.isnan(c) else v for c, v in zip((lat, lon, alt), local))
    return _common(m, p, pos, state, frame)  # type: ignore[arg-type]
