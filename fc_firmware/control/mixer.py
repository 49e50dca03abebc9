"""Mixer: control allocation from the rotor geometry, virtual inputs u1..u4 to rotor speeds, with saturation.

Per-rotor thrust f_i = b omega_i^2 [N]. The effectiveness matrix B maps the four thrusts to
(u1, u2, u3, c) with c = u4 b / d:

    u1 = sum f_i,   u2 = sum (-y_i / L) f_i,   u3 = sum (x_i / L) f_i,   c = sum spin_i f_i

(rotor positions x_i, y_i in FRD from CA_ROTOR{n}_PX/PY, spin_i = CA_ROTOR{n}_DIR, L = VEH_ARM_L:
u2 and u3 are the roll and pitch torques divided by L). The allocation A = B^-1 is computed exactly
(rational Gauss-Jordan elimination of B built from the float parameters) and then rounded, so for
the paper's '+' it is exactly eq. (7) inverted:

    f1 = (u1 + c)/4 + u3/2     f2 = (u1 - c)/4 + u2/2
    f3 = (u1 + c)/4 - u3/2     f4 = (u1 - c)/4 - u2/2

Terms with a zero coefficient are left out, so the '+' frame computes the same floating-point
operations as the paper's formulas, bit for bit.

Each f_i must lie in [0, b omega_max^2] (no negative omega^2, no overspeed),
which the paper leaves open. Priorities, as multicopter mixers do it:

1. roll/pitch (u2, u3) keep their authority: scaled down together only if
   their spread over the rotors alone exceeds the motor range;
2. collective (u1) is then moved into the range left over (reduced at the
   top, raised at the bottom);
3. yaw (u4) gets what remains, scaled down if necessary.

The achieved u and per-axis limit flags (+1: the command was cut from above,
-1: from below) are returned so integrators upstream can stop winding up,
as ArduPilot's ``limit`` flags do.
"""
from __future__ import annotations

import math
from fractions import Fraction
from typing import Mapping, NamedTuple, Sequence

from fc_firmware.parameters.params import Param, ParamGroup
from simlink.rotor_rows import row_sum as _row, terms as _terms

ROTORS = 4

PARAMS = ParamGroup("MOT", [
    Param("MOT_B", 1.55e-5, 1e-8, 1e-2, "N s^2", "rotor thrust factor b (Table I)"),
    Param("MOT_D", 2.82e-7, 1e-10, 1e-3, "N m s^2", "rotor drag factor d (Table I)"),
    Param("MOT_OMEGA_MAX", 600.0, 10.0, 10000.0, "rad/s", "maximum rotor speed, = control 1.0"),
    Param("MOT_IDLE", 0.15, 0.0, 0.5, "", "rotor speed when armed on the ground, as a fraction of MOT_OMEGA_MAX"),
])

#: the paper's '+' (simlink/airframe.py PAPER_PLUS): 1 front, 2 left, 3 rear, 4 right; 1 and 3 CCW
_PLUS = ((0.25, 0.0, 1), (0.0, -0.25, -1), (-0.25, 0.0, 1), (0.0, 0.25, -1))

#: PX4's control-allocation names (rotor n drives motor n + 1); the spin direction is its own
#: parameter here (PX4 encodes it as the sign of CA_ROTOR{n}_KM; the drag factor is MOT_D for all)
CA_PARAMS = ParamGroup("CA", [
    param
    for n, (px, py, spin) in enumerate(_PLUS)
    for param in (
        Param(f"CA_ROTOR{n}_PX", px, -10.0, 10.0, "m", f"motor {n + 1} position forward of the centre of mass (FRD x)"),
        Param(f"CA_ROTOR{n}_PY", py, -10.0, 10.0, "m", f"motor {n + 1} position right of the centre of mass (FRD y)"),
        Param(f"CA_ROTOR{n}_DIR", spin, -1, 1, "",
              f"motor {n + 1} spin: 1 counter-clockwise seen from above, -1 clockwise", integer=True),
    )
])


