"""Ground-station protocol: what the firmware says and answers on its MAVLink GCS links (pure).

No sockets and no clocks: :meth:`GroundStationProtocol.handle` takes a received message and the
simulation time and returns the replies; :meth:`GroundStationProtocol.telemetry` returns the
streams due at that time. The link shell (:mod:`fc_firmware.mavlink.link`) moves the bytes.

The firmware presents itself as a PX4 quadrotor (autopilot MAV_AUTOPILOT_PX4), so stock clients
use PX4's conventions: ``custom_mode`` = main mode << 16 (STABILIZED = 7, OFFBOARD = 6, what MAVSDK's
offboard plugin checks), integer parameters encoded bytewise in ``param_value``
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE). docs/mavlink.md lists every message.
"""
from __future__ import annotations

import math
import struct
from collections import deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.flightlog import CONTROL_ARRAY, CONTROL_FIELDS
from simlink.framing import statustext
from fc_firmware.params import ParamError
from simlink.rotation import euler_to_quat
from fc_firmware.setpoints import SetpointRejected, SetpointStream, TiltSetpoint, from_attitude_target, from_manual_control

HOLD_SETPOINT = TiltSetpoint()

M = mavlink2

MODE_STABILIZED, MODE_OFFBOARD, MODE_AUTO = 7, 6, 4     # PX4 main modes
SUB_LOITER = 3                                            # PX4 AUTO sub mode: LOITER ("hold")
MODE_HOLD = MODE_AUTO | SUB_LOITER << 8                   # our key: main | sub << 8
MODE_NAMES_PX4 = {MODE_STABILIZED: "STABILIZED", MODE_OFFBOARD: "OFFBOARD", MODE_HOLD: "HOLD"}


def px4_custom_mode(mode: int) -> int:
    """HEARTBEAT custom_mode of a mode key: main mode in bits 16-23, sub mode in bits 24-31."""
    return (mode & 0xFF) << 16 | (mode >> 8) << 24
CMD_APPLY_INERTIA = M.MAV_CMD_USER_1         # copy Ĵx, Ĵy into ATT_J_X, ATT_J_Y
CMD_EXCITE = M.MAV_CMD_USER_2                # param1: 1 start the onboard square wave now, 0 stop
FW_VERSION = (0, 1, 0)
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS)
INT_TYPES = (M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT16, M.MAV_PARAM_TYPE_INT16,
             M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT32)
INERTIA_NAMES = ("EST_JX", "EST_JY", "EST_CONV", "EST_MODE")
CONVERGED_REL = 0.01          # Ĵ moved less than 1 % over the last second ...
CONVERGED_UPDATES = 50        # ... after at least this many estimator updates: "converged"

#: default stream intervals [us] by message id; SET_MESSAGE_INTERVAL changes them
DEFAULT_INTERVALS_US = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1_000_000,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,
    M.MAVLINK_MSG_ID_ATTITUDE: 100_000,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 100_000,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 100_000,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 200_000,
    M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 200_000,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 200_000,
}


def encode_param(value: float, integer: bool) -> tuple[float, int]:
    """(param_value, param_type): floats as REAL32, integers bytewise as INT32 (PX4 convention)."""
    if integer:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], M.MAV_PARAM_TYPE_INT32
    return float(value), M.MAV_PARAM_TYPE_REAL32


def decode_param(raw: float, param_type: int) -> float:
    if param_type in INT_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return raw


@dataclass
class Counters:
    """Link and input error counters, reported in SYS_STATUS."""

    bad_frames: int = 0             # GCS links
    plant_bad_frames: int = 0
    rejected_setpoints: int = 0
    rejected_params: int = 0
    rejected_commands: int = 0
    bad_samples: int = 0
    unsigned_rejected: int = 0      # signing enabled: unsigned, wrongly signed or replayed state changes


@dataclass
class Reply:
    """A message to send: to the link it came from (``to_sender``) or to every GCS peer."""

    msg: object
    to_sender: bool = True


