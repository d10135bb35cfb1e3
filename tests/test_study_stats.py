"""The study's statistics: crossed seed x scene bootstrap, p-values, power, pre-registered
comparisons, and the detection diagnostic. Synthetic per-target values with known structure;
floats compared with stated tolerances."""

from __future__ import annotations

import numpy as np
import pytest

from lightlab.bop.results import Results, ResultsName
from lightlab.eval import hierarchical as H
from lightlab.eval.api import Scores
from lightlab.eval.detection import box_iou, detection_errors, projected_box
from lightlab.models.study_stats import family_statistics, power_analysis, preregistered

N_SCENES, PER_SCENE = 40, 8


def _scene_ids():
    return np.repeat(np.arange(N_SCENES), PER_SCENE)


def test_weighted_median_point_matches_numpy_for_odd_counts():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(3, 41 * 1))
    draws = H.crossed_draws(np.arange(41), 3, 10, rng)
    got = H.per_seed_point_values(v, draws, "median")
    assert np.allclose(got, np.median(v, axis=1), atol=0)
    assert np.allclose(H.per_seed_point_values(v, draws, "mean"), v.mean(axis=1), atol=1e-12)


def test_crossed_bootstrap_contains_seed_variance():
    """Seeds differ by a large offset and scenes barely: the crossed interval is wide, the
    seeds-fixed one narrow; with identical seeds both agree (only test-set variance is left)."""
    rng = np.random.default_rng(1)
    n_seeds = 5
    scene_effect = np.repeat(rng.normal(0, 0.01, N_SCENES), PER_SCENE)
    offsets = np.array([-0.2, -0.1, 0.0, 0.1, 0.2])
    vals = 0.5 + offsets[:, None] + scene_effect[None, :]
    draws = H.crossed_draws(_scene_ids(), n_seeds, 2000, np.random.default_rng(2))
    fixed = H.CrossedDraws(draws.scene_weights, np.tile(np.arange(n_seeds), (2000, 1)), draws.cluster_idx)
    ps = H.per_seed_scene_replicates(vals, draws, "mean")
    crossed = H.seed_mean_replicates(ps, draws)
    held = H.seed_mean_replicates(ps, fixed)
    # the SE of a mean of 5 draws from {-0.2..0.2} is sd(offsets, ddof=0) / sqrt(5) = 0.0632
    assert np.std(crossed) == pytest.approx(np.std(offsets) / np.sqrt(n_seeds), rel=0.1)
    assert np.std(held) < 0.01 < 0.05 < np.std(crossed)
    same = np.tile(vals[2], (n_seeds, 1))
    ps2 = H.per_seed_scene_replicates(same, draws, "mean")
    assert np.allclose(H.seed_mean_replicates(ps2, draws), H.seed_mean_replicates(ps2, fixed), atol=1e-12)


def test_bootstrap_p_and_mde():
    rng = np.random.default_rng(3)
    assert H.bootstrap_p(np.zeros(100)) == 1.0
    assert H.bootstrap_p(rng.normal(0.0, 1.0, 4000)) > 0.5
    assert H.bootstrap_p(rng.normal(5.0, 1.0, 4000)) < 0.002
    # (z_0.975 + z_0.8) = 1.95996 + 0.84162 = 2.80158
    assert H.mde(0.01, 0.05, 0.8) == pytest.approx(0.0280158, abs=1e-6)
    # se_test 0.004, sd_seed 0.02, target 0.02: (0.02 / 2.80158)^2 - 0.004^2 = 3.496e-5 -> n >= 11.44
    assert H.seeds_for_mde(0.02, 0.004, 0.02, 0.05, 0.8) == 12
    assert H.seeds_for_mde(0.02, 0.01, 0.02, 0.05, 0.8) is None  # the test set alone is too noisy


def test_power_analysis_reports_the_scene_factor_when_seeds_cannot_help():
    d_seed = np.array([0.01, 0.02, 0.0, 0.015, 0.005])
    fixed = np.random.default_rng(4).normal(0, 0.01, 2000)
    res = power_analysis(d_seed, fixed, 0.012, 0.05, 0.8, 0.02)
    assert res["seeds_needed"] is None and res["test_scenes_factor_needed"] > 1
    assert res["mde"] == pytest.approx(2.80158 * 0.012, abs=1e-4)
    assert power_analysis(np.zeros(5), np.zeros(100), 0.0, 0.05, 0.8, 0.02)["degenerate"]


