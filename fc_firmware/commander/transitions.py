"""The mode gate: may this request change what the vehicle does, and into which mode? (pure)

Every request that changes the vehicle's mode or target comes here, whoever makes it: the
operator (COMMAND_LONG / COMMAND_INT / SET_MODE from a ground station, a scenario's schedule), the
navigator (a mission's RTL or LAND item, the end of a take-off) and the failsafes (offboard, stick
or GCS link loss, battery, the onboard estimate, the geofence). As in PX4's commander, where
``vehicle_command`` handling and the failsafe state machine end in one mode-management path with
one set of mode requirements, the preconditions (armed, landed, estimates valid, a setpoint
stream, a stored mission, inside the fence) are the same for every source.

:data:`RULES` is the table: the first rule whose request, source and condition match decides
(refused, accepted, or accepted into another mode); a request no rule matches is accepted as
asked. ``docs/mavlink.md`` shows the same table (generated from it, see
:func:`gcs_tools.docgen.transition_table`), and ``tests/test_transitions.py`` checks it against
the flight-safety properties it must have on every state.
"""
from __future__ import annotations

from enum import Enum
from typing import Callable, NamedTuple

from fc_firmware.commander.modes import (MODE_ALTCTL, MODE_DESCEND, MODE_FOLLOW, MODE_HOLD, MODE_LAND, MODE_MISSION, MODE_NAMES_PX4,
                               MODE_OFFBOARD, MODE_ORBIT, MODE_POSCTL, MODE_RTL, MODE_TAKEOFF)


class Source(Enum):
    """Who asks."""

    OPERATOR = "operator"         # a ground station's command or SET_MODE, a scenario's schedule
    NAVIGATOR = "navigator"       # a mission item's hand-over, the end of a take-off
    FAILSAFE = "failsafe"         # the commander's failsafes and the geofence


class State(NamedTuple):
    """What the gate knows of the vehicle (every field a flag, so the table can be checked on all of them)."""

    armed: bool
    landed: bool
    attitude_valid: bool = True
    xy_valid: bool = True              # a horizontal position estimate
    z_valid: bool = True               # a height estimate
    offboard_fresh: bool = False       # an offboard setpoint stream is coming in
    mission_ok: bool = False           # a mission is stored (and feasible)
    inside_fence: bool = True          # the vehicle is inside the geofence


class Request(NamedTuple):
    mode: int                          # the mode key asked for
    source: Source
    goto: bool = False                 # a new target in that mode (MAV_CMD_DO_REPOSITION, MAV_CMD_DO_ORBIT, a scenario goto)
    target_inside_fence: bool = True   # the target of a goto (every point of an orbit's circle) is inside the geofence (PX4's GF_PREDICT)


class Decision(NamedTuple):
    accepted: bool
    mode: int                          # the mode entered (when accepted; may differ from the one asked)
    reason: str = ""                   # why refused, or why another mode


ANY = frozenset(MODE_NAMES_PX4)
ALL_SOURCES = frozenset(Source)
OPERATOR_OR_NAVIGATOR = frozenset({Source.OPERATOR, Source.NAVIGATOR})
FAILSAFE_ONLY = frozenset({Source.FAILSAFE})
HOLDS_POSITION = frozenset({MODE_POSCTL, MODE_TAKEOFF, MODE_HOLD, MODE_MISSION, MODE_ORBIT,
                            MODE_FOLLOW})    # fly or hold a horizontal position (RTL: rule of its own)
FLY_AROUND = frozenset({MODE_ORBIT, MODE_FOLLOW})   # fly about a point or a target: only in the air
REFUSE = -1                            # Rule.result: refused


class Rule(NamedTuple):
    modes: frozenset[int]              # the requests it applies to
    sources: frozenset[Source]
    condition: str                     # the condition, as the docs table shows it
    holds: Callable[[State, Request], bool]
    result: int                        # REFUSE, or the mode entered instead
    why: str


def _disarmed(s: State, r: Request) -> bool:
    return not s.armed


def _on_ground(s: State, r: Request) -> bool:
    return s.armed and s.landed


def _no_xy(s: State, r: Request) -> bool:
    return not s.xy_valid


def _no_z_in_air(s: State, r: Request) -> bool:
    return s.armed and not s.landed and not s.z_valid


