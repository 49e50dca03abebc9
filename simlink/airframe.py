"""Airframes: the vehicle both processes agree on (rotor geometry, mass, inertia, rotors, motors).

Part of the link contract: the plant builds its model from an airframe (``sitl_plant.model``), the
firmware gets the same airframe as parameters (``fc_firmware.parameters.config.airframe_params``: VEH_*,
MOT_*, CA_ROTOR*), and a peer simulator can wire its motors from this table alone.

Conventions (PX4's):

* positions in the body frame FRD (x forward, y right, z down), from the centre of mass [m];
* motors numbered as PX4 numbers them (``HIL_ACTUATOR_CONTROLS.controls[i - 1]`` drives motor i):
  quad-X 1 front-right, 2 rear-left, 3 front-left, 4 rear-right; the paper's '+' 1 front, 2 left,
  3 rear, 4 right;
* ``spin`` = +1 for a rotor turning counter-clockwise seen from above (PX4: CA_ROTOR{n}_KM > 0),
  -1 clockwise. A rotor's drag torque on the body is ``spin * d * omega^2`` about +z (FRD: a
  counter-clockwise rotor yaws the body to the right, clockwise seen from above);
* thrust ``b * omega^2`` along -z.

Gyroscopic torque of the rotors: a counter-clockwise rotor's angular momentum points up (-z), so
the rotors' total momentum is ``h = -J_r sum(spin_i omega_i) e3`` and the torque on the body is
``-omega x h`` (``"physical"``). The paper's eq. (12) (errata 2) has the opposite sign for its own
rotor directions (its drag torques make rotors 1 and 3 counter-clockwise); ``paper_plus`` keeps
the paper's sign (``"paper"``) so its figures stay what they were.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

GYROSCOPIC = ("physical", "paper")


class Rotor(NamedTuple):
    x_m: float      # forward of the centre of mass [m]
    y_m: float      # right of the centre of mass [m]
    spin: int       # +1 counter-clockwise seen from above, -1 clockwise


class AirframeError(ValueError):
    """An airframe that cannot fly: the message names the field and what is allowed."""


@dataclass(frozen=True)
class Airframe:
    """One vehicle. ``lever_m`` is the lever L of the controllers' outputs: u2, u3 [N] are the roll
    and pitch torques divided by L (the paper's arm length; default: the rotors' mean distance)."""

    name: str
    description: str
    rotors: tuple[Rotor, Rotor, Rotor, Rotor]
    mass_kg: float
    jx_kg_m2: float
    jy_kg_m2: float
    jz_kg_m2: float
    jr_kg_m2: float             # rotor (with motor bell) inertia about its axis
    thrust_b_ns2: float         # thrust factor b: f = b omega^2
    drag_d_nms2: float          # drag factor d: torque = d omega^2
    omega_max_rad_s: float      # rotor speed at control 1.0
    motor_tau_s: float = 0.0    # first-order motor time constant (0: instantaneous)
    gyroscopic: str = "physical"
    lever_m: float = 0.0        # 0: mean rotor distance
    #: the tilt loops' triple discrete pole (ATT_POLE, at the firmware's design period) chosen for
    #: this airframe's motor lag: the paper's 0.9 where its tilt loop tolerates 2 samples (20 ms) of
    #: extra transport delay with the lag (stable, slowest mode's time constant <= 2 s), else the
    #: fastest pole that does (gcs_tools.margins.chosen_pole; docs/control.md, "Stability margins")
    att_pole: float = 0.9

    def __post_init__(self) -> None:
        where = f"airframe {self.name!r}"
        if len(self.rotors) != 4:
            raise AirframeError(f"{where}: 4 rotors expected, got {len(self.rotors)}")
        for i, r in enumerate(self.rotors):
            if r.spin not in (-1, 1):
                raise AirframeError(f"{where}: rotor {i + 1} spin = {r.spin!r}: expected +1 (CCW) or -1 (CW)")
            if not (math.isfinite(r.x_m) and math.isfinite(r.y_m)):
                raise AirframeError(f"{where}: rotor {i + 1} position is not finite")
        for name in ("mass_kg", "jx_kg_m2", "jy_kg_m2", "jz_kg_m2", "thrust_b_ns2", "drag_d_nms2", "omega_max_rad_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise AirframeError(f"{where}: {name} = {v!r}: expected a positive number")
        for name in ("jr_kg_m2", "motor_tau_s", "lever_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise AirframeError(f"{where}: {name} = {v!r}: expected a number >= 0")
        if not (math.isfinite(self.att_pole) and 0.0 <= self.att_pole < 1.0):
            raise AirframeError(f"{where}: att_pole = {self.att_pole!r}: expected a stable pole in [0, 1)")
        if self.gyroscopic not in GYROSCOPIC:
            raise AirframeError(f"{where}: gyroscopic = {self.gyroscopic!r}: expected one of {', '.join(GYROSCOPIC)}")
        if self.lever_m == 0.0:
            object.__setattr__(self, "lever_m", sum(math.hypot(r.x_m, r.y_m) for r in self.rotors) / 4.0)

    @property
    def spins(self) -> tuple[int, int, int, int]:
        s = tuple(r.spin for r in self.rotors)
        return (s[0], s[1], s[2], s[3])

    @property
    def gyro_signs(self) -> tuple[float, float, float, float]:
        """Coefficients of g(u) = sum(c_i omega_i) in eq. (12)'s gyroscopic term: -spin_i (physical),
        +spin_i (the paper's sign)."""
        k = 1.0 if self.gyroscopic == "paper" else -1.0
        c = tuple(k * r.spin for r in self.rotors)
        return (c[0], c[1], c[2], c[3])


def quad_x(arm_m: float) -> tuple[Rotor, Rotor, Rotor, Rotor]:
    """PX4's quad-X: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW, arms at 45 deg."""
    a = arm_m * math.sqrt(0.5)
    return (Rotor(a, a, 1), Rotor(-a, -a, 1), Rotor(a, -a, -1), Rotor(-a, a, -1))


def quad_plus(arm_m: float) -> tuple[Rotor, Rotor, Rotor, Rotor]:
    """The paper's '+': 1 front, 2 left, 3 rear, 4 right; 1 and 3 counter-clockwise (its eq. 7)."""
    return (Rotor(arm_m, 0.0, 1), Rotor(0.0, -arm_m, -1), Rotor(-arm_m, 0.0, 1), Rotor(0.0, arm_m, -1))


PAPER_PLUS = Airframe(
    "paper_plus", "the paper's '+' quadrotor, Table I (units per errata 6)", quad_plus(0.25),
    mass_kg=0.58, jx_kg_m2=0.01, jy_kg_m2=0.01, jz_kg_m2=0.02, jr_kg_m2=3.8e-5,
    thrust_b_ns2=1.55e-5, drag_d_nms2=2.82e-7, omega_max_rad_s=600.0, gyroscopic="paper")

X250 = Airframe(
    "x250", "250-class racing quad-X: 125 mm arms, 5-inch propellers, 0.55 kg", quad_x(0.125),
    mass_kg=0.55, jx_kg_m2=3.0e-3, jy_kg_m2=3.0e-3, jz_kg_m2=5.5e-3, jr_kg_m2=6.0e-6,
    thrust_b_ns2=1.0e-6, drag_d_nms2=1.5e-8, omega_max_rad_s=2500.0, motor_tau_s=0.02)

#: RotorPy 3.0.0's ``px4_sihsim_quadx_params`` (PX4's 10040_sihsim_quadx): rotors at (+-0.17, +-0.17) m.
#: Its 50 ms motor lag leaves the paper's 0.9 tilt design 0.84 samples of delay margin; 0.931 is the
#: fastest triple pole (to 1e-3) that tolerates 2 samples with damping left: delay margin 2.36 samples
#: (23.6 ms), PM 21.7 deg, slowest mode with 2 samples 1.7 s (0.926, merely stable with 2: 23 s).
ROTORPY_X = Airframe(
    "rotorpy_x", "RotorPy's PX4 SIH quad-X preset (px4_sihsim_quadx_params): 1 kg, 50 ms motor lag",
    (Rotor(0.17, 0.17, 1), Rotor(-0.17, -0.17, 1), Rotor(0.17, -0.17, -1), Rotor(-0.17, 0.17, -1)),
    mass_kg=1.0, jx_kg_m2=0.025, jy_kg_m2=0.025, jz_kg_m2=0.030, jr_kg_m2=0.0,
    thrust_b_ns2=5e-6, drag_d_nms2=1e-7, omega_max_rad_s=1000.0, motor_tau_s=0.05, att_pole=0.931)

AIRFRAMES: dict[str, Airframe] = {a.name: a for a in (PAPER_PLUS, X250, ROTORPY_X)}
DEFAULT = PAPER_PLUS.name


def get(name: str) -> Airframe:
    """The shipped airframe ``name``; :class:`AirframeError` naming the choices otherwise."""
    try:
        return AIRFRAMES[name]
    except (KeyError, TypeError):
        raise AirframeError(f"unknown airframe {name!r}; shipped: {', '.join(AIRFRAMES)}") from None
