"""The per-iteration flight control law, wired from the pure parts (no I/O, no clocks).

One call of :meth:`InnerLoop.step` is one firmware loop iteration:
measured state in, rotor commands, a log record and events out. The process
shell (:mod:`fc_firmware.main`) feeds it samples from the plant link and
writes what it returns.
"""
from __future__ import annotations

from typing import NamedTuple

from fc_firmware.control import mixer
from fc_firmware.control.discrete import pdt1_gain_at, period_ratio, pole_at
from fc_firmware.control.motors import MotorModel
from fc_firmware.logger.records import AxisTelemetry, ControlRecord, NavRecord
from fc_firmware.control.height import HeightController
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable
from fc_firmware.control.reference import ReferenceGenerator
from simlink.rotation import euler_rates, quat_to_euler
from fc_firmware.setpoints.types import TiltSetpoint
from fc_firmware.control.tilt_axis import FIXED, MODE_NAMES, AxisConfig, TiltAxis
from fc_firmware.control.yaw import YawRateController
from simlink.gravity import GRAVITY_M_S2


PARAMS = ParamGroup("VEH", [
    Param("VEH_MASS", 0.58, 0.01, 100.0, "kg", "vehicle mass for weight compensation (Table I)"),
    Param("VEH_ARM_L", 0.25, 0.01, 5.0, "m", "lever length L, centre to rotor (Table I)"),
    Param("VEH_PERIOD_US", 10000, 1000, 100000, "us", "loop period T the controllers are designed for", integer=True),
    Param("VEH_ARM_START", 0, 0, 1, "", "1: arm on the first plant sample (scenario start)", integer=True),
])


