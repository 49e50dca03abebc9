"""The commander's mode gate, checked on every state, every request and every source.

The gate's table (fc_firmware.commander.transitions.RULES, shown in docs/mavlink.md) is checked here not by
example but exhaustively: every combination of the gate's flags, every mode (and an unknown one),
every source, with and without a goto and its target inside or outside the fence, against the
flight-safety properties the table must have, written independently of it.
"""
from __future__ import annotations

import itertools

import pytest

from fc_firmware.commander import transitions as tr
from fc_firmware.commander.modes import (MODE_ALTCTL, MODE_DESCEND, MODE_FOLLOW, MODE_HOLD, MODE_LAND, MODE_MISSION, MODE_NAMES_PX4,
                               MODE_OFFBOARD, MODE_ORBIT, MODE_POSCTL, MODE_RTL, MODE_STABILIZED, MODE_TAKEOFF)
from fc_firmware.commander.transitions import Request, Source, State
from gcs_tools import docgen

UNKNOWN_MODE = 5                     # PX4's main mode 5 (ACRO) is not flown here
MODES = (*MODE_NAMES_PX4, UNKNOWN_MODE)
NEEDS_XY = {MODE_POSCTL, MODE_TAKEOFF, MODE_HOLD, MODE_MISSION, MODE_RTL, MODE_ORBIT,
            MODE_FOLLOW}   # fly or hold a horizontal position


def every_state():
    for flags in itertools.product((False, True), repeat=len(State._fields)):
        yield State(*flags)


def every_request():
    for mode, source, goto, inside in itertools.product(MODES, Source, (False, True), (False, True)):
        if inside and not goto:
            continue                   # the target's flag means something only with a goto
        yield Request(mode, source, goto, inside)


CASES = [(s, r, tr.decide(r, s)) for s in every_state() for r in every_request()]


def test_every_combination_is_decided():
    assert len(CASES) == 2 ** len(State._fields) * len(MODES) * len(Source) * 3
    for s, r, d in CASES:
        assert d.accepted in (True, False)
        assert d.accepted or d.reason, (s, r)
        if d.accepted:
            assert d.mode in MODE_NAMES_PX4, (s, r, d)


def test_unknown_modes_are_refused():
    for s, r, d in CASES:
        if r.mode == UNKNOWN_MODE:
            assert d == (False, UNKNOWN_MODE, "unsupported mode")


def test_an_accepted_mode_has_what_it_needs():
    for s, r, d in CASES:
        if not d.accepted:
            continue
        idles = s.armed and s.landed and r.source is Source.FAILSAFE and d.mode == MODE_HOLD
        if d.mode in NEEDS_XY and not idles:        # a failsafe's HOLD on the ground only idles the rotors
            assert s.xy_valid, (s, r, d)
        if d.mode == MODE_ALTCTL:
            assert s.z_valid, (s, r, d)
        if d.mode != MODE_DESCEND and s.armed and not s.landed and r.source is Source.FAILSAFE:
            assert s.z_valid, (s, r, d)              # a failsafe in the air flies on a height only if there is one
        if d.mode == MODE_DESCEND and r.source is not Source.FAILSAFE:
            assert s.armed and not s.landed and not s.z_valid, (s, r, d)   # a fallback only
        if d.mode == MODE_TAKEOFF:
            assert s.armed, (s, r, d)
        if r.source is not Source.FAILSAFE:
            if d.mode == MODE_OFFBOARD:
                assert s.offboard_fresh, (s, r, d)
            if d.mode == MODE_MISSION:
                assert s.mission_ok, (s, r, d)


def test_nothing_but_the_operator_takes_off_from_the_ground():
    """On the ground (armed, landed) neither a failsafe nor the navigator starts a mode that climbs."""
    for s, r, d in CASES:
        if s.armed and s.landed and d.accepted and r.source is not Source.OPERATOR:
            assert d.mode not in (MODE_TAKEOFF, MODE_RTL, MODE_MISSION, MODE_POSCTL, MODE_ALTCTL), (s, r, d)
        if s.armed and s.landed and d.accepted and r.source is Source.FAILSAFE:
            assert d.mode == MODE_HOLD, (s, r, d)


def test_landing_again_after_landing_is_refused():
    for s, r, d in CASES:
        if s.armed and s.landed and r.mode in (MODE_LAND, MODE_RTL) and r.source is not Source.FAILSAFE:
            assert not d.accepted, (s, r, d)


def test_failsafes_act_only_while_armed():
    for s, r, d in CASES:
        if r.source is Source.FAILSAFE and not s.armed:
            assert not d.accepted, (s, r, d)


