"""Failure injection across the HIL link: what the plant models and how the firmware asks for it.

A ground station injects a failure with ``MAV_CMD_INJECT_FAILURE`` (param1 the failure unit,
param2 the failure type, param3 the instance: 0 every instance, n the n-th), as in PX4's SITL. The
firmware does not fake the failure in its own inputs: it forwards the command to the plant on the
HIL link (a ``COMMAND_LONG`` addressed to the plant's component, sent before the
``HIL_ACTUATOR_CONTROLS`` of an iteration), and the plant changes its sensor and motor models from
then on (:mod:`sitl_plant.failures`), so the firmware's estimator sees what a real failed sensor
gives it and the vehicle flies with the thrust a failed motor gives. This module is the contract
both processes share: which unit and type combinations the plant models (the firmware answers the
others ``MAV_RESULT_UNSUPPORTED``, as PX4's simulated sensors do), how many instances each unit has,
and the message (pure, no I/O).

Supported (PX4's ``FailureInjection`` of the simulated sensors and ``FailureInjector`` of the
motors): gyro, accelerometer, magnetometer, barometer: ok, off (no more readings: the HIL_SENSOR
``fields_updated`` bits cleared), stuck (the last reading repeated); GPS: ok, off (no fix sent),
stuck (the last fix repeated), wrong (PX4's offsets: +1° latitude and longitude, +100 m altitude,
velocity +5 north, -8 east, +2 down m/s); motor: ok, off (no thrust). ``ok`` clears every
failure of the unit's instances.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
PLANT_COMPONENT_ID = 51             # the plant's component on the HIL link (a PX4 simulator peer's)

UNIT_NAMES = {M.FAILURE_UNIT_SENSOR_GYRO: "gyro", M.FAILURE_UNIT_SENSOR_ACCEL: "accel",
              M.FAILURE_UNIT_SENSOR_MAG: "mag", M.FAILURE_UNIT_SENSOR_BARO: "baro",
              M.FAILURE_UNIT_SENSOR_GPS: "gps", M.FAILURE_UNIT_SENSOR_OPTICAL_FLOW: "optical_flow",
              M.FAILURE_UNIT_SENSOR_VIO: "vio", M.FAILURE_UNIT_SENSOR_DISTANCE_SENSOR: "distance_sensor",
              M.FAILURE_UNIT_SENSOR_AIRSPEED: "airspeed", M.FAILURE_UNIT_SYSTEM_BATTERY: "battery",
              M.FAILURE_UNIT_SYSTEM_MOTOR: "motor", M.FAILURE_UNIT_SYSTEM_SERVO: "servo",
              M.FAILURE_UNIT_SYSTEM_AVOIDANCE: "avoidance", M.FAILURE_UNIT_SYSTEM_RC_SIGNAL: "rc_signal",
              M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL: "mavlink_signal"}
TYPE_NAMES = {M.FAILURE_TYPE_OK: "ok", M.FAILURE_TYPE_OFF: "off", M.FAILURE_TYPE_STUCK: "stuck",
              M.FAILURE_TYPE_GARBAGE: "garbage", M.FAILURE_TYPE_WRONG: "wrong", M.FAILURE_TYPE_SLOW: "slow",
              M.FAILURE_TYPE_DELAYED: "delayed", M.FAILURE_TYPE_INTERMITTENT: "intermittent"}
UNITS = {name: unit for unit, name in UNIT_NAMES.items()}
TYPES = {name: kind for kind, name in TYPE_NAMES.items()}

OK, OFF, STUCK, WRONG = M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK, M.FAILURE_TYPE_WRONG
_SENSOR = frozenset({OK, OFF, STUCK})
#: the failure types the plant models, by unit
PLANT_TYPES: dict[int, frozenset[int]] = {
    M.FAILURE_UNIT_SENSOR_GYRO: _SENSOR, M.FAILURE_UNIT_SENSOR_ACCEL: _SENSOR, M.FAILURE_UNIT_SENSOR_MAG: _SENSOR,
    M.FAILURE_UNIT_SENSOR_BARO: _SENSOR, M.FAILURE_UNIT_SENSOR_GPS: frozenset({OK, OFF, STUCK, WRONG}),
    M.FAILURE_UNIT_SYSTEM_MOTOR: frozenset({OK, OFF}),
}
#: instances of each unit the plant has (param3 1..n; 0 means all of them)
INSTANCES: dict[int, int] = {**dict.fromkeys(PLANT_TYPES, 1), M.FAILURE_UNIT_SYSTEM_MOTOR: 4}


class Injection(NamedTuple):
    """One failure to inject: MAV_CMD_INJECT_FAILURE's params as integers."""

    unit: int
    type: int
    instance: int = 0

    @property
    def text(self) -> str:
        """E.g. ``gps off`` or ``motor 2 off``."""
        which = f" {self.instance}" if self.instance else ""
        return (f"{UNIT_NAMES.get(self.unit, f'unit {self.unit}')}{which} "
                f"{TYPE_NAMES.get(self.type, f'type {self.type}')}")

    def instances(self) -> range:
        """The 0-based instances it applies to (all of the unit's for instance 0)."""
        n = INSTANCES[self.unit]
        return range(n) if self.instance == 0 else range(self.instance - 1, self.instance)


def plant_models(inj: Injection) -> bool:
    """Does the plant model this unit and type?"""
    return inj.type in PLANT_TYPES.get(inj.unit, frozenset())


def valid_instance(inj: Injection) -> bool:
    return 0 <= inj.instance <= INSTANCES.get(inj.unit, 0)


def to_plant(inj: Injection) -> Any:
    """The COMMAND_LONG the firmware sends the plant for ``inj`` (to any system's plant component)."""
    return M.MAVLink_command_long_message(0, PLANT_COMPONENT_ID, M.MAV_CMD_INJECT_FAILURE, 0,
                                          float(inj.unit), float(inj.type), float(inj.instance), 0.0, 0.0, 0.0, 0.0)


def is_injection(m: Any) -> bool:
    """Is ``m`` (a message from the firmware) a failure injection?"""
    return m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_INJECT_FAILURE


def of_message(m: Any) -> Injection | None:
    """The injection a failure injection message carries, or None (params that are no integers)."""
    p = (m.param1, m.param2, m.param3)
    if not all(math.isfinite(v) and abs(v) < 2**31 for v in p):
        return None
    return Injection(*(round(v) for v in p))
