"""Ground-station protocol: what the firmware says and answers on its MAVLink GCS links (pure).

No sockets and no clocks: :meth:`GroundStationProtocol.handle` takes a received message and the
simulation time and returns the replies; :meth:`GroundStationProtocol.telemetry` returns the
streams due at that time. The link shell (:mod:`fc_firmware.mavlink.link`) moves the bytes.

This module only routes: addressing (MAVLink's rules: a message with a target is ours when its
target system is 0 or ours and its target component 0 or ours), then the services: the
commander (modes, failsafes; :mod:`fc_firmware.commander.commander`), the parameter protocol
(:mod:`.param_service`), the command table (:mod:`.commands`), the stream schedule
(:mod:`.streams`), the message builders (:mod:`.messages`) and the rate-limited STATUSTEXT queue
(:mod:`.reporter`). docs/mavlink.md lists every message.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.vehicle.autopilot import Autopilot
from fc_firmware.control.inertia_convergence import ConvergenceMonitor
from fc_firmware.setpoints import position_targets
from fc_firmware.mavlink import messages, mission_service, nav_messages, time_services
from fc_firmware.mavlink import imu_messages
from fc_firmware.mavlink import commands
from fc_firmware.mavlink.ftp import FtpServer
from fc_firmware.mavlink.log_service import Directed, LogService, LogStore
from fc_firmware.mavlink.vehicle_files import VehicleFiles
from fc_firmware.mavlink.mission_service import MissionService
from fc_firmware.mavlink.nav_messages import NavView
from fc_firmware.mavlink.param_service import ParamAnswer, ParamService
from fc_firmware.mavlink.reporter import StatusReporter
from fc_firmware.mavlink.streams import DEFAULT_INTERVALS_US, StreamSchedule
from fc_firmware.setpoints.attitude_targets import from_attitude_target, from_manual_control
from fc_firmware.setpoints.types import SetpointRejected, SetpointStream, TiltSetpoint
from simlink.framing import statustext
from simlink.gravity import GRAVITY_M_S2

M = mavlink2
INERTIA_NAMES = ("EST_JX", "EST_JY", "EST_CONV", "EST_MODE")
#: the streams built from the navigation view (fc_firmware.mavlink.nav_messages)
NAV_BUILDERS: dict[int, Callable[[NavView], Any]] = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: nav_messages.global_position_int,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: nav_messages.gps_raw_int,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: nav_messages.local_position_ned,
    M.MAVLINK_MSG_ID_HOME_POSITION: nav_messages.home_position,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: nav_messages.extended_sys_state,
    M.MAVLINK_MSG_ID_VFR_HUD: nav_messages.vfr_hud,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: nav_messages.battery_status,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: nav_messages.system_time,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: nav_messages.servo_output_raw,
}
#: messages that change the vehicle's state and are refused from system 0 or from this very
#: component (a spoofed or looped-back sender; PX4 ignores commands from its own system and component)
SENDER_CHECKED = ("PARAM_SET", "COMMAND_LONG", "COMMAND_INT", "SET_MODE")
#: file data (FTP burst reads, LOG_DATA) sent per telemetry call, i.e. per loop iteration: a download
#: takes a bounded share of each iteration (about 8 FTP or 23 LOG_DATA messages)
TRANSFER_BYTES_PER_CALL = 2048


@dataclass
class Counters:
    """Link and input error counters, reported in SYS_STATUS."""

    bad_frames: int = 0             # GCS links
    plant_bad_frames: int = 0
    rejected_sensor_input: int = 0  # HIL_SENSOR fields / HIL_GPS messages the state input refused (EST_SOURCE 1)
    rejected_setpoints: int = 0
    rejected_params: int = 0
    rejected_commands: int = 0
    command_faults: int = 0         # commands whose handler failed (answered FAILED; also in rejected_commands)
    rejected_senders: int = 0       # state changes from system 0 or from the vehicle's own system and component
    bad_samples: int = 0
    unsigned_rejected: int = 0      # signing enabled: unsigned, wrongly signed or replayed state changes
    gcs_dropped: int = 0            # GCS datagrams the kernel dropped, the link's buffer full (a flood)

    def sys_status_errors(self) -> dict[str, int]:
        """SYS_STATUS errors_comm and errors_count1..4."""
        refused = self.rejected_params + self.rejected_commands + self.unsigned_rejected + self.rejected_senders
        plant = self.plant_bad_frames + self.rejected_sensor_input
        return {"comm": self.bad_frames + self.rejected_setpoints + refused + self.rejected_sensor_input + self.gcs_dropped,
                "count1": self.bad_frames, "count2": plant, "count3": self.rejected_setpoints, "count4": refused}


class Reply(NamedTuple):
    """A message to send: to the link it came from (``to_sender``) or to every GCS peer."""

    msg: Any
    to_sender: bool = True


def addressed_to(m: Any, system_id: int, component_id: int) -> bool:
    """MAVLink routing: is ``m`` for this component? (0 is the broadcast system / component; the
    mission messages also take MAV_COMP_ID_MISSIONPLANNER, as PX4's mission manager does)."""
    kind = m.get_type()
    if kind == "MANUAL_CONTROL":                   # its one target field is the system
        return m.target in (0, system_id)
    names = m.get_fieldnames()
    if "target_system" in names and m.target_system not in (0, system_id):
        return False
    if kind in mission_service.MESSAGES and m.target_component == M.MAV_COMP_ID_MISSIONPLANNER:
        return True
    return "target_component" not in names or m.target_component in (0, component_id)


class GroundStationProtocol:
    def __init__(self, autopilot: Autopilot, system_id: int = 1, component_id: int = 1) -> None:
        self.ap = autopilot
        self.fc = autopilot.fc                 # the inner loop (attitude, estimates, mixer)
        self.system_id = system_id
        self.component_id = component_id
        self.counters = Counters()
        self.commander = autopilot.commander
        self.params = ParamService(autopilot.params)
        self.streams = StreamSchedule()
        self.reporter = StatusReporter()
        self.estimates = ConvergenceMonitor()
        self.missions = MissionService(autopilot)
        self.logs = LogService()
        self.ftp = FtpServer(VehicleFiles(autopilot.params, self.logs.store))
        self.time_us = 0
        self.ignored = 0                # messages for another system or component
        self._text_id = 0

    @property
    def plant_ok(self) -> bool:
        return self.ap.plant_ok

    @plant_ok.setter
    def plant_ok(self, ok: bool) -> None:
        self.ap.plant_ok = ok

    def serve_logs(self, store: LogStore) -> None:
        """Serve ``store``'s logs (log download and FTP ``/log``; the firmware's shell gives its store)."""
        self.logs.store = store
        self.ftp.tree = VehicleFiles(self.ap.params, store)

    # -- events ------------------------------------------------------------------------------
    def status_text(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT for every GCS peer (sent with the next telemetry)."""
        self.reporter.say(severity, text)

    def _reject(self, kind: str, text: str) -> list[Reply]:
        """Count a rejection of ``kind`` and report it (rate-limited per reason) to the sender."""
        setattr(self.counters, kind, getattr(self.counters, kind) + 1)
        limited = self.reporter.limit(text, self.time_us)
        if limited is None:
            return []
        return [Reply(m) for m in statustext(M.MAV_SEVERITY_WARNING, limited, self._next_text_id())]

    def refuse(self, result: int, text: str) -> commands.Outcome:
        """A command refused with ``result``: counted and reported (rate-limited) with ``text``."""
        return commands.Outcome(result, [r.msg for r in self._reject("rejected_commands", text)])

    def _bad_sender(self, m: Any) -> str:
        """Why ``m`` must not change anything here ('' when its sender may): system 0 is no sender's
        id (it is the broadcast address), and this component's own ids are a spoof or a loop."""
        src = (m.get_srcSystem(), m.get_srcComponent())
        if src[0] == 0:
            return f"{m.get_type()} from system 0 ignored (0 is the broadcast id, no sender's)"
        if src == (self.system_id, self.component_id):
            return f"{m.get_type()} from this vehicle's own system/component {src[0]}/{src[1]} ignored"
        return ""

    def _next_text_id(self) -> int:
        self._text_id = self._text_id % 65535 + 1
        return self._text_id

    # -- input -------------------------------------------------------------------------------
    def handle(self, m: Any, now_us: int) -> list[Reply]:
        """Replies to one received message (never raises on content)."""
        self.time_us = now_us
        if not addressed_to(m, self.system_id, self.component_id):
            self.ignored += 1
            return []
        kind = m.get_type()
        if kind in SENDER_CHECKED:
            why = self._bad_sender(m)
            if why:                     # not answered (an answer would go to no one or to us): reported to every peer
                return [r._replace(to_sender=False) for r in self._reject("rejected_senders", why)]
        if kind in mission_service.MESSAGES:
            answer = self.missions.handle(m, now_us)
            out = self._reject("rejected_commands", answer.refused) if answer.refused else []
            return [Reply(r) for r in answer.replies] + out
        handler = getattr(self, "_on_" + kind.lower(), None)
        return handler(m) if handler else []

    def _on_heartbeat(self, m: Any) -> list[Reply]:
        if m.type == M.MAV_TYPE_GCS:
            self.commander.gcs_heartbeat(self.time_us)
            self.logs.store.prepare()            # ready before it asks for the logs (once; then a no-op)
        return []

    def _param_replies(self, answer: ParamAnswer) -> list[Reply]:
        out = self._reject("rejected_params", answer.refused) if answer.refused else []
        return out + [Reply(v, to_sender=not answer.broadcast) for v in answer.values]

    def _on_param_request_list(self, m: Any) -> list[Reply]:
        return self._param_replies(self.params.request_list())

    def _on_param_request_read(self, m: Any) -> list[Reply]:
        return self._param_replies(self.params.request_read(m.param_id, m.param_index))

    def _on_param_set(self, m: Any) -> list[Reply]:
        return self._param_replies(self.params.set(m.param_id, m.param_value, m.param_type))

    def _on_file_transfer_protocol(self, m: Any) -> list[Reply]:
        sender = (m.get_srcSystem(), m.get_srcComponent())
        return [Reply(self._ftp_message(sender, p)) for p in self.ftp.handle(bytes(m.payload), sender, self.time_us)]

    @staticmethod
    def _ftp_message(sender: tuple[int, int], payload: bytes) -> Any:
        return M.MAVLink_file_transfer_protocol_message(0, sender[0], sender[1], list(payload))

    def _on_log(self, m: Any) -> list[Reply]:
        self.logs.handle(m, (m.get_srcSystem(), m.get_srcComponent()))
        return []                           # answered by transfers()

    _on_log_request_list = _on_log_request_data = _on_log_erase = _on_log_request_end = _on_log

    def transfers(self, now_us: int) -> list[Directed]:
        """File data and deferred answers for one client each (FTP first, then log download), at most
        :data:`TRANSFER_BYTES_PER_CALL` of file data."""
        self.time_us = now_us
        out = [Directed(t.sender, self._ftp_message(t.sender, t.payload))
               for t in self.ftp.transfers(TRANSFER_BYTES_PER_CALL, now_us)]
        sent = sum(len(d.msg.payload) for d in out)
        return out + self.logs.transfers(max(TRANSFER_BYTES_PER_CALL - sent, 0))

    def _on_timesync(self, m: Any) -> list[Reply]:
        reply = time_services.timesync_reply(m, self.time_us)
        return [Reply(reply)] if reply is not None else []

    def _on_ping(self, m: Any) -> list[Reply]:
        reply = time_services.ping_reply(m, self.time_us, self.system_id, self.component_id)
        return [Reply(reply)] if reply is not None else []

    def _on_set_attitude_target(self, m: Any) -> list[Reply]:
        stream = self.commander.offboard
        last = stream.setpoint if isinstance(stream.setpoint, TiltSetpoint) else TiltSetpoint()
        return self._setpoint(stream, m, lambda: from_attitude_target(m, last, self.fc.params))

    def _on_set_position_target_local_ned(self, m: Any) -> list[Reply]:
        return self._setpoint(self.commander.offboard, m,
                              lambda: position_targets.from_local_ned(m, self.ap.params, self.ap.state))

    def _on_set_position_target_global_int(self, m: Any) -> list[Reply]:
        return self._setpoint(self.commander.offboard, m, lambda: position_targets.from_global_int(
            m, self.ap.params, self.ap.state, self.ap.global_to_local, self.ap.home_amsl_m()))

    def _on_follow_target(self, m: Any) -> list[Reply]:
        """FOLLOW_TARGET (MAVSDK's follow_me): the target's position (and velocity, when it says so)."""
        fix = nav_messages.target_fix(m, self.time_us, self.ap.global_to_local)
        if isinstance(fix, str):
            return self._reject("rejected_setpoints", fix)
        self.ap.follow_target(fix)
        return []

    def _on_manual_control(self, m: Any) -> list[Reply]:
        return self._setpoint(self.commander.sticks, m, lambda: from_manual_control(m, self.fc.params))

    def _setpoint(self, stream: SetpointStream, m: Any, convert: Callable[[], Any]) -> list[Reply]:
        """A setpoint message into ``stream``: accepted, or refused whole with the reason."""
        try:
            sp = convert()
        except SetpointRejected as exc:
            stream.rejected += 1
            return self._reject("rejected_setpoints", str(exc))
        stream.accept(sp, self.time_us, m.get_type())
        return []

    def _on_command_int(self, m: Any) -> list[Reply]:
        """COMMAND_INT: x, y, z read by ``frame`` (:func:`fc_firmware.mavlink.commands.dispatch`)."""
        return self._command(m.command, (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z), m, m.frame)

    def _on_set_mode(self, m: Any) -> list[Reply]:
        """The legacy SET_MODE message (custom mode in PX4's encoding); answered like DO_SET_MODE."""
        return self._command(M.MAV_CMD_DO_SET_MODE, (float(m.base_mode), float((m.custom_mode >> 16) & 0xFF),
                                                     float((m.custom_mode >> 24) & 0xFF), 0.0, 0.0, 0.0, 0.0), m)

    def _on_command_long(self, m: Any) -> list[Reply]:
        return self._command(m.command, (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7), m)

    def _command(self, command: int, p: tuple, m: Any, frame: int | None = None) -> list[Reply]:
        """The one COMMAND_ACK for a command (and the handler's replies): the only place one is built."""
        outcome = commands.dispatch(self, command, p, frame)
        ack = M.MAVLink_command_ack_message(command, outcome.result, 0, 0, m.get_srcSystem(), m.get_srcComponent())
        return ([Reply(ack)] + [Reply(r) for r in outcome.replies]
                + [Reply(b, to_sender=False) for b in outcome.broadcast])

    # -- the flight loop's view --------------------------------------------------------------
    # -- telemetry ---------------------------------------------------------------------------
    def telemetry(self, now_us: int) -> list:
        """Messages due at ``now_us`` (simulation time) for every GCS peer, STATUSTEXTs first."""
        self.time_us = now_us
        for notice in self.commander.take_notices():
            self.reporter.say(notice.severity, notice.text)
        mission, refused = self.missions.telemetry(now_us)
        for text in refused:
            self.counters.rejected_commands += 1
            self.reporter.say(M.MAV_SEVERITY_WARNING, text)
        out = [m for t in self.reporter.take() for m in statustext(t.severity, t.text, self._next_text_id())]
        out.extend(mission)
        self.estimates.add(now_us, self.fc.roll.estimator.inertia, self.fc.pitch.estimator.inertia)
        for msg_id in self.streams.due(now_us):
            out.extend(self._stream(msg_id))
        return out

    @property
    def converged(self) -> bool:
        updates = min(self.fc.roll.estimator.rls.updates, self.fc.pitch.estimator.rls.updates)
        return self.estimates.converged(updates)

    def _stream(self, msg_id: int) -> list:
        if msg_id == M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            ms = self.time_us // 1000
            values = (self.fc.roll.estimator.inertia, self.fc.pitch.estimator.inertia, float(self.converged),
                      float(self.fc.active_mode))
            return [M.MAVLink_named_value_float_message(ms, n.encode(), v) for n, v in zip(INERTIA_NAMES, values)]
        msg = self.message_by_id(msg_id)
        return [msg] if msg is not None else []

    def heartbeat(self) -> Any:
        fc = self.fc
        return messages.heartbeat(fc.armed, self.commander.nav_mode,
                                  self.commander.critical(fc.armed, self.plant_ok, fc.fallback))

    def view(self) -> NavView | None:
        """The vehicle as the navigation messages read it, or None before the first iteration."""
        ap, last = self.ap, self.ap.last
        if last is None or last.nav is None:
            return None
        home = ap.home
        return NavView(self.time_us, self.fc.armed, ap.origin, ap.home_global(),
                       (home.north_m, home.east_m, home.down_m) if home else None, last.control, last.nav,
                       ap.params["MOT_OMEGA_MAX"], ap.params["VEH_MASS"] * GRAVITY_M_S2)

    def _sys_status(self) -> Any:
        ap = self.ap
        view = self.view()
        armable = self.fc.armed or ap.commander.may_arm(ap.situation()).accepted
        est = ap.state_input.estimator
        sensors = est.health(self.time_us).bits() if est is not None else None
        xy_ok = ap.situation().xy_valid
        return nav_messages.sys_status(self.plant_ok, self.fc.fallback, self.counters.sys_status_errors(),
                                       nav_messages.battery_of(view.nav) if view else None,
                                       self.plant_ok and ap.origin is not None and xy_ok, ap.home is not None, armable,
                                       sensors)

    def message_by_id(self, msg_id: int) -> Any:
        """The message ``msg_id`` now (streams and MAV_CMD_REQUEST_MESSAGE), or None if not available."""
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return messages.autopilot_version(self.system_id)
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            return self._sys_status()
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.missions.current_message()
        if msg_id == M.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS:     # only while orbiting
            o, origin = self.ap.orbit_plan(), self.ap.origin
            return nav_messages.orbit_execution_status(self.time_us, o, origin) if o and origin else None
        if msg_id == M.MAVLINK_MSG_ID_ESTIMATOR_STATUS:     # only with the onboard estimator (EST_SOURCE 1)
            est = self.ap.state_input.estimator
            return M.MAVLink_estimator_status_message(*est.status(self.time_us)) if est is not None else None
        imu = imu_messages.BUILDERS.get(msg_id)
        if imu is not None:            # while HIL_SENSOR is read (EST_SOURCE 1 or EST_RATES_SRC 1)
            sensor = self.ap.state_input.sensor
            return imu(sensor) if sensor is not None else None
        last, view = self.fc.last, self.view()
        if last is None or view is None or msg_id not in DEFAULT_INTERVALS_US:
            return None
        builder = NAV_BUILDERS.get(msg_id)
        if builder is not None:
            return builder(view)
        c, ms = last.control, self.time_us // 1000
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            return messages.attitude(ms, c)
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return messages.attitude_quaternion(ms, c)
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_TARGET:
            return messages.attitude_target(ms, c, self.fc.params["HGT_U1_MAX"])
        if msg_id == M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS:
            return messages.actuator_output_status(self.time_us, c)
        return None

