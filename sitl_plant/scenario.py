"""Scenario files (TOML): plant parameters, initial state, sensors, timed events, firmware parameters.

Every key is checked: an unknown key, a wrong type or an out-of-range value
raises :class:`ScenarioError` naming the file, the key and what is allowed. The keys of
``[sensors]``, its sub-tables ``[sensors.imu]``, ``[sensors.baro]``, ``[sensors.mag]``,
``[sensors.gps]`` and the sensor fault events are declared by the sensor models
(:mod:`sitl_plant.sensors`); the schema itself is :mod:`sitl_plant.schema`.
This module checks the plant's sections; the ``[firmware]`` and ``[mission]`` tables belong to the
firmware, which checks them against its own parameter table when it reads the same file
(:func:`fc_firmware.parameters.config.load_firmware_table`, :func:`fc_firmware.navigator.mission.plan.load`;
``quadsitl run`` and ``up`` check both sides before any process starts). The plant never imports the firmware. The ``[[expect]]`` tables
(what the flight must achieve) are kept raw in :attr:`Scenario.expect` for
``gcs_tools.expectations``, which checks and evaluates them; the plant ignores them.

Example::

    [scenario]
    name = "fig4"
    duration_s = 5.0
    seed = 1

    [plant]
    jx_kg_m2 = 0.01

    [initial]
    roll_deg = 70.0
    pitch_deg = 70.0

    [[events]]
    t_s = 1.2
    type = "torque"
    torque_nm = [0.25, 0.25, 0.0]

    [firmware.params]
    VEH_ARM_START = 1
"""
from __future__ import annotations

import importlib.resources
from dataclasses import dataclass, field, fields as dc_fields, replace
from pathlib import Path
from typing import Any

from simlink import airframe as airframe_mod
from simlink import tables, textfile
from sitl_plant import sensors as sensors_mod
from sitl_plant.model import PlantParams
from sitl_plant.schema import Key, ScenarioError, check_table, vector


def shipped_dir() -> Path:
    """Where the shipped scenarios are: ``sitl_plant/scenarios/``, package data of any install."""
    # a regular package on the file system (a wheel, an editable install, the source tree): a real path
    return Path(str(importlib.resources.files("sitl_plant") / "scenarios"))


def shipped() -> list[str]:
    """The names of the shipped scenarios (``default``, ``fig4``, ...), sorted."""
    return sorted(f.stem for f in shipped_dir().glob("*.toml"))


def resolve(name: str | Path) -> Path:
    """A scenario file: ``name`` itself if it is a file, else the shipped scenario of that name
    (``fig4`` or ``fig4.toml`` -> ``sitl_plant/scenarios/fig4.toml``)."""
    p = Path(name)
    if p.is_file():
        return p
    stem = p.name[:-len(".toml")] if p.name.endswith(".toml") else p.name
    if p.name == str(name) and stem in shipped():      # a bare name, not a path to a missing file
        return shipped_dir() / f"{stem}.toml"
    raise ScenarioError(f"{name}: no such file, nor a shipped scenario ({', '.join(shipped())})")


