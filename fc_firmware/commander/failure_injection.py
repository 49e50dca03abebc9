"""MAV_CMD_INJECT_FAILURE: whether a failure is injected, and where it goes (pure).

As PX4 SITL: refused (``MAV_RESULT_DENIED``) unless ``SYS_FAILURE_EN`` is 1; a unit and type the
simulation does not model answered ``MAV_RESULT_UNSUPPORTED`` (PX4's simulated sensors and motor
failure injector answer so); an instance the vehicle does not have is ``DENIED`` (PX4 accepts it and
does nothing). An accepted failure is not applied here: it is forwarded to the plant
(:mod:`simlink.failures`), which changes what its sensors measure and what thrust its motors give.
The firmware's estimator then sees the failed sensor as it would a real one, and nothing in the
firmware reads the injected state. The battery is the exception, as in PX4: its simulator runs
beside the firmware (:mod:`fc_firmware.commander.battery`), so battery off (instance 0) makes that
simulator read empty and ok makes it read its charge again; the commander sees an empty pack.
"""
from __future__ import annotations

from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.parameters.params import Param, ParamGroup
from simlink.failures import INSTANCES, PLANT_TYPES, TYPE_NAMES, UNIT_NAMES, Injection, plant_models, valid_instance

__all__ = ["PARAMS", "Decision", "Injection", "decide"]

M = mavlink2
PARAMS = ParamGroup("SYS", [
    Param("SYS_FAILURE_EN", 0, 0, 1, "", "failure injection (MAV_CMD_INJECT_FAILURE; SITL): 0 refused, "
          "1 enabled", integer=True),
])
SUPPORTED = "; ".join(f"{UNIT_NAMES[u]}: {', '.join(TYPE_NAMES[t] for t in sorted(ts))}"
                      for u, ts in PLANT_TYPES.items()) + "; battery: ok, off"


BATTERY = M.FAILURE_UNIT_SYSTEM_BATTERY
BATTERY_TYPES = (M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF)


class Decision(NamedTuple):
    result: int                          # MAV_RESULT
    text: str                            # what was injected, or why not
    injection: Injection | None = None   # accepted: to forward to the plant
    battery_empty: bool | None = None    # accepted battery failure: the battery simulator reads empty or not


def decide(enabled: bool, unit: float, failure_type: float, instance: float) -> Decision:
    """The answer to MAV_CMD_INJECT_FAILURE (param1 unit, param2 type, param3 instance; finite)."""
    if not enabled:
        return Decision(M.MAV_RESULT_DENIED, "failure injection disabled (SYS_FAILURE_EN 0)")
    inj = Injection(round(unit), round(failure_type), round(instance))
    if inj.unit == BATTERY and inj.type in BATTERY_TYPES:
        if inj.instance != 0:
            return Decision(M.MAV_RESULT_DENIED, f"failure injection: battery instance {inj.instance} (0 only)")
        return Decision(M.MAV_RESULT_ACCEPTED, f"failure injected: {inj.text}", battery_empty=inj.type != M.FAILURE_TYPE_OK)
    if not plant_models(inj):
        return Decision(M.MAV_RESULT_UNSUPPORTED, f"failure injection: {inj.text} not supported ({SUPPORTED})")
    if not valid_instance(inj):
        return Decision(M.MAV_RESULT_DENIED, f"failure injection: {UNIT_NAMES[inj.unit]} instance {inj.instance} "
                        f"(0 all, 1..{INSTANCES[inj.unit]})")
    return Decision(M.MAV_RESULT_ACCEPTED, f"failure injected: {inj.text}", inj)
