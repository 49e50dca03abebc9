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

:func:`fly_lockstep` flies RotorPy's PX4Multirotor, constructed and stepped as its users do (on its
ground, its own integrator and aerodynamics), with the firmware in this process instead of behind
TCP: the MAVLink connection RotorPy opens is a :class:`LockstepLink` that hands each sample's
messages to the firmware (as a receiver decodes them) and RotorPy's wait for the answer returns
the firmware's answer, or the one ``answer_delay_samples`` samples older (none before the first:
RotorPy stops the motors), as RotorPy consumes them once a slow firmware iteration has put it
behind. Deterministic: no wall clock, RotorPy's noise from numpy's seeded global generator.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import deque
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, NamedTuple, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

INITIAL_ALTITUDE_M = 2.0


def _hover_state(quad_params: dict, altitude_m: float) -> dict:
    """Level, at rest ``altitude_m`` above RotorPy's ground, rotors at the hover speed."""
    omega = float(np.sqrt(quad_params["mass"] * 9.81 /   # RotorPy's own g (Multirotor.g)
                               (quad_params["num_rotors"] * quad_params["k_eta"])))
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


class _Capture(mavlink2.MAVLink):
    """RotorPy's ``conn.mav``: its ``*_send`` calls build the messages; they are kept, not packed."""

    def __init__(self) -> None:
        super().__init__(None)
        self.sent: list = []

    def send(self, mavmsg: Any, force_mavlink1: bool = False) -> None:
        self.sent.append(mavmsg)


class LockstepLink:
    """The connection PX4Multirotor talks to, with the firmware of ``flight`` (an
    :class:`gcs_tools.engine.InProcessFlight`) behind it; see :func:`fly_lockstep`."""

    def __init__(self, flight: Any, answer_delay_samples: int = 0) -> None:
        self.flight = flight
        self.mav = _Capture()
        self.late: deque = deque([None] * answer_delay_samples)
        self.samples = self.unanswered = self.stale = 0

    def wait_heartbeat(self, *args: Any, **kwargs: Any) -> None:
        """The firmware is here already: nothing to wait for."""

    def recv_match(self, type: str | None = None, blocking: bool = False, timeout: float | None = None) -> Any:
        """The sample RotorPy has just sent flown by the firmware; the answer it gets now."""
        from simlink.wire import through_wire
        from sitl_plant.simulator import SampleOut

        msgs, self.mav.sent = tuple(self.mav.sent), []
        t_us = msgs[0].time_usec
        self.late.append(self.flight.firmware(SampleOut(t_us, msgs, (), ())))
        self.samples += 1
        answer = self.late.popleft()
        if answer is None:
            self.unanswered += 1
            return None
        self.stale += answer.time_usec != t_us
        return through_wire(answer)

    def close(self) -> None:
        """Nothing to close."""


class LockstepFlight(NamedTuple):
    data: Any                   # gcs_tools.logread.FlightData: the firmware's log
    steps: int
    unanswered: int             # steps RotorPy flew without an answer (motors stopped)
    stale: int                  # answers of an older sample than the one they answered
    final_state: dict           # RotorPy's state at the end (ENU, FLU)
    wall_s: float


@contextmanager
def _rotorpy_connects_to(link: LockstepLink) -> Iterator[None]:
    """RotorPy's ``mavutil.mavlink_connection`` returns ``link`` while inside."""
    from rotorpy.vehicles import px4_multirotor

    saved = px4_multirotor.mavutil.mavlink_connection
    px4_multirotor.mavutil.mavlink_connection = lambda *a, **kw: link
    try:
        yield
    finally:
        px4_multirotor.mavutil.mavlink_connection = saved


def fly_lockstep(path: Path, duration_s: float, answer_delay_samples: int = 0, seed: int = 0,
                 params: Sequence[str] = (), step_s: float = 0.01) -> LockstepFlight:
    """Scenario ``path``'s firmware (airframe, parameters, schedule; its ``[plant]`` otherwise
    unused) flying RotorPy 3.0.0's PX4Multirotor with its ``px4_sihsim_quadx_params`` preset,
    constructed with RotorPy's defaults (at rest on its ground at the origin, ground contact and
    aerodynamics on, lockstep), stepped ``step_s`` at a time for ``duration_s``."""
    from rotorpy.vehicles.px4_multirotor import PX4Multirotor
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params

    from gcs_tools.engine import InProcessFlight, MemoryLog

    flight = InProcessFlight(Path(path), "", params, duration_s, progress_s=1e9)
    memory = MemoryLog()
    flight.fw.flog = memory
    link = LockstepLink(flight, answer_delay_samples)
    np.random.seed(seed)                    # RotorPy's IMU and motor noise draw from numpy's global generator
    start = time.monotonic()
    try:
        with _rotorpy_connects_to(link):
            vehicle = PX4Multirotor(quad_params, mavlink_url="lockstep", enable_ground=True)
        state = vehicle.initial_state
        control = {"cmd_motor_speeds": np.zeros(vehicle.num_rotors)}
        steps = round(duration_s / step_s)
        for _ in range(steps):
            state = vehicle.step(state, control, step_s)
    finally:
        flight.fw.close()
    return LockstepFlight(memory.data(), steps, link.unanswered, link.stale, state, time.monotonic() - start)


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
