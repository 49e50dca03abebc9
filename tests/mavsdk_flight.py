"""MAVSDK-Python flight against `quadsitl up`, run by test_stock_clients.py in a private network
namespace (mavsdk_server's gRPC server binds 0.0.0.0; there only loopback exists). Prints JSON."""
import asyncio
import json
import os
import subprocess
import sys
import time
import warnings

warnings.filterwarnings("ignore")
sys.path.insert(0, os.path.dirname(__file__))

import mavsdk  # noqa: E402
from mavsdk import System  # noqa: E402
from mavsdk.offboard import Attitude  # noqa: E402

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
    out["armed"] = True
    await asyncio.sleep(3.0)                         # climbs to 2 m (hover scenario)
    await drone.offboard.set_attitude(Attitude(8.0, 0.0, 0.0, 0.5))
    await drone.offboard.start()
    out["offboard_started"] = True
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


def main() -> None:
    import tempfile
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        v = start_vehicle(SCENARIO, tmp)
        grpc = free_port(__import__("socket").SOCK_STREAM)
        server = os.path.join(os.path.dirname(mavsdk.__file__), "bin", "mavsdk_server")
        srv = subprocess.Popen([server, "-p", str(grpc), f"udpin://127.0.0.1:{v.api_port}"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            asyncio.run(asyncio.wait_for(fly(v.api_port, grpc, out), 90))
        except Exception as exc:     # reported, the test asserts on what was reached
            out["error"] = repr(exc)
        finally:
            srv.terminate()
            srv.wait()
            v.stop()
    print("RESULT " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
