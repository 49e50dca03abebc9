"""The simulated vehicle: model state, scenario events and one sample-period step (pure, no I/O)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from simlink.rotation import euler_to_quat

from sitl_plant.integrator import integrate, normalise_quaternion, rk4_step_varying
from sitl_plant.model import PZ, Q0, Q3, VX, VZ, WX, WZ, Inputs, PlantParams, STATE_SIZE, derivative, virtual_inputs
from sitl_plant.motors import Motors
from sitl_plant.scenario import PLANT_EVENT_KEYS, Event, EventQueue, Scenario


@dataclass
class AppliedEvent:
    time_us: int
    text: str


class Vehicle:
    """State x (13, see :mod:`sitl_plant.model`), parameters, disturbances and faults."""

    def __init__(self, scenario: Scenario) -> None:
        self.params: PlantParams = scenario.plant
        self.period_us = scenario.sample_period_us
        self.substeps = scenario.substeps
        self.ground_z_m = scenario.ground_z_m
        self.time_us = 0
        init = scenario.initial
        q = euler_to_quat(math.radians(init.get("roll_deg", 0.0)), math.radians(init.get("pitch_deg", 0.0)),
                          math.radians(init.get("yaw_deg", 0.0)))
        v = init.get("velocity_m_s", [0.0, 0.0, 0.0])
        w = init.get("rate_rad_s", [0.0, 0.0, 0.0])
        r = init.get("position_m", [0.0, 0.0, 0.0])
        self.x: list[float] = [float(c) for c in (*v, *q, *w, *r)]
        assert len(self.x) == STATE_SIZE
        self.torque_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.thrust_scale: list[float] = [1.0, 1.0, 1.0, 1.0]
        self._events = EventQueue(ev for ev in scenario.events if ev.kind in PLANT_EVENT_KEYS)
        self.omega_rad_s: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)   # the rotors' speeds after the last step
        tau = self.params.motor_tau_s
        self.motors = Motors(tau, self.period_us * 1e-6 / self.substeps) if tau > 0.0 else None
        self.xdot: list[float] = derivative(self.x, (0.0,) * 5, self.params, self.torque_nm)
        #: the mean acceleration [m/s^2 NED] over the last step if it ended on the ground (see accel_ned_m_s2)
        self._contact_accel: tuple[float, float, float] = (0.0, 0.0, 0.0)
        #: the mean body rate [rad/s] over the last step if it ended on the ground, else None (see gyro_rate_rad_s)
        self._contact_rate: tuple[float, float, float] | None = None

    def apply_events(self) -> list[AppliedEvent]:
        """Apply every plant event due at or before the current time; return what happened.

        (The simulator takes the events itself, plant and sensor kinds alike, and calls :meth:`apply`.)"""
        return [AppliedEvent(self.time_us, self.apply(ev)) for ev in self._events.due(self.time_us)]

    def apply(self, ev: Event) -> str:
        """Apply one plant event (a kind of ``scenario.PLANT_EVENT_KEYS``); the text reported for it."""
        v = ev.values
        if ev.kind == "inertia":
            self.params = self.params.with_inertia(v.get("jx_kg_m2"), v.get("jy_kg_m2"), v.get("jz_kg_m2"))
            return f"inertia Jx={self.params.jx_kg_m2:g} Jy={self.params.jy_kg_m2:g} Jz={self.params.jz_kg_m2:g}"
        if ev.kind == "torque":
            tx, ty, tz = (float(c) for c in v["torque_nm"])
            self.torque_nm = (tx, ty, tz)
            return "torque " + " ".join(f"{c:g}" for c in self.torque_nm) + " Nm"
        self.thrust_scale[v["motor"] - 1] = float(v["thrust_scale"])
        return f"motor {v['motor']} thrust x{v['thrust_scale']:g}"

    @property
    def resting(self) -> bool:
        """On the ground with the net force pressing it down: the ground holds it still."""
        return self.ground_z_m is not None and self.x[PZ] >= self.ground_z_m and self.xdot[VZ] >= 0.0

    @property
    def accel_ned_m_s2(self) -> tuple[float, float, float]:
        """The vehicle's actual acceleration [m/s^2 NED]: the model's; on the ground, resting, the mean
        over the last period, the ground's reaction included (which ``xdot`` does not include): zero
        while it stays there (the accelerometer then reads -g), the velocity the ground took over the
        period at a touchdown (the shock an accelerometer feels)."""
        if self.resting:
            return self._contact_accel
        return (self.xdot[VX], self.xdot[VX + 1], self.xdot[VZ])

    @property
    def gyro_rate_rad_s(self) -> tuple[float, float, float]:
        """The body rate a gyro measures [rad/s]: the state's; after a step that ended on the ground,
        the mean rate of that step, from the attitude's change over it (ground contact zeroes the
        state's rates, while the torques of the step still turned the attitude: a gyro measures that
        turn, so an estimator integrating it follows the attitude)."""
        if self._contact_rate is not None:
            return self._contact_rate
        x = self.x
        return (x[WX], x[WX + 1], x[WZ])

    def _ground_contact(self, v_start: tuple[float, float, float], q_start: tuple[float, float, float, float]) -> None:
        """Flat rigid ground with full friction: resting on it, the vehicle does not move or turn.

        Taking off (net upward force) is left to the dynamics: only downward motion is removed.
        """
        x = self.x
        assert self.ground_z_m is not None      # only called with a ground
        x[PZ] = self.ground_z_m
        if x[VZ] > 0.0:
            x[VZ] = 0.0
        for i in (VX, VX + 1, WX, WX + 1, WZ):
            x[i] = 0.0
        rate = 1e6 / self.period_us          # the velocity change over the step, per second
        self._contact_accel = ((x[VX] - v_start[0]) * rate, (x[VX + 1] - v_start[1]) * rate,
                               (x[VZ] - v_start[2]) * rate)
        # the step's rotation in body axes, q_start^-1 (x) q_end, as a rotation vector per second
        a0, a1, a2, a3 = q_start
        b0, b1, b2, b3 = x[Q0], x[Q0 + 1], x[Q0 + 2], x[Q3]
        w = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
        vx = a0 * b1 - a1 * b0 - a2 * b3 + a3 * b2
        vy = a0 * b2 + a1 * b3 - a2 * b0 - a3 * b1
        vz = a0 * b3 - a1 * b2 + a2 * b1 - a3 * b0
        n = math.sqrt(vx * vx + vy * vy + vz * vz)
        if n > 0.0:
            k = 2.0 * math.atan2(n, abs(w)) / n * (1.0 if w >= 0.0 else -1.0) * rate
            self._contact_rate = (vx * k, vy * k, vz * k)
        else:
            self._contact_rate = (0.0, 0.0, 0.0)

    def step(self, omega_rad_s: Sequence[float]) -> None:
        """Advance one sample period with the rotor speed command held (zero-order hold); without a
        motor model the rotors run at the commanded speeds, with one they follow it with lag."""
        x = self.x
        v_start = (x[VX], x[VX + 1], x[VZ])
        q_start = (x[Q0], x[Q0 + 1], x[Q0 + 2], x[Q3])
        self._contact_rate = None
        if self.motors is None:
            self.omega_rad_s = tuple(omega_rad_s)
            u = virtual_inputs(omega_rad_s, self.params, self.thrust_scale)
            self.x = integrate(self.x, self.period_us * 1e-6, self.substeps, u, self.params, self.torque_nm)
        else:
            u = self._step_motors(omega_rad_s)
        if self.ground_z_m is not None and self.x[PZ] >= self.ground_z_m:
            self._ground_contact(v_start, q_start)
        self.time_us += self.period_us
        self.xdot = derivative(self.x, u, self.params, self.torque_nm)

    def _step_motors(self, cmd: Sequence[float]) -> Inputs:
        """One period through the motor model: each RK4 sub-step with the rotor speeds at its stage
        times; returns the virtual inputs at the end (for the measured acceleration)."""
        assert self.motors is not None
        p, k, h = self.params, self.thrust_scale, self.period_us * 1e-6 / self.substeps
        x = self.x
        u1 = virtual_inputs(self.motors.omega, p, k)
        for _ in range(self.substeps):
            _, mid, end = self.motors.substep(cmd)
            u0, u_mid, u1 = u1, virtual_inputs(mid, p, k), virtual_inputs(end, p, k)
            x = rk4_step_varying(x, h, u0, u_mid, u1, p, self.torque_nm)
            normalise_quaternion(x)
        self.x = x
        self.omega_rad_s = tuple(self.motors.omega)
        return u1