@dataclass
class GroundStationProtocol:
    fc: object                      # fc_firmware.flight_controller.FlightController
    system_id: int = 1
    component_id: int = 1
    counters: Counters = field(default_factory=Counters)

    def __post_init__(self) -> None:
        self.nav_mode = MODE_STABILIZED
        self.setpoints = SetpointStream()        # SET_ATTITUDE_TARGET: used in OFFBOARD
        self.sticks = SetpointStream()           # MANUAL_CONTROL: used in STABILIZED
        self.intervals_us = dict(DEFAULT_INTERVALS_US)
        self._next_due: dict[int, int] = {}
        self._texts: list[tuple[int, str]] = []
        self._j_history: deque[tuple[int, float, float]] = deque()
        self.plant_ok = False
        self.time_us = 0
        self.last_gcs_heartbeat_us: int | None = None
        self.gcs_lost = False
        self._next_text_id = 0

    # -- events ------------------------------------------------------------------------------
    def status_text(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT for every GCS peer (sent with the next telemetry)."""
        self._texts.append((severity, text))

    def _reject(self, kind: str, text: str) -> list[Reply]:
        setattr(self.counters, kind, getattr(self.counters, kind) + 1)
        return [Reply(m, True) for m in statustext(M.MAV_SEVERITY_WARNING, text, self._text_id())]

    def _text_id(self) -> int:
        self._next_text_id = self._next_text_id % 65535 + 1
        return self._next_text_id

    # -- input -------------------------------------------------------------------------------
    def handle(self, m, now_us: int) -> list[Reply]:
        """Replies to one received message (never raises on content)."""
        self.time_us = now_us
        kind = m.get_type()
        target = getattr(m, "target_system", None)
        if target not in (None, 0, self.system_id) and kind != "MANUAL_CONTROL":
            return []
        if kind == "MANUAL_CONTROL" and m.target not in (0, self.system_id):
            return []
        handler = getattr(self, "_on_" + kind.lower(), None)
        return handler(m, now_us) if handler else []

    def _on_heartbeat(self, m, now_us):
        if m.type == M.MAV_TYPE_GCS:
            if self.gcs_lost:
                self.gcs_lost = False
                self.status_text("GCS link regained")
            self.last_gcs_heartbeat_us = now_us
        return []

    def _on_param_request_list(self, m, now_us):
        return [Reply(self._param_value(i)) for i in range(len(self.fc.params))]

    def _on_param_request_read(self, m, now_us):
        table = self.fc.params
        try:
            index = m.param_index if m.param_index >= 0 else table.index(m.param_id)
            return [Reply(self._param_value(index))]
        except ParamError as exc:
            return self._reject("rejected_params", f"param read: {exc}")

    def _on_param_set(self, m, now_us):
        table = self.fc.params
        name = m.param_id
        if name not in table:
            return self._reject("rejected_params", f"param set: unknown parameter {name!r}")
        spec = table.spec(name)
        index = table.index(name)
        expected = M.MAV_PARAM_TYPE_INT32 if spec.integer else M.MAV_PARAM_TYPE_REAL32
        if (m.param_type in INT_TYPES) != spec.integer or m.param_type not in (*INT_TYPES, M.MAV_PARAM_TYPE_REAL32):
            return (self._reject("rejected_params", f"{name}: wrong type {m.param_type}, expected {expected}")
                    + [Reply(self._param_value(index))])
        value = decode_param(m.param_value, m.param_type)
        try:
            table.set(name, value)
        except ParamError as exc:
            return self._reject("rejected_params", str(exc)) + [Reply(self._param_value(index))]
        return [Reply(self._param_value(index), to_sender=False)]

    def _param_value(self, index: int):
        table = self.fc.params
        name = table.name_at(index)
        value, ptype = encode_param(table[name], table.spec(name).integer)
        return M.MAVLink_param_value_message(name.encode(), value, ptype, len(table), index)

    def _on_mission_request_list(self, m, now_us):
        return [Reply(M.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(), 0, m.mission_type))]

    def _on_set_attitude_target(self, m, now_us):
        try:
            sp = from_attitude_target(m, self.setpoints.setpoint, self.fc.params)
        except SetpointRejected as exc:
            self.setpoints.rejected += 1
            return self._reject("rejected_setpoints", str(exc))
        self.setpoints.accept(sp, now_us, "SET_ATTITUDE_TARGET")
        return []

    def _on_manual_control(self, m, now_us):
        try:
            sp = from_manual_control(m, self.fc.params)
        except SetpointRejected as exc:
            self.sticks.rejected += 1
            return self._reject("rejected_setpoints", str(exc))
        self.sticks.accept(sp, now_us, "MANUAL_CONTROL")
        return []

    def _on_command_int(self, m, now_us):
        return self._command(m.command, (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z), m)

    def _on_command_long(self, m, now_us):
        return self._command(m.command, (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7), m)

    # -- commands ----------------------------------------------------------------------------
    def _command(self, command: int, p: tuple, m) -> list[Reply]:
        handler = COMMANDS.get(command)
        extra: list[Reply] = []
        if handler is None:
            result = M.MAV_RESULT_UNSUPPORTED
            self.counters.rejected_commands += 1
        else:
            used = p[:handler.n_params]
            if not all(math.isfinite(v) for v in used):
                result = M.MAV_RESULT_DENIED
                extra = self._reject("rejected_commands", f"command {command}: parameter not finite")
            else:
                result, extra = handler(self, *used)
        ack = M.MAVLink_command_ack_message(command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())
        return [Reply(ack)] + extra

    def _cmd_arm(self, arm: float):
        if arm == 1.0:
            if not self.plant_ok:
                return M.MAV_RESULT_TEMPORARILY_REJECTED, self._reject("rejected_commands", "arm: no plant samples")
            self.fc.arm()
        elif arm == 0.0:
            self.fc.disarm()
        else:
            return M.MAV_RESULT_DENIED, self._reject("rejected_commands", f"arm: param1 {arm:g} not 0 or 1")
        return M.MAV_RESULT_ACCEPTED, []

    def _cmd_set_mode(self, base_mode: float, main_mode: float, sub_mode: float):
        mode = int(main_mode) | (int(sub_mode) << 8 if main_mode == MODE_AUTO else 0)
        if not int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or mode not in MODE_NAMES_PX4:
            return M.MAV_RESULT_UNSUPPORTED, self._reject(
                "rejected_commands", f"mode {main_mode:g}/{sub_mode:g}: only STABILIZED 7, OFFBOARD 6, HOLD 4/3")
        if mode == MODE_OFFBOARD and not self.setpoints.fresh(self.time_us, self.fc.params["SP_LOSS_T"]):
            return M.MAV_RESULT_DENIED, self._reject("rejected_commands", "offboard: no setpoint stream")
        if self.nav_mode != mode:
            self.nav_mode = mode
            self.status_text(f"mode {MODE_NAMES_PX4[mode]}")
        return M.MAV_RESULT_ACCEPTED, []

    def _cmd_message_interval(self, msg_id: float, interval_us: float):
        msg_id = int(msg_id)
        if msg_id not in DEFAULT_INTERVALS_US:
            return M.MAV_RESULT_DENIED, self._reject("rejected_commands", f"message {msg_id} is not streamed")
        if interval_us == 0:
            self.intervals_us[msg_id] = DEFAULT_INTERVALS_US[msg_id]
        elif interval_us < 0:
            self.intervals_us[msg_id] = -1
        else:
            self.intervals_us[msg_id] = max(int(interval_us), self.fc.params["VEH_PERIOD_US"])
        self._next_due.pop(msg_id, None)
        return M.MAV_RESULT_ACCEPTED, []

    def _cmd_request_message(self, msg_id: float):
        msg = self._message_by_id(int(msg_id))
        if msg is None:
            return M.MAV_RESULT_UNSUPPORTED, []
        return M.MAV_RESULT_ACCEPTED, [Reply(msg)]

    def _cmd_capabilities(self, flag: float):
        return M.MAV_RESULT_ACCEPTED, [Reply(self._autopilot_version())]

    def _cmd_home(self):
        return M.MAV_RESULT_ACCEPTED, [Reply(self._home_position())]

    def _cmd_apply_inertia(self):
        jx, jy = self.fc.apply_inertia_estimates()
        self.status_text(f"applied Jx={jx:.5f} Jy={jy:.5f}")
        return M.MAV_RESULT_ACCEPTED, [Reply(self._param_value(self.fc.params.index(n)), False)
                                       for n in ("ATT_J_X", "ATT_J_Y")]

    def _cmd_excite(self, start: float):
        p = self.fc.params
        if start == 1.0:
            p.update({"REF_MODE": 2, "REF_START_S": round(self.time_us / 1e6, 3)})
        elif start == 0.0:
            p.set("REF_MODE", 0)
        else:
            return M.MAV_RESULT_DENIED, []
        self.status_text("excitation " + ("started" if start else "stopped"))
        return M.MAV_RESULT_ACCEPTED, []

    # -- the flight loop's view --------------------------------------------------------------
    def setpoint(self, now_us: int):
        """The setpoint for this iteration, by mode: OFFBOARD the SET_ATTITUDE_TARGET stream,
        STABILIZED the MANUAL_CONTROL sticks, HOLD level at constant height. A stream that stops
        for SP_LOSS_T fails safe: offboard to HOLD (as PX4 does), sticks to level."""
        self._check_gcs_link(now_us)
        timeout = self.fc.params["SP_LOSS_T"]
        if self.nav_mode == MODE_OFFBOARD:
            if self.setpoints.check_loss(now_us, timeout):
                self.status_text(f"setpoint stream lost for {timeout:g} s: failsafe HOLD (level, hold height)",
                                 M.MAV_SEVERITY_CRITICAL)
                self.nav_mode = MODE_HOLD
            else:
                return self.setpoints.setpoint
        elif self.nav_mode == MODE_STABILIZED:
            if self.sticks.check_loss(now_us, timeout):
                self.status_text(f"manual control lost for {timeout:g} s: failsafe level, hold height",
                                 M.MAV_SEVERITY_CRITICAL)
            return self.sticks.setpoint
        return HOLD_SETPOINT

    def _check_gcs_link(self, now_us: int) -> None:
        """GCS heartbeat loss (only once a GCS has been heard): report, and HOLD if GCS_LOSS_ACT = 1."""
        p = self.fc.params
        last = self.last_gcs_heartbeat_us
        if last is None or self.gcs_lost or now_us - last <= p["GCS_HB_LOSS_T"] * 1e6:
            return
        self.gcs_lost = True
        if p["GCS_LOSS_ACT"] == 1 and self.fc.armed:
            self.nav_mode = MODE_HOLD
            self.status_text(f"GCS heartbeat lost for {p['GCS_HB_LOSS_T']:g} s: failsafe HOLD", M.MAV_SEVERITY_CRITICAL)
        else:
            self.status_text(f"GCS heartbeat lost for {p['GCS_HB_LOSS_T']:g} s", M.MAV_SEVERITY_WARNING)

    # -- telemetry ---------------------------------------------------------------------------
    def telemetry(self, now_us: int) -> list:
        """Messages due at ``now_us`` (simulation time) for every GCS peer, STATUSTEXTs first."""
        self.time_us = now_us
        out = [m for sev, text in self._texts for m in statustext(sev, text, self._text_id())]
        self._texts.clear()
        self._track_estimates(now_us)
        for msg_id, interval in self.intervals_us.items():
            if interval <= 0:
                continue
            due = self._next_due.get(msg_id, now_us)
            if now_us >= due:
                self._next_due[msg_id] = now_us + interval
                out.extend(self._stream(msg_id))
        return out

    def _track_estimates(self, now_us: int) -> None:
        h = self._j_history
        h.append((now_us, self.fc.roll.estimator.inertia, self.fc.pitch.estimator.inertia))
        while h and now_us - h[0][0] > 1_000_000:
            h.popleft()

    @property
    def converged(self) -> bool:
        h = self._j_history
        if len(h) < 2 or h[-1][0] - h[0][0] < 900_000:
            return False
        if min(self.fc.roll.estimator.rls.updates, self.fc.pitch.estimator.rls.updates) < CONVERGED_UPDATES:
            return False        # unchanged is not converged: the estimate must have seen excitation
        return all(abs(h[-1][i] / h[0][i] - 1.0) < CONVERGED_REL for i in (1, 2))

    def _stream(self, msg_id: int) -> list:
        if msg_id == M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            ms = self.time_us // 1000
            values = (self.fc.roll.estimator.inertia, self.fc.pitch.estimator.inertia, float(self.converged),
                      float(self.fc.active_mode))
            return [M.MAVLink_named_value_float_message(ms, n.encode(), v) for n, v in zip(INERTIA_NAMES, values)]
        msg = self._message_by_id(msg_id)
        return [msg] if msg is not None else []

    def heartbeat(self):
        armed = self.fc.armed
        base = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
                | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
                | (M.MAV_MODE_FLAG_GUIDED_ENABLED if self.nav_mode == MODE_OFFBOARD else 0))
        if not self.plant_ok or self.fc.fallback or self.setpoints.lost or self.sticks.lost:
            state = M.MAV_STATE_CRITICAL if armed else M.MAV_STATE_STANDBY
        else:
            state = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                           px4_custom_mode(self.nav_mode), state, 3)

    def _autopilot_version(self):
        major, minor, patch = FW_VERSION
        version = (major << 24) | (minor << 16) | (patch << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
        return M.MAVLink_autopilot_version_message(CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                   0, 0, self.system_id, [0] * 18)

    def _home_position(self):
        return M.MAVLink_home_position_message(473977420, 85455940, 488000, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                               0.0, 0.0, 0.0, self.time_us)

    def _sys_status(self):
        c = self.counters
        health = SENSORS if self.plant_ok else SENSORS & ~(M.MAV_SYS_STATUS_SENSOR_3D_GYRO
                                                          | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_AHRS)
        if self.fc.fallback:
            health &= ~M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        health |= M.MAV_SYS_STATUS_GEOFENCE     # absent, so not failing (MAVProxy reads a clear bit as a breach)
        errors = c.bad_frames + c.rejected_setpoints + c.rejected_params + c.rejected_commands + c.unsigned_rejected
        clip = lambda v: min(int(v), 65535)  # noqa: E731
        return M.MAVLink_sys_status_message(SENSORS, SENSORS, health, 0, 0, -1, -1, 0, clip(errors),
                                            clip(c.bad_frames), clip(c.plant_bad_frames), clip(c.rejected_setpoints),
                                            clip(c.rejected_params + c.rejected_commands + c.unsigned_rejected),
                                            0, 0, 0)

    def _message_by_id(self, msg_id: int):
        last = self.fc.last
        ms = self.time_us // 1000
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            return self._home_position()
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            return self._sys_status()
        if last is None or msg_id not in DEFAULT_INTERVALS_US:
            return None
        c = dict(zip(CONTROL_FIELDS, last.arrays[CONTROL_ARRAY]))
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            return M.MAVLink_attitude_message(ms, c["roll_rad"], c["pitch_rad"], c["yaw_rad"], c["roll_rate_rad_s"],
                                              c["pitch_rate_rad_s"], c["yaw_rate_rad_s"])
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = euler_to_quat(c["roll_rad"], c["pitch_rad"], c["yaw_rad"])
            return M.MAVLink_attitude_quaternion_message(ms, *q, c["roll_rate_rad_s"], c["pitch_rate_rad_s"],
                                                         c["yaw_rate_rad_s"], [0.0] * 4)
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_TARGET:
            q = euler_to_quat(c["roll_ref_rad"], c["pitch_ref_rad"], c["yaw_rad"])
            thrust = min(max(c["u1_n"] / self.fc.params["HGT_U1_MAX"], 0.0), 1.0)
            return M.MAVLink_attitude_target_message(ms, M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                                                     | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE, list(q),
                                                     0.0, 0.0, c["yaw_rate_ref_rad_s"], thrust)
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return M.MAVLink_local_position_ned_message(ms, 0.0, 0.0, c["z_m"], 0.0, 0.0, 0.0)
        if msg_id == M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS:
            w = [c[f"omega{i}_rad_s"] for i in range(1, 5)]
            return M.MAVLink_actuator_output_status_message(self.time_us, 0b1111, w + [0.0] * 28)
        return None


@dataclass(frozen=True)
class _Command:
    fn: object
    n_params: int

    def __call__(self, proto, *params):
        return self.fn(proto, *params)


COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: _Command(GroundStationProtocol._cmd_arm, 1),
    M.MAV_CMD_DO_SET_MODE: _Command(GroundStationProtocol._cmd_set_mode, 3),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: _Command(GroundStationProtocol._cmd_message_interval, 2),
    M.MAV_CMD_REQUEST_MESSAGE: _Command(GroundStationProtocol._cmd_request_message, 1),
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _Command(GroundStationProtocol._cmd_capabilities, 1),
    M.MAV_CMD_GET_HOME_POSITION: _Command(GroundStationProtocol._cmd_home, 0),
    CMD_APPLY_INERTIA: _Command(GroundStationProtocol._cmd_apply_inertia, 0),
    CMD_EXCITE: _Command(GroundStationProtocol._cmd_excite, 1),
}
