"""Simulated battery pack drained by the motors' power (pure, simulation time).

PX4's ``battery_simulator`` role, but driven by physics instead of a fixed discharge time:

* shaft power of rotor i: drag torque x speed = d w_i^2 |w_i| = d |w_i|^3 [W] (d: rotor drag factor,
  the paper's Table I has 2.82e-7 N m s^2);
* electrical power P = sum_i d |w_i|^3 / SIM_BAT_EFF (motor and ESC losses);
* open-circuit voltage, linear in the state of charge soc as PX4's simple model:
  V_oc = BAT1_N_CELLS (BAT1_V_EMPTY + soc (BAT1_V_CHARGED - BAT1_V_EMPTY));
* current I from P = I (V_oc - I R), R = BAT1_R_INTERNAL: the smaller root
  I = 2 P / (V_oc + sqrt(V_oc^2 - 4 R P)), the physical branch (the larger root burns more than half
  of the cell's power in R and leaves V < V_oc / 2). When P exceeds the pack's maximum deliverable
  power V_oc^2 / (4 R) there is no real root: the current is clamped at V_oc / (2 R), the pack
  delivers only V_oc^2 / (4 R), and :attr:`BatterySim.power_limited` says so;
* terminal voltage V = V_oc - I R (the sag under load);
* charge: soc falls by I dt / (BAT1_CAPACITY 3.6) (capacity in coulombs, 1 mAh = 3.6 C), never
  below SIM_BAT_MIN_PCT / 100.

The electrical state over a step is solved at the charge at the step's start (explicit Euler).
SIM_BAT_MIN_PCT is PX4's name, but its default here is 0 (PX4: 50) so that the low-battery
failsafes can be exercised; PX4 keeps the simulated battery from ever running low.

An injected battery failure (``MAV_CMD_INJECT_FAILURE`` battery off, as PX4's battery simulator
takes it: :mod:`fc_firmware.commander.failure_injection`) makes the pack read empty while it
lasts (:attr:`BatterySim.force_empty`): its charge taken at the SIM_BAT_MIN_PCT floor for the
voltage and the warnings; the charge drawn goes on underneath and is read again after ``ok``.

Warnings from the remaining charge, as PX4's BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR
(``remaining < threshold``; the most severe threshold crossed wins): ``WARNING_NONE`` 0, ``WARNING_LOW``
1, ``WARNING_CRITICAL`` 2, ``WARNING_EMERGENCY`` 3. :func:`charge_state` maps them to MAVLink's
``MAV_BATTERY_CHARGE_STATE`` (OK 1, LOW 2, CRITICAL 3, EMERGENCY 4) for BATTERY_STATUS.

Non-finite inputs (a rotor speed, the drag factor, the step) are taken as 0 and counted in
:attr:`BatterySim.nonfinite_inputs`, as are negative drag factors and steps; every output is finite.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from fc_firmware.parameters.params import Param, ParamGroup, ParamTable

BAT1_PARAMS = ParamGroup("BAT1", [
    Param("BAT1_N_CELLS", 3, 1, 16, "", "number of cells in series", integer=True),
    Param("BAT1_CAPACITY", 2200.0, 1.0, 100_000.0, "mAh", "capacity of the full pack"),
    Param("BAT1_V_EMPTY", 3.5, 2.5, 4.2, "V", "open-circuit cell voltage when empty (0 %)"),
    Param("BAT1_V_CHARGED", 4.05, 3.0, 4.5, "V", "open-circuit cell voltage when full (100 %)"),
    Param("BAT1_R_INTERNAL", 0.02, 0.0, 1.0, "Ohm", "internal resistance of the pack (voltage sag)"),
])
BAT_PARAMS = ParamGroup("BAT", [
    Param("BAT_LOW_THR", 0.15, 0.0, 1.0, "", "remaining charge below which the battery is low"),
    Param("BAT_CRIT_THR", 0.07, 0.0, 1.0, "", "remaining charge below which the battery is critical"),
    Param("BAT_EMERGEN_THR", 0.05, 0.0, 1.0, "", "remaining charge below which the battery is an emergency"),
])
SIM_BAT_PARAMS = ParamGroup("SIM_BAT", [
    Param("SIM_BAT_EFF", 0.7, 0.05, 1.0, "", "motor and ESC efficiency: shaft power / electrical power"),
    Param("SIM_BAT_MIN_PCT", 0.0, 0.0, 100.0, "%",
          "the simulated charge does not fall below this (PX4 default 50; 0 lets failsafes be tested)"),
    Param("SIM_BAT_START", 1.0, 0.0, 1.0, "", "state of charge at start (reset)"),
])
#: every group this module declares (three prefixes, so a tuple: ``ParamTable([..., *battery.PARAMS])``)
PARAMS: tuple[ParamGroup, ...] = (BAT1_PARAMS, BAT_PARAMS, SIM_BAT_PARAMS)

WARNING_NONE, WARNING_LOW, WARNING_CRITICAL, WARNING_EMERGENCY = 0, 1, 2, 3
_CHARGE_STATE = {
    WARNING_NONE: mavlink2.MAV_BATTERY_CHARGE_STATE_OK,
    WARNING_LOW: mavlink2.MAV_BATTERY_CHARGE_STATE_LOW,
    WARNING_CRITICAL: mavlink2.MAV_BATTERY_CHARGE_STATE_CRITICAL,
    WARNING_EMERGENCY: mavlink2.MAV_BATTERY_CHARGE_STATE_EMERGENCY,
}
COULOMB_PER_MAH = 3.6


def charge_state(warning: int) -> int:
    """MAV_BATTERY_CHARGE_STATE of a :class:`BatteryState` ``warning`` (OK 1, LOW 2, CRITICAL 3, EMERGENCY 4)."""
    return _CHARGE_STATE[warning]


class BatteryState(NamedTuple):
    """The pack at the end of a step (what BATTERY_STATUS / SYS_STATUS report)."""

    voltage_v: float             # terminal voltage under the present load
    current_a: float             # drawn from the pack (>= 0)
    used_mah: float              # charge drawn since reset
    remaining: float             # state of charge, 0..1
    warning: int                 # WARNING_NONE .. WARNING_EMERGENCY
    time_remaining_s: float      # to empty at the present current; 0 if unknown (no current)


class BatterySim:
    """A battery pack drained by the rotors' power; the plant calls :meth:`update` once per step.

    Parameters
    ----------
    params : ParamTable
        Holds the BAT1, BAT and SIM_BAT groups (:data:`PARAMS`); read on every update, so a
        retune takes effect at the next step. SIM_BAT_START is read on :meth:`reset`.
    """

    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """A fresh pack at SIM_BAT_START (not below the SIM_BAT_MIN_PCT floor), nothing drawn yet."""
        self._soc = max(self.params["SIM_BAT_START"], self._floor())
        self._used_mah = 0.0
        #: inputs taken as 0 because they were not finite (or were negative where they cannot be)
        self.nonfinite_inputs = 0
        #: True while the demanded power exceeded what the pack can deliver (current clamped)
        self.power_limited = False
        #: electrical power the motors demanded in the last step [W]
        self.power_w = 0.0
        #: an injected failure: the pack reads empty (the floor) while set
        self.force_empty = False
        self.state = self._state(0.0, self.open_circuit_voltage_v())

    def _floor(self) -> float:
        return self.params["SIM_BAT_MIN_PCT"] / 100.0

    def open_circuit_voltage_v(self) -> float:
        """V_oc of the pack at the present charge (a span V_CHARGED < V_EMPTY counts as 0)."""
        p = self.params
        span_v = max(0.0, p["BAT1_V_CHARGED"] - p["BAT1_V_EMPTY"])
        return p.integer("BAT1_N_CELLS") * (p["BAT1_V_EMPTY"] + self._read_soc() * span_v)

    def _read_soc(self) -> float:
        """The charge the pack reads: its own, or the floor while :attr:`force_empty`."""
        return self._floor() if self.force_empty else self._soc

    def electrical_power_w(self, rotor_omega_rad_s: tuple[float, ...], drag_d_nms2: float) -> float:
        """sum_i d |w_i|^3 / SIM_BAT_EFF; non-finite inputs count as 0 (and are counted)."""
        d_nms2 = self._sanitize(drag_d_nms2)
        shaft_w = 0.0
        for omega in rotor_omega_rad_s:
            speed = abs(omega)
            # a product, not ** 3 (which raises on overflow): a finite but enormous speed gives inf,
            # which is treated as the non-finite input it stands for
            shaft_w += self._sanitize(d_nms2 * speed * speed * speed)
        return self._sanitize(shaft_w) / self.params["SIM_BAT_EFF"]     # the sum may overflow too

    def update(self, dt_s: float, rotor_omega_rad_s: tuple[float, ...], drag_d_nms2: float) -> BatteryState:
        """Draw the rotors' power for ``dt_s`` seconds of simulation time; the pack's state after the step.

        Parameters
        ----------
        dt_s : float
            Step length [s].
        rotor_omega_rad_s : tuple of float
            Rotor speeds [rad/s] (the sign, i.e. the spin direction, does not matter).
        drag_d_nms2 : float
            Rotor drag factor d [N m s^2]: drag torque = d w^2.
        """
        return self.draw(dt_s, self.electrical_power_w(rotor_omega_rad_s, drag_d_nms2))

    def draw(self, dt_s: float, power_w: float) -> BatteryState:
        """Draw ``power_w`` [W] (electrical, e.g. a mean over several loop iterations) for ``dt_s``."""
        dt_s = self._sanitize(dt_s)
        self.power_w = self._sanitize(power_w)
        v_oc = self.open_circuit_voltage_v()
        current_a = self._current_a(self.power_w, v_oc)
        capacity_mah = self.params["BAT1_CAPACITY"]
        drawn_mah = min(current_a * dt_s / COULOMB_PER_MAH, max(0.0, self._soc - self._floor()) * capacity_mah)
        self._soc -= drawn_mah / capacity_mah
        self._used_mah += drawn_mah
        self.state = self._state(current_a, v_oc - current_a * self.params["BAT1_R_INTERNAL"])
        return self.state

    def _current_a(self, power_w: float, v_oc: float) -> float:
        """The physical root of R I^2 - V_oc I + P = 0, clamped at V_oc / (2 R) when there is none."""
        r_ohm = self.params["BAT1_R_INTERNAL"]
        discriminant = v_oc * v_oc - 4.0 * r_ohm * power_w
        self.power_limited = discriminant < 0.0
        if self.power_limited:
            return v_oc / (2.0 * r_ohm)          # r_ohm > 0 here: the discriminant is v_oc^2 otherwise
        # the stable form of (V_oc - sqrt(disc)) / (2 R); also right for R = 0 (I = P / V_oc)
        return 2.0 * power_w / (v_oc + math.sqrt(discriminant))

    def _sanitize(self, x: float) -> float:
        """``x`` if finite and >= 0, else 0 (counted)."""
        if math.isfinite(x) and x >= 0.0:
            return x
        self.nonfinite_inputs += 1
        return 0.0

    def _state(self, current_a: float, voltage_v: float) -> BatteryState:
        p = self.params
        remaining = min(1.0, max(0.0, self._read_soc()))
        if remaining < p["BAT_EMERGEN_THR"]:
            warning = WARNING_EMERGENCY
        elif remaining < p["BAT_CRIT_THR"]:
            warning = WARNING_CRITICAL
        elif remaining < p["BAT_LOW_THR"]:
            warning = WARNING_LOW
        else:
            warning = WARNING_NONE
        charge_c = remaining * p["BAT1_CAPACITY"] * COULOMB_PER_MAH
        time_remaining_s = charge_c / current_a if current_a > 0.0 else 0.0
        if not math.isfinite(time_remaining_s):  # a vanishing current: unknown
            time_remaining_s = 0.0
        return BatteryState(voltage_v=voltage_v, current_a=current_a, used_mah=self._used_mah,
                            remaining=remaining, warning=warning, time_remaining_s=time_remaining_s)


class BatteryDrain:
    """The pack drawn from the rotors' shaft power d w^3, summed every iteration and drawn every
    ``every`` iterations with the mean (a battery changes slowly; this keeps the loop cheap)."""

    def __init__(self, battery: BatterySim, params: ParamTable, every: int = 10) -> None:
        self.battery = battery
        self.params = params
        self.every = every
        self._shaft_j = 0.0                      # rotor shaft energy since the last draw [J]
        self._steps = 0

    def add(self, w1: float, w2: float, w3: float, w4: float, dt_s: float) -> BatteryState | None:
        """One iteration of the rotor speeds ``w1..w4`` [rad/s]; the pack's new state when drawn, else None."""
        self._shaft_j += (w1 * w1 * w1 + w2 * w2 * w2 + w3 * w3 * w3 + w4 * w4 * w4) * self.params["MOT_D"] * dt_s
        self._steps += 1
        if self._steps < self.every:
            return None
        span = self._steps * dt_s
        state = self.battery.draw(span, self._shaft_j / span / self.params["SIM_BAT_EFF"])
        self._shaft_j, self._steps = 0.0, 0
        return state
