"""Seed x scene bootstrap for studies that train every variant with several seeds.

Every seed's model is scored on the same test scenes, so seeds and scenes are *crossed*
factors: a replicate draws the seeds with replacement and, independently, the scenes with
replacement (one scene draw shared by every seed, variant and level, so differences are
paired), and takes the mean over the drawn seeds of each seed's scene-resampled metric. Its
spread contains both the training-seed variance and the test-set sampling variance, which a
t-interval over seeds (the test set held fixed) leaves out.

Power: with ``se`` the bootstrap standard error of a paired difference, the minimum
detectable effect at two-sided level ``alpha`` and power ``power`` is
``(z_{1-alpha/2} + z_power) * se``; the seeds needed for a wanted MDE follow from
``se^2 ~ sd_seed^2 / n_seeds + se_test^2`` (``se_test``: the test-set part, which more seeds
do not shrink).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

from lightlab.eval import stats as S


@dataclass(frozen=True)
class CrossedDraws:
    """One set of resampling draws, shared by every quantity of a study family.

    ``scene_weights`` (B, C): how often each scene cluster is drawn (``stats.bootstrap_weights``);
    ``seed_draws`` (B, n_seeds): indices of the drawn seeds; ``cluster_idx`` (U,): each target's
    scene cluster."""

    scene_weights: np.ndarray
    seed_draws: np.ndarray
    cluster_idx: np.ndarray

    @property
    def n_boot(self) -> int:
        return int(self.scene_weights.shape[0])


def crossed_draws(scene_ids: np.ndarray, n_seeds: int, n_boot: int, rng: np.random.Generator) -> CrossedDraws:
    """Draw ``n_boot`` scene resamples and seed resamples from ``rng`` (scenes first)."""
    labels, cidx = S.cluster_index(scene_ids)
    weights = S.bootstrap_weights(len(labels), n_boot, rng)
    seeds = rng.integers(0, n_seeds, size=(n_boot, n_seeds))
    return CrossedDraws(weights, seeds, cidx)


def per_seed_scene_replicates(values: np.ndarray, draws: CrossedDraws, kind: str) -> np.ndarray:
    """(B, n_seeds) scene-resampled metric of each seed. ``values`` (n_seeds, U) per-target
    values; ``kind`` ``median`` takes the (lower) weighted median, anything else the pooled mean."""
    v = np.atleast_2d(np.asarray(values, dtype=np.float64))
    if kind == "median":
        return np.stack([S.bootstrap_weighted_medians(row, draws.cluster_idx, draws.scene_weights) for row in v],
                        axis=1)
    return S.bootstrap_means(v, draws.cluster_idx, draws.scene_weights)


def per_seed_point_values(values: np.ndarray, draws: CrossedDraws, kind: str) -> np.ndarray:
    """(n_seeds,) each seed's metric on the full test set, by the same estimator as the
    replicates (the lower median for ``median``), so a point value lies inside its interval."""
    ones = CrossedDraws(np.ones((1, draws.scene_weights.shape[1]), dtype=np.int64), draws.seed_draws[:1],
                        draws.cluster_idx)
    return per_seed_scene_replicates(values, ones, kind)[0]


def seed_mean_replicates(per_seed_reps: np.ndarray, draws: CrossedDraws) -> np.ndarray:
    """(B,) mean over each replicate's drawn seeds of ``per_seed_reps`` (B, n_seeds)."""
    rows = np.arange(per_seed_reps.shape[0])[:, None]
    return per_seed_reps[rows, draws.seed_draws].mean(axis=1)


def bootstrap_p(replicates: np.ndarray) -> float:
    """Two-sided bootstrap p-value of ``replicates`` against 0:
    ``min(1, 2 min(P(d <= 0), P(d >= 0)))`` with the (count + 1) / (B + 1) correction; 1 when
    every replicate is exactly 0 (no difference anywhere)."""
    d = np.asarray(replicates, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return math.nan
    if np.all(d == 0):
        return 1.0
    tail = min(np.count_nonzero(d <= 0), np.count_nonzero(d >= 0))
    return float(min(1.0, 2.0 * (tail + 1) / (d.size + 1)))


def mde(se: float, alpha: float, power: float) -> float:
    """Minimum detectable effect ``(z_{1-alpha/2} + z_power) * se`` (two-sided test, same unit as ``se``)."""
    return float((sps.norm.ppf(1 - alpha / 2) + sps.norm.ppf(power)) * se)


def seeds_for_mde(sd_seed: float, se_test: float, target: float, alpha: float, power: float) -> int | None:
    """Seeds needed so that ``mde(sqrt(sd_seed^2 / n + se_test^2)) <= target``; ``None`` when the
    test-set part alone exceeds the target (more test scenes are needed, not more seeds)."""
    budget = (target / (sps.norm.ppf(1 - alpha / 2) + sps.norm.ppf(power))) ** 2 - se_test ** 2
    if budget <= 0:
        return None
    return max(2, int(math.ceil(sd_seed ** 2 / budget)))


def summarise(point: float, replicates: np.ndarray, alpha: float) -> dict:
    """Point value, percentile ``1 - alpha`` interval, bootstrap SE and p-value of replicates."""
    lo, hi = S.percentile_ci(replicates, alpha)
    finite = np.asarray(replicates, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    return {"value": _finite(point), "ci_low": _finite(lo), "ci_high": _finite(hi),
            "se": _finite(np.std(finite, ddof=1)) if finite.size > 1 else None, "p": _finite(bootstrap_p(replicates))}


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None
