"""What every sensor shares: a rate (its schedule in simulation time: quadsitl.schedule) and a bias that drifts."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from quadsitl.errors import UserError


def config_from_table(cls, table: dict, where: str):
    """Build a sensor config dataclass from an airframe [sensors.x] table, rejecting unknown keys."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise UserError(f"{where}.{unknown[0]}: unknown key (known: {', '.join(sorted(known))})")
    for key, value in table.items():
        if value < 0:
            raise UserError(f"{where}.{key}: must be ≥ 0, got {value:g}")
    config = cls(**table)
    if config.rate_Hz <= 0:
        raise UserError(f"{where}.rate_Hz: must be > 0, got {config.rate_Hz:g}")
    return config


class NormalBlocks:
    """Standard normal numbers from one generator, drawn `block` samples at a time, `width` numbers per sample.

    One numpy call per block instead of several per sample (they cost ~1 µs each at 250 Hz). Every sample takes its
    `width` numbers whether or not each noise term is on, so the stream, and every reading, depends on the seed alone.
    """

    def __init__(self, rng: np.random.Generator, width: int, block: int = 256):
        self.rng, self.width, self.block = rng, width, block
        self._rows: list[list[float]] = []
        self._next = 0

    def next(self) -> list[float]:
        """The next sample's `width` standard normal numbers (Python floats)."""
        if self._next == len(self._rows):
            self._rows = self.rng.standard_normal((self.block, self.width)).tolist()
            self._next = 0
        row = self._rows[self._next]
        self._next += 1
        return row


def normal_blocks(rng: np.random.Generator | None, width: int) -> NormalBlocks | None:
    """A sensor's noise source; None when the sensor is noise-free."""
    return NormalBlocks(rng, width) if rng is not None else None


@dataclass
class DriftingBias:
    """A bias with a turn-on offset and a random walk, per axis, in the sensor's unit."""

    value: list[float]
    walk: float  # unit/s/√Hz

    @classmethod
    def draw(cls, rng: np.random.Generator | None, size: int, turn_on: float, walk: float) -> "DriftingBias":
        start = rng.normal(0.0, turn_on, size).tolist() if rng is not None and turn_on > 0 else [0.0] * size
        return cls(start, walk if rng is not None else 0.0)

    def step(self, normals: list[float], dt: float) -> list[float]:
        """Walk for dt seconds, N(0, walk²·dt) per axis from one standard normal each; returns the bias."""
        if self.walk > 0 and dt > 0:
            k = self.walk * math.sqrt(dt)
            self.value = [v + k * n for v, n in zip(self.value, normals)]
        return self.value


def white_sigma(density: float, rate_hz: float) -> float:
    """σ of one sample of white noise with the given density (unit/√Hz) at a sample rate."""
    return density * math.sqrt(rate_hz)