class AllocationError(ValueError):
    """A rotor geometry the allocation cannot use (the message says why)."""


class MixerOutput(NamedTuple):
    omega_rad_s: tuple[float, float, float, float]
    u_achieved: tuple[float, float, float, float]   # (N, N, N, N m) after saturation
    limit: tuple[int, int, int, int]                 # per u_i: +1 cut from above, -1 from below, 0 none


Geometry = tuple[tuple[float, ...], tuple[float, ...], tuple[int, ...], float]   # px, py, spin, lever


def geometry_of(p: Mapping[str, float]) -> Geometry:
    """(px, py, spin, lever) from the parameter table."""
    return (tuple(float(p[f"CA_ROTOR{n}_PX"]) for n in range(ROTORS)),
            tuple(float(p[f"CA_ROTOR{n}_PY"]) for n in range(ROTORS)),
            tuple(int(p[f"CA_ROTOR{n}_DIR"]) for n in range(ROTORS)), float(p["VEH_ARM_L"]))


def effectiveness(px: Sequence[float], py: Sequence[float], spin: Sequence[int], lever_m: float) -> list[list[Fraction]]:
    """B, exactly: rows u1, u2, u3, c = u4 b / d; columns the rotors' thrusts f_i."""
    L = Fraction(lever_m)
    return [[Fraction(1)] * ROTORS, [-Fraction(y) / L for y in py], [Fraction(x) / L for x in px],
            [Fraction(s) for s in spin]]


def exact_inverse(m: list[list[Fraction]]) -> list[list[Fraction]]:
    """Gauss-Jordan elimination in rationals; AllocationError if singular."""
    n = len(m)
    a = [row[:] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(m)]
    for col in range(n):
        pivot = next((r for r in range(col, n) if a[r][col] != 0), None)
        if pivot is None:
            raise AllocationError("the rotor geometry cannot produce every roll, pitch, yaw and thrust "
                                  "combination (singular effectiveness matrix)")
        a[col], a[pivot] = a[pivot], a[col]
        inv = 1 / a[col][col]
        a[col] = [v * inv for v in a[col]]
        for r in range(n):
            if r != col and a[r][col] != 0:
                f = a[r][col]
                a[r] = [v - f * w for v, w in zip(a[r], a[col])]
    return [row[n:] for row in a]


def _sign(x: float) -> int:
    return 1 if x > 0.0 else -1 if x < 0.0 else 0


