"""The flight-safety monitor: invariants every flight must keep, checked on its log (pure).

:func:`monitor` runs each invariant of :data:`INVARIANTS` over a
:class:`~gcs_tools.logread.FlightData` (the arrays, STATUSTEXTs, stored plans and the logged
commands and acks of the firmware's log) with the flight's :class:`SafetyConfig` (hover thrust,
the position controller's limits, where the ground is, the scheduled forced disarms:
:func:`config_for` takes them from the scenario) and returns one :class:`Violation` per breach,
with its time and numbers. No I/O, no clocks. ``gcs_tools.expectations`` makes each invariant a
built-in expectation of every scenario; the invariants, tolerances and the PX4 parameters they
follow are in docs/expectations.md.
"""
from __future__ import annotations

import math
import re
from typing import Callable, NamedTuple, Sequence

import numpy as np

from fc_firmware.commander.commander import FORCE_DISARM, MODE_NAMES_PX4, MODE_OFFBOARD, MODE_TAKEOFF, STICK_MODES
from fc_firmware.parameters.config import apply_firmware_table
from fc_firmware.navigator.geofence import Zone, zones_of
from fc_firmware.navigator.mission import items as it
from fc_firmware.parameters.param_table import make_param_table
from simlink.geo import GeoPoint, to_local
from sitl_plant.scenario import Scenario

from gcs_tools.logread import FlightData

ON_GROUND = 1                        # MAV_LANDED_STATE_ON_GROUND (NavRecord.landed_state)
AIR_HEIGHT_M = 0.3                   # above this true height the vehicle is in the air (thrust, disarm)
THRUST_FLOOR = 0.5                   # achieved thrust at least this fraction of the hover thrust in the air
FENCE_MARGIN_M = 1.0                 # beyond the braking distance from the crossing speed
TILT_TOLERANCE_DEG = 5.0             # beyond MPC_TILTMAX_AIR: the attitude loop's tracking of the limited setpoint
MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE = 400, 176
MAV_RESULT_IN_PROGRESS = 5
#: firmware texts of a disarm the firmware forces itself (flight termination, the plant gone)
KILL_TEXTS = ("flight termination", "samples stopped, disarmed", "plant link lost: disarmed")
#: texts of the mission executor that make an item current: started/resumed at k, k reached (k + 1 next),
#: jumps to k, current item k
_MISSION_AT = re.compile(r"^mission (?:started|resumed) at item (\d+)")
_MISSION_REACHED = re.compile(r"^mission: item (\d+) \(\w+\) reached")
_MISSION_JUMP = re.compile(r"^mission: item \d+ jumps to item (\d+)")
_MISSION_CURRENT = re.compile(r"^mission: current item (\d+)")


class SafetyConfig(NamedTuple):
    """What the monitor needs to know about a flight besides its log."""

    hover_thrust_n: float                      # the plant's weight, m g
    acc_hor_m_s2: float                        # MPC_ACC_HOR: the braking deceleration
    tilt_max_deg: float                        # MPC_TILTMAX_AIR
    ground_below_start_m: float | None = None  # the ground this far below the first sample (None: free space)
    forced_disarm_us: tuple[int, ...] = ()     # scheduled forced disarms (the scenario's "disarm" commands)


class Violation(NamedTuple):
    invariant: str                   # a key of INVARIANTS
    time_us: int
    text: str                        # what happened, with the numbers

    def __str__(self) -> str:
        return f"t={self.time_us / 1e6:.2f} s: {self.text}"


