"""Setpoint validation and mapping, parameter encoding (pure)."""
import math
import struct

import pytest
from hypothesis import given, strategies as st
from pymavlink.dialects.v20 import common as M

from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.mavlink.param_service import decode_param, encode_param
from simlink.rotation import euler_to_quat, quat_to_euler
from fc_firmware.setpoints.attitude_targets import from_attitude_target, from_manual_control
from fc_firmware.setpoints.types import SetpointRejected, SetpointStream, TiltSetpoint

P = make_param_table()


def sat(q=(1.0, 0.0, 0.0, 0.0), yaw_rate=0.0, thrust=0.5, mask=0b011):
    return M.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), 0.0, 0.0, yaw_rate, thrust)


def test_attitude_target_maps_quaternion_yaw_rate_and_thrust():
    sp = from_attitude_target(sat(euler_to_quat(0.1, -0.2, 1.3), 0.3, 0.75), TiltSetpoint(), P)
    assert sp.roll_rad == pytest.approx(0.1) and sp.pitch_rad == pytest.approx(-0.2)
    assert sp.yaw_rate_rad_s == pytest.approx(0.3)
    assert sp.climb_m_s == pytest.approx(0.5 * P["SP_CLIMB_MAX"])


def test_type_mask_is_honoured():
    last = TiltSetpoint(0.05, 0.07, 0.0, 0.0)
    mask = (M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
            | M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)
    sp = from_attitude_target(sat((math.nan,) * 4, math.nan, math.nan, mask), last, P)   # ignored fields unchecked
    assert (sp.roll_rad, sp.pitch_rad, sp.yaw_rate_rad_s, sp.climb_m_s) == (0.05, 0.07, 0.0, 0.0)


ANY = st.floats(allow_nan=True, allow_infinity=True)


@st.composite
def unit_quaternions(draw, tilt_max_deg=None):
    """Unit quaternions from Euler angles (roll and pitch within ``tilt_max_deg`` if given)."""
    lim = math.radians(tilt_max_deg) if tilt_max_deg is not None else math.pi
    roll, pitch = (draw(st.floats(-lim, lim)) for _ in range(2))
    yaw = draw(st.floats(-math.pi, math.pi))
    return euler_to_quat(roll, min(max(pitch, -1.5), 1.5), yaw)


@given(unit_quaternions(P["SP_TILT_MAX"] - 0.01), st.floats(-1.5, 1.5), st.floats(0.0, 1.0))
def test_valid_attitude_targets_are_accepted_as_sent(q, yaw_rate, thrust):
    """Every unit quaternion within the tilt limit, with yaw rate and thrust in range, is accepted
    and mapped exactly (roll, pitch of eq. 13; climb linear in thrust)."""
    sp = from_attitude_target(sat(q, yaw_rate, thrust), TiltSetpoint(), P)
    roll, pitch, _ = quat_to_euler(*q)
    assert sp.roll_rad == pytest.approx(roll, abs=1e-12) and sp.pitch_rad == pytest.approx(pitch, abs=1e-12)
    assert sp.yaw_rate_rad_s == yaw_rate
    assert sp.climb_m_s == pytest.approx((thrust - 0.5) * 2.0 * P["SP_CLIMB_MAX"])


@given(st.one_of(st.tuples(ANY, ANY, ANY, ANY), unit_quaternions()), ANY, ANY)
def test_invalid_attitude_targets_are_rejected_and_anything_accepted_is_in_range(q, yaw_rate, thrust):
    """Whatever arrives: rejected with a reason, or accepted finite and within every limit; the
    reason matches what is wrong."""
    norm_ok = all(map(math.isfinite, q)) and abs(math.sqrt(sum(c * c for c in q)) - 1.0) <= 1e-3
    try:
        sp = from_attitude_target(sat(q, yaw_rate, thrust), TiltSetpoint(), P)
    except SetpointRejected as exc:
        if not norm_ok:
            assert "quaternion" in str(exc)
        return
    assert norm_ok and math.isfinite(yaw_rate) and 0.0 <= thrust <= 1.0
    tilt = math.radians(P["SP_TILT_MAX"])
    assert all(math.isfinite(v) for v in (sp.roll_rad, sp.pitch_rad, sp.yaw_rate_rad_s, sp.climb_m_s))
    assert abs(sp.roll_rad) <= tilt + 1e-9 and abs(sp.pitch_rad) <= tilt + 1e-9
    assert abs(sp.yaw_rate_rad_s) <= math.radians(P["SP_YAWR_MAX"]) and abs(sp.climb_m_s) <= P["SP_CLIMB_MAX"]


def test_manual_control_sticks():
    m = M.MAVLink_manual_control_message(1, 1000, -400, 1000, 0, 0)
    sp = from_manual_control(m, P)
    assert sp.pitch_rad == pytest.approx(-math.radians(P["SP_MAN_TILT"]))       # stick forward: nose down
    assert sp.roll_rad == pytest.approx(-0.4 * math.radians(P["SP_MAN_TILT"]))
    assert sp.climb_m_s == pytest.approx(P["SP_CLIMB_MAX"])
    with pytest.raises(SetpointRejected, match="x = 1500"):
        from_manual_control(M.MAVLink_manual_control_message(1, 1500, 0, 500, 0, 0), P)


def test_stream_loss_is_reported_once_and_levels():
    s = SetpointStream()
    s.accept(TiltSetpoint(0.1, 0.0, 0.0, 0.3), 1_000_000, "x")
    assert not s.check_loss(1_900_000, 1.0)
    assert s.check_loss(2_000_001, 1.0)
    assert s.setpoint == TiltSetpoint() and not s.check_loss(3_000_000, 1.0)


@pytest.mark.parametrize("value", [0, 1, 3, -7, 100000])
def test_integer_params_are_bytewise(value):
    raw, ptype = encode_param(value, True)
    assert ptype == M.MAV_PARAM_TYPE_INT32
    assert struct.pack("<f", raw) == struct.pack("<i", value)
    assert decode_param(raw, ptype) == value
    assert encode_param(0.25, False) == (0.25, M.MAV_PARAM_TYPE_REAL32)


def test_thrust_means_a_climb_rate_or_px4_s_collective_thrust_by_parameter():
    p = make_param_table()
    assert from_attitude_target(sat(thrust=0.75), TiltSetpoint(), p) == TiltSetpoint(climb_m_s=0.5 * p["SP_CLIMB_MAX"])
    p.set("SP_THR_MODE", 1)
    sp = from_attitude_target(sat(thrust=0.5), TiltSetpoint(), p)
    assert sp.thrust_n == 0.5 * p["HGT_U1_MAX"] and sp.climb_m_s == 0.0
