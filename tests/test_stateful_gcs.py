"""A stateful property test of the whole vehicle: random ground-station sessions, flown in lockstep.

Hypothesis' rule-based state machine sends random sequences of the requests a ground station
makes — arm, disarm (plain and forced), take-off, goto inside and outside the fence, land, RTL,
hold, mode changes, offboard streams started and stopped, mission and fence uploads, mission
start — at random times, to a vehicle flown in this process (plant and firmware, the in-process
engine, deterministic). The starts (on the ground, or in the air at 2 to 10 m after a take-off,
with or without a fence) are flown once each in a process and kept; a session flies on from a copy
of its start, which flies exactly as the vehicle it was copied from would. After every step the
flight so far is judged by the flight-safety monitor (gcs_tools.safety, the same one `quadsitl
check` runs on every flight), and every command addressed to the vehicle must have had exactly one
COMMAND_ACK. A failing sequence is shrunk by hypothesis to a minimal one, to be kept as a
regression test below.

CI runs ``STATEFUL_EXAMPLES`` sequences (200); ``pytest -m slow`` runs 10 000.
"""
from __future__ import annotations

import copy
import copyreg
import math
import os
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule
from pymavlink.dialects.v20 import common as M

from fc_firmware.navigator.mission import items as it
from fc_firmware.commander.modes import MODE_ALTCTL, MODE_HOLD, MODE_LAND, MODE_MISSION, MODE_POSCTL, MODE_RTL, MODE_STABILIZED
from fc_firmware.mavlink.gcs_links import LOGGED_COMMANDS
from gcs_tools import safety
from gcs_tools.engine import InProcessFlight, MemoryLog
from sitl_plant import scenario as scenario_mod
from simlink.geo import to_global

from conftest import ROOT

SCENARIO = ROOT / "tests" / "data" / "stateful_ground.toml"   # on the ground at PX4's SITL home, the truth flown
SAFETY = safety.config_for(scenario_mod.load(SCENARIO))
STATEFUL_EXAMPLES = int(os.environ.get("QUADSITL_STATEFUL_EXAMPLES", "200"))
STEPS = 10                        # requests per sequence
FENCE_RADIUS_M = 30.0
GCS_SYSTEM, GCS_COMPONENT = 255, 190
FORCE = 21196.0
POSITION_ONLY = 0b0000_1111_1111_1000          # SET_POSITION_TARGET_LOCAL_NED type_mask: x, y, z used
VELOCITY_ONLY = 0b0000_1111_1100_0111          # vx, vy, vz used


class Vehicle:
    """The in-process flight as a ground station sees it: messages in, replies out, time moving on."""

    def __init__(self, scenario=SCENARIO) -> None:
        self.flight = InProcessFlight(scenario, "", progress_s=1e9)
        self.memory = MemoryLog()
        self.flight.fw.flog = self.memory        # type: ignore[assignment]
        self.mav = M.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
        self.rx = M.MAVLink(None)
        self.stream = None                       # the offboard setpoint streamed every iteration, if any
        self.commands = 0
        self.acks = 0
        self.bad_acks: list[str] = []
        self.iterate(5)                          # the origin and home are known after the first samples

    @property
    def now_us(self) -> int:
        return self.flight.sim.time_us

    def send(self, msg) -> list:
        m = self.rx.decode(bytearray(msg.pack(self.mav)))
        logged = m.get_type() in LOGGED_COMMANDS       # into the onboard log as the firmware's links log them
        if logged:
            self.memory.message(self.now_us, m)
        replies = [self.rx.decode(bytearray(r.msg.pack(self.mav))) for r in self.flight.fw.gcs.handle(m, self.now_us)]
        for r in replies:
            if logged and r.get_type() == "COMMAND_ACK":
                self.memory.message(self.now_us, r)
        if m.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            self.commands += 1
            got = [r for r in replies if r.get_type() == "COMMAND_ACK"]
            self.acks += len(got)
            if len(got) != 1 or got[0].command != m.command:
                self.bad_acks.append(f"command {m.command} at t={self.now_us / 1e6:.2f} s: {len(got)} COMMAND_ACKs")
        return replies

    def command(self, cmd: int, *params: float) -> list:
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def iterate(self, n: int) -> None:
        f = self.flight
        for _ in range(n):
            if self.stream is not None:
                self.send(self.stream(f.sim.time_us))
            f.command(f.firmware(f.sample()))
            f.step()

    def geo(self, north_m: float, east_m: float) -> tuple[int, int]:
        origin = self.flight.fw.ap.origin
        assert origin is not None
        p = to_global(origin, north_m, east_m, 0.0)
        return round(p.lat_deg * 1e7), round(p.lon_deg * 1e7)

    def upload(self, mission_type: int, items: list[it.MissionItem]) -> int:
        """A complete upload as MAVSDK does it; the MISSION_ACK's result."""
        replies = self.send(M.MAVLink_mission_count_message(1, 1, len(items), mission_type))
        for _ in range(len(items) + 1):
            ack = [r for r in replies if r.get_type() == "MISSION_ACK"]
            if ack:
                return ack[0].type
            req = [r for r in replies if r.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]
            assert req, f"upload stalled: {replies}"
            i = items[req[0].seq]
            replies = self.send(M.MAVLink_mission_item_int_message(
                1, 1, req[0].seq, i.frame, i.command, 0, 1, i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z,
                mission_type))
        raise AssertionError("upload did not end")


