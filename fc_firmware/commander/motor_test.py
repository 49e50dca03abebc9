"""Motor test on the ground (MAV_CMD_DO_MOTOR_TEST), as PX4's commander and output module do it (pure).

A request is decided here (:meth:`MotorTest.request`) and, once accepted, the tested rotor runs
at its throttle until its timeout (:meth:`MotorTest.output`): the autopilot hands that output to
the mixer's place in the inner loop, so the rotor command reaches the plant exactly as the
mixer's would (rotor speed / MOT_OMEGA_MAX), and the shell marks the outputs live while a test
runs. PX4's rules (``Commander::handle_command_motor_test``):

* refused (DENIED) while armed, or when COM_MOT_TEST_EN is not 1;
* param1 the motor (1..4, the mixer's rotor order); another number: DENIED (PX4 passes it on and
  the output module ignores it);
* param2 the throttle type: only 0 (MOTOR_TEST_THROTTLE_PERCENT), else UNSUPPORTED;
* param3 the throttle in percent, clamped to 0..100; 0 stops that motor;
* param4 the timeout in seconds; 0 or more than 3 s: 3 s (PX4's limit);
* param5 the motor count: 0 or 1 (one motor), more: UNSUPPORTED; param6 (order) not used.

Each motor has its own test (a new request for it replaces the old one); arming ends every test.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.parameters.params import Param, ParamGroup, ParamTable

M = mavlink2

PARAMS = ParamGroup("COM", [
    Param("COM_MOT_TEST_EN", 1, 0, 1, "", "motor test (MAV_CMD_DO_MOTOR_TEST, disarmed only): 1 allowed (PX4)",
          integer=True),
])

ROTORS = 4
MAX_TIMEOUT_US = 3_000_000            # PX4: a test never runs longer, and 0 means this long


class Answer(NamedTuple):
    result: int                       # MAV_RESULT
    text: str                         # what it did, or why not


class _Run(NamedTuple):
    throttle: float                   # rotor speed / MOT_OMEGA_MAX
    until_us: int


class MotorTest:
    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self._runs: dict[int, _Run] = {}

    @property
    def running(self) -> bool:
        """A rotor is under test (as of the last :meth:`output`): the outputs are live, though disarmed."""
        return bool(self._runs)

    def request(self, armed: bool, now_us: int, motor: float, throttle_type: float, throttle_pct: float,
                timeout_s: float, count: float) -> Answer:
        """MAV_CMD_DO_MOTOR_TEST's param1..5 (finite) at ``now_us``: PX4's answer."""
        if armed:
            return Answer(M.MAV_RESULT_DENIED, "motor test: refused while armed")
        if int(self.params["COM_MOT_TEST_EN"]) != 1:
            return Answer(M.MAV_RESULT_DENIED, "motor test: disabled (COM_MOT_TEST_EN 0)")
        if round(throttle_type) != M.MOTOR_TEST_THROTTLE_PERCENT:
            return Answer(M.MAV_RESULT_UNSUPPORTED, f"motor test: throttle type {throttle_type:g} not supported "
                          "(0: percent)")
        if round(count) > 1:
            return Answer(M.MAV_RESULT_UNSUPPORTED, f"motor test: motor count {count:g} not supported (one motor)")
        index = math.floor(motor + 0.5) - 1
        if not 0 <= index < ROTORS:
            return Answer(M.MAV_RESULT_DENIED, f"motor test: no motor {motor:g} (1..{ROTORS})")
        throttle = min(max(throttle_pct / 100.0, 0.0), 1.0)
        if throttle <= 0.0:
            self._runs.pop(index, None)
            return Answer(M.MAV_RESULT_ACCEPTED, f"motor test: motor {index + 1} stopped")
        timeout_us = round(timeout_s * 1e6)
        if timeout_us <= 0 or timeout_us > MAX_TIMEOUT_US:
            timeout_us = MAX_TIMEOUT_US
        self._runs[index] = _Run(throttle, now_us + timeout_us)
        return Answer(M.MAV_RESULT_ACCEPTED, f"motor test: motor {index + 1} at {throttle * 100:g} % "
                      f"for {timeout_us / 1e6:g} s")

    def output(self, now_us: int) -> tuple[float, float, float, float] | None:
        """The rotor commands (rotor speed / MOT_OMEGA_MAX) of the tests still running at
        ``now_us``, the others 0; None when none runs."""
        self._runs = {k: r for k, r in self._runs.items() if now_us < r.until_us}
        if not self._runs:
            return None
        runs = self._runs
        r0, r1, r2, r3 = (runs[k].throttle if k in runs else 0.0 for k in range(ROTORS))
        return (r0, r1, r2, r3)

    def stop(self) -> None:
        self._runs.clear()