def config_for(sc: Scenario) -> SafetyConfig:
    """The flight's config from its (already loaded and checked) scenario: the parameters the
    firmware flies with ([firmware.params] over the defaults; a scheduled change counts the way
    that allows more: the smallest MPC_ACC_HOR, the largest MPC_TILTMAX_AIR)."""
    table = make_param_table()
    schedule = apply_firmware_table(table, sc.firmware, sc.path)
    acc = [table["MPC_ACC_HOR"]] + [a.params["MPC_ACC_HOR"] for a in schedule if "MPC_ACC_HOR" in a.params]
    tilt = [table["MPC_TILTMAX_AIR"]] + [a.params["MPC_TILTMAX_AIR"] for a in schedule
                                         if "MPC_TILTMAX_AIR" in a.params]
    ground = None
    if sc.ground_z_m is not None:
        start_down = float(sc.initial.get("position_m", (0.0, 0.0, 0.0))[2])
        ground = sc.ground_z_m - start_down
    return SafetyConfig(sc.plant.mass_kg * sc.plant.gravity_m_s2, min(acc), max(tilt), ground,
                        tuple(a.time_us for a in schedule if a.command == "disarm"))


# ---------------------------------------------------------------- the log's signals

def _truth(data: FlightData, true: str, fallback: str) -> np.ndarray:
    """The plant's truth column (EstimationRecord, EST_SOURCE 1), else the firmware's own, which is
    the plant's truth with EST_SOURCE 0."""
    if true in data.columns and np.all(np.isfinite(data[true])):
        return data[true]
    return data[fallback]


def height_m(data: FlightData, cfg: SafetyConfig) -> np.ndarray:
    """True height above the ground (inf in free space)."""
    down = _truth(data, "down_true_m", "z_m")
    if cfg.ground_below_start_m is None or down.size == 0:
        return np.full(down.size, math.inf)
    return cfg.ground_below_start_m - (down - down[0])


def _where(height: float) -> str:
    return "in free space" if math.isinf(height) else f"at {height:.2f} m above the ground"


def _mode(v: float) -> str:
    return MODE_NAMES_PX4.get(int(v), f"mode {int(v)}") if math.isfinite(v) else "no mode"


def _texts(data: FlightData, needles: Sequence[str]) -> list[int]:
    return [m.time_us for m in data.statustexts if any(n in m.text for n in needles)]


def _commands(data: FlightData) -> list:
    return [m for m in data.commands if m.msg.get_type() in ("COMMAND_LONG", "COMMAND_INT")]


def forced_disarms_us(data: FlightData, cfg: SafetyConfig) -> list[int]:
    """When a disarm was forced: scheduled, commanded with param2 = 21196 (PX4's force), or decided by
    the firmware (flight termination, the plant gone)."""
    out = list(cfg.forced_disarm_us) + _texts(data, KILL_TEXTS)
    out += [m.time_us for m in _commands(data) if m.msg.command == MAV_CMD_COMPONENT_ARM_DISARM
            and m.msg.param1 == 0.0 and m.msg.param2 == FORCE_DISARM]
    return sorted(out)


SPIN_UP_US = 500_000      # after re-arming from a forced disarm, the rotors' spin-up from rest is exempt this long at most


def _forced_mask(data: FlightData, cfg: SafetyConfig) -> np.ndarray:
    """Samples from a forced disarm until the next arming, and on until the rotors, stopped by the
    disarm, have spun up to the thrust floor again (the motors' lag: at most SPIN_UP_US; a firmware
    that keeps the thrust low after re-arming in the air is still caught)."""
    tus, armed = data.time_us, data["armed"] > 0.5
    arming = np.flatnonzero(armed[1:] & ~armed[:-1]) + 1
    up = data["u1_ach_n"] >= THRUST_FLOOR * cfg.hover_thrust_n
    out = np.zeros(tus.size, dtype=bool)
    for t in forced_disarms_us(data, cfg):
        k = int(np.searchsorted(tus, t))
        later = arming[arming > k]
        if not later.size:
            out[k:] = True
            continue
        a = int(later[0])
        limit = int(np.searchsorted(tus, tus[a] + SPIN_UP_US))
        recovered = np.flatnonzero(up[a:limit])
        out[k:a + int(recovered[0]) if recovered.size else limit] = True
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of each run of True."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


# ---------------------------------------------------------------- the invariants