_PLANT_RANGES = {  # name: (lo, hi)
    "mass_kg": (1e-3, 100.0), "arm_length_m": (1e-3, 10.0),
    "jx_kg_m2": (1e-5, 10.0), "jy_kg_m2": (1e-5, 10.0), "jz_kg_m2": (1e-5, 10.0), "jr_kg_m2": (0.0, 1.0),
    "drag_d_nms2": (1e-12, 1.0), "thrust_b_ns2": (1e-10, 1.0), "gravity_m_s2": (0.0, 100.0),
    "omega_max_rad_s": (1.0, 1e5), "motor_tau_s": (0.0, 1.0),
    "rotor_drag_kd_n_s2_m": (0.0, 1.0), "rotor_drag_kz_n_s2_m": (0.0, 1.0),
}
#: the airframe's values, overridden by any of the keys above (the plant flies these; the firmware's
#: parameters keep the airframe's, as a design that does not know the plant exactly)
PLANT_KEYS = [Key("airframe", str, choices=tuple(airframe_mod.AIRFRAMES),
                  desc="the vehicle (simlink/airframe.py); the other keys override its values")] + [
    Key(f.name, float, *_PLANT_RANGES[f.name]) for f in dc_fields(PlantParams) if f.name in _PLANT_RANGES] + [
    Key("sample_period_us", int, 100, 1_000_000, desc="sample period T of plant and firmware loop"),
    Key("substeps", int, 1, 1000, desc="RK4 steps per sample period"),
    Key("ground_z_m", float, -1e6, 1e6, desc="NED height of a flat ground (default: none, free space)"),
    Key("body_drag_quad_n_s2_m2", float, 0.0, 100.0, length=3, desc="body drag quadratic in airspeed, body x y z"),
    Key("body_drag_lin_n_s_m", float, 0.0, 100.0, length=3, desc="body drag linear in airspeed, body x y z"),
    Key("sample_delay_samples", int, 0, 1000, desc="transport delay plant -> firmware: samples measured N earlier"),
    Key("answer_delay_samples", int, 0, 1000, desc="transport delay firmware -> plant: answers applied N samples late"),
]
LINK_DELAY_KEYS = ("sample_delay_samples", "answer_delay_samples")
SCENARIO_KEYS = [Key("name", str), Key("duration_s", float, 1e-3, 1e7), Key("seed", int, 0, 2**63 - 1),
                 Key("description", str)]
INITIAL_KEYS = [Key("roll_deg", float, -180, 180), Key("pitch_deg", float, -90, 90), Key("yaw_deg", float, -180, 180),
                Key("position_m", float, -1e6, 1e6, length=3), Key("velocity_m_s", float, -1e3, 1e3, length=3),
                Key("rate_rad_s", float, -100, 100, length=3)]
SENSOR_KEYS: list[Key] = sensors_mod.KEYS              # flat [sensors] keys; sub-tables [sensors.imu] ...: SENSOR_TABLES
SENSOR_TABLES: dict[str, list[Key]] = sensors_mod.TABLES
PLANT_EVENT_KEYS = {
    "inertia": [Key("jx_kg_m2", float, 1e-5, 10.0, optional=True), Key("jy_kg_m2", float, 1e-5, 10.0, optional=True),
                Key("jz_kg_m2", float, 1e-5, 10.0, optional=True)],
    "torque": [Key("torque_nm", float, -100, 100, length=3)],
    "motor_fault": [Key("motor", int, 1, 4), Key("thrust_scale", float, 0.0, 1.0)],
}
SENSOR_EVENT_KEYS: dict[str, list[Key]] = sensors_mod.EVENT_KEYS   # sensor faults: applied by sitl_plant.sensors
EVENT_KEYS = {**PLANT_EVENT_KEYS, **SENSOR_EVENT_KEYS}
EVENT_TYPES = tuple(EVENT_KEYS)
SECTIONS = ("scenario", "plant", "initial", "sensors", "events", "firmware", "expect", "mission")


@dataclass(frozen=True)
class Event:
    time_us: int
    kind: str
    values: dict[str, Any]


class EventQueue:
    """Timed events in file order within a time; each is taken once, at the first sample at or after its time."""

    def __init__(self, events) -> None:
        self._events: list[Event] = sorted(events, key=lambda e: e.time_us)
        self._next = 0

    def due(self, time_us: int) -> list[Event]:
        """The events due at or before ``time_us`` not taken yet, in order."""
        events, first = self._events, self._next
        if first == len(events) or events[first].time_us > time_us:
            return []                       # the usual sample: nothing due
        n = first
        while n < len(events) and events[n].time_us <= time_us:
            n += 1
        self._next = n
        return events[first:n]


@dataclass(frozen=True)
class Scenario:
    path: str = "<defaults>"
    name: str = "default"
    duration_s: float = 10.0
    seed: int = 0
    plant: PlantParams = PlantParams()
    sample_period_us: int = 10_000
    substeps: int = 2
    ground_z_m: float | None = None
    sample_delay_samples: int = 0     # plant -> firmware transport delay [samples]
    answer_delay_samples: int = 0     # firmware -> plant transport delay [samples]
    initial: dict[str, Any] = field(default_factory=dict)
    sensors: dict[str, Any] = field(default_factory=dict)
    events: tuple[Event, ...] = ()
    firmware: dict[str, Any] = field(default_factory=dict)
    expect: Any = ()         # the raw [[expect]] tables: never read here (gcs_tools.expectations checks them)

    @property
    def duration_us(self) -> int:
        return round(self.duration_s * 1e6)


