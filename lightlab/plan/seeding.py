"""Every seed lightlab derives, in one place.

A unit's generator depends only on the recipe seed, the split name and the scene id --
never on the order in which units run -- so any shard, worker count or resume renders
identical bytes. Everything else is derived from seeds the plan already holds (a view's
render and noise seeds, the recipe seed, a model unit's training seed), each with its own
fixed salt, so adding draws to one stream never shifts another. The salts are part of the
output bytes: changing one changes every dataset or model that uses it.
"""

from __future__ import annotations

import zlib

import numpy as np

# The scene stream of a work unit: layout, lights and views.
_SCENE_STREAM = zlib.crc32(b"scene")
# Salt of the probe's sampler seed (a prime, so it never coincides with an im_id).
_PROBE_SALT = 7919
# Salt of the probe's extra rounds (ASCII "PRND").
_PROBE_ROUND_SALT = 0x5052_4E44
# Salt of the sensor's fixed pattern (PRNU): ASCII "PRNU".
_PRNU_SALT = 0x5052_4E55
# Numpy/torch sub-stream of a model unit's seed for the refiner phase.
REFINER_STREAM = 0x5EF
# Multiplier that spreads (scene_id, im_id) over a per-image seed (a prime > any im_id).
_IMAGE_STRIDE = 1000003


def unit_rng(recipe_seed: int, split: str, scene_id: int) -> np.random.Generator:
    """Generator of one work unit (scene ``scene_id`` of ``split``): layout, lights, views."""
    seq = np.random.SeedSequence([int(recipe_seed) % (2**63), zlib.crc32(split.encode()),
                                  int(scene_id), _SCENE_STREAM])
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


def probe_seed(render_seed: int, im_id: int) -> int:
    """The calibration probe's sampler seed (< 2**32) for a view, independent of its render seed."""
    return int(np.random.SeedSequence([render_seed, im_id, _PROBE_SALT]).generate_state(1)[0])


def scene_probe_seed(recipe_seed: int, split: str, scene_id: int) -> int:
    """The calibration probe's sampler seed (< 2**32) for a whole scene (``probe.normal: up``:
    one probe serves every view), from the recipe seed and the unit (split, scene id) alone."""
    return int(np.random.SeedSequence([int(recipe_seed) % (2**63), zlib.crc32(split.encode()), int(scene_id),
                                       _PROBE_SALT]).generate_state(1)[0])


def probe_round_seed(probe_seed_value: int, round_index: int) -> int:
    """Sampler seed (< 2**32) of the probe's render number ``round_index`` of a view (or scene);
    round 0 uses the probe seed itself, so extra rounds never change it."""
    if int(round_index) == 0:
        return int(probe_seed_value)
    return int(np.random.SeedSequence([int(probe_seed_value), int(round_index), _PROBE_ROUND_SALT]
                                      ).generate_state(1)[0])


def level_noise_rng(noise_seed: int, level_index: int) -> np.random.Generator:
    """Sensor-noise generator of one view at light level number ``level_index``."""
    return np.random.default_rng(np.random.SeedSequence([noise_seed, level_index]))


def prnu_rng(recipe_seed: int) -> np.random.Generator:
    """Generator of the sensor's fixed PRNU pattern: one camera per dataset (recipe seed)."""
    return np.random.default_rng(np.random.SeedSequence([recipe_seed % (2**63), _PRNU_SALT]))


def refiner_seed_sequence(train_seed: int) -> np.random.SeedSequence:
    """The refiner phase's own stream of a model unit's training seed."""
    return np.random.SeedSequence([train_seed, REFINER_STREAM])


def image_rng(scene_id: int, im_id: int) -> np.random.Generator:
    """A generator fixed per image (e.g. the RGB-D model's point sample at prediction)."""
    return np.random.default_rng(_IMAGE_STRIDE * scene_id + im_id)


_TARGET_IMAGE_STRIDE = 1009


def target_rng(scene_id: int, im_id: int, obj_id: int) -> np.random.Generator:
    """A generator fixed per (image, object) target (the RGB-D model's point sample of one
    object crop at prediction), whatever else is predicted."""
    return np.random.default_rng(_IMAGE_STRIDE * scene_id + _TARGET_IMAGE_STRIDE * im_id + obj_id)


# Salt of the trivial floor's yaw draws (ASCII "FLOR").
_FLOOR_SALT = 0x464C_4F52


def floor_rng(floor_seed: int, draw: int) -> np.random.Generator:
    """Generator of draw number ``draw`` of the evaluator's trivial floor (a random yaw per
    target, :mod:`lightlab.eval.floor`): the same yaws at every level of a dataset."""
    return np.random.default_rng(np.random.SeedSequence([int(floor_seed), int(draw), _FLOOR_SALT]))
