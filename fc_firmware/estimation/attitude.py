"""Attitude and body rates from gyro, accelerometer and magnetometer: a quaternion complementary
filter with gyro-bias estimation (pure, plain floats).

In the manner of PX4's ``attitude_estimator_q`` (Mahony's explicit complementary filter on SO(3)):
the gyro, less the bias estimate, propagates the quaternion; two correction rates pull it towards
the measurements:

* tilt: ``ATT_W_ACC (d_meas x d_est)``, the cross product of the measured and the predicted "down"
  direction in the body frame. The accelerometer measures specific force, ``f = R^T (a - g e3)``,
  so down is ``-f/|f|`` only when the vehicle does not accelerate: for a multicopter, whose thrust
  is along body z, the accelerometer says "level" whenever the vehicle accelerates at constant
  height, so this reference is right only on average (hover). A sample whose norm is outside
  [0.5 g, 1.5 g] (free fall, a hard knock) corrects nothing. With ``ATT_ACC_COMP`` and a
  GPS-aided position estimate, the caller passes ``tilt_aided`` and corrects the tilt instead
  with :meth:`AttitudeEstimator.correct_tilt` from the GPS velocity (PX4's acceleration
  compensation from GPS velocity, done through the position estimator: see
  :mod:`fc_firmware.estimation.position`); the accelerometer's gravity direction is then not
  used. Each such correction is spread evenly over the next TILT_SPREAD_S (one GPS interval at
  10 Hz) instead of turning the estimate at once: a jump of the attitude at every GPS fusion
  would reach the controllers as an angular acceleration, which the adaptive laws would fit
  (EKF2 smooths its output for the controllers likewise, with its output predictor);
* heading: ``ATT_W_MAG`` times the heading error of the magnetometer (its field rotated to NED,
  azimuth less ``ATT_MAG_DECL``) about the earth's z axis only, so a magnetic disturbance cannot
  tilt the estimate. The gain grows with the spin rate above 50 deg/s (up to 10x) as PX4's does.
  A field whose strength or inclination differs from the one at initialisation by more than
  MAG_NORM_TOL or MAG_INCL_TOL_RAD (EKF2's field-strength and inclination checks) is disturbed:
  it corrects nothing, and its test ratio (the larger deviation over its tolerance) exceeds 1;
* gyro bias: the integral of the correction, ``b' = -ATT_W_GYRO_BIAS corr``, learnt only while the
  spin rate is below 10 deg/s (where the correction is not dominated by propagation error), each
  axis limited to ``ATT_BIAS_MAX``. It learns only while a measurement observes the tilt: GPS
  velocity (``tilt_aided``), or the accelerometer's gravity direction where the specific force is
  gravity, at rest on the ground (``gravity_observed``, the caller's: not in the air). In the air
  without GPS aiding the accelerometer measures thrust and drag (with no drag "level" whatever the
  tilt; while accelerating, tilted by the acceleration over g): its correction still pulls the
  tilt (with drag it converges in steady flight), but learnt as a bias it would turn every
  acceleration into a bias error, which the controller, holding the estimate level, would turn
  into a real tilt that accelerates the vehicle further: a runaway. The heading correction is not
  learnt there either: the magnetometer's heading is measured through the tilt estimate (a tilt
  error e leaks into it as about e tan(inclination)). The bias learnt while observed is kept.
  PX4's ``attitude_estimator_q`` learns from every correction; EKF2 keeps the tilt observable
  without GPS only with its fake position at rest.

The quaternion is propagated from the previous sample to this one with the mean of the two gyro
samples (trapezoidal rule): the plant's rates change linearly over a period with the command held,
so the estimate has no half-sample lag. The first sample with a usable accelerometer (and
magnetometer, if ``ATT_W_MAG`` > 0) initialises the attitude from the measured down and north
directions (PX4's ``init``); without a usable magnetometer for INIT_MAG_WAIT_US, with yaw 0 (the
heading converges once the magnetometer is back). Like PX4's, the initialisation assumes the
vehicle does not accelerate (at rest or in hover): a multicopter's accelerometer measures thrust,
so a vehicle started tilted with its rotors running would be initialised level. A non-finite
result restores the last good attitude and zeroes the bias (PX4's reset); it is counted.

Conventions: q = (q0, q1, q2, q3), q0 scalar, body (FRD) to NED, as ``simlink/rotation.py``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from simlink.rotation import rotation_matrix
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable
from simlink.gravity import GRAVITY_M_S2

PARAMS = ParamGroup("ATT", [
    Param("ATT_W_ACC", 0.2, 0.0, 1.0, "1/s", "complementary filter: accelerometer (tilt) correction weight"),
    Param("ATT_W_MAG", 0.5, 0.0, 1.0, "1/s", "complementary filter: magnetometer (heading) weight; 0: no magnetometer"),
    Param("ATT_W_GYRO_BIAS", 0.15, 0.0, 1.0, "1/s^2", "complementary filter: gyro bias weight (integral of the correction)"),
    Param("ATT_BIAS_MAX", 0.05, 0.0, 2.0, "rad/s", "gyro bias limit, each axis"),
    Param("ATT_MAG_DECL", 4.1, -180.0, 180.0, "deg",
          "magnetic declination (east positive); the default is the plant's field at the SITL home"),
    Param("ATT_ACC_COMP", 1, 0, 1, "", "1: while GPS aids the position, tilt corrected from GPS velocity "
          "(position estimator), not from the accelerometer's gravity direction", integer=True),
])

ACC_NORM_MIN = 0.5 * GRAVITY_M_S2        # accelerometer norms outside [0.5 g, 1.5 g] do not correct tilt
ACC_NORM_MAX = 1.5 * GRAVITY_M_S2
BIAS_LEARN_MAX_RATE_RAD_S = 0.175        # 10 deg/s (PX4)
MAG_SPIN_RATE_RAD_S = 0.873              # 50 deg/s: above it the heading gain grows with the rate (PX4)
MAG_SPIN_GAIN_MAX = 10.0
MAG_NORM_MIN_GAUSS = 0.01                # a field weaker than this has no direction (PX4's degenerate-mag test)
DT_MAX_S = 0.05                          # a longer gap between samples integrates at most this long
INIT_MAG_WAIT_US = 500_000               # without a usable magnetometer this long, initialise with yaw 0
MAG_NORM_TOL = 0.15                      # relative field-strength deviation that marks a disturbed field
MAG_INCL_TOL_RAD = math.radians(10.0)    # inclination deviation likewise
TILT_SPREAD_S = 0.1                      # a tilt correction from GPS velocity is applied over this long


class AttitudeConfig(NamedTuple):
    w_acc: float
    w_mag: float
    w_gyro_bias: float
    bias_max_rad_s: float
    mag_decl_rad: float
    acc_comp: bool

    @classmethod
    def from_params(cls, p: ParamTable) -> "AttitudeConfig":
        v = p.values
        return cls(v["ATT_W_ACC"], v["ATT_W_MAG"], v["ATT_W_GYRO_BIAS"], v["ATT_BIAS_MAX"],
                   math.radians(v["ATT_MAG_DECL"]), bool(v["ATT_ACC_COMP"]))


class AttitudeEstimate(NamedTuple):
    """The attitude estimator's output (the log's columns)."""

    time_us: int
    q0: float                        # attitude quaternion, body -> NED
    q1: float
    q2: float
    q3: float
    rate_x_rad_s: float              # body rates: gyro less the bias estimate
    rate_y_rad_s: float
    rate_z_rad_s: float
    bias_x_rad_s: float              # gyro bias estimate (gyro = rate + bias)
    bias_y_rad_s: float
    bias_z_rad_s: float
    valid: bool                      # initialised, finite
    tilt_corrected: bool             # the accelerometer corrected the tilt on this sample
    heading_corrected: bool          # the magnetometer corrected the heading on this sample
    bias_learning: bool              # the bias integrator ran on this sample
    bias_saturated: bool             # an axis of the bias estimate is at ATT_BIAS_MAX
    tilt_error_rad: float            # angle between measured and predicted down (NaN when not corrected)
    heading_error_rad: float         # magnetometer heading less the estimate's (NaN when not corrected)
    mag_test_ratio: float            # field strength / inclination deviation over tolerance: > 1 disturbed

    @property
    def q(self) -> tuple[float, float, float, float]:
        return self.q0, self.q1, self.q2, self.q3

    @property
    def rate_rad_s(self) -> tuple[float, float, float]:
        return self.rate_x_rad_s, self.rate_y_rad_s, self.rate_z_rad_s

    @property
    def gyro_bias_rad_s(self) -> tuple[float, float, float]:
        return self.bias_x_rad_s, self.bias_y_rad_s, self.bias_z_rad_s


Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
NAN = math.nan


def attitude_from_vectors(accel_m_s2: Vec3, mag_gauss: Vec3 | None, mag_decl_rad: float) -> Quat | None:
    """The quaternion whose down is along ``-accel`` and whose north is the horizontal part of
    ``mag`` turned by the declination (yaw 0 without ``mag``); None if either vector is degenerate."""
    fx, fy, fz = accel_m_s2
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not n > 0.0:
        return None
    kx, ky, kz = -fx / n, -fy / n, -fz / n                  # NED down, in body axes (row 3 of R)
    if mag_gauss is None:
        # any horizontal direction: the body x axis projected on the horizontal plane (yaw 0)
        mx, my, mz = 1.0, 0.0, 0.0
        if abs(kx) > 0.9:
            mx, my = 0.0, 1.0
        decl = 0.0
    else:
        mx, my, mz = mag_gauss
        decl = mag_decl_rad
    d = mx * kx + my * ky + mz * kz
    ix, iy, iz = mx - d * kx, my - d * ky, mz - d * kz       # magnetic north, horizontal (row 1 of R)
    n = math.sqrt(ix * ix + iy * iy + iz * iz)
    if not n > 1e-9:
        return None
    ix, iy, iz = ix / n, iy / n, iz / n
    jx, jy, jz = ky * iz - kz * iy, kz * ix - kx * iz, kx * iy - ky * ix   # east = down x north
    q = _quat_from_rows((ix, iy, iz), (jx, jy, jz), (kx, ky, kz))
    if decl:
        # the field points to magnetic north, declination east of true north: turn the estimate by +decl
        c, s = math.cos(0.5 * decl), math.sin(0.5 * decl)
        q0, q1, q2, q3 = q
        q = (c * q0 - s * q3, c * q1 - s * q2, c * q2 + s * q1, c * q3 + s * q0)
    return q


def _field_reference(accel_m_s2: Vec3, mag_gauss: Vec3) -> tuple[float, float] | None:
    """(strength [gauss], inclination [rad], down positive) of the field ``mag`` with down along ``-accel``."""
    fx, fy, fz = accel_m_s2
    mx, my, mz = mag_gauss
    nf = math.sqrt(fx * fx + fy * fy + fz * fz)
    nm = math.sqrt(mx * mx + my * my + mz * mz)
    if not (nf > 0.0 and nm > MAG_NORM_MIN_GAUSS):
        return None
    return nm, math.asin(max(-1.0, min(1.0, -(fx * mx + fy * my + fz * mz) / (nf * nm))))


def _quat_from_rows(r0: Vec3, r1: Vec3, r2: Vec3) -> Quat:
    """Unit quaternion of the rotation matrix with rows r0, r1, r2 (Shepperd's method)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = r0, r1, r2
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q[0] / n, q[1] / n, q[2] / n, q[3] / n


class AttitudeEstimator:
    """One :meth:`update` per IMU sample. ``params`` is read at construction and on :meth:`retune`."""

    def __init__(self, params: ParamTable) -> None:
        self.config = AttitudeConfig.from_params(params)
        self.q: tuple[float, float, float, float] | None = None
        self.bias: list[float] = [0.0, 0.0, 0.0]
        self._last_us = -1
        self._gyro_prev: Vec3 = (0.0, 0.0, 0.0)
        self.resets = 0                  # non-finite results undone
        self.mag_rejected = 0            # disturbed magnetometer samples
        self._mag_ref: tuple[float, float] | None = None     # field strength [gauss] and inclination [rad]
        self._first_accel_us = -1
        self.last: AttitudeEstimate | None = None
        self._tilt_todo = (0.0, 0.0)          # tilt correction (north, east) [rad] not yet applied
        self._tilt_rate = (0.0, 0.0)          # ... and the rate it is applied at [rad/s]

    def retune(self, params: ParamTable) -> None:
        """New parameter values; the attitude and bias are kept."""
        self.config = AttitudeConfig.from_params(params)

    def reset(self) -> None:
        """Forget the attitude: the next usable sample initialises it again."""
        self.q = None
        self.bias = [0.0, 0.0, 0.0]
        self._last_us = -1
        self._mag_ref = None
        self._first_accel_us = -1
        self._tilt_todo = self._tilt_rate = (0.0, 0.0)

    def align(self, time_us: int, q: Quat) -> None:
        """Start from attitude ``q`` just before ``time_us`` (a scenario that starts in flight, whose
        vehicle is taken as aligned before it began: EST_ALIGN 1); the bias starts at zero."""
        self.q = q
        self._last_us = time_us - 1
        self._first_accel_us = time_us
        self._tilt_todo = self._tilt_rate = (0.0, 0.0)

    def update(self, time_us: int, gyro_rad_s: Vec3, accel_m_s2: Vec3 | None, mag_gauss: Vec3 | None,
               tilt_aided: bool = False, gravity_observed: bool = True) -> AttitudeEstimate:
        """Step to ``time_us`` with one IMU sample.

        ``accel_m_s2`` / ``mag_gauss``: None when not usable this sample (the correction is skipped).
        ``tilt_aided``: the tilt is corrected by :meth:`correct_tilt` (GPS velocity), so the
        accelerometer's gravity direction is not used (it still initialises the attitude).
        ``gravity_observed``: the specific force is gravity (not in the air); with neither it nor
        ``tilt_aided`` the corrections are applied but the bias learns nothing.
        """
        c = self.config
        gx, gy, gz = gyro_rad_s
        if self.q is None:
            if accel_m_s2 is None:
                return self._output(time_us, gyro_rad_s, False, False, False, NAN, NAN, NAN)
            if self._first_accel_us < 0:
                self._first_accel_us = time_us
            if mag_gauss is None and c.w_mag > 0.0 and time_us - self._first_accel_us < INIT_MAG_WAIT_US:
                return self._output(time_us, gyro_rad_s, False, False, False, NAN, NAN, NAN)
            q_init = attitude_from_vectors(accel_m_s2, mag_gauss if c.w_mag > 0.0 else None, c.mag_decl_rad)
            if q_init is None:
                return self._output(time_us, gyro_rad_s, False, False, False, NAN, NAN, NAN)
            self.q = q_init
            if mag_gauss is not None:
                self._mag_ref = _field_reference(accel_m_s2, mag_gauss)
            self._last_us = time_us
            self._gyro_prev = (gx, gy, gz)
            return self._output(time_us, gyro_rad_s, False, False, False, NAN, NAN, NAN)
        if time_us <= self._last_us:
            return self.last if self.last is not None else self._output(time_us, gyro_rad_s, False, False, False,
                                                                           NAN, NAN, NAN)
        dt = (time_us - self._last_us) * 1e-6
        if dt > DT_MAX_S:
            dt = DT_MAX_S
        self._last_us = time_us
        q0, q1, q2, q3 = q_last = self.q
        # R (body -> NED), eq. (9); its last row is the predicted down in body axes: (r20, r21, r22)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation_matrix(q0, q1, q2, q3)
        cx = cy = cz = 0.0
        spin = math.sqrt(gx * gx + gy * gy + gz * gz)

        heading_err = mag_ratio = NAN
        if mag_gauss is not None and c.w_mag > 0.0:
            mx, my, mz = mag_gauss
            hn = r00 * mx + r01 * my + r02 * mz
            he = r10 * mx + r11 * my + r12 * mz
            norm = math.sqrt(mx * mx + my * my + mz * mz)
            ref = self._mag_ref
            if ref is None and norm > MAG_NORM_MIN_GAUSS:
                ref = self._mag_ref = (norm, math.asin(max(-1.0, min(1.0, (r20 * mx + r21 * my + r22 * mz) / norm))))
            if ref is not None and norm > MAG_NORM_MIN_GAUSS:
                incl = math.asin(max(-1.0, min(1.0, (r20 * mx + r21 * my + r22 * mz) / norm)))
                mag_ratio = max(abs(norm / ref[0] - 1.0) / MAG_NORM_TOL, abs(incl - ref[1]) / MAG_INCL_TOL_RAD)
                if mag_ratio > 1.0:
                    self.mag_rejected += 1
            if mag_ratio <= 1.0 and hn * hn + he * he > MAG_NORM_MIN_GAUSS * MAG_NORM_MIN_GAUSS:
                err = math.atan2(he, hn) - c.mag_decl_rad
                heading_err = err = (err + math.pi) % (2.0 * math.pi) - math.pi
                gain = c.w_mag * (min(spin / MAG_SPIN_RATE_RAD_S, MAG_SPIN_GAIN_MAX)
                                  if spin > MAG_SPIN_RATE_RAD_S else 1.0)
                k = -err * gain                    # rotation about NED z, into body axes: R^T (0, 0, k)
                cx, cy, cz = r20 * k, r21 * k, r22 * k

        tilt_err = NAN
        if accel_m_s2 is not None and c.w_acc > 0.0 and not tilt_aided:
            fx, fy, fz = accel_m_s2
            n = math.sqrt(fx * fx + fy * fy + fz * fz)
            if ACC_NORM_MIN <= n <= ACC_NORM_MAX:
                w = c.w_acc / n                    # measured down: -f/n; correction (-f/n) x (r20, r21, r22)
                ex = fz * r21 - fy * r22
                ey = fx * r22 - fz * r20
                ez = fy * r20 - fx * r21
                tilt_err = math.asin(min(math.sqrt(ex * ex + ey * ey + ez * ez) / n, 1.0))
                cx += w * ex
                cy += w * ey
                cz += w * ez

        b = self.bias
        learning = spin < BIAS_LEARN_MAX_RATE_RAD_S and c.w_gyro_bias > 0.0 and (gravity_observed or tilt_aided)
        if learning:
            kb, lim = c.w_gyro_bias * dt, c.bias_max_rad_s
            b[0] = min(max(b[0] - kb * cx, -lim), lim)
            b[1] = min(max(b[1] - kb * cy, -lim), lim)
            b[2] = min(max(b[2] - kb * cz, -lim), lim)
        px, py, pz = self._gyro_prev
        wx = 0.5 * (gx + px) - b[0] + cx
        wy = 0.5 * (gy + py) - b[1] + cy
        wz = 0.5 * (gz + pz) - b[2] + cz
        h = 0.5 * dt
        n0 = q0 + h * (-q1 * wx - q2 * wy - q3 * wz)
        n1 = q1 + h * (q0 * wx - q3 * wy + q2 * wz)
        n2 = q2 + h * (q3 * wx + q0 * wy - q1 * wz)
        n3 = q3 + h * (-q2 * wx + q1 * wy + q0 * wz)
        n = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        if not (math.isfinite(n) and n > 0.0):
            self.q = q_last
            self.bias = [0.0, 0.0, 0.0]
            self.resets += 1
            return self._output(time_us, gyro_rad_s, False, False, False, NAN, NAN, NAN)
        self.q = (n0 / n, n1 / n, n2 / n, n3 / n)
        self._gyro_prev = (gx, gy, gz)
        if self._tilt_todo != (0.0, 0.0):
            self._apply_tilt(dt)
        return self._output(time_us, gyro_rad_s, not math.isnan(tilt_err), not math.isnan(heading_err), learning,
                            tilt_err, heading_err, mag_ratio)

    def correct_tilt(self, north_rad: float, east_rad: float) -> None:
        """A tilt correction found from GPS velocity: the small rotation (``north_rad``, ``east_rad``,
        0) about the NED axes, applied evenly over the next TILT_SPREAD_S of samples (with what is
        left of the previous one); the gyro-bias integrator learns from it at once, as from the
        filter's own corrections (``b -= ATT_W_GYRO_BIAS R^T phi``, gated and limited alike)."""
        q = self.q
        if q is None or not (math.isfinite(north_rad) and math.isfinite(east_rad)):
            return
        n, e = self._tilt_todo[0] + north_rad, self._tilt_todo[1] + east_rad
        self._tilt_todo = (n, e)
        self._tilt_rate = (n / TILT_SPREAD_S, e / TILT_SPREAD_S)
        c = self.config
        last = self.last
        if c.w_gyro_bias > 0.0 and last is not None and last.bias_learning:
            # phi in body axes: R^T phi (rows 0 and 1 of R, i.e. its first two columns transposed)
            (r00, r01, r02), (r10, r11, r12), _ = rotation_matrix(*q)
            k, lim, b = c.w_gyro_bias, c.bias_max_rad_s, self.bias
            b[0] = min(max(b[0] - k * (r00 * north_rad + r10 * east_rad), -lim), lim)
            b[1] = min(max(b[1] - k * (r01 * north_rad + r11 * east_rad), -lim), lim)
            b[2] = min(max(b[2] - k * (r02 * north_rad + r12 * east_rad), -lim), lim)
            self.last = last._replace(rate_x_rad_s=last.rate_x_rad_s + last.bias_x_rad_s - b[0],
                                      rate_y_rad_s=last.rate_y_rad_s + last.bias_y_rad_s - b[1],
                                      rate_z_rad_s=last.rate_z_rad_s + last.bias_z_rad_s - b[2],
                                      bias_x_rad_s=b[0], bias_y_rad_s=b[1], bias_z_rad_s=b[2])

    def _apply_tilt(self, dt: float) -> None:
        """This sample's share of the pending tilt correction: q = (1, phi/2) (x) q, renormalised."""
        (tn, te), (rn, re) = self._tilt_todo, self._tilt_rate
        dn, de = rn * dt, re * dt
        if abs(dn) >= abs(tn) and abs(de) >= abs(te):      # the last share
            dn, de = tn, te
        self._tilt_todo = (tn - dn, te - de) if (dn, de) != (tn, te) else (0.0, 0.0)
        assert self.q is not None
        q0, q1, q2, q3 = self.q
        hx, hy = 0.5 * dn, 0.5 * de
        n0 = q0 - hx * q1 - hy * q2
        n1 = q1 + hx * q0 + hy * q3
        n2 = q2 + hy * q0 - hx * q3
        n3 = q3 + hx * q2 - hy * q1
        n = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        self.q = (n0 / n, n1 / n, n2 / n, n3 / n)

    def output(self, time_us: int) -> AttitudeEstimate:
        """The last estimate, or an invalid one at ``time_us`` before the first sample."""
        if self.last is not None:
            return self.last
        return self._output(time_us, (0.0, 0.0, 0.0), False, False, False, NAN, NAN, NAN)

    def _output(self, time_us: int, gyro: Vec3, tilt: bool, heading: bool, learning: bool, tilt_err: float,
                heading_err: float, mag_ratio: float) -> AttitudeEstimate:
        b = self.bias
        q = self.q
        lim = self.config.bias_max_rad_s
        if q is None:
            out = AttitudeEstimate(time_us, NAN, NAN, NAN, NAN, gyro[0] - b[0], gyro[1] - b[1], gyro[2] - b[2],
                                   b[0], b[1], b[2], False, False, False, False, False, NAN, NAN, NAN)
        else:
            out = AttitudeEstimate(time_us, q[0], q[1], q[2], q[3], gyro[0] - b[0], gyro[1] - b[1], gyro[2] - b[2],
                                   b[0], b[1], b[2], True, tilt, heading, learning,
                                   lim > 0.0 and max(abs(b[0]), abs(b[1]), abs(b[2])) >= lim, tilt_err, heading_err,
                                   mag_ratio)
        self.last = out
        return out