def check_sensors(path: str, data: Any) -> dict[str, Any]:
    """Validate ``[sensors]``: its flat keys and its sub-tables ``[sensors.imu]``, ``[sensors.baro]``, ..."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: [sensors] must be a table, got {type(data).__name__}")
    flat = {k: v for k, v in data.items() if k not in SENSOR_TABLES}
    for name, v in flat.items():
        if isinstance(v, dict):
            raise ScenarioError(f"{path}: unknown section [sensors.{name}]; allowed: "
                                f"{', '.join(f'sensors.{t}' for t in SENSOR_TABLES)}")
    check_table(path, "sensors", flat, SENSOR_KEYS)
    for name, keys in SENSOR_TABLES.items():
        if name in data:
            check_table(path, f"sensors.{name}", data[name], keys)
    return data


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file (plant side; the firmware table is checked by the firmware)."""
    path = str(path)
    return parse(textfile.read_toml(path, "scenario file", ScenarioError), path)


def parse(data: dict[str, Any], path: str = "<scenario>") -> Scenario:
    path = str(path)
    for name in data:
        if name not in SECTIONS:
            raise ScenarioError(f"{path}: unknown section [{name}]; allowed: {', '.join(SECTIONS)}")
    sc = check_table(path, "scenario", data.get("scenario", {}), SCENARIO_KEYS)
    pl = dict(check_table(path, "plant", data.get("plant", {}), PLANT_KEYS))
    period_us = pl.pop("sample_period_us", 10_000)
    substeps = pl.pop("substeps", 2)
    ground = pl.pop("ground_z_m", None)
    delays = {k: int(pl.pop(k)) for k in LINK_DELAY_KEYS if k in pl}
    frame = airframe_mod.get(pl.pop("airframe", airframe_mod.DEFAULT))
    overrides: dict[str, Any] = {k: vector(v) if isinstance(v, list) else float(v) for k, v in pl.items()}
    plant = replace(PlantParams.from_airframe(frame), **overrides)
    initial = check_table(path, "initial", data.get("initial", {}), INITIAL_KEYS)
    sensors = check_sensors(path, data.get("sensors", {}))
    raw_events = data.get("events", [])
    if not isinstance(raw_events, list):
        raise ScenarioError(f"{path}: events must be an array of tables ([[events]])")
    events = []
    for i, ev in enumerate(raw_events):
        section = f"events #{i + 1}"
        if not isinstance(ev, dict):
            raise ScenarioError(f"{path}: [{section}] must be a table")
        kind = ev.get("type")
        if kind not in EVENT_TYPES:
            raise ScenarioError(f"{path}: [{section}] type = {kind!r}: expected one of {', '.join(EVENT_TYPES)}")
        section = f"events #{i + 1} ({kind})"        # its type named: which keys it needs depends on it
        keys = [Key("t_s", float, 0.0, 1e7, unit="s"), Key("type", str, choices=EVENT_TYPES)] + EVENT_KEYS[kind]
        check_table(path, section, ev, keys)
        tables.table(f"{path}: [{section}]", ev, [k.name for k in keys], ScenarioError,
                     required=[k.name for k in keys if not k.optional])
        values = {k: v for k, v in ev.items() if k not in ("t_s", "type")}
        events.append(Event(round(ev["t_s"] * 1e6), kind, values))
    events.sort(key=lambda e: e.time_us)
    firmware = data.get("firmware", {})
    if not isinstance(firmware, dict):
        raise ScenarioError(f"{path}: [firmware] must be a table")
    return Scenario(path=path, name=sc.get("name", Path(path).stem), duration_s=float(sc.get("duration_s", 10.0)),
                    seed=int(sc.get("seed", 0)), plant=plant, sample_period_us=int(period_us),
                    substeps=int(substeps), ground_z_m=None if ground is None else float(ground), **delays, initial=initial, sensors=sensors, events=tuple(events),
                    firmware=firmware, expect=data.get("expect", ()))
