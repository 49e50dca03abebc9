"""The geofence alone (pure): point in polygon against matplotlib's Path, zones from fence items,
breaches (once per crossing, only in the air), each GF_ACTION through the commander."""
import math

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from fc_firmware.commander.commander import CRITICAL, FAILSAFES, MODE_HOLD, MODE_LAND, MODE_RTL, Commander, Situation
from fc_firmware.navigator.geofence import GeofenceMonitor, Zone, inside_polygon, zones_of
from fc_firmware.navigator.mission import items as it
from fc_firmware.navigator.mission.storage import MissionStore
from fc_firmware.parameters.param_table import make_param_table
from simlink.geo import GeoPoint, to_local

from mission_gcs import HOME, waypoint


def star(rng, n: int) -> list[tuple[float, float]]:
    """A random simple polygon (a star about the origin: convex or not)."""
    angles = np.sort(rng.uniform(0, 2 * math.pi, n))
    radii = rng.uniform(5.0, 50.0, n)
    return [(r * math.cos(a), r * math.sin(a)) for a, r in zip(angles, radii)]


def test_point_in_polygon_agrees_with_matplotlib_on_random_polygons():
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(200):
        poly = star(rng, int(rng.integers(3, 12)))
        path = MplPath(poly + [poly[0]], closed=True)
        points = rng.uniform(-60.0, 60.0, (50, 2))
        theirs = path.contains_points(points)
        near = [path.contains_point(p, radius=1e-6) != path.contains_point(p, radius=-1e-6) for p in points]
        for (x, y), inside, edge in zip(points, theirs, near):
            if not edge:                      # a point on an edge may count either way
                assert inside_polygon(x, y, poly) == bool(inside)
                checked += 1
    assert checked > 9000


def test_zones_from_fence_items_and_what_they_cover():
    to_ne = lambda lat, lon: to_local(HOME, GeoPoint(lat, lon, HOME.alt_m))[:2]   # noqa: E731
    square = [waypoint(n, e, 0.0, command=it.POLYGON_INCLUSION)._replace(param1=4.0)
              for n, e in ((-50, -50), (-50, 50), (50, 50), (50, -50))]
    circle = waypoint(20.0, 0.0, 0.0, command=it.CIRCLE_EXCLUSION)._replace(param1=5.0)
    zones = zones_of(square + [circle], to_ne)
    assert [(z.inclusion, len(z.vertices)) for z in zones] == [(True, 4), (False, 0)]
    assert zones[1].center == pytest.approx((20.0, 0.0), abs=0.01) and zones[1].radius_m == 5.0
    assert zones[0].covers(49.0, -49.0) and not zones[0].covers(51.0, 0.0)
    assert zones[1].covers(23.0, 4.0) and not zones[1].covers(23.0, 4.1)      # 5 m from the centre


def monitor(**params):
    p = make_param_table()
    p.update(params)
    store = MissionStore()
    return GeofenceMonitor(p, store), store


def test_a_breach_is_the_first_sample_outside_while_flying_and_counts_once_per_crossing():
    fence, store = monitor(GF_ACTION=3)
    store.replace(it.FENCE, [waypoint(0.0, 0.0, 0.0, command=it.CIRCLE_INCLUSION)._replace(param1=30.0)])
    assert fence.stale()
    fence.load(lambda lat, lon: to_local(HOME, GeoPoint(lat, lon, HOME.alt_m))[:2])
    home = (0.0, 0.0, 0.0)
    path = [(float(n), 0.0, -5.0) for n in range(0, 41)] + [(float(n), 0.0, -5.0) for n in range(40, -1, -1)] * 2
    breaches = [(k, b) for k, pos in enumerate(path) if (b := fence.update(pos, home, True)) is not None]
    outside = [k for k, pos in enumerate(path) if math.hypot(pos[0], pos[1]) > 30.0 + 0.01]
    first_out = [k for k in outside if k - 1 not in outside]
    assert [k for k, _ in breaches] == first_out
    assert len(breaches) == 2 and breaches[0][1].mode == MODE_RTL and "inclusion circle" in breaches[0][1].text
    assert fence.update((50.0, 0.0, 0.0), home, flying=False) is None           # not in the air: no action


@pytest.mark.parametrize("action,mode", [(2, MODE_HOLD), (3, MODE_RTL), (5, MODE_LAND), (1, None), (4, None)])
def test_each_gf_action_through_the_commander(action, mode):
    fence, _ = monitor(GF_ACTION=action, GF_MAX_HOR_DIST=10.0)
    c = Commander(make_param_table())
    breach = fence.update((11.0, 0.0, -3.0), (0.0, 0.0, 0.0), True)
    assert breach is not None and breach.mode == mode and "GF_MAX_HOR_DIST" in breach.text
    c.failsafe_action("geofence", breach.mode, breach.text, Situation(True, False, True), terminate=action == 4)
    notices = c.take_notices()
    assert any(n.severity == CRITICAL for n in notices) == (action != 1)
    if mode is not None:
        assert c.nav_mode == mode and c.failsafe == "geofence" and FAILSAFES[c.failsafe] == 6
    assert c.take_disarm() == (action == 4)


def test_no_action_and_the_height_limit():
    fence, _ = monitor(GF_ACTION=0, GF_MAX_VER_DIST=20.0)
    assert fence.violation((0.0, 0.0, -21.0), (0.0, 0.0, 0.0)) and fence.update((0.0, 0.0, -21.0),
                                                                                 (0.0, 0.0, 0.0), True) is None
    assert fence.breaches == 1 and fence.violation((0.0, 0.0, -19.0), (0.0, 0.0, 0.0)) is None


def test_exclusion_polygon():
    zone = Zone(False, ((0.0, 0.0), (0.0, 10.0), (10.0, 10.0), (10.0, 0.0)))
    fence, _ = monitor()
    fence.zones = (zone,)
    assert fence.violation((5.0, 5.0, -5.0), (0.0, 0.0, 0.0)) == "inside the exclusion polygon of 4 vertices"
    assert fence.violation((15.0, 5.0, -5.0), (0.0, 0.0, 0.0)) is None


@pytest.mark.parametrize("inclusion,here,allowed", [(True, (5.0, 0.0, 0.0), True), (True, (40.0, 0.0, 0.0), False),
                                                    (False, (5.0, 0.0, 0.0), False),
                                                    (False, (40.0, 0.0, 0.0), True)])
def test_arming_is_refused_outside_an_inclusion_or_inside_an_exclusion_zone(inclusion, here, allowed):
    fence, _ = monitor(GF_ACTION=2)
    fence.zones = (Zone(inclusion, center=(0.0, 0.0), radius_m=20.0),)
    verdict = fence.arming_check(here, here)                 # home: where it arms
    assert verdict.accepted == allowed
    if not allowed:
        kind = "outside the inclusion" if inclusion else "inside the exclusion"
        assert verdict.reason == f"arm: vehicle outside the geofence ({kind} circle of 20 m)"


def test_arming_outside_the_fence_is_allowed_with_gf_action_0_and_without_a_fence():
    fence, _ = monitor(GF_ACTION=0)
    fence.zones = (Zone(True, center=(0.0, 0.0), radius_m=20.0),)
    assert fence.arming_check((40.0, 0.0, 0.0), (40.0, 0.0, 0.0)).accepted
    bare, _ = monitor(GF_ACTION=2)
    assert bare.arming_check((4000.0, 0.0, 0.0), (4000.0, 0.0, 0.0)).accepted
