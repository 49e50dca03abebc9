"""The mission's feasibility against the fence and the GF_MAX_* limits (pure,
validation.check_feasible): PX4's mission feasibility check of the geofence."""
import pytest
from pymavlink.dialects.v20 import common as M

from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission.validation import Limits, check_feasible, limits_from

from mission_gcs import HOME, waypoint


def circle(north_m: float, east_m: float, radius_m: float, inclusion: bool = True) -> it.MissionItem:
    centre = waypoint(north_m, east_m, 0.0)
    return it.make(it.CIRCLE_INCLUSION if inclusion else it.CIRCLE_EXCLUSION, it.M.MAV_FRAME_GLOBAL_INT, radius_m,
                   x=centre.x, y=centre.y)


def polygon(corners, inclusion: bool = True) -> list[it.MissionItem]:
    cmd = it.POLYGON_INCLUSION if inclusion else it.POLYGON_EXCLUSION
    return [it.make(cmd, it.M.MAV_FRAME_GLOBAL_INT, len(corners), x=p.x, y=p.y)
            for p in (waypoint(n, e, 0.0) for n, e in corners)]


TAKEOFF = waypoint(0.0, 0.0, 5.0, command=it.TAKEOFF)
LIMITS = Limits(HOME)


def test_a_waypoint_outside_the_inclusion_circle_is_not_feasible_and_named():
    fence = [circle(0.0, 0.0, 20.0)]
    assert check_feasible([TAKEOFF, waypoint(10.0, 5.0, 5.0)], fence, LIMITS) is None
    why = check_feasible([TAKEOFF, waypoint(10.0, 0.0, 5.0), waypoint(220.0, 0.0, 5.0)], fence, LIMITS)
    assert why is not None and why.result == M.MAV_MISSION_ERROR
    assert why.text == "mission item 2 (NAV_WAYPOINT) not feasible: outside the inclusion circle of 20 m"


def test_exclusion_zones_polygons_and_a_landing_point():
    hole = polygon([(30.0, -5.0), (30.0, 5.0), (40.0, 5.0), (40.0, -5.0)], inclusion=False)
    assert check_feasible([waypoint(20.0, 0.0, 5.0)], hole, LIMITS) is None
    why = check_feasible([waypoint(20.0, 0.0, 5.0), waypoint(35.0, 0.0, 0.0, command=it.LAND)], hole, LIMITS)
    assert why is not None and why.text.startswith("mission item 1 (NAV_LAND) not feasible: inside the exclusion")


def test_a_take_off_or_an_item_here_is_placed_where_the_vehicle_is_only_its_height_counts():
    fence = [circle(500.0, 500.0, 20.0)]                   # home is outside this inclusion circle
    far_takeoff = waypoint(300.0, 0.0, 5.0, command=it.TAKEOFF)
    assert check_feasible([far_takeoff, it.make(it.LOITER_UNLIM, it.M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, z=5.0)],
                          fence, LIMITS) is None
    high = limits_from(HOME, 30.0, 0.0)
    why = check_feasible([waypoint(0.0, 0.0, 40.0, command=it.TAKEOFF)], [], high)
    assert why is not None and "40.0 m above home" in why.text and "NAV_TAKEOFF" in why.text


def test_the_distance_and_height_limits_from_home():
    limits = limits_from(HOME, 30.0, 100.0)
    assert check_feasible([waypoint(60.0, 60.0, 29.0)], [], limits) is None
    assert "from home" in check_feasible([waypoint(80.0, 80.0, 10.0)], [], limits).text
    assert "above home" in check_feasible([waypoint(10.0, 0.0, 31.0)], [], limits).text


@pytest.mark.parametrize("fence", [[], [circle(0.0, 0.0, 20.0)]])
def test_without_home_nothing_can_be_placed_so_nothing_is_refused(fence):
    assert check_feasible([waypoint(220.0, 0.0, 5.0)], fence, Limits(None)) is None