TALLY = {"sequences": 0, "steps": 0, "commands": 0, "flown_s": 0.0, "airborne_s": 0.0}


# The link's packers (struct.Struct, immutable) are rebuilt in a copy; everything else of a flight copies as is.
copyreg.pickle(struct.Struct, lambda packer: (struct.Struct, (packer.format,)))
ON_THE_GROUND = ("ground", 0.0)
STARTS: dict[tuple[str, float], Vehicle] = {}    # each start flown so far in this process, kept as it ended


def copied(vehicle: Vehicle) -> Vehicle:
    """A copy of ``vehicle`` that flies on exactly as it would (test_a_copied_start_flies_on_as_the_original),
    so a session from a copy of a start is the session from a fresh start, without flying the start again."""
    records = {id(r): r for rows in vehicle.memory.rows.values() for r in rows}   # immutable: shared, not rebuilt
    return copy.deepcopy(vehicle, records)


def copy_of(key: tuple[str, float]) -> Vehicle:
    """A copy of the vehicle kept for ``key``."""
    return copied(STARTS[key])


class GroundStationSession(RuleBasedStateMachine):
    """One vehicle, one ground station, ``STEPS`` random requests at random times."""

    def __init__(self) -> None:
        super().__init__()
        if ON_THE_GROUND not in STARTS:
            STARTS[ON_THE_GROUND] = Vehicle()
        self.v = copy_of(ON_THE_GROUND)
        TALLY["sequences"] += 1

    def teardown(self):
        d = self.v.memory.data()
        TALLY["commands"] += self.v.commands
        TALLY["flown_s"] += self.v.now_us / 1e6
        TALLY["airborne_s"] += float(((d["landed_state"] != 1) & (d["armed"] > 0.5)).sum()) * 0.01

    # -- the start, and time --------------------------------------------------------------------
    @initialize(start=st.sampled_from(("air", "ground", "air with a fence")), height_m=st.integers(2, 10))
    def start(self, start, height_m):
        """Most sessions start in the air (arm, take off, settle), where most can go wrong. Each start (its
        height in whole metres) is flown once in a process; later sessions fly on from a copy of it."""
        if start == "ground":
            return                                # as __init__ made it
        key = (start, float(height_m))
        if key in STARTS:
            self.v = copy_of(key)
            return
        if start == "air with a fence":
            self.upload_fence(inclusion=True)
        self.arm()
        self.takeoff(height_m)
        self.v.iterate(round((2.0 + height_m) * 100))
        STARTS[key] = copied(self.v)

    @rule(seconds=st.sampled_from((1.0, 0.3, 3.0, 6.0)))
    def wait(self, seconds):
        self.v.iterate(round(seconds * 100))

    # -- arming --------------------------------------------------------------------------------
    @rule()
    def arm(self):
        self.v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    @rule(force=st.booleans())
    def disarm(self, force):
        self.v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE if force else 0.0)

    # -- navigation ----------------------------------------------------------------------------
    @rule(height_m=st.floats(1.0, 12.0))
    def takeoff(self, height_m):
        home = self.v.flight.fw.ap.home_amsl_m()
        self.v.command(M.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan,
                       (home if home is not None else 0.0) + height_m)

    @rule(distance_m=st.floats(0.0, 60.0), bearing_deg=st.floats(0.0, 360.0), height_m=st.floats(1.0, 15.0))
    def goto(self, distance_m, bearing_deg, height_m):
        """Inside or outside the fence (it has a radius of FENCE_RADIUS_M when uploaded)."""
        b = math.radians(bearing_deg)
        lat, lon = self.v.geo(distance_m * math.cos(b), distance_m * math.sin(b))
        home = self.v.flight.fw.ap.home_amsl_m() or 0.0
        self.v.command(M.MAV_CMD_DO_REPOSITION, -1.0, 1.0, 0.0, math.nan, lat * 1e-7, lon * 1e-7, home + height_m)

    @rule()
    def land(self):
        self.v.command(M.MAV_CMD_NAV_LAND)

    @rule()
    def rtl(self):
        self.v.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    @rule(mode=st.sampled_from((MODE_HOLD, MODE_LAND, MODE_RTL, MODE_MISSION, MODE_POSCTL, MODE_ALTCTL,
                                MODE_STABILIZED, 6, 4 | 2 << 8, 5)))
    def set_mode(self, mode):
        self.v.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode & 0xFF, mode >> 8)

    # -- offboard ------------------------------------------------------------------------------
    @rule(kind=st.sampled_from(("position", "velocity")), north=st.floats(-20.0, 20.0),
          east=st.floats(-20.0, 20.0), height=st.floats(1.0, 8.0))
    def offboard_start(self, kind, north, east, height):
        if kind == "position":
            def stream(t_us):
                return M.MAVLink_set_position_target_local_ned_message(
                    t_us // 1000, 1, 1, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY, north, east, -height,
                    0, 0, 0, 0, 0, 0, 0, 0)
        else:
            def stream(t_us):
                return M.MAVLink_set_position_target_local_ned_message(
                    t_us // 1000, 1, 1, M.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0,
                    north / 10.0, east / 10.0, -height / 8.0, 0, 0, 0, 0, 0)
        self.v.stream = stream
        self.v.iterate(3)                     # a fresh stream first, then the switch (as MAVSDK's offboard.start)
        self.v.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)

    @precondition(lambda self: self.v.stream is not None)
    @rule()
    def offboard_stop(self):
        self.v.stream = None

    # -- plans ---------------------------------------------------------------------------------
    @rule(legs=st.lists(st.tuples(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0), st.floats(2.0, 15.0)),
                        min_size=1, max_size=3),
          takeoff_first=st.booleans(), land_last=st.booleans())
    def upload_mission(self, legs, takeoff_first, land_last):
        frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        items = [it.make(it.TAKEOFF, frame, 0.0, x=0, y=0, z=legs[0][2])] if takeoff_first else []
        for north, east, height in legs:
            lat, lon = self.v.geo(north, east)
            items.append(it.make(it.WAYPOINT, frame, 0.0, x=lat, y=lon, z=height))
        if land_last:
            items.append(it.make(it.LAND, frame, 0.0, x=0, y=0, z=0.0))
        self.v.upload(it.MISSION, items)

    @rule(inclusion=st.booleans())
    def upload_fence(self, inclusion):
        """An inclusion circle about home, or an exclusion circle off to the north-east."""
        lat, lon = self.v.geo(0.0, 0.0) if inclusion else self.v.geo(25.0, 25.0)
        kind = it.CIRCLE_INCLUSION if inclusion else it.CIRCLE_EXCLUSION
        radius = FENCE_RADIUS_M if inclusion else 10.0
        self.v.upload(it.FENCE, [it.make(kind, M.MAV_FRAME_GLOBAL, radius, x=lat, y=lon, z=0.0)])

    @rule()
    def mission_start(self):
        self.v.command(M.MAV_CMD_MISSION_START, math.nan, math.nan)

    # -- after every step ----------------------------------------------------------------------
    @invariant()
    def safe(self):
        TALLY["steps"] += 1
        assert not self.v.bad_acks, self.v.bad_acks
        violations = safety.monitor(self.v.memory.data(), SAFETY)
        assert not violations, "\n".join(str(v) for v in violations)


