"""Position and velocity from the accelerometer, the barometer and GPS, with the GPS delay
compensated (pure, plain floats).

Three decoupled NED axes, each a Kalman filter with fixed (steady-state) gains on the state
(position, velocity, acceleration error ``b``)::

    p' = p + v dt + (a - b) dt^2 / 2,   v' = v + (a - b) dt,   b' = b

``a`` is the accelerometer's specific force rotated to NED with the attitude estimate, gravity
added back. ``b`` is what the accelerometer gets wrong in NED: its bias and, horizontally,
gravity leaking through a tilt error (g times the tilt error). Down is fused with the barometer,
north and east with GPS position and velocity. Gains and innovation variances are the filter's
steady state for the parameters (``EKF2_*_NOISE``; horizontally the process noise of ``b`` adds
g ``EKF2_GYR_NOISE``, the tilt's), computed once per measurement interval by the discrete
algebraic Riccati equation (scipy) and cached (the usual intervals at construction); the per-sample work is a few dozen float
operations per axis. Until the gains reach that steady state, an axis uses the gains of the plain
(time-varying) Kalman filter started from the initial uncertainty of its state (position: the
measurement's noise, velocity VEL_INIT_SIGMA_M_S, b: ``EKF2_ABIAS_INIT``), precomputed once (they
do not depend on the data) and used one per measurement from the start and after each reset: so an
accelerometer's bias is learnt within seconds, as EKF2 does from its initial covariances, instead of
at the steady state's slow rate.

Delay. A GPS message sent at t measures the state at t - ``EKF2_GPS_DELAY``. Each axis keeps,
beside its current state, the state at the delayed fusion horizon (t - delay), propagated with
the accelerometer samples from a buffer, as EKF2's delayed time horizon. A measurement is fused
there, against the state at its own time; the current state receives the same correction carried
forward over the delay tau exactly (for this model the correction (dp, dv, db) at the horizon is
(dp + dv tau - db tau^2/2, dv - db tau, db) now). The barometer has its own delay
(``EKF2_BARO_DELAY``, default 0).

Innovation checks (EKF2): a measurement whose test ratio ``innovation^2 / (gate^2 * S)`` exceeds 1
is rejected, horizontally for north and east together (the larger ratio counts); GPS position and
velocity are judged apart, so a position glitch still lets velocity in. After a stall (time no
accelerometer sample covered) S is widened by what an unknown acceleration of GAP_ACC_SIGMA_M_S2
over that time adds to the position and velocity variances (:func:`gap_variance_m2`), for the
barometer and for GPS alike, so the first measurements after it are fused, not rejected; a stall
that left the position less known than one fix (gap variance above ``EKF2_GPS_P_NOISE``^2) restarts
the horizontal state from the fix, counted as a reset (as the barometer's restart of the height). GPS is used only with a 3D
fix, ``EKF2_REQ_NSATS`` satellites and ``eph`` <= ``EKF2_REQ_EPH``.

Validity and resets. An axis is aided while a measurement was fused within ``EKF2_NOAID_TOUT``;
otherwise it is invalid and held still (EKF2's constant-position mode: no drift while nothing
aids it), and the next usable measurement resets position and velocity to it (counted, like
EKF2's reset counters). A GPS position rejected for ``EKF2_NOAID_TOUT`` while its velocity is
fused (a jump that stays) resets the position to it too. The height is reset to the barometer
(EKF2's reset to the baro, the height's reference) when it was rejected with one sign for
BAD_ACC_RESET_DELAY_US (EKF2's bad vertical acceleration: the height runs away on a wrong
acceleration) or not fused for ``EKF2_NOAID_TOUT`` (EKF2's height fusion timeout): the vertical speed
is set to 0, the jump kept (``z_reset_delta_m``, EKF2's delta_z) and counted, the start-up gains
restart (after a bad vertical acceleration from BAD_ACC_BIAS_SIGMA_M_S2, so the bias is relearnt). The first GPS fix sets the horizontal origin (unless one was given), the
first barometer sample the height datum (the origin's altitude if given). The first barometer sample
sets the height, as EKF2's height initialisation from the baro; :meth:`PositionEstimator.align_down`
instead starts it at a known height with the steady-state gains (a scenario that starts in flight).

Tilt error hand-over (``ATT_ACC_COMP``): horizontally ``b`` is mostly gravity leaking through the
attitude's tilt error, which GPS velocity reveals; :meth:`take_tilt` hands it to the attitude
estimator as a tilt correction after each GPS fusion (as EKF2 corrects its tilt from velocity
innovations), and the filter forgets it. Inputs already in the delay buffer keep the error they were
measured with (``moved``). The tilt counts as GPS-aided (:meth:`PositionEstimator.tilt_aided`) only
while GPS velocity is being fused, within TILT_AID_TIMEOUT_US of the last velocity fusion (a few
GPS intervals), not for the whole ``EKF2_NOAID_TOUT`` the position dead-reckons after a loss: during
that time nothing would correct the tilt, so the attitude estimator goes back to the accelerometer
once GPS velocity stops.
"""
from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np

from fc_firmware.parameters.params import Param, ParamGroup, ParamTable
from simlink.geo import GeoPoint, to_local
from simlink.gravity import GRAVITY_M_S2

