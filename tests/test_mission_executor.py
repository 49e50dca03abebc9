"""The mission executor alone (pure), flying a stand-in vehicle: a point that goes where the
navigator's setpoint says at the output's speed limits. Each item type, DO_JUMP counts, pause and
resume, autocontinue, the end behaviour, a new mission in flight, rewinding after landing."""
import math

import pytest

from fc_firmware.control.position import State
from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission.executor import Context, Handover, MissionExecutor, item_position
from fc_firmware.navigator.mission.storage import MissionStore
from fc_firmware.navigator.navigator import Navigator, Task
from fc_firmware.parameters.param_table import make_param_table
from simlink.geo import GeoPoint, to_local

from mission_gcs import HOME, waypoint

DT_S = 0.05
M_FRAME = it.M.MAV_FRAME_MISSION


class Point:
    """The stand-in vehicle: horizontal and vertical moves toward the setpoint at the limits, a
    descent at the commanded rate where only that is set, the ground at z = 0."""

    def __init__(self) -> None:
        self.pos = [0.0, 0.0, 0.0]
        self.landed = True

    def step(self, out) -> None:
        sp, lim = out.setpoint, out.limits
        x, y, z = sp.position_m
        if math.isfinite(x) and math.isfinite(y):
            dx, dy = x - self.pos[0], y - self.pos[1]
            dist = math.hypot(dx, dy)
            k = min(1.0, lim.xy_m_s * DT_S / dist) if dist > 0 else 0.0
            self.pos[0] += k * dx
            self.pos[1] += k * dy
        if math.isfinite(z):
            self.pos[2] += min(max(z - self.pos[2], -lim.up_m_s * DT_S), lim.down_m_s * DT_S)
        elif math.isfinite(sp.velocity_m_s[2]):
            self.pos[2] += sp.velocity_m_s[2] * DT_S
        self.pos[2] = min(self.pos[2], 0.0)
        self.landed = self.pos[2] >= 0.0 and not out.climbing


class Flight:
    def __init__(self, items, **params) -> None:
        self.params = make_param_table()
        self.params.update(params)
        self.store = MissionStore()
        self.store.replace(it.MISSION, items)
        self.nav = Navigator(self.params)
        self.ex = MissionExecutor(self.params, self.nav, self.store)
        self.ex.sync(True)
        self.ex.activate(True)
        self.v = Point()
        self.t_us = 0
        self.reached: list[tuple[int, float, tuple]] = []     # (seq, t_s, position)
        self.requests: list[str] = []
        self.texts: list[str] = []
        self.track: list[tuple[float, tuple, object]] = []
        self.out = None

    def locate(self, item):
        return item_position(item, lambda lat, lon, alt: to_local(HOME, GeoPoint(lat, lon, alt)), HOME.alt_m,
                             tuple(self.v.pos))

    def run(self, seconds: float, until=lambda f: False) -> "Flight":
        end = self.t_us + round(seconds * 1e6)
        while self.t_us < end and not until(self):
            seen = self.ex.reached_count
            s = State(tuple(self.v.pos), (0.0, 0.0, 0.0), 0.0)
            self.out = self.ex.update(Context(s, self.v.landed, True, self.t_us, 0.0, self.locate))
            for seq in list(self.ex.reached)[len(self.ex.reached) - (self.ex.reached_count - seen):]:
                self.reached.append((seq, self.t_us / 1e6, tuple(self.v.pos)))
            self.texts += self.ex.take_texts()
            request = self.ex.take_mode_request()
            if request:
                self.requests.append(request)
            self.v.step(self.out)
            self.track.append((self.t_us / 1e6, tuple(self.v.pos), self.out))
            self.t_us += round(DT_S * 1e6)
        return self

    @property
    def order(self) -> list[int]:
        return [seq for seq, _, _ in self.reached]


def takeoff(height_m: float = 5.0):
    return waypoint(0.0, 0.0, height_m, command=it.TAKEOFF)


def land(north_m: float = 0.0, east_m: float = 0.0):
    return waypoint(north_m, east_m, 0.0, command=it.LAND)


