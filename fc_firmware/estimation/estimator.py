"""The onboard estimator: validators, attitude and position estimators and health, wired (pure).

One :meth:`Estimator.on_sensor` per HIL_SENSOR and one :meth:`Estimator.on_gps` per HIL_GPS, in
arrival order; :meth:`Estimator.output` gives the estimates, :meth:`status` ESTIMATOR_STATUS,
:meth:`health` the SYS_STATUS sensor bits. Per HIL_SENSOR:

1. the validator judges each sensor; a sensor rejected is not used (counted);
2. with a usable gyro, the attitude estimator steps (accelerometer and magnetometer where usable;
   ``in_air``, the land detector's, set by the vehicle: in the air the accelerometer's correction
   is not learnt into the gyro bias, :mod:`fc_firmware.estimation.attitude`);
3. with a usable accelerometer and a valid attitude, the position estimator predicts (and fuses a
   GPS message whose time its delayed horizon has reached); with ``ATT_ACC_COMP`` and GPS velocity
   fused within TILT_AID_TIMEOUT_US (:meth:`PositionEstimator.tilt_aided`: not the whole
   ``EKF2_NOAID_TOUT`` of dead reckoning after a loss), the tilt error GPS revealed is handed to the attitude estimator
   (:meth:`PositionEstimator.take_tilt`, :meth:`AttitudeEstimator.correct_tilt`), which then does
   not use the accelerometer's gravity direction;
4. a usable barometer is fused.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from fc_firmware.estimation.attitude import AttitudeEstimate, AttitudeEstimator
from fc_firmware.estimation.health import (IMU_TIMEOUT_US, EstimatorStatus, LastAccepted, SensorHealth,
                                           SensorTimeouts, estimator_status, sensor_health)
from fc_firmware.estimation.inputs import GpsInput, GpsValidator, Reject, SensorInput, SensorValidator, SensorVerdict
from fc_firmware.estimation.position import PositionEstimate, PositionEstimator, timed_out
from fc_firmware.parameters.params import ParamTable
from simlink.geo import GeoPoint

NONE = Reject.NONE


class EstimatorOutput(NamedTuple):
    attitude: AttitudeEstimate
    position: PositionEstimate


class Estimator:
    """The firmware's state estimate from its sensors. ``origin``: see :class:`PositionEstimator`."""

    def __init__(self, params: ParamTable, origin: GeoPoint | None = None) -> None:
        self.sensor_check = SensorValidator(stale_samples=params.integer("EST_STALE_N"))
        self.gps_check = GpsValidator()
        self.attitude = AttitudeEstimator(params)
        self.position = PositionEstimator(params, origin)
        self._gyro_us = self._accel_us = self._mag_us = self._baro_us = self._gps_us = -1
        self._accel_rejected_us = -1
        self.in_air = False          # the land detector's (set by the vehicle): the accelerometer measures thrust
        self._out: EstimatorOutput | None = None     # output() until the next message (read several times a loop)
        self._timeouts: tuple[int, SensorTimeouts] | None = None     # likewise timeouts(now)

    def retune(self, params: ParamTable) -> None:
        self._out = None
        self.sensor_check.stale_samples = params.integer("EST_STALE_N")
        self.attitude.retune(params)
        self.position.retune(params)

    def on_sensor(self, s: SensorInput) -> SensorVerdict:
        self._out = self._timeouts = None
        v = self.sensor_check.check(s)
        if v.time is not NONE:
            return v
        t = s.time_us
        accel = s.accel_m_s2 if v.accel is NONE else None
        if accel is not None:
            self._accel_us = t
        elif v.accel is not Reject.NOT_UPDATED:
            self._accel_rejected_us = t
        if v.mag is NONE:
            self._mag_us = t
        if v.gyro is NONE:
            self._gyro_us = t
            att_est, pos = self.attitude, self.position
            tilt_aided = att_est.config.acc_comp and pos.tilt_aided(t)
            att = att_est.update(t, s.gyro_rad_s, accel, s.mag_gauss if v.mag is NONE else None, tilt_aided,
                                 gravity_observed=not self.in_air)
            if att.valid and accel is not None:
                pos.predict(t, accel, att.q)
                if tilt_aided and pos.tilt_pending:
                    self._hand_over_tilt()
        if v.baro is NONE:
            self._baro_us = t
            self.position.fuse_baro(t, s.pressure_alt_m)
        return v

    def on_gps(self, g: GpsInput) -> Reject:
        self._out = self._timeouts = None
        r = self.gps_check.check(g, self.sensor_check.last_us)
        if r is NONE and self.position.fuse_gps(g.time_us, g.fix_type, g.satellites_visible, g.eph_cm, g.lat_e7,
                                                g.lon_e7, g.vn_cm_s * 0.01, g.ve_cm_s * 0.01):
            self._gps_us = g.time_us
            if self.position.tilt_pending and self.attitude.config.acc_comp \
                    and self.position.tilt_aided(self.sensor_check.last_us):
                self._hand_over_tilt()
        return r

    def _hand_over_tilt(self) -> None:
        tilt = self.position.take_tilt()
        if tilt is not None:
            self.attitude.correct_tilt(*tilt)

    def output(self) -> EstimatorOutput:
        """The estimates after the last sample. Without a usable accelerometer for IMU_TIMEOUT_US
        nothing propagates the position, velocity and height: they are not valid, however recently
        they were aided (the position estimator's own clock stops with its inputs). Computed once
        per message (the loop, its log record and the health checks read it several times)."""
        if self._out is not None:
            return self._out
        now = self.sensor_check.last_us
        pos = self.position.output()
        if (pos.xy_valid or pos.z_valid) and timed_out(now, self._accel_us, IMU_TIMEOUT_US):
            pos = pos._replace(xy_valid=False, z_valid=False, pos_horiz_accuracy_m=math.nan,
                               pos_vert_accuracy_m=math.nan)
        self._out = EstimatorOutput(self.attitude.output(now), pos)
        return self._out

    @property
    def last_accepted(self) -> LastAccepted:
        return LastAccepted(self._gyro_us, self._accel_us, self._mag_us, self._baro_us, self._gps_us,
                            self._accel_rejected_us)

    def timeouts(self, now_us: int) -> SensorTimeouts:
        cached = self._timeouts
        if cached is not None and cached[0] == now_us:
            return cached[1]
        t = SensorTimeouts.at(now_us, self.last_accepted)
        self._timeouts = (now_us, t)
        return t

    def status(self, now_us: int) -> EstimatorStatus:
        out = self.output()
        return estimator_status(now_us, out.attitude, out.position, self.timeouts(now_us), self.last_accepted,
                                self.position.origin is not None)

    def health(self, now_us: int) -> SensorHealth:
        out = self.output()
        return sensor_health(now_us, out.attitude, out.position, self.timeouts(now_us), self.last_accepted)
