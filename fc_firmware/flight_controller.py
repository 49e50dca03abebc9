"""The per-iteration flight control law, wired from the pure parts (no I/O, no clocks).

One call of :meth:`FlightController.step` is one firmware loop iteration:
measured state in, rotor commands and a log record out. The process shell
(:mod:`fc_firmware.main`) feeds it samples from the plant link and writes
what it returns.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from . import attitude, height, mixer, reference, yaw
from .attitude import IntegralStateController, tilt_gains
from .height import HeightController
from .params import Param, ParamGroup, ParamTable
from .reference import ReferenceGenerator
from .rotation import euler_rates, quat_to_euler
from .yaw import YawRateController

GRAVITY_M_S2 = 9.81

PARAMS = ParamGroup("VEH", [
    Param("VEH_MASS", 0.58, 0.01, 100.0, "kg", "vehicle mass for weight compensation (Table I)"),
    Param("VEH_ARM_L", 0.25, 0.01, 5.0, "m", "lever length L, centre to rotor (Table I)"),
    Param("VEH_PERIOD_US", 10000, 1000, 100000, "us", "loop period T the controllers are designed for", integer=True),
    Param("VEH_ARM_START", 0, 0, 1, "", "1: arm on the first plant sample (scenario start)", integer=True),
])

ALL_GROUPS = (PARAMS, attitude.PARAMS, height.PARAMS, yaw.PARAMS, mixer.PARAMS, reference.PARAMS)


def make_param_table() -> ParamTable:
    """The firmware's one parameter table, from every module's declaration."""
    return ParamTable(ALL_GROUPS)


@dataclass
class Sample:
    """One plant sample as the firmware sees it (the measured state)."""

    time_us: int
    q: tuple[float, float, float, float]        # attitude quaternion (body -> NED)
    rate_rad_s: tuple[float, float, float]      # body rates (wx, wy, wz)
    z_m: float                                  # NED down position relative to the start point


@dataclass(frozen=True)
class Setpoint:
    """Pilot/GCS setpoint; ``None`` fields fall back to the onboard reference / parameter."""

    roll_rad: float | None = None
    pitch_rad: float | None = None
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True)
class StepOutput:
    controls: tuple[float, float, float, float]   # omega_i / omega_max in [0, 1]
    record: tuple[float, ...]                      # one row of fc_firmware.flightlog.FIELDS


class FlightController:
    """Attitude (fixed integral state control), height and yaw-rate control, and the mixer."""

    def __init__(self, params: ParamTable | None = None) -> None:
        self.params = params if params is not None else make_param_table()
        self.armed = False
        self.iteration = 0
        self._revision = -1
        self._limit = (0, 0, 0, 0)
        self.configure()

    # -- configuration -------------------------------------------------------------------------
    def configure(self) -> None:
        """(Re)build the controllers from the parameter table; integrator states survive."""
        p = self.params
        period_s = p["VEH_PERIOD_US"] * 1e-6
        poles = (p["ATT_POLE"],) * 3
        old = getattr(self, "roll", None), getattr(self, "pitch", None)
        self.roll = IntegralStateController(
            tilt_gains(period_s, p["VEH_ARM_L"], p["ATT_J_X"], poles), p["ATT_U_MAX"])
        self.pitch = IntegralStateController(
            tilt_gains(period_s, p["VEH_ARM_L"], p["ATT_J_Y"], poles), p["ATT_U_MAX"])
        for new, prev in zip((self.roll, self.pitch), old):
            if prev is not None:
                new.x_i = prev.x_i
        if not hasattr(self, "height"):
            self.height = self._make_height()
            self.yaw = YawRateController(p["YAW_KP"], p["YAW_PF_POLE"], p["YAW_U4_MAX"])
        else:
            self._retune_height_yaw()
        self.reference = ReferenceGenerator.from_params(p)
        self._revision = p.revision

    def _make_height(self) -> HeightController:
        p = self.params
        return HeightController(p["HGT_GAIN"], p["HGT_ZERO"], p["HGT_POLE"], p["HGT_PF_POLE"],
                                p["VEH_MASS"] * GRAVITY_M_S2, p["HGT_U1_MIN"], p["HGT_U1_MAX"])

    def _retune_height_yaw(self) -> None:
        """Parameter change in flight: new coefficients, filter states kept."""
        p = self.params
        h, y = self.height, self.yaw
        fresh_h = self._make_height()
        fresh_h.controller.x_prev, fresh_h.controller.y = h.controller.x_prev, h.controller.y
        fresh_h.prefilter.x_prev, fresh_h.prefilter.y = h.prefilter.x_prev, h.prefilter.y
        self.height = fresh_h
        fresh_y = YawRateController(p["YAW_KP"], p["YAW_PF_POLE"], p["YAW_U4_MAX"])
        fresh_y.prefilter.x_prev, fresh_y.prefilter.y = y.prefilter.x_prev, y.prefilter.y
        self.yaw = fresh_y

    def arm(self) -> None:
        if not self.armed:
            self.armed = True
            self.roll.reset()
            self.pitch.reset()

    def disarm(self) -> None:
        self.armed = False

    # -- one loop iteration --------------------------------------------------------------------
    def step(self, s: Sample, setpoint: Setpoint = Setpoint()) -> StepOutput:
        p = self.params
        if p.revision != self._revision:
            self.configure()
        if self.iteration == 0 and p["VEH_ARM_START"]:
            self.arm()
        self.iteration += 1

        phi, theta, psi = quat_to_euler(*s.q)
        dphi, dtheta, dpsi = euler_rates(phi, theta, *s.rate_rad_s)   # eq. (6), errata 7
        ref_roll, ref_pitch = self.reference.roll_pitch(s.time_us)
        if setpoint.roll_rad is not None:
            ref_roll += setpoint.roll_rad
        if setpoint.pitch_rad is not None:
            ref_pitch += setpoint.pitch_rad
        z_ref = -p["HGT_SP_M"]

        lim1, lim2, lim3, lim4 = self._limit
        if self.armed:
            u1 = self.height.update(z_ref, s.z_m)
            u2 = self.roll.update(ref_roll, phi, dphi, lim2)
            u3 = self.pitch.update(ref_pitch, theta, dtheta, lim3)
            u4 = self.yaw.update(setpoint.yaw_rate_rad_s, dpsi)
            out = mixer.mix(u1, u2, u3, u4, p["MOT_B"], p["MOT_D"], p["MOT_OMEGA_MAX"])
            self._limit = out.limit
            omega = out.omega_rad_s
            u_ach = out.u_achieved
        else:
            u1 = u2 = u3 = u4 = 0.0
            omega = (0.0, 0.0, 0.0, 0.0)
            u_ach = (0.0, 0.0, 0.0, 0.0)
            self._limit = (0, 0, 0, 0)
        w_max = p["MOT_OMEGA_MAX"]
        controls = tuple(min(max(w / w_max, 0.0), 1.0) for w in omega)
        lim = self._limit
        record = (phi, theta, psi, dphi, dtheta, dpsi, ref_roll, ref_pitch, setpoint.yaw_rate_rad_s,
                  s.z_m, z_ref, u1, u2, u3, u4, *u_ach, *omega,
                  float(lim[0]), float(lim[1]), float(lim[2]), float(lim[3]),
                  self.roll.x_i, self.pitch.x_i,
                  self.roll.gains.k_angle, self.roll.gains.k_rate, self.roll.gains.k_i,
                  self.pitch.gains.k_angle, self.pitch.gains.k_rate, self.pitch.gains.k_i,
                  1.0 if self.armed else 0.0)
        return StepOutput(controls, record)


def is_finite_sample(s: Sample) -> bool:
    return all(math.isfinite(v) for v in (*s.q, *s.rate_rad_s, s.z_m))
