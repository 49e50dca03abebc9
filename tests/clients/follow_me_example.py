# Vendored unmodified from MAVSDK-Python (https://github.com/mavlink/MAVSDK-Python),
# examples/follow_me_example.py at commit 4fab80e453072b8404313ebccb41c5fc04942aa5;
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

# This example shows how to use the follow me plugin

import asyncio
from mavsdk import System
from mavsdk.follow_me import Config, TargetLocation


follow_height = 8.0  # in meters
# distance between drone and target
follow_distance = 2.0  # in meters
responsiveness = 0.02
altitude_mode = Config.FollowAltitudeMode.TARGET_GPS
max_follow_vel = 10
# direction relative to the target
follow_angle_deg = 0

# This list contains fake location coordinates
# (These coordinates are obtained from mission.py example)
fake_location = [
    [47.398039859999997, 8.5455725400000002],
    [47.398036222362471, 8.5450146439425509],
    [47.397825620791885, 8.5450092830163271],
]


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

    # Arming the drone
    print("-- Arming")
    await drone.action.arm()

    # Follow me Mode requires some configuration to be done before starting
    # the mode
    conf = Config(
        follow_height,
        follow_distance,
        responsiveness,
        altitude_mode,
        max_follow_vel,
        follow_angle_deg,
    )
    await drone.follow_me.set_config(conf)

    print("-- Taking Off")
    await drone.action.takeoff()
    await asyncio.sleep(8)
    print("-- Starting Follow Me Mode")
    await drone.follow_me.start()
    await asyncio.sleep(8)

    # This for loop provides fake coordinates from the fake_location list for
    # the follow me mode to work.
    # In a simulator it won't make much sense though
    target = TargetLocation(0, 0, 0, 0, 0, 0)
    for latitude, longitude in fake_location:
        target.latitude_deg = latitude
        target.longitude_deg = longitude
        target.absolute_altitude_m = 480.0
        target.velocity_x_m_s = 0
        target.velocity_y_m_s = 0
        target.velocity_z_m_s = 0
        print("-- Following Target")
        await drone.follow_me.set_target_location(target)
        await asyncio.sleep(2)

    # Stopping the follow me mode
    print("-- Stopping Follow Me Mode")
    await drone.follow_me.stop()
    await asyncio.sleep(5)

    print("-- Landing")
    await drone.action.land()


if __name__ == "__main__":
    # Run the asyncio loop
    asyncio.run(run())