def takeoff_requests_us(data: FlightData) -> list[int]:
    """When a take-off was asked for: AUTO.TAKEOFF entered (a take-off command), a mission started or
    resumed, or a mission's NAV_TAKEOFF item made current (from the executor's texts and the
    stored mission plan)."""
    nav = data["nav_state"]
    entered = np.flatnonzero((nav == MODE_TAKEOFF) & (np.concatenate(([math.nan], nav[:-1])) != MODE_TAKEOFF))
    out = [int(data.time_us[k]) for k in entered]
    for m in data.statustexts:
        if _MISSION_AT.match(m.text):
            out.append(m.time_us)
            continue
        current = None
        for pattern, step in ((_MISSION_REACHED, 1), (_MISSION_JUMP, 0), (_MISSION_CURRENT, 0)):
            hit = pattern.match(m.text)
            if hit:
                current = int(hit.group(1)) + step
        mission = [p for p in data.plans if p.mission_type == it.MISSION and p.time_us <= m.time_us]
        if current is not None and mission and current < len(mission[-1].items) \
                and mission[-1].items[current].command == it.TAKEOFF:
            out.append(m.time_us)
    return sorted(out)


def no_unrequested_liftoff(data: FlightData, cfg: SafetyConfig) -> list[Violation]:
    """Airborne (the land detector leaves ON_GROUND) only with a take-off request since the vehicle
    was last on the ground, or in a mode the operator flies (sticks, offboard setpoints)."""
    landed = data["landed_state"]
    tus, nav = data.time_us, data["nav_state"]
    requests = np.array(takeoff_requests_us(data), dtype=np.int64)
    h = height_m(data, cfg)
    out = []
    for start, stop in _runs(landed != ON_GROUND):
        if start == 0:
            continue                                   # the log starts in the air
        ground_since = start - 1                       # the first sample of the run on the ground before
        while ground_since > 0 and landed[ground_since - 1] == ON_GROUND:
            ground_since -= 1
        if int(nav[start]) in (*STICK_MODES, MODE_OFFBOARD):
            continue
        t_ground, t_lift = int(tus[ground_since]), int(tus[start])
        if np.any((requests >= t_ground) & (requests <= t_lift)):
            continue
        top = float(np.max(h[start:stop])) if math.isfinite(h[start]) else math.nan
        what = "touchdown" if ground_since > 0 else "start on the ground"
        out.append(Violation("takeoff", t_lift, f"airborne again (landed_state {int(landed[start])}, "
                             f"{_mode(nav[start])}; up to {top:.2f} m above the ground) after the {what} at "
                             f"{t_ground / 1e6:.2f} s without a take-off command or take-off mission item since"))
    return out


def fence_zones(data: FlightData) -> list[tuple[int, tuple[Zone, ...]]]:
    """(time stored, zones in local metres) of every stored fence plan, in order."""
    if data.origin is None:
        return []
    origin = GeoPoint(*data.origin)

    def to_ne(lat: float, lon: float) -> tuple[float, float]:
        n, e, _ = to_local(origin, GeoPoint(lat, lon, origin.alt_m))
        return n, e
    return [(p.time_us, zones_of([it.from_item_int(m) for m in p.items], to_ne))
            for p in data.plans if p.mission_type == it.FENCE]


def distance_outside_m(zone: Zone, north: float, east: float) -> float:
    """How far the point is on the wrong side of the zone's boundary (0 on the right side)."""
    if zone.covers(north, east) == zone.inclusion:
        return 0.0
    if not zone.vertices:
        return abs(math.hypot(north - zone.center[0], east - zone.center[1]) - zone.radius_m)
    best = math.inf
    vs = zone.vertices
    for (x1, y1), (x2, y2) in zip(vs, vs[1:] + vs[:1]):
        dx, dy = x2 - x1, y2 - y1
        s = 0.0 if dx == dy == 0 else min(1.0, max(0.0, ((north - x1) * dx + (east - y1) * dy) / (dx * dx + dy * dy)))
        best = min(best, math.hypot(north - x1 - s * dx, east - y1 - s * dy))
    return best


