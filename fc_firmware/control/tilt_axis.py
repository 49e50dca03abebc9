"""One tilt axis (roll or pitch): fixed, MIAC, MRAC, PX4 cascade and INDI laws, bumpless switching, supervision.

Roll and pitch are two instances, each with its own parameters (design inertia).
The inertia estimator runs in every mode (it identifies the plant from the
applied input and the angle, whoever computes the input), so Ĵ is always live;
MIAC uses it to re-synthesise the integral state controller every iteration.

Bumpless transfer: on a switch between the two integral-structure laws (fixed,
MIAC) the integrator is re-initialised so the new law's output equals the
previous output; on a switch into MRAC the difference is carried as an offset
that fades out with the time constant ATT_BLEND_S. Into the PX4 cascade its rate integrator takes
the difference (within its limit); INDI starts incrementally from the last output.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from fc_firmware.control.discrete import period_ratio, pole_at
from fc_firmware.control import cascade
from fc_firmware.control.attitude import IntegralStateController, TiltGains, is_finite_gains, tilt_gains
from fc_firmware.control.indi import IndiConfig, IndiController
from fc_firmware.control.miac import InertiaEstimator
from fc_firmware.control.mrac import MracController
from fc_firmware.control.supervisor import Supervisor
from fc_firmware.logger.records import AxisTelemetry

FIXED, MIAC, MRAC, CASCADE, INDI = 0, 1, 2, 3, 4
MODE_NAMES = {FIXED: "fixed", MIAC: "MIAC", MRAC: "MRAC", CASCADE: "PX4", INDI: "INDI"}
#: the PX4 cascade's parameter names per axis, by the axis's design-inertia parameter
CASCADE_PARAMS = {"ATT_J_X": cascade.ROLL, "ATT_J_Y": cascade.PITCH}
ZERO_GAINS = TiltGains(0.0, 0.0, 0.0)

@dataclass(frozen=True)
class AxisConfig:
    """Everything one axis needs, read from the parameter table (see :meth:`from_params`)."""

    period_s: float
    lever_m: float
    j_design: float
    pole: float
    u_max_n: float
    blend_s: float
    miac: dict
    mrac: dict
    cascade: cascade.CascadeGains
    indi: IndiConfig
    sup_enable: bool
    sup_err_rad: float
    sup_trip_samples: int

    @classmethod
    def from_params(cls, p, j_design_param: str) -> "AxisConfig":
        T = p["VEH_PERIOD_US"] * 1e-6
        r = period_ratio(p)          # VEH_DESIGN_T_US: the discrete values at this loop period
        return cls(period_s=T, lever_m=p["VEH_ARM_L"], j_design=p[j_design_param], pole=pole_at(p["ATT_POLE"], r),
                   u_max_n=p["ATT_U_MAX"], blend_s=p["ATT_BLEND_S"],
                   miac=dict(b0=p["MIAC_B0"] if r == 1.0 else p["MIAC_B0"] * r * r, p0=p["MIAC_P0"],
                             lam=pole_at(p["MIAC_LAMBDA"], r), trace_max=p["MIAC_P_MAX"],
                             u_min_n=p["MIAC_U_MIN"], excitation_s=p["MIAC_EXC_S"], j_min=p["MIAC_J_MIN"],
                             j_max=p["MIAC_J_MAX"], pe_min_n2=p["MIAC_PE_N2"]),
                   mrac=dict(omega_rad_s=p["MRAC_OMEGA"], q=p["MRAC_Q"], gamma=p["MRAC_GAMMA"],
                             sigma=p["MRAC_SIGMA"], project=bool(p["MRAC_PROJ"]), j_max=p["MIAC_J_MAX"],
                             u_max_n=p["ATT_U_MAX"], bias=bool(p["MRAC_BIAS"])),
                   cascade=cascade.CascadeGains.from_params(p, CASCADE_PARAMS[j_design_param], p["ATT_U_MAX"]),
                   indi=IndiConfig(T, p["VEH_ARM_L"] / p[j_design_param], p["INDI_ATT_K"], p["INDI_RATE_K"],
                                   p["INDI_ACT_TAU_S"], p["INDI_FILT_HZ"], p["ATT_U_MAX"]),
                   sup_enable=bool(p["SUP_ENABLE"]), sup_err_rad=math.radians(p["SUP_ERR_DEG"]),
                   sup_trip_samples=round(p["SUP_TRIP_S"] / T))


def _blend_decay(cfg: AxisConfig) -> float:
    """Per-sample decay of the bumpless-transfer offset (time constant ATT_BLEND_S)."""
    return math.exp(-cfg.period_s / cfg.blend_s) if cfg.blend_s > 0 else 0.0


class TiltAxis:
    def __init__(self, cfg: AxisConfig, freeze: bool = False) -> None:
        self.cfg = cfg
        self.isc = IntegralStateController(self._fixed_gains(cfg), cfg.u_max_n)
        self.estimator = InertiaEstimator(cfg.period_s, cfg.lever_m, **cfg.miac)
        self.estimator.frozen = freeze
        self.mrac = MracController(cfg.period_s, cfg.lever_m, j_nominal=cfg.j_design, **cfg.mrac)
        self.cascade = cascade.CascadeController(cfg.cascade, cfg.period_s, cfg.u_max_n)
        self.indi = IndiController(cfg.indi)
        self.supervisor = Supervisor(cfg.sup_enable, cfg.sup_err_rad, cfg.sup_trip_samples)
        self.mode = FIXED
        self.offset_n = 0.0         # bumpless-transfer offset into MRAC [N]
        self.u_n = 0.0              # last commanded u (before the mixer) [N]
        self._x = (0.0, 0.0)        # last (angle, rate), for hand-overs
        self._blend_pending = False
        self._blend_decay = _blend_decay(cfg)
        self.est_updated = False

    @staticmethod
    def _fixed_gains(cfg: AxisConfig) -> TiltGains:
        return tilt_gains(cfg.period_s, cfg.lever_m, cfg.j_design, (cfg.pole,) * 3)

    def retune(self, cfg: AxisConfig, freeze: bool) -> None:
        """New parameters in flight: every state (integrator, estimate, adaptive gains, supervisor
        trip counters) is kept and u does not jump; only what the changed parameters affect is
        rebuilt. The same configuration again changes nothing."""
        old_cfg, self.cfg = self.cfg, cfg
        est = self.estimator
        est.frozen = freeze
        if cfg == old_cfg:
            return
        self._blend_decay = _blend_decay(cfg)
        self.isc.u_max_n = cfg.u_max_n
        if self.mode == FIXED and self._fixed_gains(cfg) != self.isc.gains:
            self._hand_over(self._fixed_gains(cfg))
        est.u_min_n, est.j_min, est.j_max = cfg.miac["u_min_n"], cfg.miac["j_min"], cfg.miac["j_max"]
        est.pe_min_n2 = cfg.miac["pe_min_n2"]
        tau = cfg.miac["excitation_s"]
        est.exc_alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-cfg.period_s / tau)
        est.rls.lam, est.rls.trace_max = cfg.miac["lam"], cfg.miac["trace_max"]
        if (cfg.period_s, cfg.lever_m, cfg.j_design, cfg.mrac) != (old_cfg.period_s, old_cfg.lever_m,
                                                                   old_cfg.j_design, old_cfg.mrac):
            old = self.mrac
            self.mrac = MracController(cfg.period_s, cfg.lever_m, j_nominal=cfg.j_design, **cfg.mrac)
            self.mrac.k, self.mrac.v, self.mrac.d, self.mrac.xg = old.k, old.v, old.d, old.xg
        self.cascade.gains, self.cascade.u_max_n, self.cascade.T = cfg.cascade, cfg.u_max_n, cfg.period_s
        if cfg.indi != old_cfg.indi:      # new filter and actuator model, their states kept
            old_indi, self.indi = self.indi, IndiController(cfg.indi)
            self.indi.take_state(old_indi)
        self.supervisor.configure(cfg.sup_enable, cfg.sup_err_rad, cfg.sup_trip_samples)

    def _hand_over(self, gains: TiltGains) -> None:
        """Use ``gains`` in the integral state controller with the integrator set so u does not jump."""
        self.isc.gains = gains
        angle, rate = self._x
        if gains.k_i > 0.0:
            self.isc.x_i = (self.u_n + gains.k_angle * angle + gains.k_rate * rate) / gains.k_i

    def reset(self) -> None:
        """At arming: controller states to zero (the estimate is kept)."""
        self.isc.reset()
        self.mrac.reset()
        self.cascade.reset()
        self.indi.reset()
        self.offset_n = 0.0
        self.u_n = 0.0

    def set_mode(self, mode: int, angle_rad: float, rate_rad_s: float, ref_rad: float = 0.0) -> None:
        """Switch control law without a bump in u."""
        if mode == self.mode:
            return
        self._x = (angle_rad, rate_rad_s)
        self.offset_n = 0.0
        if mode in (FIXED, MIAC):
            self._hand_over(self._fixed_gains(self.cfg) if mode == FIXED else self._miac_gains())
        elif mode == CASCADE:
            self.cascade.hand_over(self.u_n, ref_rad, angle_rad, rate_rad_s)
        elif mode == INDI:
            self.indi.reset(self.u_n, rate_rad_s)
        else:   # the offset is taken at the first MRAC update, where the law's output is known
            self.mrac.reset(angle_rad, rate_rad_s)
            self._blend_pending = True
        self.mode = mode
        self.supervisor.reset()

    def _miac_gains(self) -> TiltGains:
        if self.estimator.samples == 0:
            return ZERO_GAINS            # paper: k(0) = 0, k_I(0) = 0; then synthesised from b_hat
        return tilt_gains(self.cfg.period_s, self.cfg.lever_m, self.estimator.inertia, (self.cfg.pole,) * 3)

    def update(self, ref_rad: float, angle_rad: float, rate_rad_s: float, u_applied_prev_n: float,
               limited_prev: int, estimate: bool = True, u_applied_tail_n: float | None = None,
               u_achieved_prev_n: float | None = None) -> tuple[float, str | None]:
        """u [N] for this sample, and a fallback reason if the supervisor tripped this iteration.
        ``estimate`` False: the inertia estimate holds (the vehicle touches the ground).
        ``u_applied_tail_n``: with a motor lag, the last interval's tail mean of the applied u
        (``u_applied_prev_n`` its head mean; see :meth:`InertiaEstimator.update`).
        ``u_achieved_prev_n``: what the mixer achieved of the last output (INDI's actuator model;
        None: ``u_applied_prev_n``, the same without a motor lag)."""
        est = self.estimator
        self._x = (angle_rad, rate_rad_s)
        self.est_updated = est.update(angle_rad, u_applied_prev_n, limited_prev, hold=not estimate,
                                      u_prev_tail_n=u_applied_tail_n)
        if self.mode == MRAC:
            u_law = self.mrac.update(ref_rad, angle_rad, rate_rad_s)
            if self._blend_pending:
                self.offset_n = self.u_n - u_law if self.cfg.blend_s > 0 else 0.0
                self._blend_pending = False
            else:
                self.offset_n *= self._blend_decay
            u = min(max(u_law + self.offset_n, -self.cfg.u_max_n), self.cfg.u_max_n)
            error = self.mrac.error[0]
            m = self.mrac
            finite = math.isfinite(u) and all(map(math.isfinite, (m.k[0], m.k[1], m.v, m.d)))
        elif self.mode in (CASCADE, INDI):
            if self.mode == CASCADE:
                u = self.cascade.update(ref_rad, angle_rad, rate_rad_s, limited_prev)
            else:
                u = self.indi.update(ref_rad, angle_rad, rate_rad_s,
                                     u_applied_prev_n if u_achieved_prev_n is None else u_achieved_prev_n)
            error = 0.0           # not adaptive: no tracking-error rule (as the fixed law), finiteness only
            finite = math.isfinite(u)
        else:
            if self.mode == MIAC:
                self.isc.gains = self._miac_gains()
            u = self.isc.update(ref_rad, angle_rad, rate_rad_s, limited_prev)
            error = ref_rad - angle_rad
            finite = math.isfinite(u) and is_finite_gains(self.isc.gains)
        reason = None
        if self.mode != FIXED:
            if self.mode == MIAC:
                in_bounds, text = est.j_min <= est.raw_inertia <= est.j_max, "inertia estimate outside its bounds"
            elif self.mode in (CASCADE, INDI):
                in_bounds, text = True, ""
            else:
                in_bounds, text = not self.mrac.at_bound, "MRAC gains held at their projection bound"
            reason = self.supervisor.check(error, in_bounds, finite, text)
            if reason is not None:
                if not math.isfinite(u):
                    u = self.u_n if math.isfinite(self.u_n) else 0.0
                self.u_n = u
                self.set_mode(FIXED, angle_rad, rate_rad_s)
                if not math.isfinite(self.isc.x_i):
                    self.isc.x_i = 0.0
                return u, reason
        self.u_n = u
        return u, None

    def telemetry(self) -> AxisTelemetry:
        """This axis's estimator and adaptive-law state (the log's ``roll_*`` / ``pitch_*`` columns)."""
        est, m, g = self.estimator, self.mrac, self.isc.gains
        return AxisTelemetry(est.inertia, est.theta[0], est.theta[1], est.rls.trace, float(self.est_updated),
                             m.xg_k[0], m.xg_k[1], m.error[0], m.error[1], m.k[0], m.k[1], m.v, m.d,
                             float(self.mode), g.k_angle, g.k_rate, g.k_i, self.isc.x_i)