RULES: tuple[Rule, ...] = (
    Rule(ANY, FAILSAFE_ONLY, "disarmed", _disarmed, REFUSE,
         "a failsafe acts only while armed (it must not outlive the next arming)"),
    Rule(ANY, FAILSAFE_ONLY, "armed, on the ground", _on_ground, MODE_HOLD,
         "on the ground a failsafe idles the rotors (HOLD, no position needed) until auto-disarm; it never takes off"),
    Rule(ANY - {MODE_DESCEND}, FAILSAFE_ONLY, "no height estimate, in the air", _no_z_in_air, MODE_DESCEND,
         "every mode but DESCEND holds or lands on the height (STABILIZED too: the paper's height loop); without "
         "it PX4 descends (DESCEND: a thrust below hover, level, until the land detector confirms the landing)"),
    Rule(frozenset({MODE_LAND}), OPERATOR_OR_NAVIGATOR, "no height estimate, in the air", _no_z_in_air,
         MODE_DESCEND, "AUTO.LAND descends on the height; without it, DESCEND (PX4's Land falls back to Descend)"),
    Rule(frozenset({MODE_DESCEND}), OPERATOR_OR_NAVIGATOR, "with a height, or not flying",
         lambda s, r: not _no_z_in_air(s, r), REFUSE,
         "DESCEND is the landing without a height, a fallback only (PX4); with a height AUTO.LAND lands"),
    Rule(frozenset({MODE_OFFBOARD}), OPERATOR_OR_NAVIGATOR, "no setpoint stream",
         lambda s, r: not s.offboard_fresh, REFUSE, "OFFBOARD is entered only with a fresh stream (PX4)"),
    Rule(frozenset({MODE_TAKEOFF}), OPERATOR_OR_NAVIGATOR, "disarmed", _disarmed, REFUSE,
         "a take-off needs the vehicle armed (arm first)"),
    Rule(frozenset({MODE_LAND, MODE_RTL}), OPERATOR_OR_NAVIGATOR, "already landed", _on_ground, REFUSE,
         "already landed: landing again would take off (RTL climbs) or do nothing"),
    Rule(ANY - {MODE_HOLD}, frozenset({Source.NAVIGATOR}), "on the ground", _on_ground, REFUSE,
         "after a touchdown only the operator takes off again (a take-off command or MISSION_START)"),
    Rule(frozenset({MODE_HOLD}), OPERATOR_OR_NAVIGATOR, "goto: not flying",
         lambda s, r: r.goto and (not s.armed or s.landed), REFUSE,
         "a goto moves a flying vehicle; on the ground take off first"),
    Rule(FLY_AROUND, OPERATOR_OR_NAVIGATOR, "not flying", lambda s, r: not s.armed or s.landed, REFUSE,
         "an orbit or a follow flies a flying vehicle about a point; on the ground take off first"),
    Rule(frozenset({MODE_HOLD}), OPERATOR_OR_NAVIGATOR, "goto: target outside the geofence",
         lambda s, r: r.goto and not r.target_inside_fence, REFUSE,
         "the target would breach the fence (PX4's GF_PREDICT)"),
    Rule(frozenset({MODE_ORBIT}), OPERATOR_OR_NAVIGATOR, "orbit: circle outside the geofence",
         lambda s, r: r.goto and not r.target_inside_fence, REFUSE,
         "a point of the circle would breach the fence (as a goto's target, PX4's GF_PREDICT)"),
    Rule(frozenset({MODE_RTL}), ALL_SOURCES, "no position estimate", _no_xy, MODE_LAND,
         "RTL cannot fly home without a position: it lands where it is (PX4)"),
    Rule(HOLDS_POSITION, OPERATOR_OR_NAVIGATOR, "no position estimate", _no_xy, REFUSE,
         "the mode holds or flies a horizontal position"),
    Rule(HOLDS_POSITION, FAILSAFE_ONLY, "no position estimate", _no_xy, MODE_LAND,
         "a failsafe without a position lands (descends without horizontal control)"),
    Rule(frozenset({MODE_ALTCTL}), OPERATOR_OR_NAVIGATOR, "no height estimate", lambda s, r: not s.z_valid, REFUSE,
         "ALTCTL holds a height"),
    Rule(frozenset({MODE_MISSION}), OPERATOR_OR_NAVIGATOR, "no feasible mission stored",
         lambda s, r: not s.mission_ok, REFUSE, "nothing to fly"),
)


def decide(request: Request, state: State) -> Decision:
    """The decision on ``request`` in ``state``: the first matching rule of :data:`RULES`, or accepted."""
    if request.mode not in MODE_NAMES_PX4:
        return Decision(False, request.mode, "unsupported mode")
    name = MODE_NAMES_PX4[request.mode]
    for rule in RULES:
        if request.mode in rule.modes and request.source in rule.sources and rule.holds(state, request):
            if rule.result == REFUSE:
                return Decision(False, request.mode, f"{name}: {rule.condition}")
            if rule.result == request.mode:
                return Decision(True, request.mode)
            # another mode instead: that one must be allowed too (the table has no cycles)
            instead = decide(request._replace(mode=rule.result, goto=False), state)
            if not instead.accepted:
                return instead
            return instead._replace(reason=f"{name}: {rule.condition}: {MODE_NAMES_PX4[instead.mode]}")
    return Decision(True, request.mode)


def available(mode: int, state: State) -> Decision:
    """May the vehicle arm in ``mode``? (PX4's arming check that the selected mode can run): the
    operator could enter it just after arming, on the ground. So AUTO.LAND and AUTO.RTL, which
    the table refuses on the ground (RTL would climb away), cannot be armed in."""
    return decide(Request(mode, Source.OPERATOR), state._replace(armed=True, landed=True))
