"""Seeded Gaussian noise for the sensor models: one independent stream per sensor, drawn in blocks.

Stream ``k`` of a scenario's seed is numpy's ``SeedSequence(seed).spawn(...)[k]`` child (built
directly as ``SeedSequence(seed, spawn_key=(k,))``): independent of every other stream and of the
legacy truth-mode generator ``default_rng(seed)`` (:mod:`sitl_plant.truth`), so adding, removing
or reconfiguring one sensor never shifts another's noise. numpy fills a block in draw order, so
the values do not depend on the block size; a block of rows costs one numpy call per
:data:`BLOCK_ROWS` samples instead of one per sample. Pure (no I/O, no clocks).
"""
from __future__ import annotations

import numpy as np

BLOCK_ROWS = 1000

#: the stream of each sensor model (never renumber: a stream's values follow its number)
GYRO_STREAM, ACCEL_STREAM, MAG_STREAM, BARO_STREAM, GPS_STREAM = range(5)


def stream_rng(seed: int, stream: int) -> np.random.Generator:
    """The generator of noise stream ``stream`` of scenario seed ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream,)))


class NormalRows:
    """Rows of ``width`` independent standard normal draws, one row per :meth:`next`."""

    def __init__(self, rng: np.random.Generator, width: int, block_rows: int = BLOCK_ROWS) -> None:
        self.rng = rng
        self.width = width
        self.block_rows = block_rows
        self._rows: list[list[float]] = []
        self._i = 0

    def draws(self, n: int) -> list[float]:
        """``n`` standard normal draws taken from the stream now (e.g. a turn-on bias, before any row)."""
        return self.rng.standard_normal(n).tolist()

    def next(self) -> list[float]:
        i = self._i
        if i == len(self._rows):
            self._rows = self.rng.standard_normal((self.block_rows, self.width)).tolist()
            i = 0
        self._i = i + 1
        return self._rows[i]
