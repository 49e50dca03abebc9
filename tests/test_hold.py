"""HOLD entered at speed, flown in lockstep (the in-process engine): the vehicle brakes to a stop
ahead of where the mode began and holds there, as PX4's navigator does (it loiters at its braking
stop point); it does not overshoot the entry point and fly back to it."""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as M

from fc_firmware.commander.modes import MODE_HOLD
from fc_firmware.navigator.navigator import stopping_point
from simlink.rotation import euler_to_quat

from test_stateful_gcs import Vehicle

OFFBOARD = 6
ROLL_DEG = 10.0


def test_hold_after_a_lost_offboard_stream_stops_ahead_and_does_not_fly_back(tmp_path):
    scenario = tmp_path / "free.toml"            # hovering in free space, armed from the start
    scenario.write_text('[scenario]\nduration_s = 1e6\n[firmware.params]\nVEH_ARM_START = 1\n')
    v = Vehicle(scenario)
    q = list(euler_to_quat(math.radians(ROLL_DEG), 0.0, 0.0))
    v.stream = lambda t_us: M.MAVLink_set_attitude_target_message(t_us // 1000, 1, 1, 0b011, q, 0, 0, 0, 0.5)
    v.iterate(50)
    v.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD)
    v.iterate(100)                               # rolled 10 deg for 1 s: flying east
    v.stream = None
    ap = v.flight.fw.ap
    for _ in range(300):                         # the stream lost: HOLD after SP_LOSS_T
        v.iterate(1)
        if ap.commander.nav_mode == MODE_HOLD:
            break
    assert ap.commander.nav_mode == MODE_HOLD
    entry = ap.state
    speed = math.hypot(*entry.velocity_m_s[:2])
    target = stopping_point(entry, ap.params["MPC_ACC_HOR"])
    assert speed > 2.0 and ap.navigator.target_m == target
    v.iterate(800)
    d = v.memory.data()
    after = d.t >= v.now_us / 1e6 - 8.0
    course = np.array(entry.velocity_m_s[:2]) / speed
    along = d["vn_m_s"][after] * course[0] + d["ve_m_s"][after] * course[1]
    ahead = (d["north_m"][after] - entry.position_m[0]) * course[0] + (d["east_m"][after] - entry.position_m[1]) * course[1]
    planned = math.hypot(target[0] - entry.position_m[0], target[1] - entry.position_m[1])
    print(f"HOLD at {speed:.2f} m/s: stop planned {planned:.2f} m ahead, flown {ahead.max():.2f} m, "
          f"held at {ahead[-1]:.2f} m; least along-track speed {along.min():+.2f} m/s")
    assert along.min() >= -0.3                   # no flight back (holding the entry point: -1.9 m/s)
    assert abs(ahead[-1] - planned) <= 0.5       # held at the planned point
    assert ahead.max() <= planned + 0.5          # no overshoot past it
    assert math.hypot(d["vn_m_s"][-1], d["ve_m_s"][-1]) < 0.05 and abs(math.degrees(d["roll_rad"][-1])) < 0.5
