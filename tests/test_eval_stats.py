"""Bootstrap, McNemar, Holm, Cochran's Q and the robustness summaries."""

import math

import numpy as np
import pytest
from scipy import stats as sps

from lightlab.eval import stats as S


def test_mcnemar_exact_matches_binomtest():
    # b = 7 (ref success, other failure), c = 2
    ref = np.array([1] * 7 + [0] * 2 + [1] * 5 + [0] * 4, bool)
    oth = np.array([0] * 7 + [1] * 2 + [1] * 5 + [0] * 4, bool)
    r = S.mcnemar(ref, oth)
    assert (r["b"], r["c"], r["test"]) == (7, 2, "exact")
    assert r["p"] == pytest.approx(sps.binomtest(2, 9, 0.5).pvalue)
    assert r["p"] == pytest.approx(2 * (1 + 9 + 36) / 512)  # 2 * P(X <= 2), X ~ Bin(9, 1/2)


def test_mcnemar_chi2_with_continuity():
    ref = np.array([1] * 30 + [0] * 10, bool)
    oth = ~ref
    r = S.mcnemar(ref, oth)
    assert r["test"] == "chi2_cc"
    assert r["chi2"] == pytest.approx(19 ** 2 / 40)
    assert r["p"] == pytest.approx(sps.chi2.sf(9.025, 1))
    assert S.mcnemar(ref, ref)["p"] == 1.0


def test_holm_known_example():
    adj = S.holm([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(adj, [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(S.holm([0.5, 0.9]), [1.0, 1.0])


def test_cochran_q_hand_example():
    x = np.array([[1, 1, 0], [1, 0, 0], [1, 1, 1], [0, 0, 0], [1, 1, 0]])
    r = S.cochran_q(x)
    assert r["q"] == pytest.approx(28 / 6)
    assert r["df"] == 2
    assert r["p"] == pytest.approx(math.exp(-28 / 12))  # chi2_2 survival = exp(-q/2)


def test_bootstrap_weights_rows_sum_to_clusters():
    w = S.bootstrap_weights(7, 50, np.random.default_rng(0))
    assert w.shape == (50, 7)
    assert (w.sum(axis=1) == 7).all()


def test_bootstrap_ci_coverage_simulated():
    """Clustered Bernoulli data: the 95% scene-bootstrap CI covers the true mean ~95% of the time."""
    rng = np.random.default_rng(12345)
    n_sim, n_scene, per_scene, B = 200, 40, 8, 400
    a, b = 2.0, 3.0
    true = a / (a + b)
    covered = 0
    for _ in range(n_sim):
        p = rng.beta(a, b, size=n_scene)
        vals = (rng.random((n_scene, per_scene)) < p[:, None]).astype(float).ravel()
        clusters = np.repeat(np.arange(n_scene), per_scene)
        _, lo, hi = S.bootstrap_mean_ci(vals, clusters, B, rng)
        covered += lo <= true <= hi
    assert 0.88 <= covered / n_sim <= 0.99


def test_paired_bootstrap_same_indices():
    rng = np.random.default_rng(0)
    v = rng.random(60)
    cl = np.repeat(np.arange(12), 5)
    d, lo, hi = S.paired_bootstrap_diff_ci(v, v, cl, 300, rng)
    assert d == lo == hi == 0.0
    d, lo, hi = S.paired_bootstrap_diff_ci(v + 0.1, v, cl, 300, rng)
    assert d == pytest.approx(0.1) and lo == pytest.approx(0.1) and hi == pytest.approx(0.1)


def test_bootstrap_means_is_cluster_weighted():
    vals = np.array([1.0, 1.0, 0.0])   # scene 0 has two units, scene 1 one unit
    cidx = np.array([0, 0, 1])
    w = np.array([[2, 0], [0, 2], [1, 1]])
    np.testing.assert_allclose(S.bootstrap_means(vals, cidx, w)[:, 0], [1.0, 0.0, 2 / 3])


def test_bootstrap_median_statistic():
    vals = np.array([1.0, 2.0, 10.0, 20.0])
    cidx = np.array([0, 0, 1, 1])
    w = np.array([[2, 0], [0, 2]])
    np.testing.assert_allclose(S.bootstrap_statistic(vals, cidx, w, np.median), [1.5, 15.0])


def test_hierarchical_bootstrap():
    rng = np.random.default_rng(2)
    per_seed = [(np.full(20, 0.2), np.repeat(np.arange(5), 4)), (np.full(20, 0.6), np.repeat(np.arange(5), 4))]
    pt, lo, hi = S.hierarchical_bootstrap_mean(per_seed, 500, rng)
    assert pt == pytest.approx(0.4)
    # Only the seed draw varies: replicates are 0.2, 0.4 or 0.6.
    assert lo == pytest.approx(0.2) and hi == pytest.approx(0.6)


def test_summaries_hand_values():
    A = np.array([0.2, 0.6, 0.8, 0.7, 0.4])
    ev = np.log2(0.4 * np.array([10, 100, 1000, 1e4, 1e5]))
    s = S.robustness_summaries(A, ev, 2)
    assert s["aurc"] == pytest.approx((0.1 + 0.6 + 0.8 + 0.7 + 0.2) / 4)
    assert s["raurc"] == pytest.approx(0.75)
    assert s["mRR"] == pytest.approx((0.25 + 0.75 + 0.875 + 0.5) / 4)
    assert s["mRR_dark"] == pytest.approx(0.5)
    assert s["mRR_bright"] == pytest.approx(0.6875)
    assert s["A_min"] == 0.2 and s["argmin"] == 0
    np.testing.assert_allclose(s["D"], 1 - A / 0.8)
    ur = S.useful_range_stops(A, ev, 2)
    assert ur["stops"] == pytest.approx(1.2 * math.log2(10))
    assert not ur["truncated_low"] and not ur["truncated_high"]
    # Vectorised over replicates.
    s2 = S.robustness_summaries(np.stack([A, A]), ev, 2)
    np.testing.assert_allclose(s2["aurc"], [0.6, 0.6])


def test_ce_and_relce():
    assert S.corruption_error([0.5, 0.5], [0.0, 0.5]) == pytest.approx(1 / 1.5)
    assert S.corruption_error([0.5, 0.5], [1.0, 1.0]) is None
    assert S.relative_corruption_error([0.5, 0.9, 0.7], [0.8, 0.8, 0.8], 1) is None
    assert S.relative_corruption_error([0.5, 0.9, 0.7], [0.2, 0.8, 0.6], 1) == pytest.approx(0.6 / 0.8)


def test_wilcoxon_signed_rank_against_scipy_and_missing_pairs():
    import scipy.stats as sps

    from lightlab.eval.stats import wilcoxon_signed_rank

    ref = np.array([10.0, 12.0, 9.0, 15.0, 11.0, 13.0, np.inf, 8.0])
    other = np.array([12.5, 12.0, 13.0, 19.0, 10.0, 18.0, 5.0, 14.0])
    out = wilcoxon_signed_rank(ref, other)
    d = np.array([2.5, 4.0, 4.0, -1.0, 5.0, 6.0])  # inf pair and the zero difference dropped
    assert out["n"] == 6
    assert out["p"] == pytest.approx(sps.wilcoxon(d).pvalue)
    assert out["median_diff"] == pytest.approx(4.0)
    assert wilcoxon_signed_rank([1.0, 2.0], [1.0, 2.0])["p"] == 1.0
