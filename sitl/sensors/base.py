"""What every sensor shares: a rate (its schedule in simulation time: quadsitl.schedule), a bias that drifts,
white noise."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np

from quadsitl.compiled import stage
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


@stage
def bias_walk(bias: float, walk: float, dt: float, normal: float) -> float:
    """A bias after a random walk of dt s: a step N(0, walk²·dt) (walk in unit/s/√Hz) from one standard normal."""
    if walk > 0.0 and dt > 0.0:
        return bias + walk * math.sqrt(dt) * normal
    return bias


@stage
def reading(truth: float, bias: float, sigma: float, normal: float) -> float:
    """A measurement: the true value, the bias and white noise of σ sigma from one standard normal."""
    return truth + bias + sigma * normal


def white_sigma(density: float, rate_hz: float) -> float:
    """σ of one sample of white noise with the given density (unit/√Hz) at a sample rate."""
    return density * math.sqrt(rate_hz)


def turn_on_bias(rng: np.random.Generator | None, size: int, sigma: float) -> list[float]:
    """A bias drawn at power-on, N(0, σ²) per axis; zeros without noise."""
    return rng.normal(0.0, sigma, size).tolist() if rng is not None and sigma > 0 else [0.0] * size


class NormalBlocks:
    """Standard normal numbers from one generator, drawn `block` samples at a time, `width` numbers per sample.

    One numpy call per block instead of several per sample (they cost ~1 µs each). Every sample takes its `width`
    numbers whether or not each noise term is on, so the stream, and every reading, depends on the seed alone.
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