PARAMS = ParamGroup("EKF2", [
    Param("EKF2_GPS_DELAY", 110.0, 0.0, 300.0, "ms", "GPS measurement delay relative to its message"),
    Param("EKF2_BARO_DELAY", 0.0, 0.0, 300.0, "ms", "barometer measurement delay relative to its message"),
    Param("EKF2_ACC_NOISE", 0.35, 0.01, 2.0, "m/s^2", "accelerometer noise (process noise of the velocity)"),
    Param("EKF2_ACC_B_NOISE", 0.1, 0.0001, 1.0, "m/s^3", "process noise of the accelerometer bias"),
    Param("EKF2_GYR_NOISE", 0.015, 0.0001, 1.0, "rad/s",
          "gyro noise: process noise of the tilt error, which leaks gravity into the horizontal acceleration"),
    Param("EKF2_GPS_P_NOISE", 0.5, 0.01, 10.0, "m", "GPS horizontal position noise (1 sigma)"),
    Param("EKF2_GPS_V_NOISE", 0.3, 0.01, 5.0, "m/s", "GPS horizontal velocity noise (1 sigma)"),
    Param("EKF2_BARO_NOISE", 0.5, 0.01, 15.0, "m", "barometric altitude noise (1 sigma)"),
    Param("EKF2_GPS_P_GATE", 5.0, 1.0, 10.0, "SD", "GPS position innovation gate (standard deviations)"),
    Param("EKF2_GPS_V_GATE", 5.0, 1.0, 10.0, "SD", "GPS velocity innovation gate (standard deviations)"),
    Param("EKF2_BARO_GATE", 5.0, 1.0, 10.0, "SD", "barometer innovation gate (standard deviations)"),
    Param("EKF2_REQ_NSATS", 6, 4, 12, "", "satellites a GPS fix needs to be used", integer=True),
    Param("EKF2_REQ_EPH", 3.0, 0.5, 100.0, "m", "largest GPS horizontal accuracy (eph) used"),
    Param("EKF2_NOAID_TOUT", 5_000_000, 500_000, 10_000_000, "us",
          "an axis not aided for this long is invalid (held still; the next measurement resets it)", integer=True),
    Param("EKF2_ABIAS_INIT", 0.2, 0.0, 1.0, "m/s^2", "initial uncertainty (1 sigma) of the accelerometer bias: "
          "the start-up gains learn a bias of this size within seconds"),
])

GPS_FIX_3D = 3
GPS_RATES_HZ = (20.0, 10.0, 5.0)    # GPS rates whose gains are computed at construction
DT_MAX_S = 0.05                      # a longer gap between accelerometer samples integrates at most this long
MAX_INTERVAL_SAMPLES = 50            # a longer measurement interval (a loss) keeps the last regular one's gains
VEL_INIT_SIGMA_M_S = 0.5             # initial velocity uncertainty of the start-up gains
STARTUP_REL_TOL = 0.01               # the start-up gains end within this of the steady state's
STARTUP_MAX_FUSIONS = 5000           # ... or after this many measurements
BAD_ACC_RESET_DELAY_US = 500_000     # EKF2's bad_acc_reset_delay_us: the barometer rejected with one sign this long
#                                      (the vertical acceleration wrong, not noise) resets the height to it
BAD_ACC_BIAS_SIGMA_M_S2 = 1.0        # the bias uncertainty the start-up gains restart from after that reset (EKF2
#                                      raises its accelerometer bias process noise after a bad vertical acceleration)
GAP_ACC_SIGMA_M_S2 = GRAVITY_M_S2    # the vertical acceleration over time the accelerometer did not cover (a stall:
#                                      no samples) is unknown, 1 sigma: from a free fall to twice the hover thrust
HEIGHT_RESETS_MAX = 3                # this many height resets (the initialisation aside) within HEIGHT_RESET_WINDOW_US
HEIGHT_RESET_WINDOW_US = 10_000_000  # make the height invalid until they age out (PX4 has no parameter for it)


class PositionConfig(NamedTuple):
    gps_delay_us: int
    baro_delay_us: int
    acc_noise_m_s2: float
    acc_b_noise_m_s3: float
    xy_b_noise_m_s3: float           # horizontal error state: accelerometer bias and g x tilt error (gyro noise)
    gps_p_noise_m: float
    gps_v_noise_m_s: float
    baro_noise_m: float
    gps_p_gate: float
    gps_v_gate: float
    baro_gate: float
    req_nsats: int
    req_eph_m: float
    noaid_tout_us: int
    period_s: float                  # the loop period the gains are computed for
    abias_init_m_s2: float

    @classmethod
    def from_params(cls, p: ParamTable) -> "PositionConfig":
        v = p.values
        return cls(round(v["EKF2_GPS_DELAY"] * 1000), round(v["EKF2_BARO_DELAY"] * 1000), v["EKF2_ACC_NOISE"],
                   v["EKF2_ACC_B_NOISE"], math.hypot(v["EKF2_ACC_B_NOISE"], GRAVITY_M_S2 * v["EKF2_GYR_NOISE"]),
                   v["EKF2_GPS_P_NOISE"], v["EKF2_GPS_V_NOISE"], v["EKF2_BARO_NOISE"],
                   v["EKF2_GPS_P_GATE"], v["EKF2_GPS_V_GATE"], v["EKF2_BARO_GATE"], int(v["EKF2_REQ_NSATS"]),
                   v["EKF2_REQ_EPH"], int(v["EKF2_NOAID_TOUT"]), v["VEH_PERIOD_US"] * 1e-6, v["EKF2_ABIAS_INIT"])


class Gains(NamedTuple):
    """Steady-state gains of one axis for measurements every ``n`` loop periods.

    k_*: (position, velocity, b) gain rows for position and velocity measured together
    (k_pp: of the position innovation, k_pv: of the velocity innovation), for position alone (k_p)
    and for velocity alone (k_v); s_p, s_v: innovation variances; sigma_p_m, sigma_v_m_s: the
    prior standard deviations (the accuracy reported)."""

    k_pp: tuple[float, float, float]
    k_pv: tuple[float, float, float]
    k_p: tuple[float, float, float]
    k_v: tuple[float, float, float]
    s_p: float
    s_v: float
    sigma_p_m: float
    sigma_v_m_s: float


