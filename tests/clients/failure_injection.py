#!/usr/bin/env python3
# Vendored unmodified from MAVSDK-Python (https://github.com/mavlink/MAVSDK-Python),
# examples/failure_injection.py (newest on 2026-12-24);
# only this header is added. tests/test_mavsdk_examples.py runs it as a user would.
#
# Copyright (c) 2020, MAVSDK Development Team
# All rights reserved.
#
# Redistribution and use in source and binary forms, with or without modification, are permitted provided that the following conditions are met:
#
# 1. Redistributions of source code must retain the above copyright notice, this list of conditions and the following disclaimer.
#
# 2. Redistributions in binary form must reproduce the above copyright notice, this list of conditions and the following disclaimer in the documentation and/or other materials provided with the distribution.
#
# 3. Neither the name of the copyright holder nor the names of its contributors may be used to endorse or promote products derived from this software without specific prior written permission.
#
# THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS" AND ANY EXPRESS OR IMPLIED WARRANTIES, INCLUDING, BUT NOT LIMITED TO, THE IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR A PARTICULAR PURPOSE ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT HOLDER OR CONTRIBUTORS BE LIABLE FOR ANY DIRECT, INDIRECT, INCIDENTAL, SPECIAL, EXEMPLARY, OR CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT LIMITED TO, PROCUREMENT OF SUBSTITUTE GOODS OR SERVICES; LOSS OF USE, DATA, OR PROFITS; OR BUSINESS INTERRUPTION) HOWEVER CAUSED AND ON ANY THEORY OF LIABILITY, WHETHER IN CONTRACT, STRICT LIABILITY, OR TORT (INCLUDING NEGLIGENCE OR OTHERWISE) ARISING IN ANY WAY OUT OF THE USE OF THIS SOFTWARE, EVEN IF ADVISED OF THE POSSIBILITY OF SUCH DAMAGE.
#

import asyncio

from mavsdk import System
from mavsdk.failure import FailureType, FailureUnit


async def run():
    drone = System()
    await drone.connect(system_address="udpin://0.0.0.0:14540")

    print("Waiting for drone to connect...")
    async for state in drone.core.connection_state():
        if state.is_connected:
            print("-- Connected to drone!")
            break

    print("Waiting for drone to have a global position estimate...")
    async for health in drone.telemetry.health():
        if health.is_global_position_ok and health.is_home_position_ok:
            print("-- Global position estimate OK")
            break

    print("-- Enabling failure injection")
    await drone.param.set_param_int('SYS_FAILURE_EN', 1)

    print("-- Arming")
    await drone.action.arm()

    print("-- Taking off")
    await drone.action.takeoff()

    await asyncio.sleep(5)

    goto_lat = 0.0
    goto_lon = 0.0
    goto_alt = 0.0
    async for position in drone.telemetry.position():
        # Only need position once
        if position.latitude_deg and position.longitude_deg:
            goto_lat = position.latitude_deg
            goto_lon = position.longitude_deg
            goto_alt = position.absolute_altitude_m
            break

    print("-- Flying up")
    flying_alt = goto_alt + 20.0  # To fly drone 20m above the ground plane
    await drone.action.goto_location(goto_lat, goto_lon, flying_alt, 0)

    await asyncio.sleep(5)

    print("-- Injecting GPS failure")
    await drone.failure.inject(
        FailureUnit.SENSOR_GPS, FailureType.OFF, instance=0)

    print("-- Waiting 20s before exiting script...")
    await asyncio.sleep(20)

    print("-- Disabling failure injection")
    await drone.param.set_param_int('SYS_FAILURE_EN', 0)

if __name__ == "__main__":
    # Run the asyncio loop
    asyncio.run(run())