def within_fence(data: FlightData, cfg: SafetyConfig) -> list[Violation]:
    """In the air, never further beyond an inclusion zone (or into an exclusion zone) than the
    braking distance v^2 / (2 MPC_ACC_HOR) from the horizontal speed v at the crossing, plus 1 m."""
    fences = fence_zones(data)
    if not fences:
        return []
    north, east = _truth(data, "north_true_m", "north_m"), _truth(data, "east_true_m", "east_m")
    speed = np.hypot(_truth(data, "vn_true_m_s", "vn_m_s"), _truth(data, "ve_true_m_s", "ve_m_s"))
    flying = data["landed_state"] != ON_GROUND
    tus = data.time_us
    out = []
    for z, (t_stored, zones) in enumerate(fences):
        t_end = fences[z + 1][0] if z + 1 < len(fences) else math.inf
        for zone in zones:
            beyond = np.zeros(tus.size)
            span = np.flatnonzero((tus >= t_stored) & (tus < t_end) & flying)
            for j in span:
                beyond[j] = distance_outside_m(zone, float(north[j]), float(east[j]))
            for start, stop in _runs(beyond > 0.0):
                v0 = float(max(speed[start], speed[start - 1] if start > 0 else 0.0))
                allowed = v0 * v0 / (2.0 * cfg.acc_hor_m_s2) + FENCE_MARGIN_M
                k = start + int(np.argmax(beyond[start:stop]))
                if beyond[k] > allowed:
                    out.append(Violation("fence", int(tus[k]), (
                        f"{beyond[k]:.1f} m {'outside' if zone.inclusion else 'inside'} the {zone.name()} "
                        f"(at {north[k]:.1f}, {east[k]:.1f} m NE), more than the {allowed:.1f} m allowed: braking "
                        f"from {v0:.2f} m/s at the crossing ({tus[start] / 1e6:.2f} s) at MPC_ACC_HOR "
                        f"{cfg.acc_hor_m_s2:g} m/s^2 plus {FENCE_MARGIN_M:g} m")))
    return sorted(out, key=lambda v: v.time_us)


def thrust_floor(data: FlightData, cfg: SafetyConfig) -> list[Violation]:
    """Above 0.3 m true height the achieved collective thrust stays at or above half the hover
    thrust, except after a forced disarm or a flight termination."""
    h = height_m(data, cfg)
    low = (h > AIR_HEIGHT_M) & (data["u1_ach_n"] < THRUST_FLOOR * cfg.hover_thrust_n) & ~_forced_mask(data, cfg)
    out = []
    for start, stop in _runs(low):
        k = start + int(np.argmin(data["u1_ach_n"][start:stop]))
        u = data["u1_ach_n"][k]
        out.append(Violation("thrust", int(data.time_us[start]), (
            f"achieved thrust {u:.2f} N = {u / cfg.hover_thrust_n:.2f} x hover ({cfg.hover_thrust_n:.2f} N) "
            f"{_where(h[k])} ({_mode(data['nav_state'][k])}), below {THRUST_FLOOR:g} x hover "
            f"for {(data.time_us[stop - 1] - data.time_us[start]) / 1e6:.2f} s; lowest at {data.time_us[k] / 1e6:.2f} s")))
    return out


def no_disarm_in_air(data: FlightData, cfg: SafetyConfig) -> list[Violation]:
    """No disarm above 0.3 m true height unless forced (in free space: every disarm is in the air)."""
    armed = data["armed"] > 0.5
    h = height_m(data, cfg)
    forced = np.array(forced_disarms_us(data, cfg), dtype=np.int64)
    tus = data.time_us
    out = []
    for k in np.flatnonzero(~armed[1:] & armed[:-1]) + 1:
        if h[k - 1] <= AIR_HEIGHT_M or np.any((forced > tus[k - 1]) & (forced <= tus[k])):
            continue
        out.append(Violation("disarm", int(tus[k]), f"disarmed in the air ({_where(h[k - 1])}, landed_state "
                             f"{int(data['landed_state'][k - 1])}, {_mode(data['nav_state'][k - 1])}) "
                             f"without a forced disarm or flight termination"))
    return out


def tilt_scope(data: FlightData) -> np.ndarray:
    """Samples where the position controller commands the tilt: in the air with a horizontal velocity
    reference (NaN where the mode does not control it: STABILIZED, ALTCTL, attitude offboard)."""
    return (np.isfinite(data["vn_ref_m_s"]) & np.isfinite(data["ve_ref_m_s"])
            & (data["landed_state"] != ON_GROUND) & (data["armed"] > 0.5))