def run_sessions(examples: int) -> None:
    for key in TALLY:
        TALLY[key] = 0
    GroundStationSession.TestCase.settings = settings(
        max_examples=examples, stateful_step_count=STEPS, deadline=None, derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much], print_blob=True)
    GroundStationSession.TestCase().runTest()
    print(f"stateful: {TALLY['sequences']} sequences, {TALLY['steps']} steps, {TALLY['commands']} commands, "
          f"{TALLY['flown_s']:.0f} s flown ({TALLY['airborne_s']:.0f} s in the air)")
    assert TALLY["sequences"] >= examples


def test_random_ground_station_sessions_stay_safe():
    run_sessions(STATEFUL_EXAMPLES)


@pytest.mark.slow
def test_ten_thousand_random_ground_station_sessions_stay_safe():
    run_sessions(10_000)


def test_a_copied_start_flies_on_as_the_original():
    """What lets sessions fly on from a kept start: a copy of a vehicle in the air, sent the same requests
    at the same times as the vehicle it was copied from, logs the same flight, every column and message."""
    session = GroundStationSession()
    session.start(start="air with a fence", height_m=3.5)
    twin = copy_of(("air with a fence", 3.5))
    assert twin is not session.v and twin.flight is not session.v.flight
    home_m = session.v.flight.fw.ap.home_amsl_m()
    assert home_m is not None
    results = []
    for v in (session.v, twin):
        replies = []
        for north_m in (20.0, 40.0):              # inside the fence, then outside it (refused)
            replies += v.command(M.MAV_CMD_DO_REPOSITION, -1.0, 1.0, 0.0, math.nan,
                                 *(c * 1e-7 for c in v.geo(north_m, 0.0)), home_m + 5.0)
            v.iterate(300)
        replies += v.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        v.iterate(900)
        results.append([r.result for r in replies if r.get_type() == "COMMAND_ACK"])
    assert results[0] == results[1] == [M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_ACCEPTED]
    a, b = session.v.memory.data(), twin.memory.data()
    assert len(a.t) == len(b.t) == session.v.now_us // 10_000
    for name in a.columns:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert a.statustexts == b.statustexts and any("AUTO.RTL" in s.text for s in a.statustexts)
    assert a["north_m"].max() > 15.0
    assert (session.v.commands, session.v.acks, session.v.bad_acks) == (twin.commands, twin.acks, [])


