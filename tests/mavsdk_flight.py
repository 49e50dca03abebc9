"""MAVSDK-Python flights against `quadsitl up`, run by the tests in a private network namespace
(mavsdk_server's gRPC server binds 0.0.0.0; there only loopback exists). Prints one JSON RESULT line.

``python3 tests/mavsdk_flight.py`` (test_stock_clients.py): connect, parameters, offboard attitude.
``python3 tests/mavsdk_flight.py flight`` (test_flight_clients.py): the MAVSDK examples' flows in
one flight, real time: health, arm, take-off, offboard velocity and position legs, goto, land.
``python3 tests/mavsdk_flight.py mission`` (test_mission_clients.py): the mission plugin, real time:
upload, download, clear, start from the ground, pause (HOLD) and resume, progress, RTL after the
mission, landed and disarmed.
``python3 tests/mavsdk_flight.py geofence`` (test_stock_clients.py): the geofence example's upload
(a square and a zero-radius circle), then arming inside the square.
"""
import asyncio
import json
import math
import os
import subprocess
import sys
import time
import warnings

warnings.filterwarnings("ignore")
sys.path.insert(0, os.path.dirname(__file__))

import mavsdk  # noqa: E402
from mavsdk import System  # noqa: E402
from mavsdk.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk.offboard import Attitude, PositionNedYaw, VelocityNedYaw  # noqa: E402
from mavsdk.telemetry import FlightMode, LandedState  # noqa: E402

from gcs_fixtures import free_port, start_vehicle  # noqa: E402

SCENARIO = os.path.join(os.path.dirname(__file__), "..", "sitl_plant", "scenarios", "hover.toml")


async def fly(api_port: int, grpc_port: int, out: dict) -> None:
    drone = System(mavsdk_server_address="127.0.0.1", port=grpc_port)
    await asyncio.wait_for(drone.connect(), 20)
    async for st in drone.core.connection_state():
        if st.is_connected:
            out["connected"] = True
            break
    async for att in drone.telemetry.attitude_euler():
        out["attitude_streamed"] = [att.roll_deg, att.pitch_deg]
        break
    out["ATT_POLE"] = await drone.param.get_param_float("ATT_POLE")
    await drone.param.set_param_float("SUP_ERR_DEG", 11.0)
    out["SUP_ERR_DEG"] = await drone.param.get_param_float("SUP_ERR_DEG")
    out["REF_AXES"] = await drone.param.get_param_int("REF_AXES")
    await drone.action.arm()
    out["armed"] = True                              # armed on the ground, the rotors idle
    await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.75))
    await drone.offboard.start()                     # thrust 0.75: climb at half SP_CLIMB_MAX
    out["offboard_started"] = True
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.75))
        await asyncio.sleep(0.05)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        await drone.offboard.set_attitude(Attitude(8.0, 0.0, 0.0, 0.5))
        await asyncio.sleep(0.05)
    async for att in drone.telemetry.attitude_euler():
        out["roll_in_offboard_deg"] = att.roll_deg
        break
    async for fm in drone.telemetry.flight_mode():
        out["flight_mode"] = str(fm)
        break
    await drone.offboard.stop()
    out["offboard_stopped"] = True


TAKEOFF_ALT_M = 2.0
#: `quadsitl up --param` for the real-time flight: a low take-off, a quick disarm after landing
FLIGHT_PARAMS = ("--realtime", "--param", f"MIS_TAKEOFF_ALT={TAKEOFF_ALT_M:g}", "--param", "COM_DISARM_LAND=0.5")
M_PER_DEG_LAT = 111_320.0


async def first(aiter):
    async for x in aiter:
        return x


async def until(aiter, pred, timeout_s: float, what: str):
    """The first item of ``aiter`` for which ``pred`` holds, or TimeoutError naming ``what``."""
    async def scan():
        async for x in aiter:
            if pred(x):
                return x
    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except asyncio.TimeoutError:
        raise TimeoutError(f"{what} within {timeout_s:g} s") from None


def collect_status_texts(drone, out: dict) -> None:
    """Keep every STATUSTEXT the vehicle sends in ``out["statustext"]`` (what it said when a step
    was refused), from a background task that ends with the flow's event loop."""
    texts = out.setdefault("statustext", [])

    async def collect():
        async for st in drone.telemetry.status_text():
            texts.append(f"{st.type}: {st.text}")
    asyncio.ensure_future(collect())


async def ned(drone) -> tuple[float, float, float]:
    p = (await first(drone.telemetry.position_velocity_ned())).position
    return p.north_m, p.east_m, p.down_m