def _scores(effects: dict[str, float], n_seeds: int, rng) -> tuple[Scores, dict]:
    """Binary per-target successes; level L3 at rate 0.5 + effect, L1 at 0.3 + effect / 2."""
    units = {"scene_id": _scene_ids()}
    values, methods = {}, {}
    for att, eff in effects.items():
        methods[att] = []
        for s in range(n_seeds):
            name = f"x{att}s{s}"
            methods[att].append(name)
            values[name] = {sp: {"ad_0.1d": (rng.random(len(units["scene_id"])) < p).astype(float)}
                            for sp, p in (("test_L1", 0.3 + eff / 2), ("test_L3", 0.5 + eff))}
    return Scores({}, units, values, {}), methods


def test_family_statistics_and_preregistered_holm():
    rng = np.random.default_rng(5)
    scores, methods = _scores({"none": 0.0, "eca": 0.25, "simam": 0.0}, 5, rng)
    st = family_statistics(scores, methods, [("L1", "test_L1"), ("L3", "test_L3")], "L3", ["L1"], ["ad_0.1d"],
                           1000, 0, 0.05)
    eca = st["variants"]["eca"]["levels"]["L3"]["ad_0.1d"]["diff_vs_baseline"]
    assert eca["value"] == pytest.approx(0.25, abs=0.05) and eca["ci_low"] > 0.1
    assert eca["ci_low"] <= eca["value"] <= eca["ci_high"]
    assert len(eca["per_seed"]) == 5 and eca["sd_seed"] > 0 and eca["se_test"] > 0
    # drop L3 -> L1 of eca is -0.325 vs the baseline's -0.2: the difference of drops is about -0.125
    dd = st["variants"]["eca"]["drops"]["L3->L1"]["ad_0.1d"]["diff_vs_baseline"]
    assert dd["value"] == pytest.approx(-0.125, abs=0.06)
    pre = preregistered({"x": st}, "ad_0.1d", "L3", ["L1"], 0.05, 0.8, 0.02)
    assert pre["n_comparisons"] == 4
    by = {(c["attention"], c["contrast"]): c for c in pre["comparisons"]}
    assert by[("eca", "L3")]["significant"] and not by[("simam", "L3")]["significant"]
    assert all(c["p_holm"] >= c["p"] for c in pre["comparisons"])
    assert by[("eca", "L3")]["power"]["mde"] > 0
    lo, hi = by[("simam", "L3")]["ci_low_adjusted"], by[("simam", "L3")]["ci_high_adjusted"]
    assert lo <= by[("simam", "L3")]["ci_low"] and hi >= by[("simam", "L3")]["ci_high"]  # adjusted is wider


def test_detection_errors_perfect_shifted_and_missed():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pts = np.array([[x, y, z] for x in (-50, 50) for y in (-50, 50) for z in (-50, 50)], float)
    R = np.eye(3)
    t = np.array([0.0, 0.0, 1000.0])
    units = {"scene_id": np.array([1, 1, 2]), "im_id": np.array([0, 0, 0]), "obj_id": np.array([1, 2, 1]),
             "R": np.stack([R] * 3), "t": np.stack([t] * 3), "K": np.stack([K] * 3)}
    shift = np.array([50.0, 0.0, 0.0])  # half a box width at the front face
    res = Results(path=None, name=ResultsName("m", "lightlab", "test", "L3"), scene_id=np.array([1, 1, 9]),
                  im_id=np.array([0, 0, 0]), obj_id=np.array([1, 2, 1]), score=np.array([1.0, 0.5, 1.0]),
                  R=np.stack([R] * 3), t_mm=np.stack([t, t + shift, t]), time_s=np.full(3, -1.0), line=np.arange(3))
    d = detection_errors(units, res, {1: pts, 2: pts})
    assert d["centre_px"][0] == pytest.approx(0, abs=1e-9) and d["box_iou"][0] == pytest.approx(1.0)
    gt_box = projected_box(pts, R, t, K)
    est_box = projected_box(pts, R, t + shift, K)
    assert d["box_iou"][1] == pytest.approx(box_iou(gt_box, est_box)) and 0.2 < d["box_iou"][1] < 0.5
    assert d["centre_px"][1] == pytest.approx((0 + 100 / 950 * 500) / 2, abs=1e-9)  # the near face sets the box
    assert d["centre_px"][2] == np.inf and d["box_iou"][2] == 0.0  # its estimate names another scene
    assert projected_box(pts, R, np.array([0.0, 0.0, 10.0]), K) is None  # points behind the camera
