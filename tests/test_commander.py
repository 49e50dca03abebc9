"""Commander: modes, failsafes and the CRITICAL state on synthetic simulation time (pure)."""
import pytest

from fc_firmware.commander import (MODE_HOLD, MODE_OFFBOARD, MODE_STABILIZED, Commander, mode_key,
                                   px4_custom_mode)
from fc_firmware.param_table import make_param_table
from fc_firmware.setpoints import TiltSetpoint

S = 1_000_000     # us
TILT = TiltSetpoint(roll_rad=0.1)


def commander(**params) -> Commander:
    p = make_param_table()
    p.update(params)
    return Commander(p)


def offboard_flight(c: Commander, until_us: int, step_us: int = 10_000, armed: bool = True) -> None:
    """Setpoints every iteration up to ``until_us``, in OFFBOARD."""
    for t in range(0, until_us, step_us):
        c.offboard.accept(TILT, t, "test")
        if t == 0:
            assert c.request_mode(MODE_OFFBOARD, t).accepted
        assert c.update(t, armed) == TILT


def test_px4_mode_encoding():
    assert px4_custom_mode(MODE_OFFBOARD) == 6 << 16
    assert px4_custom_mode(MODE_HOLD) == 4 << 16 | 3 << 24
    assert mode_key(4, 3) == MODE_HOLD and mode_key(7, 5) == MODE_STABILIZED


def test_offboard_needs_a_fresh_stream_and_unknown_modes_are_refused():
    c = commander()
    assert c.request_mode(MODE_OFFBOARD, 0) == (False, "offboard: no setpoint stream")
    assert not c.request_mode(mode_key(4, 4), 0).accepted             # AUTO.MISSION: not supported
    c.offboard.accept(TILT, 0, "test")
    assert not c.request_mode(MODE_OFFBOARD, round(1.5 * S)).accepted  # older than SP_LOSS_T = 1 s
    assert c.request_mode(MODE_OFFBOARD, S // 2).accepted and c.nav_mode == MODE_OFFBOARD


def test_offboard_loss_holds_at_the_timeout_and_is_critical_until_disarmed():
    c = commander(SP_LOSS_T=0.5)
    offboard_flight(c, S)
    last = S - 10_000
    assert c.update(last + S // 2, True) == TILT                      # exactly at the timeout: still fresh
    assert c.nav_mode == MODE_OFFBOARD and not c.critical(True, True, False)
    assert c.update(last + S // 2 + 10_000, True) == TiltSetpoint()   # one iteration later: HOLD
    assert c.nav_mode == MODE_HOLD and c.critical(True, True, False)
    assert [n.text for n in c.take_notices()][-1].startswith("setpoint stream lost for 0.5 s")
    c.update(2 * S, False)                                            # disarmed
    assert not c.critical(False, True, False)
    c.update(3 * S, True)                                             # re-armed: nothing fails now
    assert not c.critical(True, True, False) and c.nav_mode == MODE_HOLD


def test_an_operator_mode_change_ends_the_failsafe():
    c = commander()
    offboard_flight(c, S)
    c.update(3 * S, True)
    assert c.critical(True, True, False)
    assert c.request_mode(MODE_STABILIZED, 3 * S).accepted
    assert not c.critical(True, True, False)


def test_stick_loss_levels_and_ends_when_sticks_return():
    c = commander()
    c.sticks.accept(TILT, 0, "test")
    assert c.update(10_000, True) == TILT
    assert c.update(S + 20_000, True) == TiltSetpoint() and c.critical(True, True, False)
    c.sticks.accept(TILT, S + 30_000, "test")
    assert c.update(S + 30_000, True) == TILT and not c.critical(True, True, False)


@pytest.mark.parametrize("action, mode_after", [(0, MODE_STABILIZED), (1, MODE_HOLD)])
def test_gcs_heartbeat_loss_reports_and_holds_by_parameter(action, mode_after):
    c = commander(GCS_HB_LOSS_T=2.0, GCS_LOSS_ACT=action)
    c.update(0, True)
    assert not c.gcs_lost                                             # no GCS heard yet: nothing to lose
    c.gcs_heartbeat(S)
    c.update(3 * S, True)
    assert not c.gcs_lost                                             # 2 s silent: not yet
    c.update(3 * S + 1, True)
    assert c.gcs_lost and c.nav_mode == mode_after
    assert c.critical(True, True, False) == bool(action)
    c.gcs_heartbeat(4 * S)
    assert not c.gcs_lost and not c.critical(True, True, False)
    assert [n.text for n in c.take_notices()][-1] == "GCS link regained"


def test_critical_reflects_plant_and_fallback_only_while_armed():
    c = commander()
    assert c.critical(True, False, False) and c.critical(True, True, True)
    assert not c.critical(False, False, True) and not c.critical(True, True, False)