def _axis_model(period_s: float, n: int, acc_noise: float, acc_b_noise: float, p_noise: float,
                v_noise: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Fn, Qn, H, R) of one axis measured every ``n`` periods: see :func:`steady_state_gains`."""
    dt = period_s
    F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
    G = np.array([0.5 * dt * dt, dt, 0.0])
    Q1 = np.outer(G, G) * acc_noise ** 2
    Q1[2, 2] += (acc_b_noise * dt) ** 2
    Fn, Qn = np.eye(3), np.zeros((3, 3))
    for _ in range(n):
        Qn = F @ Qn @ F.T + Q1
        Fn = F @ Fn
    if v_noise is None:
        H, R = np.array([[1.0, 0.0, 0.0]]), np.array([[p_noise ** 2]])
    else:
        H, R = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), np.diag([p_noise ** 2, v_noise ** 2])
    return Fn, Qn, H, R


def _gains_of(P: np.ndarray, H: np.ndarray, R: np.ndarray, p_noise: float, v_noise: float | None) -> Gains:
    """The gains of prior covariance ``P`` at a measurement."""
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    s_p = float(P[0, 0] + p_noise ** 2)
    k_p = _row(P[:, 0] / s_p)
    if v_noise is None:
        k_pp, k_pv, k_v, s_v = k_p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), math.nan
    else:
        s_v = float(P[1, 1] + v_noise ** 2)
        k_pp, k_pv, k_v = _row(K[:, 0]), _row(K[:, 1]), _row(P[:, 1] / s_v)
    return Gains(k_pp, k_pv, k_p, k_v, s_p, s_v, math.sqrt(P[0, 0]), math.sqrt(P[1, 1]))


def steady_state_gains(period_s: float, n: int, acc_noise: float, acc_b_noise: float, p_noise: float,
                       v_noise: float | None) -> Gains:
    """The Kalman filter's steady state for one axis fused every ``n`` periods of ``period_s`` with
    position noise ``p_noise`` and, unless None, velocity noise ``v_noise`` (1 sigma each).

    Process noise per period: velocity (acc_noise dt)^2 (the accelerometer as EKF2's
    EKF2_ACC_NOISE), b (acc_b_noise dt)^2, accumulated over the n periods between measurements."""
    import scipy.linalg         # here, not at the top: importing it costs every command 0.2 s at start-up

    Fn, Qn, H, R = _axis_model(period_s, n, acc_noise, acc_b_noise, p_noise, v_noise)
    P = scipy.linalg.solve_discrete_are(Fn.T, H.T, Qn, R)        # the prior covariance at a measurement
    return _gains_of(P, H, R, p_noise, v_noise)


def startup_gains(period_s: float, n: int, acc_noise: float, acc_b_noise: float, p_noise: float,
                  v_noise: float | None, sigma0: tuple[float, float, float],
                  steady: Gains | None = None) -> tuple[Gains, ...]:
    """The gains of the first measurements of the Kalman filter of :func:`steady_state_gains`
    started from the prior covariance diag(``sigma0``^2) (position, velocity, b) at its first
    measurement, until its gains are within STARTUP_REL_TOL of the steady state's (at most
    STARTUP_MAX_FUSIONS). Each measurement is taken as fused (position and velocity together).
    The recursion is written out on the six entries of the symmetric covariance (plain floats: a
    few thousand steps cost milliseconds). ``steady``: the steady state, if already known."""
    Fn, Qn, _, _ = _axis_model(period_s, n, acc_noise, acc_b_noise, p_noise, v_noise)
    a, c, e = float(Fn[0, 1]), float(Fn[0, 2]), float(Fn[1, 2])     # Fn = [[1, a, c], [0, 1, e], [0, 0, 1]]
    q00, q01, q02, q11, q12, q22 = (float(Qn[i, j]) for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)))
    if steady is None:
        steady = steady_state_gains(period_s, n, acc_noise, acc_b_noise, p_noise, v_noise)
    ref = steady.k_pp + steady.k_pv
    tol = [STARTUP_REL_TOL * abs(y) for y in ref]
    rp = p_noise * p_noise
    rv = v_noise * v_noise if v_noise is not None else 0.0
    p00, p01, p02, p11, p12, p22 = sigma0[0] ** 2, 0.0, 0.0, sigma0[1] ** 2, 0.0, sigma0[2] ** 2
    out: list[Gains] = []
    zero = (0.0, 0.0, 0.0)
    for _ in range(STARTUP_MAX_FUSIONS):
        s_p = p00 + rp
        k_p = (p00 / s_p, p01 / s_p, p02 / s_p)
        if v_noise is None:
            k_pp, k_pv, k_v, s_v = k_p, zero, zero, math.nan
            # the posterior P - K H P, H = (1, 0, 0)
            m00, m01, m02 = p00 - k_p[0] * p00, p01 - k_p[0] * p01, p02 - k_p[0] * p02
            m11, m12, m22 = p11 - k_p[1] * p01, p12 - k_p[1] * p02, p22 - k_p[2] * p02
        else:
            s_v = p11 + rv
            k_v = (p01 / s_v, p11 / s_v, p12 / s_v)
            det = s_p * s_v - p01 * p01                       # S = [[s_p, p01], [p01, s_v]]
            i00, i01, i11 = s_v / det, -p01 / det, s_p / det
            k_pp = (p00 * i00 + p01 * i01, p01 * i00 + p11 * i01, p02 * i00 + p12 * i01)
            k_pv = (p00 * i01 + p01 * i11, p01 * i01 + p11 * i11, p02 * i01 + p12 * i11)
            m00 = p00 - k_pp[0] * p00 - k_pv[0] * p01
            m01 = p01 - k_pp[0] * p01 - k_pv[0] * p11
            m02 = p02 - k_pp[0] * p02 - k_pv[0] * p12
            m11 = p11 - k_pp[1] * p01 - k_pv[1] * p11
            m12 = p12 - k_pp[1] * p02 - k_pv[1] * p12
            m22 = p22 - k_pp[2] * p02 - k_pv[2] * p12
        g = Gains(k_pp, k_pv, k_p, k_v, s_p, s_v, math.sqrt(p00), math.sqrt(p11))
        if all(abs(x - y) <= t for x, y, t in zip(k_pp + k_pv, ref, tol)):
            break
        out.append(g)
        # the prior of the next measurement: Fn M Fn^T + Qn
        r00, r01, r02 = m00 + a * m01 + c * m02, m01 + a * m11 + c * m12, m02 + a * m12 + c * m22   # row 0 of Fn M
        r11, r12 = m11 + e * m12, m12 + e * m22                                                     # row 1
        p00 = r00 + a * r01 + c * r02 + q00
        p01 = r01 + e * r02 + q01
        p02 = r02 + q02
        p11 = r11 + e * r12 + q11
        p12 = r12 + q12
        p22 = m22 + q22
    return tuple(out)


def _row(x: np.ndarray) -> tuple[float, float, float]:
    return float(x[0]), float(x[1]), float(x[2])


class _Axis:
    """One NED axis: (p, v) now and (pd, vd) at the delayed horizon ``td_us``; ``b`` is shared.

    ``_buf`` holds the inputs between the horizon and now: (time, dt, a, moved) where ``moved``
    is the tilt error handed over (:meth:`absorb`) before that input; an input uses
    ``a - (b + moved_now) + moved``, unchanged by later hand-overs."""

    __slots__ = ("delay_us", "p", "v", "b", "pd", "vd", "t_us", "td_us", "moved", "_buf")

    def __init__(self, delay_us: int) -> None:
        self.delay_us = delay_us
        self.p = self.v = self.b = self.pd = self.vd = self.moved = 0.0
        self.t_us = self.td_us = -1
        self._buf: deque[tuple[int, float, float, float]] = deque()

    def predict(self, t_us: int, dt: float, a: float) -> None:
        u = a - self.b
        self.p += (self.v + 0.5 * u * dt) * dt
        self.v += u * dt
        self.t_us = t_us
        buf = self._buf
        buf.append((t_us, dt, a, self.moved))
        horizon = t_us - self.delay_us
        if buf[0][0] <= horizon:
            bm = self.b + self.moved
            pd, vd = self.pd, self.vd
            while buf and buf[0][0] <= horizon:
                tk, hk, ak, mk = buf.popleft()
                uk = ak - bm + mk
                pd += (vd + 0.5 * uk * hk) * hk
                vd += uk * hk
                self.td_us = tk
            self.pd, self.vd = pd, vd

    def correct(self, dp: float, dv: float, db: float) -> None:
        """A correction at the horizon, carried forward to now."""
        tau = (self.t_us - self.td_us) * 1e-6
        self.pd += dp
        self.vd += dv
        self.b += db
        self.p += dp + (dv - 0.5 * db * tau) * tau
        self.v += dv - db * tau

    def reset(self, p: float, v: float) -> None:
        """Position and velocity at the horizon set to (p, v); b kept; now = the horizon plus the buffer."""
        self.pd, self.vd = p, v
        bm = self.b + self.moved
        for _, hk, ak, mk in self._buf:
            uk = ak - bm + mk
            p += (v + 0.5 * uk * hk) * hk
            v += uk * hk
        self.p, self.v = p, v

    def hold(self, p: float) -> None:
        """Constant-position mode: stand still at ``p``."""
        self.p = self.pd = p
        self.v = self.vd = 0.0

    def absorb(self) -> None:
        """b handed over (to the attitude): inputs from now on are free of it."""
        self.moved += self.b
        self.b = 0.0


def rotate_to_ned(v: tuple[float, float, float], q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """R(q) v: a body vector in NED (q body -> NED, eq. 9)."""
    q0, q1, q2, q3 = q
    x, y, z = v
    return ((q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) * x + 2.0 * (q1 * q2 - q0 * q3) * y + 2.0 * (q1 * q3 + q0 * q2) * z,
            2.0 * (q1 * q2 + q0 * q3) * x + (q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3) * y + 2.0 * (q2 * q3 - q0 * q1) * z,
            2.0 * (q1 * q3 - q0 * q2) * x + 2.0 * (q2 * q3 + q0 * q1) * y + (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * z)


def gap_variance_m2(unpredicted_s: float) -> float:
    """The height's variance added by ``unpredicted_s`` of time no accelerometer sample covered (a
    stall): an unknown acceleration of GAP_ACC_SIGMA_M_S2 (1 sigma) over it, (sigma T^2 / 2)^2. A
    prediction over such a gap would have grown the filter's covariance as much (EKF2 predicts its
    covariance with every time step), so the first barometer sample after a stall is fused, not
    rejected by its gate."""
    if unpredicted_s <= 0.0:
        return 0.0
    half = 0.5 * GAP_ACC_SIGMA_M_S2 * unpredicted_s * unpredicted_s
    return half * half


def gap_velocity_variance_m2_s2(unpredicted_s: float) -> float:
    """The velocity's variance added likewise: (GAP_ACC_SIGMA_M_S2 T)^2."""
    if unpredicted_s <= 0.0:
        return 0.0
    v = GAP_ACC_SIGMA_M_S2 * unpredicted_s
    return v * v


