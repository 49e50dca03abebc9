# Vendored unmodified from MAVSDK-Python (https://github.com/mavlink/MAVSDK-Python),
# examples/highres_imu.py (newest on 2026-12-24);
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


async def get_imu_data():
    # Connect to the drone
    drone = System()
    await drone.connect(system_address="udpin://0.0.0.0:14540")

    # Wait for the drone to connect
    print("Waiting for drone to connect...")
    async for state in drone.core.connection_state():
        if state.is_connected:
            print("Drone is connected!")
            break

    telemetry = drone.telemetry

    # Set the rate at which IMU data is updated (in Hz)
    await telemetry.set_rate_imu(200.0)

    # Fetch and print IMU data
    print("Fetching IMU data...")
    async for imu in telemetry.imu():
        # Print data in HIGHRES_IMU format
        print("HIGHRES_IMU (105)")
        print(f"Time (us): {imu.timestamp_us}")
        print(f"X Acceleration (m/s^2): {imu.acceleration_frd.forward_m_s2}")
        print(f"Y Acceleration (m/s^2): {imu.acceleration_frd.right_m_s2}")
        print(f"Z Acceleration (m/s^2): {imu.acceleration_frd.down_m_s2}")
        print(f"X Gyro (rad/s): {imu.angular_velocity_frd.forward_rad_s}")
        print(f"Y Gyro (rad/s): {imu.angular_velocity_frd.right_rad_s}")
        print(f"Z Gyro (rad/s): {imu.angular_velocity_frd.down_rad_s}")
        print(f"X Mag (gauss): {imu.magnetic_field_frd.forward_gauss}")
        print(f"Y Mag (gauss): {imu.magnetic_field_frd.right_gauss}")
        print(f"Z Mag (gauss): {imu.magnetic_field_frd.down_gauss}")
        print(f"Temperature (°C): {imu.temperature_degc}")
        print("-----------------------------------------")

if __name__ == "__main__":
    loop = asyncio.get_event_loop()
    loop.run_until_complete(get_imu_data())
