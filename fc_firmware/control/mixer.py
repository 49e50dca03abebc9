"""Mixer: virtual inputs u1..u4 to rotor speeds omega_i, the inverse of eq. (7), with saturation.

Per-rotor thrust f_i = b omega_i^2 [N]. Eq. (7) inverted with c = u4 b / d:

    f1 = (u1 + c)/4 + u3/2     f2 = (u1 - c)/4 + u2/2
    f3 = (u1 + c)/4 - u3/2     f4 = (u1 - c)/4 - u2/2

Each f_i must lie in [0, b omega_max^2] (no negative omega^2, no overspeed),
which the paper leaves open. Priorities, as multicopter mixers do it:

1. roll/pitch (u2, u3) keep their authority: scaled down together only if
   their spread alone exceeds the motor range;
2. collective (u1) is then moved into the range left over (reduced at the
   top, raised at the bottom);
3. yaw (u4) gets what remains, scaled down if necessary.

The achieved u and per-axis limit flags (+1: the command was cut from above,
-1: from below) are returned so integrators upstream can stop winding up,
as ArduPilot's ``limit`` flags do.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from fc_firmware.params import Param, ParamGroup

PARAMS = ParamGroup("MOT", [
    Param("MOT_B", 1.55e-5, 1e-8, 1e-2, "N s^2", "rotor thrust factor b (Table I)"),
    Param("MOT_D", 2.82e-7, 1e-10, 1e-3, "N m s^2", "rotor drag factor d (Table I)"),
    Param("MOT_OMEGA_MAX", 600.0, 10.0, 10000.0, "rad/s", "maximum rotor speed, = control 1.0"),
    Param("MOT_IDLE", 0.15, 0.0, 0.5, "", "rotor speed when armed on the ground, as a fraction of MOT_OMEGA_MAX"),
])


class MixerOutput(NamedTuple):
    omega_rad_s: tuple[float, float, float, float]
    u_achieved: tuple[float, float, float, float]   # (N, N, N, N m) after saturation
    limit: tuple[int, int, int, int]                 # per u_i: +1 cut from above, -1 from below, 0 none


def forward(omega_sq: tuple[float, float, float, float], b: float, d: float) -> tuple[float, float, float, float]:
    """Eq. (7): virtual inputs (u1, u2, u3, u4) of squared rotor speeds [rad^2/s^2]."""
    w1, w2, w3, w4 = omega_sq
    return (b * (w1 + w2 + w3 + w4), b * (w2 - w4), b * (w1 - w3), d * (w1 - w2 + w3 - w4))


def _sign(x: float) -> int:
    return 1 if x > 0.0 else -1 if x < 0.0 else 0


def mix(u1: float, u2: float, u3: float, u4: float, b: float, d: float, omega_max_rad_s: float) -> MixerOutput:
    """Rotor speeds for (u1 [N], u2 [N], u3 [N], u4 [N m]) within [0, omega_max]."""
    f_max = b * omega_max_rad_s * omega_max_rad_s
    lim2 = lim3 = lim1 = lim4 = 0
    # 1. roll/pitch spread: rotors 1/3 carry +-u3/2, rotors 2/4 carry +-u2/2
    half_span = 0.5 * max(abs(u2), abs(u3))
    if 2.0 * half_span > f_max:
        scale = f_max / (2.0 * half_span)
        lim2, lim3 = _sign(u2), _sign(u3)
        u2, u3 = u2 * scale, u3 * scale
        half_span = 0.5 * f_max
    a = (0.5 * u3, 0.5 * u2, -0.5 * u3, -0.5 * u2)
    a_min, a_max = min(a), max(a)
    # 2. collective within what roll/pitch leave
    col = 0.25 * u1
    col_lo, col_hi = -a_min, f_max - a_max
    if col > col_hi:
        col, lim1 = col_hi, 1
    elif col < col_lo:
        col, lim1 = col_lo, -1
    # 3. yaw with the remaining headroom
    c = 0.25 * u4 * b / d
    y = (c, -c, c, -c)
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
    u_ach = forward(omega_sq, b, d)
    return MixerOutput(omega, u_ach, (lim1, lim2, lim3, lim4))
