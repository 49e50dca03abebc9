"""The scenario file's ``[firmware]`` table, checked against the firmware's parameter table.

The scenario's airframe (``[plant] airframe``, :mod:`simlink.airframe`) reaches the firmware as
parameters (:func:`airframe_params`), under the file's own ``[firmware.params]``: the firmware
never imports the plant.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from fc_firmware.control import mixer
from fc_firmware.parameters.params import ParamError, ParamTable
from simlink import airframe as airframe_mod
from simlink import failures, tables, textfile

FIRMWARE_KEYS = ("params", "schedule")
SCHEDULE_KEYS = ("t_s", "params", "command", "target_m", "velocity_m_s", "altitude_m", "yaw_deg", "center_m", "radius_m",
                 "speed_m_s", "yaw_behaviour", "target_velocity_m_s", "unit", "failure", "instance")
COMMANDS = ("apply_inertia", "arm", "disarm", "takeoff", "land", "rtl", "hold", "goto", "offboard_velocity",
            "offboard_position", "mission", "orbit", "follow", "inject_failure")
#: the extra keys each command takes (vectors of 3 numbers, NED), all others refused
COMMAND_KEYS = {"takeoff": ("altitude_m",), "goto": ("target_m", "yaw_deg"),
                "offboard_velocity": ("velocity_m_s", "yaw_deg"), "offboard_position": ("target_m", "yaw_deg"),
                "orbit": ("center_m", "radius_m", "speed_m_s", "yaw_behaviour"),
                "follow": ("target_m", "target_velocity_m_s"),
                "inject_failure": ("unit", "failure", "instance")}
VECTOR_KEYS = ("target_m", "velocity_m_s", "center_m", "target_velocity_m_s")     # [north, east, down]
#: inject_failure's names (MAV_CMD_INJECT_FAILURE's FAILURE_UNIT and FAILURE_TYPE, simlink.failures)
CHOICES = {"unit": tuple(failures.UNITS), "failure": tuple(failures.TYPES)}
VECTOR_LIMIT = 10_000.0


@dataclass(frozen=True)
class ScheduledAction:
    """A parameter change or command at a simulation time (onboard, so lockstep runs reproduce it)."""

    time_us: int
    params: dict[str, float]
    command: str | None
    args: dict[str, Any] = field(default_factory=dict)     # the command's keys (COMMAND_KEYS)


class ConfigError(tables.TableError):
    """A firmware configuration that cannot be used; the message names file and key."""


def airframe_params(af: airframe_mod.Airframe) -> dict[str, float]:
    """The firmware parameters of airframe ``af``.

    Its physics: VEH_MASS, VEH_ARM_L (the lever L), ATT_J_X, ATT_J_Y (the design inertia), MOT_B,
    MOT_D, MOT_OMEGA_MAX, MOT_TAU_S and the rotor table CA_ROTOR{n}_PX/PY/DIR. The tilt loops' pole
    ATT_POLE is the airframe's (``att_pole``: chosen for its motor lag). And the designs that
    follow from it, scaled from the paper's values so each loop keeps the paper's dynamics: the tilt
    limits and the MIAC start value, gate and bounds with J/L (the same angular acceleration per
    newton of u; the PX4 cascade's gains are fractions of ATT_U_MAX, so they follow), INDI's actuator
    model the motor lag, the height loop's gain and thrust limits with the mass, the yaw-rate gain and limit
    with Jz. ``paper_plus`` gives the defaults exactly (every factor is 1.0)."""
    ref = airframe_mod.PAPER_PLUS
    j, j_ref = 0.5 * (af.jx_kg_m2 + af.jy_kg_m2), 0.5 * (ref.jx_kg_m2 + ref.jy_kg_m2)
    per_lever = (j / af.lever_m) / (j_ref / ref.lever_m)      # u [N] for the same angular acceleration
    inertia = j / j_ref
    mass = af.mass_kg / ref.mass_kg
    yaw = af.jz_kg_m2 / ref.jz_kg_m2
    out: dict[str, float] = {
        "VEH_MASS": af.mass_kg, "VEH_ARM_L": af.lever_m, "ATT_J_X": af.jx_kg_m2, "ATT_J_Y": af.jy_kg_m2,
        "MOT_B": af.thrust_b_ns2, "MOT_D": af.drag_d_nms2, "MOT_OMEGA_MAX": af.omega_max_rad_s,
        "MOT_TAU_S": af.motor_tau_s, "ATT_POLE": af.att_pole,
        "ATT_U_MAX": 2.0 * per_lever, "MIAC_B0": 1.25e-2 / per_lever, "MIAC_U_MIN": 0.01 * per_lever,
        "MIAC_J_MIN": 1e-3 * inertia, "MIAC_J_MAX": 1.0 * inertia,
        "HGT_GAIN": -70.0 * mass, "HGT_U1_MIN": 1.0 * mass, "HGT_U1_MAX": 15.0 * mass,
        "YAW_KP": 0.1 * yaw, "YAW_U4_MAX": 0.05 * yaw,
        "INDI_ACT_TAU_S": af.motor_tau_s,
    }
    for n, r in enumerate(af.rotors):
        out.update({f"CA_ROTOR{n}_PX": r.x_m, f"CA_ROTOR{n}_PY": r.y_m, f"CA_ROTOR{n}_DIR": r.spin})
    return out


def apply_firmware_table(table: ParamTable, firmware: Any, path: str) -> list[ScheduledAction]:
    """Apply ``[firmware.params]`` to ``table`` (all checked before any is set); return the schedule."""
    tables.table(f"{path}: [firmware]", firmware, FIRMWARE_KEYS, ConfigError)
    params = firmware.get("params", {})
    _check_params(table, params, f"{path}: [firmware.params]")
    schedule = _parse_schedule(table, firmware.get("schedule", []), path)
    try:
        table.update(params, source=f"{path}: [firmware.params]")
    except ParamError as exc:
        raise ConfigError(str(exc)) from None
    check_allocation(table, f"{path}: [firmware.params]")
    return schedule


def check_allocation(table: ParamTable, where: str) -> None:
    """ConfigError if the rotor table (CA_ROTOR*, VEH_ARM_L) cannot be mixed (the firmware would keep
    its last mixer in flight; at the start there is none to keep)."""
    try:
        mixer.Allocation.from_params(table.values)
    except mixer.AllocationError as exc:
        raise ConfigError(f"{where} CA_ROTOR*, VEH_ARM_L: {exc}") from None


def _check_params(table: ParamTable, params: Any, where: str) -> None:
    if not isinstance(params, dict):
        raise ConfigError(f"{where} must be a table of NAME = value")
    for name, value in params.items():
        if name not in table:
            raise ConfigError(f"{where}: unknown parameter {name!r}")
        try:
            table.spec(name).check(value)
        except ParamError as exc:
            raise ConfigError(f"{where}: {exc}") from None


def _parse_schedule(table: ParamTable, entries: Any, path: str) -> list[ScheduledAction]:
    if not isinstance(entries, list):
        raise ConfigError(f"{path}: [firmware] schedule must be an array of tables ([[firmware.schedule]])")
    out = []
    for i, e in enumerate(entries):
        where = f"{path}: [firmware.schedule #{i + 1}]"
        tables.table(where, e, SCHEDULE_KEYS, ConfigError, required=("t_s",))
        t = tables.number(where, "t_s", e["t_s"], 0.0, unit="s", error=ConfigError)
        command = e.get("command")
        if command is not None and command not in COMMANDS:
            raise ConfigError(f"{where} command = {command!r}: expected one of {', '.join(COMMANDS)}")
        args = {k: v for k, v in e.items() if k not in ("t_s", "params", "command")}
        allowed = COMMAND_KEYS.get(command or "", ())
        for key, value in args.items():
            if key not in allowed:
                raise ConfigError(f"{where} {key!r} does not go with command {command!r}"
                                  + (f" (it takes: {', '.join(allowed)})" if allowed else ""))
            _check_arg(where, key, value)
        for key in ("target_m", "velocity_m_s"):
            if key in allowed and key not in args:
                raise ConfigError(f"{where} command {command!r} needs {key} = [north, east, down]")
        for key in CHOICES:
            if key in allowed and key not in args:
                raise ConfigError(f"{where} command {command!r} needs {key} = one of {', '.join(CHOICES[key])}")
        params = e.get("params", {})
        _check_params(table, params, where)
        out.append(ScheduledAction(round(t * 1e6), dict(params), command, args))
    return sorted(out, key=lambda a: a.time_us)


def _check_arg(where: str, key: str, value: Any) -> None:
    if key in VECTOR_KEYS:
        tables.vector(where, key, value, 3, -VECTOR_LIMIT, VECTOR_LIMIT, error=ConfigError)
    elif key in CHOICES:
        if value not in CHOICES[key]:
            raise ConfigError(f"{where} {key} = {value!r}: expected one of {', '.join(CHOICES[key])}")
    elif key == "instance":
        tables.number(where, key, value, 0, 255, integer=True, error=ConfigError)
    else:
        tables.number(where, key, value, error=ConfigError)


def load_firmware_table(table: ParamTable, path: str) -> list[ScheduledAction]:
    """Read a scenario/config TOML file, apply its ``[firmware]`` table and return its schedule."""
    data = textfile.read_toml(path, "configuration file", ConfigError)
    firmware = data.get("firmware", {})
    plant = data.get("plant", {})
    if isinstance(plant, dict) and isinstance(firmware, dict) and isinstance(firmware.get("params", {}), dict):
        derived: dict[str, Any] = {}
        if "airframe" in plant:       # the airframe's parameters, under the file's own
            try:
                derived.update(airframe_params(airframe_mod.get(plant["airframe"])))
            except airframe_mod.AirframeError as exc:
                raise ConfigError(f"{path}: [plant] airframe: {exc}") from None
        if "sample_period_us" in plant:
            # the controllers are designed for the plant's sample period unless told otherwise
            derived["VEH_PERIOD_US"] = plant["sample_period_us"]
        if derived:
            firmware = {**firmware, "params": {**derived, **firmware.get("params", {})}}
    return apply_firmware_table(table, firmware, path)