async def flight(api_port: int, grpc_port: int, out: dict) -> None:
    """What takeoff_and_land, offboard_velocity_ned, offboard_position_ned and goto do, in one flight."""
    drone = System(mavsdk_server_address="127.0.0.1", port=grpc_port)
    await asyncio.wait_for(drone.connect(), 20)
    await until(drone.core.connection_state(), lambda s: s.is_connected, 20, "connected")
    collect_status_texts(drone, out)
    t0 = time.monotonic()
    await until(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok
                and h.is_local_position_ok and h.is_armable, 20, "health ok")
    out["health_s"] = round(time.monotonic() - t0, 2)
    home = await first(drone.telemetry.home())
    out["home"] = [home.latitude_deg, home.longitude_deg, home.absolute_altitude_m]
    await drone.action.arm()
    await until(drone.telemetry.armed(), bool, 5, "armed")
    out["in_air_after_arming"] = await first(drone.telemetry.in_air())
    await drone.action.takeoff()
    await until(drone.telemetry.in_air(), bool, 5, "in air")
    await until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 15, "take-off done (HOLD)")
    await asyncio.sleep(0.5)
    out["takeoff_alt_m"] = (await first(drone.telemetry.position())).relative_altitude_m
    out["landed_state_flying"] = str(await first(drone.telemetry.landed_state()))

    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    out["mode_offboard"] = str(await first(drone.telemetry.flight_mode()))
    n0, e0, d0 = await ned(drone)
    await drone.offboard.set_velocity_ned(VelocityNedYaw(1.5, 0.0, 0.0, 0.0))   # north 1.5 m/s
    await asyncio.sleep(3.0)
    n1, e1, _ = await ned(drone)
    out["velocity_leg_north_m"] = n1 - n0
    out["velocity_leg_speed_m_s"] = (await first(drone.telemetry.velocity_ned())).north_m_s
    target = (n1, e1 + 3.0, d0 - 1.0)                                          # 3 m east, 1 m up
    await drone.offboard.set_position_ned(PositionNedYaw(*target, 0.0))
    await asyncio.sleep(5.0)
    here = await ned(drone)
    out["position_leg_error_m"] = math.dist(here, target)
    await drone.offboard.stop()
    await until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 3, "HOLD after offboard.stop()")
    out["mode_after_offboard_stop"] = "HOLD"

    lat = home.latitude_deg - 3.0 / M_PER_DEG_LAT                               # 3 m south of home
    lon = home.longitude_deg
    alt = home.absolute_altitude_m + TAKEOFF_ALT_M
    await drone.action.goto_location(lat, lon, alt, 0.0)

    def near(p) -> bool:
        dn = (p.latitude_deg - lat) * M_PER_DEG_LAT
        de = (p.longitude_deg - lon) * M_PER_DEG_LAT * math.cos(math.radians(lat))
        return math.hypot(dn, de) < 0.5 and abs(p.absolute_altitude_m - alt) < 0.5
    await until(drone.telemetry.position(), near, 15, "goto target reached")
    p = await first(drone.telemetry.position())
    out["goto_error_m"] = math.hypot((p.latitude_deg - lat) * M_PER_DEG_LAT,
                                     (p.longitude_deg - lon) * M_PER_DEG_LAT * math.cos(math.radians(lat)))
    out["goto_mode"] = str(await first(drone.telemetry.flight_mode()))

    await drone.action.land()
    await until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.LAND, 3, "LAND")
    await until(drone.telemetry.landed_state(), lambda s: s == LandedState.ON_GROUND, 15, "landed")
    out["in_air_after_landing"] = await first(drone.telemetry.in_air())
    await until(drone.telemetry.armed(), lambda a: not a, 5, "auto-disarm")
    out["disarmed"] = True
    out["flight_s"] = round(time.monotonic() - t0, 1)


MISSION_ALT_M = 6.0
#: the mission flow's vehicle: low take-off and return altitudes, a quick disarm after landing
MISSION_PARAMS = ("--realtime", "--param", "RTL_RETURN_ALT=8", "--param", "COM_DISARM_LAND=0.5")
#: its waypoints, metres north and east of home (the fourth one is visited after a resume)
MISSION_LEGS = ((15.0, 0.0), (15.0, 15.0), (0.0, 15.0))


def mission_items(home) -> list:
    items = []
    for n, e in MISSION_LEGS:
        lat = home.latitude_deg + n / M_PER_DEG_LAT
        lon = home.longitude_deg + e / (M_PER_DEG_LAT * math.cos(math.radians(home.latitude_deg)))
        items.append(MissionItem(lat, lon, MISSION_ALT_M, 4.0, True, math.nan, math.nan, MissionItem.CameraAction.NONE,
                                 math.nan, math.nan, 1.0, math.nan, math.nan, MissionItem.VehicleAction.NONE))
    return items


