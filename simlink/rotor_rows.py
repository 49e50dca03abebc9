"""Sparse rows over the rotors: the effectiveness rows of an airframe, summed without 0 * x terms.

Plant (``sitl_plant.model``: the virtual inputs of the rotor speeds) and firmware
(``fc_firmware.control.mixer``: the allocation and its forward model) sum the same kind of row;
skipping the zero coefficients keeps the '+' frame's floating-point operations those of the
paper's eq. (7) (no ``0 * x`` terms, which could flip the sign of a zero).
"""
from __future__ import annotations

from typing import Sequence

Terms = tuple[tuple[int, float], ...]


def terms(coefs: Sequence[float]) -> Terms:
    """The nonzero coefficients of a row, with their rotor index."""
    return tuple((i, c) for i, c in enumerate(coefs) if c != 0.0)


def row_sum(t: Terms, w: Sequence[float]) -> float:
    """sum(c_i w_i) over the row's terms, in rotor order."""
    if not t:
        return 0.0
    i, c = t[0]
    acc = c * w[i]
    for i, c in t[1:]:
        acc = acc + c * w[i]
    return acc