class Allocation:
    """The mixer of one rotor geometry: ``A`` = B^-1 (rounded from the exact inverse), ``B`` (rounded)."""

    def __init__(self, px: Sequence[float], py: Sequence[float], spin: Sequence[int], lever_m: float) -> None:
        if len(px) != ROTORS or len(py) != ROTORS or len(spin) != ROTORS:
            raise AllocationError(f"{ROTORS} rotors expected")
        if any(s not in (-1, 1) for s in spin):
            raise AllocationError(f"rotor spin directions {tuple(spin)}: each must be 1 (CCW) or -1 (CW)")
        if not (math.isfinite(lever_m) and lever_m > 0.0):
            raise AllocationError(f"lever {lever_m!r}: expected > 0")
        if not all(math.isfinite(v) for v in (*px, *py)):
            raise AllocationError("rotor positions must be finite")
        b_exact = effectiveness(px, py, spin, lever_m)
        a_exact = exact_inverse(b_exact)
        if len({row[0] for row in a_exact}) != 1:
            raise AllocationError("the rotors must share the collective thrust equally (centre of mass at "
                                  "the centroid of the rotor positions, as many CCW rotors as CW)")
        self.geometry: Geometry = (tuple(px), tuple(py), tuple(spin), lever_m)
        self.B = tuple(tuple(float(v) for v in row) for row in b_exact)
        self.A = tuple(tuple(float(v) for v in row) for row in a_exact)
        self.share = self.A[0][0]                                       # each rotor's part of u1
        self._tilt = tuple(_terms((row[1], row[2])) for row in self.A)   # roll/pitch part per rotor
        self._yaw = tuple(row[3] for row in self.A)
        self._rows = tuple(_terms(row) for row in self.B)

    @classmethod
    def from_params(cls, p: Mapping[str, float]) -> "Allocation":
        return cls(*geometry_of(p))

    def forward(self, omega_sq: Sequence[float], b: float, d: float) -> tuple[float, float, float, float]:
        """Eq. (7): virtual inputs (u1, u2, u3, u4) of squared rotor speeds [rad^2/s^2]."""
        r = self._rows
        return (b * _row(r[0], omega_sq), b * _row(r[1], omega_sq), b * _row(r[2], omega_sq),
                d * _row(r[3], omega_sq))

    def _tilt_part(self, u2: float, u3: float) -> list[float]:
        uv = (u2, u3)
        return [_row(t, uv) for t in self._tilt]

    def mix(self, u1: float, u2: float, u3: float, u4: float, b: float, d: float,
            omega_max_rad_s: float) -> MixerOutput:
        """Rotor speeds for (u1 [N], u2 [N], u3 [N], u4 [N m]) within [0, omega_max]."""
        f_max = b * omega_max_rad_s * omega_max_rad_s
        lim2 = lim3 = lim1 = lim4 = 0
        # 1. roll/pitch spread over the rotors
        a = self._tilt_part(u2, u3)
        spread = max(a) - min(a)
        if spread > f_max:
            scale = f_max / spread
            lim2, lim3 = _sign(u2), _sign(u3)
            u2, u3 = u2 * scale, u3 * scale
            a = self._tilt_part(u2, u3)
        a_min, a_max = min(a), max(a)
        # 2. collective within what roll/pitch leave
        col = self.share * u1
        col_lo, col_hi = -a_min, f_max - a_max
        if col > col_hi:
            col, lim1 = col_hi, 1
        elif col < col_lo:
            col, lim1 = col_lo, -1
        # 3. yaw with the remaining headroom
        y = [k * u4 * b / d for k in self._yaw]
        alpha = 1.0
        for ai, yi in zip(a, y):
            base = col + ai
            if yi > 0.0:
                alpha = min(alpha, (f_max - base) / yi)
            elif yi < 0.0:
                alpha = min(alpha, base / -yi)
        alpha = max(alpha, 0.0)
        if alpha < 1.0:
            lim4 = _sign(u4)
        f = [min(max(col + ai + alpha * yi, 0.0), f_max) for ai, yi in zip(a, y)]
        omega_sq = (f[0] / b, f[1] / b, f[2] / b, f[3] / b)
        omega = (math.sqrt(omega_sq[0]), math.sqrt(omega_sq[1]), math.sqrt(omega_sq[2]), math.sqrt(omega_sq[3]))
        u_ach = self.forward(omega_sq, b, d)
        return MixerOutput(omega, u_ach, (lim1, lim2, lim3, lim4))


#: the paper's '+' (the parameters' defaults)
PLUS = Allocation(tuple(r[0] for r in _PLUS), tuple(r[1] for r in _PLUS), tuple(int(r[2]) for r in _PLUS), 0.25)


def forward(omega_sq: tuple[float, float, float, float], b: float, d: float) -> tuple[float, float, float, float]:
    """Eq. (7) of the paper's '+': virtual inputs (u1, u2, u3, u4) of squared rotor speeds [rad^2/s^2]."""
    return PLUS.forward(omega_sq, b, d)


def mix(u1: float, u2: float, u3: float, u4: float, b: float, d: float, omega_max_rad_s: float) -> MixerOutput:
    """The paper's '+' mixer (:class:`Allocation` of the default geometry)."""
    return PLUS.mix(u1, u2, u3, u4, b, d, omega_max_rad_s)