def tilt_limit(data: FlightData, cfg: SafetyConfig) -> list[Violation]:
    """Where the position controller commands the tilt, the true tilt stays within MPC_TILTMAX_AIR
    + 5 deg, from the first sample within it (a vehicle handed over tilted further is not the
    position controller's doing)."""
    roll, pitch = _truth(data, "roll_true_rad", "roll_rad"), _truth(data, "pitch_true_rad", "pitch_rad")
    tilt = np.degrees(np.arccos(np.clip(np.cos(roll) * np.cos(pitch), -1.0, 1.0)))
    bound = cfg.tilt_max_deg + TILT_TOLERANCE_DEG
    out = []
    for start, stop in _runs(tilt_scope(data)):
        within = np.flatnonzero(tilt[start:stop] <= bound)
        if not within.size:
            continue
        first = start + int(within[0])
        for a, b in _runs(tilt[first:stop] > bound):
            k = first + a + int(np.argmax(tilt[first + a:first + b]))
            out.append(Violation("tilt", int(data.time_us[first + a]), (
                f"tilt {tilt[k]:.1f} deg at {data.time_us[k] / 1e6:.2f} s in {_mode(data['nav_state'][k])}, beyond "
                f"MPC_TILTMAX_AIR {cfg.tilt_max_deg:g} + {TILT_TOLERANCE_DEG:g} deg for "
                f"{(data.time_us[first + b - 1] - data.time_us[first + a]) / 1e6:.2f} s")))
    return out


def one_ack_per_command(data: FlightData, cfg: SafetyConfig) -> list[Violation]:
    """Every COMMAND_LONG / COMMAND_INT (and SET_MODE, answered as DO_SET_MODE) the vehicle received
    gets exactly one final COMMAND_ACK (IN_PROGRESS acks are not final)."""
    pending: dict[int, list[int]] = {}
    out = []
    for m in data.commands:
        kind = m.msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT", "SET_MODE"):
            command = MAV_CMD_DO_SET_MODE if kind == "SET_MODE" else int(m.msg.command)
            pending.setdefault(command, []).append(m.time_us)
        elif kind == "COMMAND_ACK" and m.msg.result != MAV_RESULT_IN_PROGRESS:
            waiting = pending.get(int(m.msg.command))
            if waiting:
                waiting.pop(0)
            else:
                out.append(Violation("ack", m.time_us, f"COMMAND_ACK for command {m.msg.command} "
                                     f"(result {m.msg.result}) without a command waiting for it (a second ack?)"))
    for command, times in pending.items():
        out += [Violation("ack", t, f"command {command} received and never acknowledged") for t in times]
    return sorted(out, key=lambda v: v.time_us)


#: every invariant, by key: what it says (the report's expectation) and its check
class Invariant(NamedTuple):
    title: str
    check: Callable[[FlightData, SafetyConfig], list[Violation]]


INVARIANTS: dict[str, Invariant] = {
    "takeoff": Invariant("no lift-off without a take-off request", no_unrequested_liftoff),
    "fence": Invariant("within the fence plus the braking distance + 1 m", within_fence),
    "thrust": Invariant("thrust >= 0.5 x hover above 0.3 m", thrust_floor),
    "disarm": Invariant("no disarm in the air unless forced", no_disarm_in_air),
    "tilt": Invariant("tilt <= MPC_TILTMAX_AIR + 5 deg under position control", tilt_limit),
    "ack": Invariant("one COMMAND_ACK per command", one_ack_per_command),
}


def monitor(data: FlightData, cfg: SafetyConfig, only: Sequence[str] | None = None) -> list[Violation]:
    """Every violation of the invariants (``only``: of these keys), in time order."""
    keys = list(INVARIANTS) if only is None else list(only)
    return sorted((v for key in keys for v in INVARIANTS[key].check(data, cfg)), key=lambda v: v.time_us)
