"""A MAVSDK 4 flight on the native binding's asyncio API (``mavsdk.asyncio``: ctypes over the MAVSDK
C library, no mavsdk_server), run by tests/test_mavsdk4.py in its own virtual environment against
a ``quadsitl up --realtime`` vehicle: ``python mavsdk4_flight.py API_PORT``. Health, arm, take-off,
an offboard position leg, land, disarmed. Only the standard library and mavsdk 4 are imported
(the environment has nothing else). Prints one JSON RESULT line."""
import asyncio
import json
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

TAKEOFF_ALT_M = 3.0
OFFBOARD_NORTH_M = 5.0


async def first(stream, pred, timeout_s: float, what: str):
    async def scan():
        async for value in stream:
            if pred(value):
                return value

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except asyncio.TimeoutError:
        raise AssertionError(f"never saw {what} within {timeout_s:g} s") from None


async def fly(api_port: int, out: dict) -> None:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        out["mavsdk_version"] = await mavsdk.version()
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{api_port}")
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        assert system is not None, "no autopilot within 30 s"
        action, telemetry, offboard = ActionAsync(system), TelemetryAsync(system), OffboardAsync(system)
        await first(telemetry.subscribe_health(), lambda h: h.is_local_position_ok and h.is_global_position_ok
                    and h.is_home_position_ok, 60, "a healthy position estimate")
        out["healthy"] = True
        await action.set_takeoff_altitude(TAKEOFF_ALT_M)
        await action.arm()
        out["armed"] = True
        await action.takeoff()
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 40, "HOLD after take-off")
        out["takeoff_alt_m"] = (await telemetry.position()).relative_altitude_m
        await offboard.set_position_ned(PositionNedYaw(OFFBOARD_NORTH_M, 0.0, -TAKEOFF_ALT_M, 0.0))
        await offboard.start()
        mode = await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 10, "OFFBOARD")
        out["offboard_mode"] = FlightMode(mode).name
        pv = await first(telemetry.subscribe_position_velocity_ned(),
                         lambda p: abs(p.position.north_m - OFFBOARD_NORTH_M) < 0.5, 40, "the offboard target")
        out["offboard_north_m"] = pv.position.north_m
        await offboard.stop()
        await action.land()
        await first(telemetry.subscribe_armed(), lambda armed: not armed, 60, "disarmed after landing")
        out["landed_alt_m"] = (await telemetry.position()).relative_altitude_m
        out["disarmed"] = True


def main() -> None:
    out: dict = {}
    try:
        asyncio.run(asyncio.wait_for(fly(int(sys.argv[1]), out), 200))
    except BaseException as exc:     # reported: the test asserts on what was reached
        out["error"] = repr(exc)
    print("RESULT " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