def _widened(g: "Gains", gap_var_m2: float) -> tuple[float, float, float]:
    """The position-only gain row of ``g`` with ``gap_var_m2`` added to the prior's position variance
    (the velocity and bias rows' covariances with it unchanged)."""
    if gap_var_m2 <= 0.0:
        return g.k_p
    s = g.s_p + gap_var_m2
    k = g.k_p
    return (k[0] * g.s_p + gap_var_m2) / s, k[1] * g.s_p / s, k[2] * g.s_p / s


TILT_AID_TIMEOUT_US = 500_000      # GPS velocity not fused this long: the tilt is no longer GPS-aided (2.5
#                                    intervals at 5 Hz: one lost message is not a loss, two are, as GPS_TIMEOUT_US)


def timed_out(now_us: int, last_us: int, timeout_us: int) -> bool:
    """True if nothing happened within ``timeout_us`` before ``now_us`` (``last_us`` < 0: never)."""
    return last_us < 0 or now_us - last_us > timeout_us


class PositionEstimate(NamedTuple):
    """The position estimator's output (the log's columns); NED from the origin, z down."""

    time_us: int
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    height_m: float                  # -down_m: above the origin's altitude
    climb_rate_m_s: float            # -vd_m_s
    accel_bias_n_m_s2: float         # the acceleration error state b (horizontally including g x tilt error)
    accel_bias_e_m_s2: float
    accel_bias_d_m_s2: float
    xy_valid: bool                   # horizontal position and velocity aided (GPS) within EKF2_NOAID_TOUT
    z_valid: bool                    # height and vertical speed aided (barometer) within EKF2_NOAID_TOUT
    gps_pos_innov_n_m: float         # last GPS innovations (measurement - state at its time)
    gps_pos_innov_e_m: float
    gps_vel_innov_n_m_s: float
    gps_vel_innov_e_m_s: float
    baro_innov_m: float              # last barometer innovation (down)
    gps_pos_test_ratio: float        # innovation^2 / (gate^2 S): > 1 rejected
    gps_vel_test_ratio: float
    baro_test_ratio: float
    gps_pos_rejected: bool           # the last GPS position / velocity / barometer sample failed its check
    gps_vel_rejected: bool
    baro_rejected: bool
    xy_resets: int                   # horizontal position resets (EKF2's reset counter)
    z_resets: int
    pos_horiz_accuracy_m: float      # 1 sigma of the steady state while aided, NaN when not
    pos_vert_accuracy_m: float
    z_reset_delta_m: float           # the last height reset's jump (down; EKF2's delta_z), 0 before one
    baro_rejects: int                # barometer samples rejected by the innovation gate
    baro_reject_since_us: int        # the first barometer sample rejected since the last fusion (-1: fusing)
    bad_vert_accel_us: int           # the last height reset for a bad vertical acceleration (-1: none)

    @property
    def position_ned_m(self) -> tuple[float, float, float]:
        return self.north_m, self.east_m, self.down_m

    @property
    def velocity_ned_m_s(self) -> tuple[float, float, float]:
        return self.vn_m_s, self.ve_m_s, self.vd_m_s


