"""RotorPy's PX4Multirotor as the plant of this project's firmware (a peer simulator on PX4's protocol).

    python3 -m pip install --no-deps 'rotorpy==3.0.0'        # its PX4 vehicle needs numpy, scipy, pymavlink
    python3 -m gcs_tools.rotorpy_peer --port 4560 --duration 10 &
    quadsitl fc --plant 127.0.0.1:4560 --scenario sitl_plant/scenarios/rotorpy_x_fig7.toml \
        --param EST_RATES_SRC=1 --once --no-gcs --log rp.tlog

RotorPy listens as PX4's simulators do (TCP, ``tcpin``), waits for a HEARTBEAT, then per step of
``--step-s``: sends HIL_STATE_QUATERNION and HIL_SENSOR, waits at most 10 ms of wall time for a
HIL_ACTUATOR_CONTROLS (controls[i] = omega_i / omega_max, PX4 motor order) and integrates with it,
or with the motors stopped if none came. The vehicle is its ``px4_sihsim_quadx_params`` preset:
:data:`simlink.airframe.ROTORPY_X` is the same airframe for the firmware.

RotorPy 3.0.0 sends HIL_STATE_QUATERNION's body rates in its FLU body frame while its quaternion
and HIL_SENSOR gyro are FRD (as MAVLink specifies): the firmware takes the rates from the gyro
(``EST_RATES_SRC`` = 1). ``--frd-rates`` instead sends them in FRD (pitch and yaw rate negated),
for a firmware that reads them from HIL_STATE_QUATERNION.

At the end a JSON summary goes to ``--stats``: steps, steps flown without an answer (motors
stopped), answers that echoed an older sample, the wall time per step.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

INITIAL_ALTITUDE_M = 2.0


def _hover_state(quad_params: dict, altitude_m: float) -> dict:
    """Level, at rest ``altitude_m`` above RotorPy's ground, rotors at the hover speed."""
    omega = float(np.sqrt(quad_params["mass"] * 9.81 / (quad_params["num_rotors"] * quad_params["k_eta"])))
    return {"x": np.array([0.0, 0.0, altitude_m]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
            "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(quad_params["num_rotors"], omega)}


def make_vehicle(port: int, altitude_m: float, frd_rates: bool) -> Any:
    """RotorPy's PX4Multirotor (its quad-X preset) listening on 127.0.0.1:``port``; returns once the
    firmware's first HEARTBEAT came (RotorPy's constructor waits for it)."""
    from rotorpy.vehicles.px4_multirotor import PX4Multirotor
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params

    class Counted(PX4Multirotor):     # RotorPy's own behaviour; only counted (and, if asked, FRD rates)
        def __init__(self, *a: Any, **kw: Any) -> None:
            self.unanswered = self.stale = 0
            super().__init__(*a, **kw)

        def _fetch_latest_px4_control(self, blocking: bool = True):
            msg = self.conn.recv_match(type="HIL_ACTUATOR_CONTROLS", blocking=blocking, timeout=0.01)
            if msg is None:
                self.unanswered += 1
                return None
            if msg.time_usec != int(self.t * 1e6):
                self.stale += 1
            return {"cmd_motor_speeds": [c * self.rotor_speed_max for c in msg.controls[:self.num_rotors]]}

        def _send_hil_state_quaternion(self, state, statedot):
            if frd_rates:
                w = state["w"]
                state = {**state, "w": np.array([w[0], -w[1], -w[2]])}
            super()._send_hil_state_quaternion(state, statedot)

    return Counted(quad_params, initial_state=_hover_state(quad_params, altitude_m),
                   mavlink_url=f"tcpin:127.0.0.1:{port}")


def fly(port: int, duration_s: float, step_s: float, altitude_m: float, frd_rates: bool) -> dict:
    vehicle = make_vehicle(port, altitude_m, frd_rates)
    state = vehicle.initial_state
    control = {"cmd_motor_speeds": np.zeros(vehicle.num_rotors)}
    steps = round(duration_s / step_s)
    start = time.monotonic()
    for _ in range(steps):
        state = vehicle.step(state, control, step_s)
    wall = time.monotonic() - start
    vehicle.conn.close()
    return {"steps": steps, "unanswered": vehicle.unanswered, "stale_answers": vehicle.stale,
            "wall_s": wall, "wall_ms_per_step": wall / max(steps, 1) * 1e3,
            "final_altitude_m": float(state["x"][2]), "final_q_xyzw": [float(c) for c in state["q"]]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m gcs_tools.rotorpy_peer", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", type=int, default=4560, help="TCP port RotorPy listens on (default 4560)")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    ap.add_argument("--step-s", type=float, default=0.01, help="RotorPy's step = the sample period (default 0.01)")
    ap.add_argument("--altitude", type=float, default=INITIAL_ALTITUDE_M, help="start hovering this high [m]")
    ap.add_argument("--frd-rates", action="store_true", help="send HIL_STATE_QUATERNION rates in FRD (see above)")
    ap.add_argument("--stats", help="write the run's summary (JSON) here")
    a = ap.parse_args(argv)
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        print("rotorpy is not installed: python3 -m pip install --no-deps 'rotorpy==3.0.0'", file=sys.stderr)
        return 2
    summary = fly(a.port, a.duration, a.step_s, a.altitude, a.frd_rates)
    print("rotorpy_peer: " + json.dumps(summary), file=sys.stderr)
    if a.stats:
        with open(a.stats, "w") as f:
            json.dump(summary, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
