"""The scenario file's ``[firmware]`` table, checked against the firmware's parameter table."""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from typing import Any

from fc_firmware.params import ParamError, ParamTable

FIRMWARE_KEYS = ("params", "schedule")
SCHEDULE_KEYS = ("t_s", "params", "command", "target_m", "velocity_m_s", "altitude_m", "yaw_deg")
COMMANDS = ("apply_inertia", "arm", "disarm", "takeoff", "land", "rtl", "hold", "goto", "offboard_velocity",
            "offboard_position", "mission")
#: the extra keys each command takes (vectors of 3 numbers, NED), all others refused
COMMAND_KEYS = {"takeoff": ("altitude_m",), "goto": ("target_m", "yaw_deg"),
                "offboard_velocity": ("velocity_m_s", "yaw_deg"), "offboard_position": ("target_m", "yaw_deg")}
VECTOR_LIMIT = 10_000.0


@dataclass(frozen=True)
class ScheduledAction:
    """A parameter change or command at a simulation time (onboard, so lockstep runs reproduce it)."""

    time_us: int
    params: dict[str, float]
    command: str | None
    args: dict[str, Any] = field(default_factory=dict)     # the command's keys (COMMAND_KEYS)


class ConfigError(ValueError):
    """A firmware configuration that cannot be used; the message names file and key."""


def apply_firmware_table(table: ParamTable, firmware: Any, path: str) -> list[ScheduledAction]:
    """Apply ``[firmware.params]`` to ``table`` (all checked before any is set); return the schedule."""
    if not isinstance(firmware, dict):
        raise ConfigError(f"{path}: [firmware] must be a table")
    for key in firmware:
        if key not in FIRMWARE_KEYS:
            raise ConfigError(f"{path}: [firmware] unknown key {key!r}; allowed: {', '.join(FIRMWARE_KEYS)}")
    params = firmware.get("params", {})
    _check_params(table, params, f"{path}: [firmware.params]")
    schedule = _parse_schedule(table, firmware.get("schedule", []), path)
    try:
        table.update(params, source=f"{path}: [firmware.params]")
    except ParamError as exc:
        raise ConfigError(str(exc)) from None
    return schedule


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
        if not isinstance(e, dict):
            raise ConfigError(f"{where} must be a table")
        for key in e:
            if key not in SCHEDULE_KEYS:
                raise ConfigError(f"{where} unknown key {key!r}; allowed: {', '.join(SCHEDULE_KEYS)}")
        t = e.get("t_s")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
            raise ConfigError(f"{where} t_s = {t!r}: expected a time >= 0 s")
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
        params = e.get("params", {})
        _check_params(table, params, where)
        out.append(ScheduledAction(round(t * 1e6), dict(params), command, args))
    return sorted(out, key=lambda a: a.time_us)


def _check_arg(where: str, key: str, value: Any) -> None:
    def number(v: Any) -> bool:
        return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and abs(v) <= VECTOR_LIMIT
    if key in ("target_m", "velocity_m_s"):
        if not (isinstance(value, list) and len(value) == 3 and all(number(v) for v in value)):
            raise ConfigError(f"{where} {key} = {value!r}: expected [north, east, down], finite, |v| <= {VECTOR_LIMIT:g}")
    elif not number(value):
        raise ConfigError(f"{where} {key} = {value!r}: expected a finite number")


def load_firmware_table(table: ParamTable, path: str) -> list[ScheduledAction]:
    """Read a scenario/config TOML file, apply its ``[firmware]`` table and return its schedule."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    firmware = data.get("firmware", {})
    plant = data.get("plant", {})
    if isinstance(plant, dict) and isinstance(firmware, dict) and "sample_period_us" in plant:
        params = firmware.get("params", {})
        if isinstance(params, dict) and "VEH_PERIOD_US" not in params:
            # the controllers are designed for the plant's sample period unless told otherwise
            firmware = {**firmware, "params": {**params, "VEH_PERIOD_US": plant["sample_period_us"]}}
    return apply_firmware_table(table, firmware, path)