def test_take_off_waypoints_and_land_on_the_point():
    items = [takeoff(5.0), waypoint(20.0, 0.0, 5.0, 2.0), waypoint(20.0, 20.0, 8.0)._replace(param2=0.5),
             land(3.0, 4.0)]
    f = Flight(items).run(120.0, until=lambda f: f.ex.finished)
    assert f.order == [0, 1, 2, 3] and f.ex.finished and f.ex.state == "complete"
    seq, t1, p1 = f.reached[1]
    assert math.hypot(p1[0] - 20.0, p1[1]) <= 2.0 and abs(p1[2] + 5.0) <= 0.3
    entered = next(t for t, p, _ in f.track if math.hypot(p[0] - 20.0, p[1]) <= 2.0 and abs(p[2] + 5.0) <= 0.3)
    assert t1 - entered == pytest.approx(2.0, abs=2 * DT_S)          # held param1 seconds inside the radius
    _, _, p2 = f.reached[2]
    n2, e2, _ = f.locate(items[2])                                 # the item's point (degE7 on the wire)
    assert math.hypot(p2[0] - n2, p2[1] - e2) <= 0.5 + 1e-9        # the item's own acceptance radius
    _, _, p3 = f.reached[3]
    n3, e3, _ = f.locate(items[3])
    assert (p3[0], p3[1], p3[2]) == pytest.approx((n3, e3, 0.0), abs=1e-9) and f.v.landed
    assert (n3, e3) == pytest.approx((3.0, 4.0), abs=0.01)
    assert "mission finished, landed" in f.texts
    assert f.out.task is Task.IDLE                                 # landed: the rotors idle


def test_a_position_item_from_the_ground_climbs_straight_up_first_to_at_least_mis_takeoff_alt():
    f = Flight([waypoint(10.0, 0.0, 1.0)], MIS_TAKEOFF_ALT=2.5).run(60.0, until=lambda f: f.ex.finished)
    assert f.order == [0]
    climb = [p for _, p, _ in f.track if abs(p[0]) < 1e-9]
    assert -min(p[2] for p in climb) >= 2.5 - 0.3                  # up to MIS_TAKEOFF_ALT before moving
    assert f.reached[0][2][2] == pytest.approx(-1.0, abs=0.3)      # then to the item's own height


def test_loiter_time_holds_its_time_and_loiter_unlimited_waits_for_the_operator():
    items = [takeoff(), waypoint(10.0, 0.0, 5.0, 3.0, command=it.LOITER_TIME),
             waypoint(10.0, 10.0, 5.0, command=it.LOITER_UNLIM), waypoint(0.0, 0.0, 5.0)]
    f = Flight(items).run(200.0)
    assert f.order == [0, 1, 2]                                    # reported on arrival, then waiting
    arrived = next(t for t, p, _ in f.track if math.hypot(p[0] - 10.0, p[1]) <= 2.0)
    assert f.reached[1][1] - arrived == pytest.approx(3.0, abs=2 * DT_S)
    assert f.ex.current == 2 and not f.ex.finished
    assert f.ex.set_current(3)
    f.run(60.0, until=lambda f: f.ex.finished)
    assert f.order == [0, 1, 2, 3]


def test_do_change_speed_sets_the_limits_clamped_to_mpc_xy_vel_max_and_minus_2_restores_the_default():
    p = make_param_table()
    items = [takeoff(), it.make(it.DO_CHANGE_SPEED, M_FRAME, 1, 1.5, -1, 0), waypoint(30.0, 0.0, 5.0),
             it.make(it.DO_CHANGE_SPEED, M_FRAME, 1, 50.0, -1, 0), waypoint(-30.0, 0.0, 5.0),
             it.make(it.DO_CHANGE_SPEED, M_FRAME, 1, -2.0, -1, 0), it.make(it.DO_CHANGE_SPEED, M_FRAME, 2, 1.0, -1, 0),
             waypoint(-30.0, 0.0, 20.0)]
    f = Flight(items).run(200.0, until=lambda f: f.ex.finished)
    assert f.order == list(range(8))

    def limits_while(seq):
        start = f.reached[seq - 1][1]
        end = f.reached[seq][1]
        return {out.limits for t, _, out in f.track if start < t < end}
    assert {lim.xy_m_s for lim in limits_while(2)} == {1.5}
    assert {lim.xy_m_s for lim in limits_while(4)} == {p["MPC_XY_VEL_MAX"]}
    assert {(lim.xy_m_s, lim.up_m_s) for lim in limits_while(7)} == {(p["MPC_XY_CRUISE"], 1.0)}


