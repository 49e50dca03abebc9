"""The state the controllers fly on: the plant's truth or the onboard estimate (pure).

``EST_SOURCE`` chooses, at start:

* 0 (truth, the paper's figures): the loop runs on each HIL_STATE_QUATERNION, its state is that
  message's (:func:`fc_firmware.vehicle.sample_gate.to_sample`); HIL_SENSOR and HIL_GPS are not read.
  With ``EST_RATES_SRC`` 1 the body rates come from HIL_SENSOR's gyro instead (some plants send
  HIL_STATE_QUATERNION rates in another frame: RotorPy's are FLU), and the loop runs on HIL_SENSOR
  with the attitude and position of the HIL_STATE_QUATERNION received just before it.
* 1 (onboard): the loop runs on each HIL_SENSOR, as PX4's does; the state is
  :class:`~fc_firmware.estimation.estimator.Estimator`'s estimate from HIL_SENSOR and HIL_GPS.
  HIL_STATE_QUATERNION, when the plant sends it, is only the ground truth: logged beside the
  estimate (:class:`~fc_firmware.logger.records.EstimationRecord`), it sets the local origin (a datum,
  like the EKF origin) and, with ``EST_ALIGN`` 1, the initial attitude and height of a scenario
  that starts in flight. A plant that sends no HIL_STATE_QUATERNION is flown too: the first GPS fix and
  barometer sample set the origin.

:meth:`StateInput.health_notices` turns the estimator's health into the texts the firmware
reports (a sensor lost or back, the position or height estimate lost or back), once per change.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

from fc_firmware.estimation.estimator import Estimator
from fc_firmware.estimation.health import height_innovations_failing
from fc_firmware.estimation.inputs import ALL_OK, GpsInput, Reject, SensorInput
from fc_firmware.vehicle.inner_loop import Sample
from fc_firmware.parameters.params import Param, ParamGroup, ParamTable
from fc_firmware.logger.records import EstimationRecord
from fc_firmware.vehicle.sample_gate import Origin, to_sample
from simlink.geo import GeoPoint, to_local
from simlink.rotation import quat_to_euler

PARAMS = ParamGroup("EST", [
    Param("EST_SOURCE", 0, 0, 1, "", "the state the controllers fly on (read at start): 0 the plant's "
          "HIL_STATE_QUATERNION (ground truth; the paper's figures), 1 the onboard estimator on HIL_SENSOR "
          "and HIL_GPS", integer=True),
    Param("EST_RATES_SRC", 0, 0, 1, "", "with EST_SOURCE 0, where the body rates come from (read at start): "
          "0 HIL_STATE_QUATERNION, 1 the HIL_SENSOR gyro (for plants whose HIL_STATE_QUATERNION rates are "
          "not in the body FRD frame); the loop then runs on HIL_SENSOR", integer=True),
    Param("EST_ALIGN", 0, 0, 1, "", "the onboard estimator's initial attitude and height: 0 from the "
          "accelerometer and magnetometer, and the first barometer sample (a vehicle at rest), 1 the plant's "
          "first HIL_STATE_QUATERNION, the height filter taken as converged (a scenario that starts in flight, "
          "as the paper's figures do)", integer=True),
])

TRUTH, SENSOR, GPS = "HIL_STATE_QUATERNION", "HIL_SENSOR", "HIL_GPS"
#: what counts as bad input (reported and counted); a field not updated or a repeated time is not
BAD = frozenset({Reject.NOT_FINITE, Reject.OUT_OF_RANGE, Reject.BACKWARDS, Reject.JUMP, Reject.STALE})
NAN = math.nan
GYRO_RATE_MAX_RAD_S = 100.0     # EST_RATES_SRC 1: a gyro reading beyond this is refused


class Health(NamedTuple):
    """What the estimate can be used for, and the sensors it has (the notices compare these)."""

    attitude: bool
    xy: bool
    z: bool
    gyro: bool
    accel: bool
    mag: bool
    baro: bool
    gps: bool
    mag_field: bool                  # the magnetometer's field as at initialisation (not disturbed)
    hgt_innov: bool                  # the barometer passes the height innovation check


#: the text of each health item when it goes, and when it comes back
HEALTH_TEXTS = {
    "attitude": ("attitude estimate lost", "attitude estimate valid"),
    "xy": ("position estimate lost", "position estimate valid"),
    "z": ("height estimate lost", "height estimate valid"),
    "gyro": ("gyro lost (no usable sample)", "gyro back"),
    "accel": ("accelerometer lost (no usable sample)", "accelerometer back"),
    "mag": ("magnetometer lost (no usable sample)", "magnetometer back"),
    "baro": ("barometer lost (no usable sample)", "barometer back"),
    "gps": ("GPS lost (no usable fix)", "GPS back"),
    "mag_field": ("magnetometer field disturbed: heading not corrected", "magnetometer field consistent again"),
    "hgt_innov": ("height estimate and barometer disagree: barometer rejected by the innovation check",
                  "barometer height consistent again"),
}


class StateInput:
    """Which plant message runs the loop and the :class:`Sample` it runs on."""

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self._start()

    def _start(self) -> None:
        params = self.params
        self.onboard = bool(params.integer("EST_SOURCE"))
        self.align = bool(params.integer("EST_ALIGN"))
        self.gyro_rates = not self.onboard and bool(params.integer("EST_RATES_SRC"))
        self.tick = SENSOR if self.onboard or self.gyro_rates else TRUTH
        self.origin: Origin | None = None          # truth mode, and onboard when the plant sends truth
        self.truth: Any = None                      # the last HIL_STATE_QUATERNION (onboard mode)
        self.sensor: SensorInput | None = None      # the last HIL_SENSOR read (the IMU streams show it)
        self.estimator: Estimator | None = None
        self.rejected = 0                           # bad HIL_SENSOR fields / HIL_GPS messages refused
        self.last_rejected = ""                     # what the last one was
        self._health: Health | None = None
        self._reported: Health | None = None
        self._z_resets = 0                          # height resets reported (or before the estimate was valid)
        self._revision = params.revision

    @property
    def reads(self) -> frozenset[str]:
        """The plant messages this mode reads (the others need not even be decoded)."""
        if self.onboard:
            return frozenset({TRUTH, SENSOR, GPS})
        return frozenset({TRUTH, SENSOR}) if self.gyro_rates else frozenset({TRUTH})

    def reset(self) -> None:
        """A new plant session: start over (EST_SOURCE read again)."""
        self._start()

    def geo_origin(self) -> GeoPoint | None:
        """The local NED origin the firmware's positions are relative to."""
        if self.origin is not None:
            return self.origin.geo
        return self.estimator.position.origin if self.estimator is not None else None

    # -- messages ------------------------------------------------------------------------------
    def take(self, m: Any) -> Reject | None:
        """A plant message that does not run the loop: truth (onboard mode) or HIL_GPS. Returns the
        GPS validator's verdict for HIL_GPS, else None."""
        kind = m.get_type()
        if kind == TRUTH:
            if self.origin is None and to_sample(m, Origin.of(m)) is not None:
                self.origin = Origin.of(m)
            self.truth = m
            return None
        if kind == GPS and self.onboard:
            r = self._estimator().on_gps(GpsInput.of(m))
            if r in BAD:
                self._refused(f"HIL_GPS t={m.time_usec} us: {r.value}")
            return r
        return None

    def sample(self, m: Any) -> Sample | None:
        """The state to run the loop on for the ticking message ``m``; None: not usable (the loop
        holds its last command)."""
        if self.gyro_rates:
            return self._truth_with_gyro(m)
        if not self.onboard:
            if self.origin is None:
                if to_sample(m, Origin.of(m)) is None:
                    return None
                self.origin = Origin.of(m)
            return to_sample(m, self.origin)
        est = self._estimator()
        if self.params.revision != self._revision:
            self._revision = self.params.revision
            est.retune(self.params)
        s = self.sensor = SensorInput.of(m)
        if self.align and est.attitude.q is None and self.truth is not None:
            truth = to_sample(self.truth, self.origin or Origin.of(self.truth))
            if truth is not None:
                est.attitude.align(s.time_us, truth.q)
                est.position.align_down(s.time_us, truth.z_m, truth.velocity_ned_m_s[2])
        verdict = est.on_sensor(s)
        if verdict is not ALL_OK:                   # the usual sample: nothing to report
            bad = [f"{name} {r.value}" for name, r in zip(verdict._fields, verdict) if r in BAD]
            if bad:
                self._refused(f"HIL_SENSOR t={s.time_us} us: {', '.join(bad)}")
        out = est.output()
        att, pos = out.attitude, out.position
        self._health = self._judge(s.time_us)
        if not att.valid or verdict.time is not Reject.NONE:
            return None
        return Sample(s.time_us, att.q, att.rate_rad_s, pos.down_m, (pos.north_m, pos.east_m),
                      (pos.vn_m_s, pos.ve_m_s, pos.vd_m_s))

    def catch_up(self, m: Any) -> None:
        """A tick the controllers will not run on (queued behind a newer one, after a stall): onboard,
        the estimator predicts with it and fuses what it carries, so that the newest estimate has seen
        every sample (as PX4's EKF2 sees every IMU sample); on the plant's truth the newest state is the
        state, an older one adds nothing (EST_SOURCE 0: not read)."""
        if self.onboard:
            self.sample(m)

    def set_in_air(self, in_air: bool) -> None:
        """The land detector's verdict for the onboard estimator (its accelerometer then measures thrust)."""
        if self.estimator is not None:
            self.estimator.in_air = in_air

    def _truth_with_gyro(self, m: Any) -> Sample | None:
        """EST_RATES_SRC 1: the last truth's attitude and position, the body rates of HIL_SENSOR ``m``."""
        if self.truth is None or self.origin is None:
            return None
        truth = to_sample(self.truth, self.origin)
        s = self.sensor = SensorInput.of(m)
        gyro = s.gyro_rad_s
        if truth is None or not all(math.isfinite(w) and abs(w) <= GYRO_RATE_MAX_RAD_S for w in gyro):
            if truth is not None:
                self._refused(f"HIL_SENSOR t={s.time_us} us: gyro not finite or out of range")
            return None
        return truth._replace(time_us=s.time_us, rate_rad_s=gyro)

    def _refused(self, text: str) -> None:
        self.rejected += 1
        self.last_rejected = text

    def _estimator(self) -> Estimator:
        if self.estimator is None:
            self.estimator = Estimator(self.params, self.origin.geo if self.origin is not None else None)
        return self.estimator

    # -- health --------------------------------------------------------------------------------
    def _judge(self, now_us: int) -> Health:
        est = self._estimator()
        att, pos = est.output()
        t = est.timeouts(now_us)
        disturbed = att.mag_test_ratio > 1.0 if att.mag_test_ratio == att.mag_test_ratio else (
            self._health is not None and not self._health.mag_field)       # not measured this sample: as before
        return Health(att.valid, pos.xy_valid, pos.z_valid, not t.gyro, not t.accel, not t.mag, not t.baro, not t.gps,
                      not disturbed, not height_innovations_failing(now_us, pos))

    @property
    def accel_down_m_s2(self) -> float:
        """The vertical acceleration the accelerometer measured at the last sample (NED, gravity and
        the estimated bias removed; onboard mode, the accelerometer not lost), else NaN."""
        h, est = self._health, self.estimator
        if not self.onboard or est is None or h is None or not h.accel:
            return NAN
        return est.position.accel_down_m_s2

    @property
    def health(self) -> Health | None:
        """The estimate's health after the last sample (onboard mode), else None."""
        return self._health

    def health_notices(self) -> list[tuple[bool, str]]:
        """(lost, text) for each health item that changed since the last call; nothing before the
        estimate first became valid (start-up is not a loss)."""
        h = self._health
        if h is None:
            return []
        if self._reported is None:
            if not (h.attitude and h.z):
                return []
            self._reported = h
            self._z_resets = self._estimator().position.z_resets
            return [(False, text) for name, (lost, text) in HEALTH_TEXTS.items() if name == "xy" and h.xy]
        changes = []
        for name, (lost, back) in HEALTH_TEXTS.items():
            was, now = getattr(self._reported, name), getattr(h, name)
            if was != now:
                changes.append((not now, back if now else lost))
        self._reported = h
        pos = self._estimator().position
        if pos.z_resets != self._z_resets:          # EKF2's reset counter: one text per reset, with its jump
            self._z_resets = pos.z_resets
            changes.append((True, f"height estimate reset to the barometer: {-pos.z_reset_delta_m:+.1f} m jump"))
        return changes

    # -- the log -------------------------------------------------------------------------------
    def record(self) -> EstimationRecord | None:
        """The estimate beside the truth for the log (onboard mode), else None."""
        if self.estimator is None:
            return None
        est = self.estimator
        att, pos = est.output()
        roll, pitch, yaw = quat_to_euler(*att.q) if att.valid else (NAN, NAN, NAN)
        t = self._truth()
        status = est.status(att.time_us)
        return EstimationRecord(
            roll, pitch, yaw, t.roll_rad, t.pitch_rad, t.yaw_rad, att.rate_x_rad_s, att.rate_y_rad_s, att.rate_z_rad_s,
            t.p_rad_s, t.q_rad_s, t.r_rad_s, att.bias_x_rad_s, att.bias_y_rad_s, att.bias_z_rad_s,
            pos.north_m, pos.east_m, pos.down_m, t.north_m, t.east_m, t.down_m,
            pos.vn_m_s, pos.ve_m_s, pos.vd_m_s, t.vn_m_s, t.ve_m_s, t.vd_m_s,
            pos.accel_bias_n_m_s2, pos.accel_bias_e_m_s2, pos.accel_bias_d_m_s2,
            float(att.valid), float(pos.xy_valid), float(pos.z_valid),
            pos.gps_pos_test_ratio, pos.gps_vel_test_ratio, pos.baro_test_ratio, float(status.flags),
            float(self.rejected))

    def _truth(self) -> "Truth":
        """The last truth in the local frame (NaN without one)."""
        m = self.truth
        origin = self.geo_origin()
        if m is None or origin is None:
            return NO_TRUTH
        q = tuple(m.attitude_quaternion)
        n = math.sqrt(sum(c * c for c in q)) or 1.0
        roll, pitch, yaw = quat_to_euler(q[0] / n, q[1] / n, q[2] / n, q[3] / n)
        north, east, down = to_local(origin, GeoPoint(m.lat * 1e-7, m.lon * 1e-7, m.alt / 1000.0))
        return Truth(roll, pitch, yaw, m.rollspeed, m.pitchspeed, m.yawspeed, north, east, down,
                     m.vx / 100.0, m.vy / 100.0, m.vz / 100.0)


class Truth(NamedTuple):
    """The plant's HIL_STATE_QUATERNION in the firmware's local frame."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    p_rad_s: float
    q_rad_s: float
    r_rad_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float


NO_TRUTH = Truth(*(NAN,) * 12)
