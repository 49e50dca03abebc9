"""The firmware's one parameter table, collected from every module's declaration.

Each module declares its parameters next to the code that uses them (a ``PARAMS`` group, or a list
of groups); this is the one place that lists the modules, in the order of MAVLink's
``param_index`` (new groups are appended, so existing indices stay).
"""
from __future__ import annotations

from fc_firmware.commander import battery
from fc_firmware.commander import commander
from fc_firmware.commander import failure_injection
from fc_firmware.commander import motor_test
from fc_firmware.vehicle import inner_loop
from fc_firmware.navigator import geofence
from fc_firmware.land_detector import land_detector
from fc_firmware.setpoints import follow, manual_tasks, orbit
from fc_firmware.navigator import navigator
from fc_firmware.commander import plant_watch
from fc_firmware.setpoints import attitude_targets
from fc_firmware.vehicle import state_input
from fc_firmware.control import attitude, discrete, height, miac, mixer, motors, mrac, position, reference, supervisor, yaw
from fc_firmware.control import cascade, indi
from fc_firmware.estimation import attitude as attitude_estimation, health as estimation_health
from fc_firmware.estimation import inputs as estimation_inputs, position as position_estimation
from fc_firmware.mavlink import rx_budget
from fc_firmware.navigator.mission import executor
from fc_firmware.parameters.params import ParamGroup, ParamTable

ALL_GROUPS: tuple[ParamGroup, ...] = (
    inner_loop.PARAMS, attitude.PARAMS, miac.PARAMS, mrac.PARAMS, supervisor.PARAMS, height.PARAMS,
    yaw.PARAMS, mixer.PARAMS, reference.PARAMS, attitude_targets.PARAMS, *commander.PARAMS, position.PARAMS,
    *navigator.PARAMS, manual_tasks.PARAMS, land_detector.PARAMS, *battery.PARAMS,
    attitude_estimation.PARAMS, position_estimation.PARAMS, estimation_health.PARAMS, state_input.PARAMS,
    mixer.CA_PARAMS, motors.PARAMS, discrete.PARAMS,
    executor.PARAMS, geofence.PARAMS,
    estimation_inputs.PARAMS,
    plant_watch.PARAMS, rx_budget.PARAMS,
    orbit.PARAMS, follow.PARAMS,
    failure_injection.PARAMS,
    cascade.PARAMS, indi.PARAMS,
    motor_test.PARAMS,
)


def make_param_table() -> ParamTable:
    """A table with every parameter at its default."""
    return ParamTable(ALL_GROUPS)
