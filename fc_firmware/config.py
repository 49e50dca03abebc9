"""The scenario file's ``[firmware]`` table, checked against the firmware's parameter table."""
from __future__ import annotations

import tomllib
from typing import Any

from .params import ParamError, ParamTable

FIRMWARE_KEYS = ("params",)


class ConfigError(ValueError):
    """A firmware configuration that cannot be used; the message names file and key."""


def apply_firmware_table(table: ParamTable, firmware: Any, path: str) -> None:
    """Apply ``[firmware.params]`` to ``table``; every value is checked before any is set."""
    if not isinstance(firmware, dict):
        raise ConfigError(f"{path}: [firmware] must be a table")
    for key in firmware:
        if key not in FIRMWARE_KEYS:
            raise ConfigError(f"{path}: [firmware] unknown key {key!r}; allowed: {', '.join(FIRMWARE_KEYS)}")
    params = firmware.get("params", {})
    if not isinstance(params, dict):
        raise ConfigError(f"{path}: [firmware.params] must be a table of NAME = value")
    for name in params:
        if name not in table:
            raise ConfigError(f"{path}: [firmware.params] unknown parameter {name!r}")
    try:
        table.update(params, source=f"{path}: [firmware.params]")
    except ParamError as exc:
        raise ConfigError(str(exc)) from None


def load_firmware_table(table: ParamTable, path: str) -> None:
    """Read a scenario/config TOML file and apply its ``[firmware]`` table."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    apply_firmware_table(table, data.get("firmware", {}), path)