def expected_order(items) -> list[int]:
    """The items a mission visits, by PX4's DO_JUMP rule (each jump taken param2 times), jumps unreported."""
    order, seq, taken = [], 0, {}
    while seq < len(items):
        item = items[seq]
        if item.command == it.DO_JUMP:
            if taken.get(seq, 0) < item.param2:
                taken[seq] = taken.get(seq, 0) + 1
                seq = int(item.param1)
                continue
        else:
            order.append(seq)
        seq += 1
    return order


@pytest.mark.parametrize("repeats", [(0, 0), (2, 0), (1, 2)])
def test_do_jump_repeats_its_count_and_the_counts_are_per_jump(repeats):
    inner, outer = repeats
    items = [takeoff(), waypoint(10.0, 0.0, 5.0), waypoint(10.0, 10.0, 5.0),
             it.make(it.DO_JUMP, M_FRAME, 1, inner), waypoint(0.0, 10.0, 5.0), it.make(it.DO_JUMP, M_FRAME, 2, outer),
             waypoint(0.0, 0.0, 5.0)]
    f = Flight(items).run(600.0, until=lambda f: f.ex.finished)
    assert f.ex.finished and f.order == expected_order(items)
    assert sum("jumps to item" in t for t in f.texts) == inner + outer      # each jump counted once, as PX4


def test_return_to_launch_item_hands_over_to_rtl_and_ends_the_mission():
    f = Flight([takeoff(), waypoint(10.0, 0.0, 5.0), it.make(it.RETURN_TO_LAUNCH, M_FRAME)]).run(
        60.0, until=lambda f: f.ex.finished)
    assert f.order == [0, 1] and f.requests == ["rtl"] and "mission finished: RTL" in f.texts


@pytest.mark.parametrize("action,handover", [(0, None), (1, "rtl"), (2, "land")])
def test_the_end_of_the_mission_holds_returns_or_lands_by_mis_end_act(action, handover):
    f = Flight([takeoff(), waypoint(10.0, 5.0, 6.0)], MIS_END_ACT=action).run(60.0, until=lambda f: f.ex.finished)
    f.run(5.0)
    assert f.ex.finished and f.requests == ([handover] if handover else [])
    if handover is None:                    # held at the last item, still in the air
        assert f.nav.task is Task.LOITER and f.nav.target_m[:2] == pytest.approx(f.locate(
            waypoint(10.0, 5.0, 6.0))[:2]) and f.v.pos[2] == pytest.approx(-6.0, abs=0.3)


def test_pause_keeps_the_current_item_and_resume_flies_on_to_it():
    items = [takeoff(), waypoint(40.0, 0.0, 5.0), waypoint(40.0, 20.0, 5.0)]
    f = Flight(items).run(60.0, until=lambda f: f.v.pos[0] > 15.0)
    assert f.ex.current == 1
    f.ex.activate(False)                    # HOLD: the autopilot stops calling the executor
    paused_at, paused_s = tuple(f.v.pos), f.t_us / 1e6
    f.ex.activate(True)
    assert f.ex.state == "active"
    f.run(60.0, until=lambda f: f.ex.finished)
    assert "mission resumed at item 1 of 3" in f.texts and f.order == [0, 1, 2]
    leg = [p for t, p, _ in f.track if t >= paused_s]
    assert all(p[0] >= paused_at[0] - 1e-9 for p in leg)            # on from where it paused, not back


def test_autocontinue_0_waits_at_the_item():
    f = Flight([takeoff(), waypoint(10.0, 0.0, 5.0)._replace(autocontinue=0), waypoint(0.0, 0.0, 5.0)]).run(80.0)
    assert f.order == [0, 1] and f.ex.current == 1 and not f.ex.finished


def test_yaw_of_a_waypoint_is_its_heading():
    f = Flight([takeoff(), waypoint(10.0, 0.0, 5.0)._replace(param4=90.0)]).run(
        20.0, until=lambda f: f.ex.current == 1 and f.nav.task is Task.LOITER)
    assert f.nav.yaw_rad == pytest.approx(math.pi / 2)