async def mission(api_port: int, grpc_port: int, out: dict) -> None:
    """What MAVSDK's mission example does, and pause / resume, download and clear on the way."""
    drone = System(mavsdk_server_address="127.0.0.1", port=grpc_port)
    await asyncio.wait_for(drone.connect(), 20)
    await until(drone.core.connection_state(), lambda s: s.is_connected, 20, "connected")
    await until(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok
                and h.is_armable, 20, "health ok")
    home = await first(drone.telemetry.home())
    items = mission_items(home)
    await drone.mission.clear_mission()
    await drone.mission.set_return_to_launch_after_mission(True)
    await drone.mission.upload_mission(MissionPlan(items))
    got = (await drone.mission.download_mission()).mission_items
    out["downloaded"] = [[i.latitude_deg, i.longitude_deg, i.relative_altitude_m, i.speed_m_s] for i in got]
    out["uploaded"] = [[i.latitude_deg, i.longitude_deg, i.relative_altitude_m, i.speed_m_s] for i in items]
    out["rtl_after_mission"] = await drone.mission.get_return_to_launch_after_mission()
    await drone.action.arm()
    t0 = time.monotonic()
    await drone.mission.start_mission()
    out["mode_started"] = str(await until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.MISSION, 5,
                                          "MISSION"))
    progress = await until(drone.mission.mission_progress(), lambda p: p.current >= 1, 40, "item 0 done")
    out["progress_total"] = progress.total
    await drone.mission.pause_mission()
    out["mode_paused"] = str(await until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 5, "HOLD"))
    n0, e0, _ = await ned(drone)
    await asyncio.sleep(2.0)
    n1, e1, _ = await ned(drone)
    out["moved_while_paused_m"] = math.hypot(n1 - n0, e1 - e0)
    await drone.mission.start_mission()                      # resume at the current item
    seen = []
    async def watch():
        async for p in drone.mission.mission_progress():
            seen.append(p.current)
            if p.current == p.total:
                return
    await asyncio.wait_for(watch(), 60)
    out["progress_seen"] = sorted(set(seen))
    out["finished"] = await drone.mission.is_mission_finished()
    out["mode_after_mission"] = str(await until(drone.telemetry.flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH,
                                                10, "RTL"))
    await until(drone.telemetry.landed_state(), lambda s: s == LandedState.ON_GROUND, 60, "landed")
    await until(drone.telemetry.armed(), lambda a: not a, 10, "auto-disarm")
    p = await first(drone.telemetry.position())
    out["landed_from_home_m"] = math.hypot((p.latitude_deg - home.latitude_deg) * M_PER_DEG_LAT,
                                           (p.longitude_deg - home.longitude_deg) * M_PER_DEG_LAT
                                           * math.cos(math.radians(home.latitude_deg)))
    out["flight_s"] = round(time.monotonic() - t0, 1)
    await drone.mission.clear_mission()
    out["after_clear"] = len((await drone.mission.download_mission()).mission_items)


async def geofence(api_port: int, grpc_port: int, out: dict) -> None:
    """What MAVSDK's geofence example uploads: a +-0.0001 deg inclusion square about home and a
    placeholder inclusion circle of radius 0 at latitude 0, longitude 0; then arming inside the square."""
    from mavsdk.geofence import Circle, FenceType, GeofenceData, Point, Polygon
    drone = System(mavsdk_server_address="127.0.0.1", port=grpc_port)
    await asyncio.wait_for(drone.connect(), 20)
    async for health in drone.telemetry.health():
        if health.is_global_position_ok and health.is_home_position_ok:
            break
    async for home in drone.telemetry.home():
        lat, lon = home.latitude_deg, home.longitude_deg
        break
    square = [Point(lat - 0.0001, lon - 0.0001), Point(lat + 0.0001, lon - 0.0001),
              Point(lat + 0.0001, lon + 0.0001), Point(lat - 0.0001, lon + 0.0001)]
    data = GeofenceData([Polygon(square, FenceType.INCLUSION)], [Circle(Point(0, 0), 0, FenceType.INCLUSION)])
    await drone.geofence.upload_geofence(data)
    out["uploaded"] = True
    await drone.action.arm()
    out["armed"] = True
    await drone.action.disarm()


def main() -> None:
    import tempfile
    out: dict = {}
    flow = sys.argv[1] if len(sys.argv) > 1 else "attitude"
    up_options = sys.argv[2:]        # more `quadsitl up` options, e.g. --inprocess
    with tempfile.TemporaryDirectory() as tmp:
        params = {"flight": FLIGHT_PARAMS, "mission": MISSION_PARAMS}.get(flow, ())
        v = start_vehicle(SCENARIO, tmp, *params, *up_options)
        grpc = free_port(__import__("socket").SOCK_STREAM)
        server = os.path.join(os.path.dirname(mavsdk.__file__), "bin", "mavsdk_server")
        srv = subprocess.Popen([server, "-p", str(grpc), f"udpin://127.0.0.1:{v.api_port}"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            run = {"flight": flight, "mission": mission, "geofence": geofence}.get(flow, fly)
            asyncio.run(asyncio.wait_for(run(v.api_port, grpc, out), 150))
        except Exception as exc:     # reported, the test asserts on what was reached
            out["error"] = repr(exc)
        finally:
            srv.terminate()
            srv.wait()
            v.stop()
        if "error" in out:           # the vehicle's own account (its notices, failsafes, refusals)
            out["vehicle_stderr"] = v.proc.stderr.read()[-4000:] if v.proc.stderr else ""
    print("RESULT " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