NAN = math.nan


class PositionEstimator:
    """:meth:`predict` once per accelerometer sample, :meth:`fuse_baro` per barometer sample,
    :meth:`fuse_gps` per GPS message (in any order within an iteration); :meth:`output` any time.

    ``origin``: the local NED origin (WGS-84, altitude AMSL); None: the first GPS fix's position
    and the first barometer altitude."""

    def __init__(self, params: ParamTable, origin: GeoPoint | None = None) -> None:
        self.config = c = PositionConfig.from_params(params)
        self.n, self.e, self.d = _Axis(c.gps_delay_us), _Axis(c.gps_delay_us), _Axis(c.baro_delay_us)
        self._origin_latlon = None if origin is None else (origin.lat_deg, origin.lon_deg)
        self._datum_alt_m = None if origin is None else origin.alt_m
        self._gains: dict[tuple[str, int], Gains] = {}
        self._startup: dict[tuple[str, int], tuple[Gains, ...]] = {}
        self._precompute_gains()
        self._gps_n = self._baro_n = 0                     # the last regular measurement intervals [periods]
        self._gps_fusions = self._baro_fusions = 0        # measurements fused since the start or the last reset
        self._last_gps_us = self._last_baro_us = -1       # message times, for the intervals
        self.last_xy_aid_us = self.last_z_aid_us = -1     # last fusion (or reset)
        self._last_xy_pos_us = -1                          # last GPS position fusion (or reset)
        self._last_xy_vel_us = -1                          # last GPS velocity fusion (or reset)
        self._pending_gps: tuple[int, float, float, float, float] | None = None
        self._pending_baro: deque[tuple[int, float]] = deque()
        self._time_us = -1
        self.gps_pos_innov = (NAN, NAN)
        self.gps_vel_innov = (NAN, NAN)
        self.baro_innov = NAN
        self.gps_pos_ratio = self.gps_vel_ratio = self.baro_ratio = NAN
        self.gps_pos_rejected = self.gps_vel_rejected = self.baro_rejected = False
        self.xy_resets = self.z_resets = 0
        self.z_reset_delta_m = 0.0         # the last height reset's jump (down, now; EKF2's delta_z)
        self.baro_rejects = 0              # barometer samples rejected by the innovation gate
        self.baro_reject_since_us = -1     # the first of the barometer samples rejected since the last fusion
        self._good_vert_accel_us = -1      # last barometer fusion, or rejection of the other sign (EKF2's
        self._reject_sign = 0.0            # _time_good_vert_accel), and the sign of the last rejection
        self.bad_vert_accel_us = -1        # the last height reset for a bad vertical acceleration
        self._baro_kind = "baro"           # the start-up gains of the barometer: "baro", or "baro_bad_acc" after it
        self._unpredicted_s = 0.0          # time the accelerometer did not cover since the last height fusion
        self._unpredicted_xy_s = 0.0       # ... since the last GPS fusion (widens its gates)
        self._reset_times_us: deque[int] = deque()   # the height resets within HEIGHT_RESET_WINDOW_US
        self.tilt_pending = False          # a GPS fusion changed the horizontal error state (see take_tilt)
        self.gps_used = self.gps_rejected = self.baro_used = 0   # counters
        self.gps_quality_fails = 0
        self.accel_down_m_s2 = NAN          # the last sample's vertical acceleration (NED, bias removed)

    def align_down(self, time_us: int, down_m: float, vd_m_s: float) -> None:
        """Start the height at ``down_m`` and the vertical speed at ``vd_m_s`` at ``time_us``, before
        the first sample: a scenario that starts in flight, whose estimator is taken as running
        before it began (EST_ALIGN 1, as the attitude). The height counts as aided and converged:
        the first barometer sample is fused with the steady-state gain instead of resetting the
        height to it (one noisy sample), and no start-up gains follow (their running mean of the
        first samples would move the height by centimetres per sample)."""
        self.d.reset(down_m, vd_m_s)
        self.last_z_aid_us = time_us
        self._baro_fusions = STARTUP_MAX_FUSIONS

    def retune(self, params: ParamTable) -> None:
        """New parameter values: gains recomputed; states kept (a delay change applies to new inputs)."""
        self.config = c = PositionConfig.from_params(params)
        self.n.delay_us = self.e.delay_us = c.gps_delay_us
        self.d.delay_us = c.baro_delay_us
        self._gains.clear()
        self._startup.clear()
        self._precompute_gains()

    def _precompute_gains(self) -> None:
        """The gains of the usual intervals now, so that no iteration pays for a Riccati solution:
        the barometer every sample, GPS at 20, 10 and 5 Hz (others when first seen)."""
        period_us = self.config.period_s * 1e6
        self._gain_now("baro", 1, 0)
        for rate_hz in GPS_RATES_HZ:
            self._gain_now("gps", max(1, round(1e6 / rate_hz / period_us)), 0)

    # --- origin ---------------------------------------------------------------------------------
    @property
    def origin(self) -> GeoPoint | None:
        """The local origin, once both its position and its altitude are known."""
        if self._origin_latlon is None or self._datum_alt_m is None:
            return None
        return GeoPoint(self._origin_latlon[0], self._origin_latlon[1], self._datum_alt_m)

    # --- validity -------------------------------------------------------------------------------
    def xy_aided(self, now_us: int) -> bool:
        return not timed_out(now_us, self.last_xy_aid_us, self.config.noaid_tout_us)

    def tilt_aided(self, now_us: int) -> bool:
        """GPS velocity was fused within TILT_AID_TIMEOUT_US: its tilt hand-over corrects the attitude."""
        return self.xy_aided(now_us) and not timed_out(now_us, self._last_xy_vel_us, TILT_AID_TIMEOUT_US)

    def z_aided(self, now_us: int) -> bool:
        return not timed_out(now_us, self.last_z_aid_us, self.config.noaid_tout_us)

    # --- prediction -----------------------------------------------------------------------------
    def predict(self, time_us: int, accel_m_s2: tuple[float, float, float],
                q: tuple[float, float, float, float]) -> None:
        """One accelerometer sample (specific force, body) with the attitude estimate ``q``."""
        last = self._time_us
        self._time_us = time_us
        if last < 0:            # the first sample: the state (and its delayed horizon) starts here, so the
            for axis in (self.n, self.e, self.d):     # sample's barometer and a GPS fix can set it at once
                axis.t_us = axis.td_us = time_us
            return
        if time_us <= last:
            return
        dt = min((time_us - last) * 1e-6, DT_MAX_S)       # after a gap (accelerometer lost): one period's worth
        gap_s = (time_us - last) * 1e-6 - dt
        self._unpredicted_s += gap_s       # ... and the rest widens the next height fusion's prior
        self._unpredicted_xy_s += gap_s    # ... and the next GPS fusion's gates
        an, ae, ad = rotate_to_ned(accel_m_s2, q)
        ad += GRAVITY_M_S2
        self.accel_down_m_s2 = ad - self.d.b
        if self.xy_aided(time_us):
            self.n.predict(time_us, dt, an)
            self.e.predict(time_us, dt, ae)
        else:
            self._hold(self.n, time_us, dt, an)
            self._hold(self.e, time_us, dt, ae)
        if self.z_aided(time_us):
            self.d.predict(time_us, dt, ad)
        else:
            self._hold(self.d, time_us, dt, ad)
        if self._pending_gps is not None and self._pending_gps[0] - self.config.gps_delay_us <= self.n.td_us:
            self._fuse_gps_now()
        if self._pending_baro:
            self._fuse_pending_baro()

    @staticmethod
    def _hold(axis: _Axis, time_us: int, dt: float, a: float) -> None:
        """Not aided: keep the input buffer (a reset replays it) but stand still."""
        p = axis.p
        axis.predict(time_us, dt, a)
        axis.hold(p)

    def take_tilt(self) -> tuple[float, float] | None:
        """Hand the horizontal acceleration error over to the attitude estimator as the tilt
        correction that removes it: (north, east) [rad] of a small rotation about the NED axes
        (an error e = g e3 x tilt error, so the correction is (-e_E, e_N) / g), or None if there is
        none. The filter then forgets it: its inputs from now on come from the corrected attitude,
        those already buffered keep the error they were measured with."""
        n, e = self.n, self.e
        self.tilt_pending = False
        if n.b == 0.0 and e.b == 0.0:
            return None
        tilt = (-e.b / GRAVITY_M_S2, n.b / GRAVITY_M_S2)
        n.absorb()
        e.absorb()
        return tilt

    # --- gains ----------------------------------------------------------------------------------
    def _gain(self, kind: str, n: int) -> Gains:
        key = (kind, n)
        g = self._gains.get(key)
        if g is None:
            c = self.config
            if kind == "gps":
                g = steady_state_gains(c.period_s, n, c.acc_noise_m_s2, c.xy_b_noise_m_s3, c.gps_p_noise_m,
                                       c.gps_v_noise_m_s)
            else:
                g = steady_state_gains(c.period_s, n, c.acc_noise_m_s2, c.acc_b_noise_m_s3, c.baro_noise_m, None)
            self._gains[key] = g
        return g

    def _gain_now(self, kind: str, n: int, fusions: int) -> Gains:
        """The gains of the next measurement of ``kind`` every ``n`` periods after ``fusions`` since
        the start or the last reset: the start-up gains, then the steady state."""
        key = (kind, n)
        schedule = self._startup.get(key)
        if schedule is None:
            c = self.config
            if kind == "gps":
                schedule = startup_gains(c.period_s, n, c.acc_noise_m_s2, c.xy_b_noise_m_s3, c.gps_p_noise_m,
                                         c.gps_v_noise_m_s, (c.gps_p_noise_m, VEL_INIT_SIGMA_M_S, c.abias_init_m_s2),
                                         self._gain(kind, n))
            else:
                sigma_b = BAD_ACC_BIAS_SIGMA_M_S2 if kind == "baro_bad_acc" else c.abias_init_m_s2
                schedule = startup_gains(c.period_s, n, c.acc_noise_m_s2, c.acc_b_noise_m_s3, c.baro_noise_m, None,
                                         (c.baro_noise_m, VEL_INIT_SIGMA_M_S, sigma_b), self._gain("baro", n))
            self._startup[key] = schedule
        return schedule[fusions] if fusions < len(schedule) else self._gain("gps" if kind == "gps" else "baro", n)

    def _interval(self, last_us: int, now_us: int, regular: int) -> int:
        """Measurement interval in loop periods; a gap (loss) keeps the last regular interval."""
        if last_us < 0:
            return regular
        n = round((now_us - last_us) * 1e-6 / self.config.period_s)
        if n < 1:
            return regular
        if n > MAX_INTERVAL_SAMPLES:
            return regular or MAX_INTERVAL_SAMPLES
        return n

    # --- barometer ------------------------------------------------------------------------------
    def fuse_baro(self, time_us: int, pressure_alt_m: float) -> None:
        """One barometer sample (pressure altitude AMSL) sent at ``time_us``."""
        self._baro_n = self._interval(self._last_baro_us, time_us, self._baro_n)
        self._last_baro_us = time_us
        if self._datum_alt_m is None:
            self._datum_alt_m = pressure_alt_m
        z = self._datum_alt_m - pressure_alt_m
        valid_us = time_us - self.config.baro_delay_us
        if not self._pending_baro and valid_us <= self.d.td_us:
            self._fuse_baro_now(z)                         # the usual case: the horizon is there already
        else:
            self._pending_baro.append((valid_us, z))
            self._fuse_pending_baro()

    def _fuse_pending_baro(self) -> None:
        d = self.d
        while self._pending_baro and self._pending_baro[0][0] <= d.td_us:
            _, z = self._pending_baro.popleft()
            self._fuse_baro_now(z)

    def _fuse_baro_now(self, z: float) -> None:
        d = self.d
        now = d.t_us
        if now < 0:
            return
        if not self.z_aided(now):           # lost (no barometer, or rejected for EKF2_NOAID_TOUT): reset to it
            self._reset_height(z, now, bad_accel=False, first=self.last_z_aid_us < 0)
            return
        g = self._gain_now(self._baro_kind, self._baro_n or 1, self._baro_fusions)
        nu = z - d.pd
        gap_var = gap_variance_m2(self._unpredicted_s)
        ratio = nu * nu / (self.config.baro_gate ** 2 * (g.s_p + gap_var))
        self.baro_innov, self.baro_ratio = nu, ratio
        self.baro_rejected = ratio > 1.0
        if self.baro_rejected:
            self.baro_rejects += 1
            if self.baro_reject_since_us < 0:
                self.baro_reject_since_us = now
            sign = math.copysign(1.0, nu)
            if sign != self._reject_sign:
                self._good_vert_accel_us = now
                self._reject_sign = sign
            if timed_out(now, self._good_vert_accel_us, BAD_ACC_RESET_DELAY_US):
                self._reset_height(z, now, bad_accel=True)
            return
        if gap_var > 0.0:
            self._unpredicted_s = 0.0
            if gap_var > self.config.baro_noise_m ** 2:
                self._restart_height(nu, g.s_p + gap_var, now)
                return
        k = _widened(g, gap_var)
        d.correct(k[0] * nu, k[1] * nu, k[2] * nu)
        self.last_z_aid_us = self._good_vert_accel_us = now
        self._reject_sign = 0.0
        self.baro_reject_since_us = -1
        self.baro_used += 1
        self._baro_fusions += 1

    def _restart_height(self, nu: float, s: float, now: int) -> None:
        """After a stall that left the height less known than one barometer sample: the sample fused
        with the widened prior (innovation variance ``s``; the gain nearly 1 after a long stall), the
        start-up gains restart (they relearn the speed and bias), counted as a reset with its jump,
        as EKF2 resets the height to the barometer when its data come back after a gap."""
        dp = (s - self.config.baro_noise_m ** 2) / s * nu
        self.d.correct(dp, 0.0, 0.0)
        self._baro_fusions = 0
        self._baro_kind = "baro"
        self._count_reset(dp, now)
        self.baro_used += 1

    def _count_reset(self, delta_m: float, now: int, first: bool = False) -> None:
        """A height reset (``first``: the initialisation, which does not count against the height's
        validity): its jump, the counter, the innovation state cleared."""
        self.z_reset_delta_m = delta_m
        self.z_resets += 1
        if not first:
            self._reset_times_us.append(now)
        self.last_z_aid_us = self._good_vert_accel_us = now
        self._reject_sign = 0.0
        self.baro_reject_since_us = -1
        self.baro_innov, self.baro_ratio, self.baro_rejected = 0.0, 0.0, False

    def height_unstable(self, now_us: int) -> bool:
        """HEIGHT_RESETS_MAX height resets (after the initialisation) within HEIGHT_RESET_WINDOW_US:
        the height keeps being pulled back, it is not valid until they age out."""
        times = self._reset_times_us
        while times and now_us - times[0] > HEIGHT_RESET_WINDOW_US:
            times.popleft()
        return len(times) >= HEIGHT_RESETS_MAX

    def _reset_height(self, z: float, now: int, bad_accel: bool, first: bool = False) -> None:
        """EKF2's reset to the barometer: the height (at the horizon, carried to now) to ``z``, the
        vertical speed to 0 (nothing else measures it), counted with its jump; the start-up gains
        restart (after a bad vertical acceleration from a wider bias uncertainty, so the bias is
        learnt within seconds)."""
        d = self.d
        before = d.p
        d.reset(z, 0.0)
        self._baro_fusions = 0
        self._baro_kind = "baro_bad_acc" if bad_accel else "baro"
        self._unpredicted_s = 0.0
        if bad_accel:
            self.bad_vert_accel_us = now
        self._count_reset(d.p - before, now, first)

    # --- GPS ------------------------------------------------------------------------------------
    def gps_quality_ok(self, fix_type: int, satellites: int, eph_cm: int) -> bool:
        """EKF2's GPS checks for this fix: 3D, enough satellites, horizontal accuracy."""
        c = self.config
        return fix_type >= GPS_FIX_3D and satellites >= c.req_nsats and eph_cm * 0.01 <= c.req_eph_m

    def fuse_gps(self, time_us: int, fix_type: int, satellites: int, eph_cm: int, lat_e7: int, lon_e7: int,
                 vn_m_s: float, ve_m_s: float) -> bool:
        """One GPS message sent at ``time_us``; True if its fix is good enough to use (it is then
        fused, now or as soon as the delayed horizon reaches its time)."""
        self._gps_n = self._interval(self._last_gps_us, time_us, self._gps_n)
        self._last_gps_us = time_us
        if not self.gps_quality_ok(fix_type, satellites, eph_cm):
            self.gps_quality_fails += 1
            return False
        lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
        if self._origin_latlon is None:
            self._origin_latlon = (lat, lon)
        o = self._origin_latlon
        north, east, _ = to_local(GeoPoint(o[0], o[1], 0.0), GeoPoint(lat, lon, 0.0))
        self._pending_gps = (time_us, north, east, vn_m_s, ve_m_s)
        if self.n.td_us >= 0 and time_us - self.config.gps_delay_us <= self.n.td_us:
            self._fuse_gps_now()
        return True

    def _fuse_gps_now(self) -> None:
        assert self._pending_gps is not None
        _, pn, pe, vn, ve = self._pending_gps
        self._pending_gps = None
        n, e = self.n, self.e
        now = n.t_us
        c = self.config
        if not self.xy_aided(now):
            n.reset(pn, vn)
            e.reset(pe, ve)
            self._gps_fusions = 0
            self.xy_resets += 1
            self.last_xy_aid_us = self._last_xy_pos_us = self._last_xy_vel_us = now
            self._unpredicted_xy_s = 0.0
            self.gps_pos_innov, self.gps_vel_innov = (0.0, 0.0), (0.0, 0.0)
            self.gps_pos_ratio = self.gps_vel_ratio = 0.0
            self.gps_pos_rejected = self.gps_vel_rejected = False
            self.gps_used += 1
            return
        g = self._gain_now("gps", self._gps_n or 1, self._gps_fusions)
        nun, nue = pn - n.pd, pe - e.pd
        nuvn, nuve = vn - n.vd, ve - e.vd
        self.gps_pos_innov, self.gps_vel_innov = (nun, nue), (nuvn, nuve)
        gap = self._unpredicted_xy_s        # a stall: the prior less known, the gates widened as the barometer's
        pr = max(nun * nun, nue * nue) / (c.gps_p_gate ** 2 * (g.s_p + gap_variance_m2(gap)))
        vr = max(nuvn * nuvn, nuve * nuve) / (c.gps_v_gate ** 2 * (g.s_v + gap_velocity_variance_m2_s2(gap)))
        self.gps_pos_ratio, self.gps_vel_ratio = pr, vr
        pos_ok, vel_ok = pr <= 1.0, vr <= 1.0
        self.gps_pos_rejected, self.gps_vel_rejected = not pos_ok, not vel_ok
        if pos_ok and vel_ok and gap_variance_m2(gap) > c.gps_p_noise_m ** 2:
            # the stall left the position less known than one fix: restart from it (the barometer's restart)
            n.reset(pn, vn)
            e.reset(pe, ve)
            self._gps_fusions = 0
            self.xy_resets += 1
            self._unpredicted_xy_s = 0.0
            self.last_xy_aid_us = self._last_xy_pos_us = self._last_xy_vel_us = now
            self.gps_used += 1
            return
        if pos_ok and vel_ok:
            kp, kv = g.k_pp, g.k_pv
            n.correct(kp[0] * nun + kv[0] * nuvn, kp[1] * nun + kv[1] * nuvn, kp[2] * nun + kv[2] * nuvn)
            e.correct(kp[0] * nue + kv[0] * nuve, kp[1] * nue + kv[1] * nuve, kp[2] * nue + kv[2] * nuve)
        elif pos_ok:
            k = g.k_p
            n.correct(k[0] * nun, k[1] * nun, k[2] * nun)
            e.correct(k[0] * nue, k[1] * nue, k[2] * nue)
        elif vel_ok:
            k = g.k_v
            n.correct(k[0] * nuvn, k[1] * nuvn, k[2] * nuvn)
            e.correct(k[0] * nuve, k[1] * nuve, k[2] * nuve)
            if timed_out(now, self._last_xy_pos_us, c.noaid_tout_us):
                # velocity agrees, position has not for EKF2_NOAID_TOUT: the GPS position moved
                # (a new constellation, a jump that stays); follow it, as EKF2's position reset
                n.reset(pn, n.vd)
                e.reset(pe, e.vd)
                self.xy_resets += 1
                self._last_xy_pos_us = now
        else:
            self.gps_rejected += 1
            return
        self.tilt_pending = True
        self._unpredicted_xy_s = 0.0
        if vel_ok:
            self._last_xy_vel_us = now
        if pos_ok:
            self._last_xy_pos_us = now
        else:
            self.gps_rejected += 1
        self.last_xy_aid_us = now
        self.gps_used += 1
        self._gps_fusions += 1

    # --- output ---------------------------------------------------------------------------------
    def output(self) -> PositionEstimate:
        now = self._time_us
        n, e, d = self.n, self.e, self.d
        xy, z = self.xy_aided(now), self.z_aided(now) and not self.height_unstable(now)
        gx = self._gain_now("gps", self._gps_n, self._gps_fusions) if xy and self._gps_n else None
        gz = self._gain_now(self._baro_kind, self._baro_n, self._baro_fusions) if z and self._baro_n else None
        return PositionEstimate(
            now, n.p, e.p, d.p, n.v, e.v, d.v, -d.p, -d.v, n.b, e.b, d.b, xy, z,
            self.gps_pos_innov[0], self.gps_pos_innov[1], self.gps_vel_innov[0], self.gps_vel_innov[1],
            self.baro_innov, self.gps_pos_ratio, self.gps_vel_ratio, self.baro_ratio,
            self.gps_pos_rejected, self.gps_vel_rejected, self.baro_rejected, self.xy_resets, self.z_resets,
            gx.sigma_p_m if gx is not None else NAN, gz.sigma_p_m if gz is not None else NAN,
            self.z_reset_delta_m, self.baro_rejects, self.baro_reject_since_us, self.bad_vert_accel_us)
