"""An injected failure (MAV_CMD_INJECT_FAILURE, forwarded by the firmware: :mod:`simlink.failures`)
as the plant's own fault events (pure).

The plant has one set of fault models: the scenario's fault events (:mod:`sitl_plant.sensors`,
``motor_fault`` of :mod:`sitl_plant.vehicle`). An injection is translated into those events and
applied like a scenario event, so it is reported to the firmware's log the same way
("plant event: gps fault lost"):

========= ======================= ======================= ===================== ==================
unit      ok                      off                     stuck                 wrong
========= ======================= ======================= ===================== ==================
gyro      ``gyro_fault`` none     ``gyro_fault`` off      ``gyro_fault`` stuck
accel     ``accel_fault`` none    ``accel_fault`` off     ``accel_fault`` stuck
mag       ``mag_fault`` none      ``mag_fault`` off       ``mag_fault`` stuck
baro      ``baro_fault`` none     ``baro_fault`` off      ``baro_fault`` freeze
gps       ``gps_fault`` none      ``gps_fault`` lost      ``gps_fault`` stuck   ``gps_fault`` wrong
motor n   ``motor_fault`` n x1    ``motor_fault`` n x0
========= ======================= ======================= ===================== ==================

Motor instance 0 is every motor. Anything else (another unit or type, an instance the plant does
not have, non-finite params) is no event at all: the firmware does not forward it (it answers
UNSUPPORTED or DENIED), and a plant that receives it anyway counts it and changes nothing.
"""
from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from simlink.failures import Injection, plant_models, valid_instance

M = mavlink2
_SENSOR_EVENTS = {M.FAILURE_UNIT_SENSOR_GYRO: "gyro_fault", M.FAILURE_UNIT_SENSOR_ACCEL: "accel_fault",
                  M.FAILURE_UNIT_SENSOR_MAG: "mag_fault", M.FAILURE_UNIT_SENSOR_BARO: "baro_fault",
                  M.FAILURE_UNIT_SENSOR_GPS: "gps_fault"}
_FAULT_NAMES = {M.FAILURE_TYPE_OK: "none", M.FAILURE_TYPE_OFF: "off", M.FAILURE_TYPE_STUCK: "stuck",
                M.FAILURE_TYPE_WRONG: "wrong"}
#: the fault names a model calls differently
_RENAMED = {("baro_fault", "stuck"): "freeze", ("gps_fault", "off"): "lost"}


def events(inj: Injection) -> list[tuple[str, dict[str, Any]]]:
    """The plant fault events (kind, values) that carry out ``inj``; empty when the plant has none."""
    if not (plant_models(inj) and valid_instance(inj)):
        return []
    if inj.unit == M.FAILURE_UNIT_SYSTEM_MOTOR:
        scale = 1.0 if inj.type == M.FAILURE_TYPE_OK else 0.0
        return [("motor_fault", {"motor": i + 1, "thrust_scale": scale}) for i in inj.instances()]
    kind = _SENSOR_EVENTS[inj.unit]
    fault = _FAULT_NAMES[inj.type]
    return [(kind, {"fault": _RENAMED.get((kind, fault), fault)})]