def test_a_failsafe_in_the_air_always_acts():
    """A failsafe's mode (HOLD, RTL, LAND, ALTCTL, STABILIZED, DESCEND) is never refused in the air:
    it may only be replaced by a safer one the estimates allow: LAND without a position, DESCEND
    without a height (PX4's fallback chain ends in Descend)."""
    for s, r, d in CASES:
        if (r.source is Source.FAILSAFE and s.armed and not s.landed and not r.goto
                and r.mode in (MODE_HOLD, MODE_RTL, MODE_LAND, MODE_ALTCTL, MODE_STABILIZED, MODE_DESCEND)):
            assert d.accepted, (s, r, d)
            if not s.z_valid:
                assert d.mode == MODE_DESCEND, (s, r, d)
            elif not s.xy_valid and r.mode in (MODE_HOLD, MODE_RTL):
                assert d.mode == MODE_LAND, (s, r, d)


def test_land_is_always_possible_in_the_air():
    """PX4 descends without horizontal control: no estimate or fence flag refuses LAND in the air;
    without a height it is DESCEND (PX4's Land cannot run without an altitude: Descend)."""
    for s, r, d in CASES:
        if r.mode == MODE_LAND and s.armed and not s.landed:
            if s.z_valid:
                assert d == (True, MODE_LAND, ""), (s, r, d)
            else:
                assert d.accepted and d.mode == MODE_DESCEND and "no height estimate" in d.reason, (s, r, d)


def test_descend_is_a_fallback_only():
    """Nobody but a failsafe or a LAND without a height enters DESCEND: asked for, it is refused
    unless the vehicle flies without a height (then it is what LAND gives)."""
    for s, r, d in CASES:
        if r.mode == MODE_DESCEND and r.source is not Source.FAILSAFE:
            assert d.accepted == (s.armed and not s.landed and not s.z_valid), (s, r, d)


def test_rtl_without_a_position_lands():
    for s, r, d in CASES:
        if r.mode == MODE_RTL and s.armed and not s.landed and not s.xy_valid:
            assert d.accepted and d.mode == (MODE_LAND if s.z_valid else MODE_DESCEND), (s, r, d)
            assert "no position estimate" in d.reason or "no height estimate" in d.reason, (s, r, d)


def test_a_goto_needs_the_air_and_a_target_inside_the_fence():
    for s, r, d in CASES:
        if r.goto and r.mode == MODE_HOLD and r.source is not Source.FAILSAFE:
            assert d.accepted == (s.armed and not s.landed and r.target_inside_fence and s.xy_valid), (s, r, d)


def test_orbit_and_follow_need_the_air_and_an_orbit_a_circle_inside_the_fence():
    for s, r, d in CASES:
        if r.mode in (MODE_ORBIT, MODE_FOLLOW) and r.source is not Source.FAILSAFE:
            inside = r.target_inside_fence or not r.goto or r.mode == MODE_FOLLOW
            assert d.accepted == (s.armed and not s.landed and s.xy_valid and inside), (s, r, d)


def test_the_operator_may_always_take_stabilized():
    for s, r, d in CASES:
        if r.mode == MODE_STABILIZED and r.source is Source.OPERATOR:
            assert d == (True, MODE_STABILIZED, "")


def test_every_rule_decides_something():
    """No dead row: each rule of the table is the first to match in at least one case."""
    used = set()
    for s, r, _ in CASES:
        for k, rule in enumerate(tr.RULES):
            if r.mode in rule.modes and r.source in rule.sources and rule.holds(s, r):
                used.add(k)
                break
    assert used == set(range(len(tr.RULES)))


@pytest.mark.parametrize("mode", sorted(MODE_NAMES_PX4))
def test_arming_needs_the_selected_mode_available(mode):
    """PX4's arming check of the selected mode, on the ground, disarmed."""
    for s in every_state():
        if s.armed or not s.landed:
            continue
        d = tr.available(mode, s)
        just_armed = s._replace(armed=True)
        assert d.accepted == tr.decide(Request(mode, Source.OPERATOR), just_armed).accepted
        if mode in (MODE_LAND, MODE_RTL):
            assert not d.accepted          # armed on the ground, RTL would climb away and LAND do nothing


def test_the_docs_show_the_table():
    text = docgen.DOC.read_text()
    assert docgen.transition_table() in text
    for rule in tr.RULES:
        assert rule.why in text and rule.condition in text


def test_arming_in_rtl_then_streaming_offboard_does_not_take_off_unasked():
    """Found by the stateful test (10 000 sessions): RTL selected on the ground, then arming was
    accepted in AUTO.RTL, which climbed at once: no take-off had been asked for."""
    on_ground = State(armed=False, landed=True)
    assert tr.decide(Request(MODE_RTL, Source.OPERATOR), on_ground).accepted      # selecting it disarmed is fine
    assert not tr.available(MODE_RTL, on_ground).accepted                          # arming in it is not