# -- sequences hypothesis found and shrank, kept as regression tests -------------------------------------
def test_arming_again_while_falling_after_a_forced_disarm_is_refused():
    """Found by the stateful test: a forced disarm at 6 m, then an arm 1 s later while falling, was
    accepted (disarmed counts as landed at once) and the vehicle flew off again from 1.3 m."""
    session = GroundStationSession()
    session.start(start="air", height_m=6.191107772287055)
    session.safe()
    session.disarm(force=True)
    session.wait(seconds=1.0)
    replies = session.v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert [r.result for r in replies if r.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    session.wait(seconds=1.0)
    session.safe()
    session.arm()                               # on the ground now, at rest: arming is allowed again
    assert session.v.flight.fw.ap.fc.armed
    session.wait(seconds=1.0)
    session.safe()


def test_arming_in_rtl_selected_on_the_ground_is_refused():
    """Found by the stateful test (10 000 sessions), shrunk: RTL selected on the ground, arm, then an
    offboard stream: armed in AUTO.RTL, the vehicle climbed at once without a take-off request."""
    session = GroundStationSession()
    session.start(start="ground", height_m=2.0)
    session.rtl()
    replies = session.v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert [r.result for r in replies if r.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    session.offboard_start(east=0.0, height=1.0, kind="position", north=0.0)
    session.wait(seconds=1.0)
    session.safe()


def test_rtl_to_stabilized_during_a_climb_stays_safe():
    """Found by the stateful test, shrunk: in the air at 6.9 m, RTL/HOLD switches, then STABILIZED
    while RTL climbed: the paper's height loop stopped the climb at once, the achieved thrust fell
    to 0.35 x hover for 0.14 s at 7.8 m."""
    session = GroundStationSession()
    session.start(start="air", height_m=6.9)
    session.safe()
    session.rtl()
    session.set_mode(mode=MODE_HOLD)
    session.set_mode(mode=MODE_HOLD)
    session.rtl()
    session.wait(seconds=1.0)
    session.set_mode(mode=MODE_HOLD)
    session.rtl()
    session.set_mode(mode=MODE_STABILIZED)
    session.wait(seconds=0.3)
    session.safe()


def test_offboard_position_after_a_forced_disarm_and_rearm_stays_safe():
    """Found by the 10 000-session run, shrunk: in the air at 2 m, a forced disarm (it falls), an
    offboard position target 1 m up, arm, the same target again: the thrust fell to 0.09 x hover
    at 2.5 m above the ground in OFFBOARD."""
    session = GroundStationSession()
    session.start(start="air", height_m=2.0)
    session.safe()
    session.disarm(force=True)
    session.safe()
    session.offboard_start(east=0.0, height=1.0, kind="position", north=0.0)
    session.safe()
    session.arm()
    session.safe()
    session.offboard_start(east=0.0, height=1.0, kind="position", north=0.0)
    session.safe()
    session.teardown()