def test_a_new_mission_in_flight_replaces_the_old_and_a_finished_one_rewinds_once_disarmed():
    f = Flight([takeoff(), waypoint(30.0, 0.0, 5.0)]).run(20.0, until=lambda f: f.ex.current == 1)
    f.store.replace(it.MISSION, [waypoint(0.0, 10.0, 7.0), land(0.0, 10.0)])
    f.ex.sync(True)
    assert f.ex.items[0].z == pytest.approx(7.0) and f.ex.current == 0
    f.run(80.0, until=lambda f: f.ex.finished)
    n, e, _ = f.locate(f.ex.items[1])
    assert f.v.pos == pytest.approx([n, e, 0.0], abs=1e-9) and f.ex.state == "complete"
    f.ex.sync(armed=False)
    assert (f.ex.current, f.ex.state, f.ex.finished) == (0, "not_started", False)


def test_an_empty_store_or_a_disarmed_vehicle_flies_nothing():
    p = make_param_table()
    nav = Navigator(p)
    ex = MissionExecutor(p, nav, MissionStore())
    s = State((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    out = ex.update(Context(s, True, False, 0, 0.0, lambda item: (0.0, 0.0, 0.0)))
    assert out.task is Task.IDLE and not ex.valid and ex.state == "no_mission"


def test_the_mission_cleared_in_flight_hands_over_to_hold_where_the_vehicle_is():
    f = Flight([takeoff(), waypoint(200.0, 0.0, 5.0)]).run(60.0, until=lambda f: f.v.pos[0] > 30.0)
    assert f.ex.current == 1 and f.requests == []
    f.store.clear(it.MISSION)
    f.ex.sync(True)
    here = tuple(f.v.pos)
    f.run(5.0)
    assert f.requests == ["hold"] and f.requests[0] is Handover.HOLD
    assert any("mission cleared: no valid mission, holding" in t for t in f.texts)
    assert f.nav.task is Task.LOITER and f.nav.target_m == pytest.approx(here)     # not the deleted waypoint
    assert f.v.pos == pytest.approx(list(here)) and f.ex.state == "no_mission" and not f.ex.valid


def test_a_mission_marked_infeasible_in_flight_holds_and_is_not_valid_until_feasible_again():
    f = Flight([takeoff(), waypoint(200.0, 0.0, 5.0)]).run(60.0, until=lambda f: f.v.pos[0] > 30.0)
    f.store.mark(it.MISSION, "mission item 1 (NAV_WAYPOINT) not feasible: outside the inclusion circle of 20 m")
    f.ex.sync(True)
    here = tuple(f.v.pos)
    f.run(5.0)
    assert f.requests == ["hold"] and any("mission not feasible: no valid mission, holding" in t for t in f.texts)
    assert f.v.pos == pytest.approx(list(here)) and not f.ex.valid and "outside the inclusion" in f.ex.unflyable
    f.store.mark(it.MISSION, "")
    f.ex.sync(True)
    assert f.ex.valid and f.ex.unflyable == ""
    f.run(120.0, until=lambda f: f.ex.finished)            # flown on again once in AUTO.MISSION
    assert f.order == [0, 1]


def test_a_new_mission_without_a_current_item_keeps_the_index_within_it_as_px4():
    f = Flight([takeoff(), waypoint(30.0, 0.0, 5.0), waypoint(30.0, 30.0, 5.0)]).run(
        60.0, until=lambda f: f.ex.current == 2)
    f.store.replace(it.MISSION, [takeoff(), waypoint(0.0, 20.0, 6.0), waypoint(10.0, 20.0, 6.0),
                                 land(10.0, 20.0)], current=None)
    f.ex.sync(True)
    assert f.ex.current == 2                               # kept
    f.store.replace(it.MISSION, [waypoint(0.0, 10.0, 6.0)], current=None)
    f.ex.sync(True)
    assert f.ex.current == 0                               # within the new mission
    before = len(f.order)
    f.run(30.0, until=lambda f: f.ex.finished)
    assert f.order[before:] == [0] and f.requests == []
