"""Commander: arming, modes, failsafes and the CRITICAL state on synthetic simulation time (pure)."""
import pytest

from fc_firmware.commander.commander import (MODE_ALTCTL, MODE_HOLD, MODE_LAND, MODE_OFFBOARD, MODE_POSCTL, MODE_RTL, MODE_STABILIZED,
                                   MODE_TAKEOFF, Commander, Situation, mode_key, mode_of_custom, px4_custom_mode)
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.setpoints.types import TiltSetpoint

S = 1_000_000     # us
T = 10_000
TILT = TiltSetpoint(roll_rad=0.1)
FLYING = Situation(armed=True, landed=False, plant_ok=True)
ON_GROUND = Situation(armed=True, landed=True, plant_ok=True)
DISARMED = Situation(armed=False, landed=True, plant_ok=True)


def commander(**params) -> Commander:
    p = make_param_table()
    p.update(params)
    return Commander(p)


def offboard_flight(c: Commander, until_us: int) -> None:
    """Setpoints every iteration up to ``until_us``, in OFFBOARD, flying."""
    for t in range(0, until_us, T):
        c.offboard.accept(TILT, t, "test")
        if t == 0:
            assert c.request_mode(MODE_OFFBOARD, t, FLYING).accepted
        c.update(t, FLYING)


def texts(c: Commander) -> list[str]:
    return [n.text for n in c.take_notices()]


def test_px4_mode_encoding():
    assert px4_custom_mode(MODE_OFFBOARD) == 6 << 16
    assert px4_custom_mode(MODE_HOLD) == 4 << 16 | 3 << 24
    assert mode_key(4, 3) == MODE_HOLD and mode_key(7, 5) == MODE_STABILIZED
    for mode in (MODE_TAKEOFF, MODE_LAND, MODE_RTL, MODE_POSCTL):
        assert mode_of_custom(px4_custom_mode(mode)) == mode