def samples_between(gap_us: int, period_us: int) -> int:
    """The samples of period ``period_us`` between two sample times ``gap_us`` apart: 0 for one period or
    less, else the whole periods of the gap less one (a spacing that is not a whole number of periods counts
    only its whole ones). The sample clock counts them missed (sample_gate), the loop restarts MIAC's
    regression after them (:meth:`InnerLoop.step`): one rule."""
    return max(gap_us // period_us - 1, 0)


HEIGHT_OFFSET_MAX_M = 100.0   # how far climb commands may move the height reference from HGT_SP_M
AXIS_DESIGN_PARAM = {"roll": "ATT_J_X", "pitch": "ATT_J_Y"}


class Sample(NamedTuple):
    """One plant sample as the firmware sees it (the measured state)."""

    time_us: int
    q: tuple[float, float, float, float]        # attitude quaternion (body -> NED)
    rate_rad_s: tuple[float, float, float]      # body rates (wx, wy, wz)
    z_m: float                                  # NED down position relative to the start point
    north_east_m: tuple[float, float] = (0.0, 0.0)               # NED position relative to the start point
    velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


class StepOutput(NamedTuple):
    controls: tuple[float, ...]                          # omega_i / omega_max in [0, 1], four rotors
    control: ControlRecord                               # the log's control columns
    roll: AxisTelemetry                                  # the log's roll_* adaptation columns
    pitch: AxisTelemetry                                 # ... and pitch_*
    events: list[str]                                    # things to report (status text)
    nav: NavRecord | None = None                         # the log's navigation columns (the autopilot's)


class InnerLoop:
    """Tilt control (fixed / MIAC / MRAC / PX4 cascade / INDI), height and yaw-rate control, and the mixer."""

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.armed = False
        self.iteration = 0
        self._last_step_us: int | None = None      # the sample time of the last iteration
        self.fallback = False          # supervisor fell back to the fixed law (latched until ATT_MODE is set)
        self._mode_param: float | None = None
        self._revision = -1
        self._limit = (0, 0, 0, 0)
        self._u_applied = (0.0, 0.0, 0.0, 0.0)
        self._events: list[str] = []
        self.height_offset_m = 0.0     # climb commands integrated [m, up positive]
        self.last: StepOutput | None = None
        self.axes: dict[str, TiltAxis] = {}
        self.allocation = mixer.PLUS
        self.motors: MotorModel | None = None      # MOT_TAU_S > 0: the rotors' lag, for MIAC's regression
        self._u_moments: tuple[float, float, float, float] | None = None   # with it: the last interval's
        #                                                   head means of u2, u3, then their tail means
        self.height, self.yaw = self._make_height(), self._make_yaw()
        self.configure()

    # -- configuration -------------------------------------------------------------------------
    def configure(self) -> None:
        """(Re)build from the parameter table: every controller, estimator and supervisor state
        survives, and a part whose parameters did not change is not touched."""
        p = self.params.values
        freeze = bool(p["MIAC_FREEZE"])
        for axis, j_param in AXIS_DESIGN_PARAM.items():
            cfg = AxisConfig.from_params(p, j_param)
            if axis in self.axes:
                self.axes[axis].retune(cfg, freeze)
            else:
                self.axes[axis] = TiltAxis(cfg, freeze)
        self.roll, self.pitch = self.axes["roll"], self.axes["pitch"]
        height, yaw = self._make_height(), self._make_yaw()   # new coefficients, filter states kept
        height.take_state(self.height)
        yaw.take_state(self.yaw)
        self.height, self.yaw = height, yaw
        self.reference = ReferenceGenerator.from_params(p)
        tau, period = p["MOT_TAU_S"], p["VEH_PERIOD_US"] * 1e-6
        if tau <= 0.0:
            self.motors, self._u_moments = None, None
        elif self.motors is None or (self.motors.tau_s, self.motors.period_s) != (tau, period):
            motors = MotorModel(tau, period)
            if self.motors is not None:
                motors.take_state(self.motors)
            self.motors = motors
        geometry = mixer.geometry_of(p)
        if geometry != self.allocation.geometry:
            try:
                self.allocation = mixer.Allocation(*geometry)
            except mixer.AllocationError as exc:     # e.g. half-way through setting a new frame: keep flying
                self._events.append(f"rotor geometry refused ({exc}): mixer unchanged")
        if p["ATT_MODE"] != self._mode_param:        # a mode request clears a latched fallback
            self._mode_param = p["ATT_MODE"]
            self.fallback = False
        self._revision = self.params.revision

    def _make_height(self) -> HeightController:
        p = self.params.values
        r = period_ratio(p)
        return HeightController(pdt1_gain_at(p["HGT_GAIN"], p["HGT_ZERO"], p["HGT_POLE"], r), pole_at(p["HGT_ZERO"], r),
                                pole_at(p["HGT_POLE"], r), pole_at(p["HGT_PF_POLE"], r),
                                p["VEH_MASS"] * GRAVITY_M_S2, p["HGT_U1_MIN"], p["HGT_U1_MAX"])

    def _make_yaw(self) -> YawRateController:
        p = self.params.values
        return YawRateController(p["YAW_KP"], pole_at(p["YAW_PF_POLE"], period_ratio(p)), p["YAW_U4_MAX"])

    @property
    def active_mode(self) -> int:
        return FIXED if self.fallback else int(self.params["ATT_MODE"])

    def arm(self) -> None:
        if not self.armed:
            self.armed = True
            for a in self.axes.values():
                a.reset()
            self._events.append("armed")

    def disarm(self) -> None:
        if self.armed:
            self.armed = False
            self._events.append("disarmed")

    def take_events(self) -> list[str]:
        """Events raised outside :meth:`step` (arm, disarm, apply), for the shell to report."""
        events, self._events = self._events, []
        return events

    def apply_inertia_estimates(self) -> tuple[float, float]:
        """Copy the current Ĵx, Ĵy into ATT_J_X, ATT_J_Y (the fixed law is then designed for them)."""
        jx, jy = self.roll.estimator.inertia, self.pitch.estimator.inertia
        self.params.update({"ATT_J_X": round(jx, 6), "ATT_J_Y": round(jy, 6)})
        self._events.append(f"applied Jx={jx:.5f} Jy={jy:.5f} to ATT_J_X/ATT_J_Y")
        return jx, jy

    def _after_gap(self, samples: int) -> None:
        """The loop did not run on the ``samples`` samples before this one (a stall; samples queued behind
        a newer one, of which only the newest runs the controllers): MIAC's regression would span the gap
        as if it were one period, so it restarts; the rotors kept the last command meanwhile, and so does
        the motor model."""
        self._restart_estimators()
        if self.motors is not None:
            self.motors.keep_command(samples)

    def _restart_estimators(self) -> None:
        for axis in self.axes.values():
            axis.estimator.restart()

    # -- one loop iteration --------------------------------------------------------------------
    def step(self, s: Sample, setpoint: TiltSetpoint = TiltSetpoint(), idle: bool = False,
             estimate: bool = True, motor_test: tuple[float, float, float, float] | None = None) -> StepOutput:
        """One iteration. ``setpoint``: tilt references, yaw rate, and either a climb rate for the
        paper's height loop or (``thrust_n`` set) the collective thrust of the position loops.
        ``idle``: armed on the ground, rotors at MOT_IDLE, control laws held at zero. ``estimate``
        False: the inertia estimates hold (ground contact: the samples are not free flight).
        ``motor_test``: disarmed, the rotor commands of a motor test (rotor speed / MOT_OMEGA_MAX)
        in the mixer's place."""
        p = self.params.values
        if self.params.revision != self._revision:
            self.configure()
        if self._last_step_us is not None:
            skipped = samples_between(s.time_us - self._last_step_us, int(p["VEH_PERIOD_US"]))
            if skipped:
                self._after_gap(skipped)
        self._last_step_us = s.time_us
        if self.iteration == 0 and p["VEH_ARM_START"]:
            self.arm()                  # started in the air: the height loop starts bumpless where the
            self.height.start_at(s.z_m)  # vehicle is (hover thrust, no kick), as PX4's position control
        self.iteration += 1

        phi, theta, psi = quat_to_euler(*s.q)
        dphi, dtheta, dpsi = euler_rates(phi, theta, *s.rate_rad_s)   # eq. (6), errata 7
        ref_roll, ref_pitch = self.reference.roll_pitch(s.time_us)
        ref_roll += setpoint.roll_rad
        ref_pitch += setpoint.pitch_rad
        if self.armed:    # climb commands move the height reference (up positive), bounded
            dt = p["VEH_PERIOD_US"] * 1e-6
            self.height_offset_m = min(max(self.height_offset_m + setpoint.climb_m_s * dt, -HEIGHT_OFFSET_MAX_M),
                                       HEIGHT_OFFSET_MAX_M)
        z_ref = -(p["HGT_SP_M"] + self.height_offset_m)

        mode = self.active_mode
        lim = self._limit
        for axis, angle, rate, ref in ((self.roll, phi, dphi, ref_roll), (self.pitch, theta, dtheta, ref_pitch)):
            if axis.mode != mode:
                axis.set_mode(mode, angle, rate, ref)
        if not self.armed or idle:          # the estimators do not see this sample: they start afresh after it
            self._restart_estimators()
        if self.armed and idle:
            u1 = u2 = u3 = u4 = 0.0
            self.height_offset_m = 0.0      # a later climb in STABILIZED starts from the ground
            for a in self.axes.values():
                a.reset()
            w_idle = p["MOT_IDLE"] * p["MOT_OMEGA_MAX"]
            omega = (w_idle, w_idle, w_idle, w_idle)
            w2 = w_idle * w_idle
            self._u_applied = self.allocation.forward((w2, w2, w2, w2), p["MOT_B"], p["MOT_D"])
            self._limit = (0, 0, 0, 0)
        elif self.armed:
            u1 = self.height.update(z_ref, s.z_m) if setpoint.thrust_n is None else setpoint.thrust_n
            if self._u_moments is None:     # the rotors held the last u over the interval
                h2, h3, t2, t3 = self._u_applied[1], self._u_applied[2], None, None
            else:
                h2, h3, t2, t3 = self._u_moments
            ach = self._u_applied
            u2, why_roll = self.roll.update(ref_roll, phi, dphi, h2, lim[1], estimate, t2, ach[1])
            u3, why_pitch = self.pitch.update(ref_pitch, theta, dtheta, h3, lim[2], estimate, t3, ach[2])
            u4 = self.yaw.update(setpoint.yaw_rate_rad_s, dpsi)
            why = why_roll or why_pitch
            if why:
                self.fallback = True
                self._events.append(f"{MODE_NAMES[mode]} fallback to fixed: "
                                    f"{'roll' if why_roll else 'pitch'} {why}")
                for axis, angle, rate in ((self.roll, phi, dphi), (self.pitch, theta, dtheta)):
                    axis.set_mode(FIXED, angle, rate)
            out = self.allocation.mix(u1, u2, u3, u4, p["MOT_B"], p["MOT_D"], p["MOT_OMEGA_MAX"])
            self._limit = out.limit
            omega, self._u_applied = out.omega_rad_s, out.u_achieved
        elif motor_test is not None:
            u1 = u2 = u3 = u4 = 0.0
            w_max = p["MOT_OMEGA_MAX"]
            omega = (motor_test[0] * w_max, motor_test[1] * w_max, motor_test[2] * w_max, motor_test[3] * w_max)
            self._u_applied = self.allocation.forward(tuple(w * w for w in omega), p["MOT_B"], p["MOT_D"])
            self._limit = (0, 0, 0, 0)
        else:
            u1 = u2 = u3 = u4 = 0.0
            omega = self._u_applied = (0.0, 0.0, 0.0, 0.0)
            self._limit = (0, 0, 0, 0)
        if self.motors is not None:       # what the lagging rotors will deliver over the coming interval
            head_sq, tail_sq = self.motors.interval(omega)
            head = self.allocation.forward(head_sq, p["MOT_B"], p["MOT_D"])
            tail = self.allocation.forward(tail_sq, p["MOT_B"], p["MOT_D"])
            self._u_moments = (head[1], head[2], tail[1], tail[2])
        w_max = p["MOT_OMEGA_MAX"]
        controls = tuple(min(max(w / w_max, 0.0), 1.0) for w in omega)
        lim = self._limit
        control = ControlRecord(phi, theta, psi, dphi, dtheta, dpsi, ref_roll, ref_pitch, setpoint.yaw_rate_rad_s,
                                s.z_m, z_ref, u1, u2, u3, u4, *self._u_applied, *omega,
                                float(lim[0]), float(lim[1]), float(lim[2]), float(lim[3]),
                                1.0 if self.armed else 0.0, 1.0 if self.fallback else 0.0)
        self.last = StepOutput(controls, control, self.roll.telemetry(), self.pitch.telemetry(), self.take_events())
        return self.last
