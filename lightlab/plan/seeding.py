"""One seeded generator per work unit.

A unit's generator depends only on the recipe seed, the split name and the
scene id -- never on the order in which units run -- so any shard, worker count
or resume renders identical bytes.
"""

from __future__ import annotations

import zlib

import numpy as np


def unit_rng(recipe_seed: int, split: str, scene_id: int, stream: str = "scene") -> np.random.Generator:
    """Generator for one work unit; ``stream`` separates independent uses
    (``scene`` for layout and views, ``sensor`` for noise) so adding draws to one
    never shifts the other."""
    seq = np.random.SeedSequence([int(recipe_seed) % (2**63), zlib.crc32(split.encode()),
                                  int(scene_id), zlib.crc32(stream.encode())])
    return np.random.default_rng(seq)


def draw_seed(rng: np.random.Generator) -> int:
    """A 32-bit seed for Mitsuba's sampler or the sensor-noise generator."""
    return int(rng.integers(0, 2**32 - 1, dtype=np.uint64))


def draw_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    """Uniform draw from [lo, hi]; a degenerate range returns lo without a draw
    being skipped (one draw is always consumed, so streams stay aligned)."""
    lo, hi = float(lo_hi[0]), float(lo_hi[1])
    u = float(rng.random())
    return lo + (hi - lo) * u