def test_offboard_needs_a_fresh_stream_and_unknown_modes_are_refused():
    c = commander()
    assert c.request_mode(MODE_OFFBOARD, 0, FLYING) == (False, "OFFBOARD: no setpoint stream")
    assert c.request_mode(mode_key(4, 4), 0, FLYING) == (False, "AUTO.MISSION: no feasible mission stored")
    assert c.request_mode(mode_key(4, 7), 0, FLYING) == (False, "unsupported mode")     # AUTO.FOLLOW_TARGET
    c.offboard.accept(TILT, 0, "test")
    assert not c.request_mode(MODE_OFFBOARD, round(1.5 * S), FLYING).accepted  # older than SP_LOSS_T = 1 s
    assert c.request_mode(MODE_OFFBOARD, S // 2, FLYING).accepted and c.nav_mode == MODE_OFFBOARD


def test_arming_needs_plant_and_ground_and_disarm_in_the_air_needs_force():
    c = commander()
    assert c.may_arm(Situation(False, True, False)) == (False, "arm: no plant samples")
    assert c.may_arm(Situation(False, False, True)) == (False, "arm: not on the ground")
    assert c.may_arm(Situation(False, True, True, battery_warning=2)).reason == "arm: battery critical"
    assert c.may_arm(DISARMED).accepted
    # the onboard estimate (EST_SOURCE 1) must have an attitude and a height (PX4's preflight checks)
    assert c.may_arm(DISARMED._replace(attitude_valid=False)) == (False, "arm: no attitude estimate")
    assert c.may_arm(DISARMED._replace(z_valid=False)) == (False, "arm: no height estimate")
    assert c.may_arm(DISARMED._replace(xy_valid=False)).accepted          # position: only the position modes need it
    assert not c.may_disarm(FLYING, force=False).accepted
    assert c.may_disarm(FLYING, force=True).accepted and c.may_disarm(ON_GROUND, force=False).accepted
    assert c.request_mode(MODE_TAKEOFF, 0, DISARMED) == (False, "AUTO.TAKEOFF: disarmed")
    assert not c.request_mode(MODE_LAND, 0, ON_GROUND).accepted


@pytest.mark.parametrize("took_off, param, wait_s", [(False, "COM_DISARM_PRFLT", 10.0), (True, "COM_DISARM_LAND", 2.0)])
def test_auto_disarm_after_the_parameter_s_time_on_the_ground(took_off, param, wait_s):
    c = commander()
    assert make_param_table()[param] == wait_s
    c.update(0, ON_GROUND)                        # armed at 0
    t = 0
    if took_off:
        for t in range(T, 5 * S, T):
            c.update(t, FLYING)
        t += T
        c.update(t, ON_GROUND)                    # touchdown
    since = t                                     # landed (or armed) since
    while not c.take_disarm():
        t += T
        c.update(t, ON_GROUND)
        assert t - since <= wait_s * S, "no auto-disarm"
    assert t - since == round(wait_s * S)


def test_offboard_loss_holds_then_lands_and_is_critical_until_disarmed():
    c = commander(SP_LOSS_T=0.5, COM_OF_HOLD_T=2.0)
    offboard_flight(c, S)
    last = S - T
    c.update(last + S // 2, FLYING)                        # exactly at the timeout: still fresh
    assert c.nav_mode == MODE_OFFBOARD and not c.critical(True, True, False)
    lost = last + S // 2 + T
    c.update(lost, FLYING)                                 # one iteration later: HOLD
    assert c.nav_mode == MODE_HOLD and c.critical(True, True, False)
    assert texts(c)[-2].startswith("setpoint stream lost for 0.5 s: failsafe HOLD")
    c.update(lost + 2 * S - T, FLYING)
    assert c.nav_mode == MODE_HOLD
    c.update(lost + 2 * S, FLYING)                         # COM_OF_HOLD_T later: LAND
    assert c.nav_mode == MODE_LAND and c.critical(True, True, False)
    c.update(lost + 3 * S, DISARMED)
    assert not c.critical(False, True, False)
    c.update(lost + 4 * S, ON_GROUND)                      # re-armed: nothing fails now
    assert not c.critical(True, True, False)


@pytest.mark.parametrize("action, mode", [(1, MODE_HOLD), (2, MODE_LAND), (3, MODE_RTL)])
def test_offboard_loss_action_by_parameter(action, mode):
    c = commander(COM_OBL_ACT=action)
    offboard_flight(c, S)
    c.update(3 * S, FLYING)
    assert c.nav_mode == mode and c.failsafe == "offboard"


def test_an_operator_mode_change_ends_the_failsafe():
    c = commander()
    offboard_flight(c, S)
    c.update(3 * S, FLYING)
    assert c.critical(True, True, False)
    assert c.request_mode(MODE_STABILIZED, 3 * S, FLYING).accepted
    assert not c.critical(True, True, False)


def test_stick_loss_is_critical_until_sticks_return():
    c = commander()
    c.sticks.accept(TILT, 0, "test")
    c.update(T, FLYING)
    c.update(S + 2 * T, FLYING)
    assert c.critical(True, True, False) and c.sticks.setpoint == TiltSetpoint()
    c.sticks.accept(TILT, S + 3 * T, "test")
    c.update(S + 3 * T, FLYING)
    assert not c.critical(True, True, False)


@pytest.mark.parametrize("action, mode_after", [(0, MODE_STABILIZED), (1, MODE_HOLD), (2, MODE_RTL), (3, MODE_LAND)])
def test_gcs_heartbeat_loss_reports_and_acts_by_parameter(action, mode_after):
    c = commander(GCS_HB_LOSS_T=2.0, GCS_LOSS_ACT=action)
    c.update(0, FLYING)
    assert not c.gcs_lost                                  # no GCS heard yet: nothing to lose
    c.gcs_heartbeat(S)
    c.update(3 * S, FLYING)
    assert not c.gcs_lost                                  # 2 s silent: not yet
    c.update(3 * S + 1, FLYING)
    assert c.gcs_lost and c.nav_mode == mode_after
    assert c.critical(True, True, False) == bool(action)
    c.gcs_heartbeat(4 * S)
    assert not c.gcs_lost and not c.critical(True, True, False)
    assert texts(c)[-1] == "GCS link regained"


@pytest.mark.parametrize("action, at_critical, at_emergency", [(0, MODE_STABILIZED, MODE_STABILIZED),
                                                               (1, MODE_RTL, MODE_RTL), (2, MODE_LAND, MODE_LAND),
                                                               (3, MODE_RTL, MODE_LAND)])
def test_battery_failsafe_by_parameter(action, at_critical, at_emergency):
    c = commander(COM_LOW_BAT_ACT=action)
    c.update(0, Situation(True, False, True, battery_warning=1))
    assert c.nav_mode == MODE_STABILIZED and texts(c)[-1] == "battery low"
    c.update(T, Situation(True, False, True, battery_warning=2))
    assert c.nav_mode == at_critical
    c.update(2 * T, Situation(True, False, True, battery_warning=3))
    assert c.nav_mode == at_emergency
    assert c.critical(True, True, False) == (action != 0)


def test_takeoff_done_holds():
    c = commander()
    assert c.request_mode(MODE_TAKEOFF, 0, ON_GROUND).accepted
    c.takeoff_done(FLYING)
    assert c.nav_mode == MODE_HOLD


def test_critical_reflects_plant_and_fallback_only_while_armed():
    c = commander()
    assert c.critical(True, False, False) and c.critical(True, True, True)
    assert not c.critical(False, False, True) and not c.critical(True, True, False)


@pytest.mark.parametrize("mode, sticks, navl, fallback", [
    (MODE_HOLD, True, 0, MODE_LAND),          # an auto mode never falls back to ALTCTL (PX4: RTL -> Land)
    (MODE_TAKEOFF, False, 0, MODE_LAND),
    (MODE_POSCTL, True, 0, MODE_ALTCTL),      # the operator in POSCTL flies on in ALTCTL ...
    (MODE_POSCTL, False, 0, MODE_LAND),       # ... only with sticks (ALTCTL needs them)
    (MODE_POSCTL, True, 1, MODE_LAND),
    (MODE_LAND, False, 0, MODE_LAND),         # LAND lands without a horizontal position: it stays
])
def test_the_position_lost_in_the_air_falls_back_as_pxs_mode_fallback(mode, sticks, navl, fallback):
    c = commander(COM_POSCTL_NAVL=navl)
    if sticks:
        c.sticks.accept(TiltSetpoint(), 0, "test")
    c.update(0, FLYING)
    assert c.request_mode(mode, 0, FLYING).accepted
    take_before = c.epoch
    c.update(T, FLYING._replace(xy_valid=False))
    assert c.nav_mode == fallback
    assert (c.failsafe == "estimate") == (fallback != mode) and (c.epoch > take_before) == (fallback != mode)
