"""Offboard position targets at intake, as a GCS sends them (packed and decoded MAVLink to the
firmware's protocol, synthetic simulation time): a horizontal pair half set is refused whole
(PX4's PositionControl::_inputValid: x and y come in pairs), counted, reported rate-limited and
no proof of life; the whole pair is accepted and flies."""
import math

import pytest
from pymavlink.dialects.v20 import common as M

from fc_firmware.commander.commander import MODE_OFFBOARD, MODE_STABILIZED
from fc_firmware.vehicle.inner_loop import Sample
from mission_gcs import HOME, Gcs, texts, vehicle
from simlink.geo import to_global

T = M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE, M.POSITION_TARGET_TYPEMASK_Z_IGNORE
V = M.POSITION_TARGET_TYPEMASK_VX_IGNORE, M.POSITION_TARGET_TYPEMASK_VY_IGNORE, M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
A = M.POSITION_TARGET_TYPEMASK_AX_IGNORE, M.POSITION_TARGET_TYPEMASK_AY_IGNORE, M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
YAW = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
NO_VEL, NO_ACC, NO_POS = sum(V), sum(A), sum(T)


def local(mask: int, x=20.0, y=0.0, z=-2.0, vx=1.0, vy=0.0, vz=0.0, ax=0.5, ay=0.0, az=0.0):
    return M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, x, y, z,
                                                           vx, vy, vz, ax, ay, az, 0.0, 0.0)


def global_int(mask: int):
    p = to_global(HOME, 20.0, 0.0, 0.0)
    return M.MAVLink_set_position_target_global_int_message(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
                                                            round(p.lat_deg * 1e7), round(p.lon_deg * 1e7), 2.0,
                                                            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def flying() -> Gcs:
    """A GCS on a vehicle armed in the air (VEH_ARM_START) at the origin, in STABILIZED."""
    g = vehicle(VEH_ARM_START=1)
    gcs = Gcs(g)
    gcs.now_us = 10_000
    return gcs


def set_offboard(gcs: Gcs) -> int:
    replies = gcs.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                                      M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0))
    return [r.result for r in replies if r.get_type() == "COMMAND_ACK"][0]


HALF = [
    pytest.param(local(M.POSITION_TARGET_TYPEMASK_Y_IGNORE | NO_VEL | NO_ACC | YAW), "position x used but y ignored",
                 id="position-x-only"),
    pytest.param(local(M.POSITION_TARGET_TYPEMASK_X_IGNORE | NO_VEL | NO_ACC | YAW), "position y used but x ignored",
                 id="position-y-only"),
    pytest.param(local(NO_POS | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | NO_ACC | YAW), "velocity x used but y ignored",
                 id="velocity-x-only"),
    pytest.param(local(NO_POS | NO_VEL | M.POSITION_TARGET_TYPEMASK_AX_IGNORE | YAW),
                 "acceleration y used but x ignored", id="acceleration-y-only"),
    pytest.param(global_int(M.POSITION_TARGET_TYPEMASK_Y_IGNORE | NO_VEL | NO_ACC | YAW),
                 "position x used but y ignored", id="global-lat-only"),
]


@pytest.mark.parametrize("msg, why", HALF)
def test_a_half_horizontal_pair_is_refused_and_changes_nothing(msg, why):
    gcs = flying()
    g = gcs.g
    before = g.commander.offboard.setpoint
    replies = gcs.send(msg)
    said = texts(replies)
    assert len(said) == 1 and why in said[0]
    assert g.counters.rejected_setpoints == 1 and g.commander.offboard.rejected == 1
    assert g.commander.offboard.accepted == 0 and g.commander.offboard.setpoint is before
    assert set_offboard(gcs) == M.MAV_RESULT_TEMPORARILY_REJECTED          # no proof of life
    assert g.commander.nav_mode == MODE_STABILIZED


def test_half_pairs_are_reported_once_a_second_and_every_one_counted():
    gcs = flying()
    msg = HALF[0].values[0]
    seen = []
    for k in range(20):                    # 20 a second
        gcs.now_us = 10_000 + k * 50_000
        seen += texts(gcs.send(msg))
    assert len(seen) == 1 and gcs.g.counters.rejected_setpoints == 20


@pytest.mark.parametrize("msg", [
    pytest.param(local(NO_VEL | NO_ACC | YAW), id="position"),
    pytest.param(local(NO_POS | NO_ACC | YAW), id="velocity"),
    pytest.param(local(NO_POS | NO_VEL | YAW), id="acceleration"),
    pytest.param(global_int(NO_VEL | NO_ACC | YAW), id="global"),
])
def test_the_whole_pair_is_accepted_and_flown_smoothly(msg):
    """The full target switches to OFFBOARD and its first iterations tilt gently (the trajectory's
    jerk limit), where a half pair skipped the smoothing and pitched ~27 deg at once."""
    gcs = flying()
    g = gcs.g
    assert gcs.send(msg) == [] and g.commander.offboard.accepted == 1
    assert set_offboard(gcs) == M.MAV_RESULT_ACCEPTED and g.commander.nav_mode == MODE_OFFBOARD
    ap, period_us = g.ap, g.ap.params["VEH_PERIOD_US"]
    pitches = []
    for k in range(1, 6):
        t = gcs.now_us + k * period_us
        gcs.now_us = t
        gcs.send(msg)                                       # the stream keeps coming
        out = ap.step(Sample(t, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))
        pitches.append(out.control.pitch_ref_rad)
    assert all(math.isfinite(p) and abs(math.degrees(p)) < 5.0 for p in pitches)
