"""The evaluator's fast paths (issue 15) against the pre-issue-15 code kept in
:mod:`lightlab.testing.reference_metrics`: same errors to 1e-9 on random poses, near and gross."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lightlab.eval import metrics as M
from lightlab.eval import stats as S
from lightlab.eval.matching import ModelData, pair_errors
from lightlab.testing import reference_metrics as REF
from lightlab.testing.eval_data import make_mesh

K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
TOL_MM_PX = 1e-9

CYLINDER_SYM = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
# A continuous axis off the origin combined with a discrete flip: composed transforms with offsets.
MIXED_SYM = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [2.0, -1.0, 0.0]}],
             "symmetries_discrete": [np.diag([1.0, -1.0, -1.0, 1.0]).reshape(16).tolist()]}
BOX_FLIPS = {"symmetries_discrete": [np.diag([-1.0, -1.0, 1.0, 1.0]).reshape(16).tolist(),
                                     np.diag([1.0, -1.0, -1.0, 1.0]).reshape(16).tolist(),
                                     np.diag([-1.0, 1.0, -1.0, 1.0]).reshape(16).tolist()]}


def random_pairs(rng, n, rot_sigma_rad, trans_sigma_mm, gross_frac=0.2):
    """n GT poses 0.5-1.5 m in front of the camera and estimates near them; ``gross_frac`` of the
    estimates get an arbitrary rotation and a translation off by up to 300 mm."""
    R_g = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    t_g = np.column_stack([rng.uniform(-150, 150, n), rng.uniform(-100, 100, n), rng.uniform(500, 1500, n)])
    R_e = Rotation.from_rotvec(rng.normal(size=(n, 3)) * rot_sigma_rad).as_matrix() @ R_g
    t_e = t_g + rng.normal(size=(n, 3)) * trans_sigma_mm
    gross = rng.random(n) < gross_frac
    R_e[gross] = Rotation.random(int(gross.sum()), random_state=rng.integers(1 << 31)).as_matrix()
    t_e[gross] += rng.uniform(-300, 300, (int(gross.sum()), 3))
    return R_e, t_e, R_g, t_g


def model(kind, sym, detail=3):
    pts = np.asarray(make_mesh(kind, detail=detail).vertices, dtype=np.float64)
    S_R, S_t = M.symmetry_transforms(sym, 0.01)
    return ModelData(pts_mm=pts, hull_mm=M.hull_points(pts), tree=M.ModelTree(pts), diameter_mm=100.0,
                     symmetric=M.is_symmetric(sym), S_R=S_R, S_t=S_t)


@pytest.mark.parametrize("kind, sym", [("cylinder", CYLINDER_SYM), ("cylinder", MIXED_SYM), ("box", BOX_FLIPS)])
@pytest.mark.parametrize("rot_sigma_rad, trans_sigma_mm", [(0.05, 5.0), (0.5, 40.0)])
def test_mssd_mspd_staged_bounds_equal_reference(kind, sym, rot_sigma_rad, trans_sigma_mm):
    rng = np.random.default_rng(11)
    md = model(kind, sym)
    n = 120
    R_e, t_e, R_g, t_g = random_pairs(rng, n, rot_sigma_rad, trans_sigma_mm)
    Kb = np.broadcast_to(K, (n, 3, 3))
    new = M.mssd_mm(R_e, t_e, R_g, t_g, md.hull_mm, md.S_R, md.S_t, pts_are_hull=True)
    old = REF.mssd_mm_reference(R_e, t_e, R_g, t_g, md.hull_mm, md.S_R, md.S_t, pts_are_hull=True)
    np.testing.assert_allclose(new, old, rtol=0, atol=TOL_MM_PX)
    new = M.mspd_px(R_e, t_e, R_g, t_g, md.pts_mm, Kb, md.S_R, md.S_t)
    old = REF.mspd_px_reference(R_e, t_e, R_g, t_g, md.pts_mm, Kb, md.S_R, md.S_t)
    np.testing.assert_allclose(new, old, rtol=0, atol=TOL_MM_PX)


def test_staged_bounds_equal_brute_force_on_every_symmetry():
    """Against the definition itself: every symmetry on every point, then min of max."""
    rng = np.random.default_rng(5)
    md = model("cylinder", MIXED_SYM, detail=2)
    n = 8
    R_e, t_e, R_g, t_g = random_pairs(rng, n, 0.3, 20.0)
    mssd = M.mssd_mm(R_e, t_e, R_g, t_g, md.pts_mm, md.S_R, md.S_t)
    mspd = M.mspd_px(R_e, t_e, R_g, t_g, md.pts_mm, K, md.S_R, md.S_t)
    for i in range(n):
        E = md.pts_mm @ R_e[i].T + t_e[i]
        G = (md.pts_mm @ np.swapaxes(md.S_R, 1, 2) + md.S_t[:, None]) @ R_g[i].T + t_g[i]  # (S, N, 3)
        assert mssd[i] == pytest.approx(np.linalg.norm(G - E, axis=2).max(axis=1).min(), rel=1e-12)
        pe = E @ K.T
        pg = G @ K.T
        d2 = pg[..., :2] / pg[..., 2:] - pe[:, :2] / pe[:, 2:]
        assert mspd[i] == pytest.approx(np.linalg.norm(d2, axis=2).max(axis=1).min(), rel=1e-12)


def test_fused_passes_equal_the_separate_metrics():
    rng = np.random.default_rng(3)
    pts = np.asarray(make_mesh("sphere", detail=3).vertices, dtype=np.float64)
    n = 50
    R_e, t_e, R_g, t_g = random_pairs(rng, n, 0.1, 10.0)
    add, mssd = M.add_mssd_nosym_mm(R_e, t_e, R_g, t_g, pts)
    np.testing.assert_allclose(add, M.add_mm(R_e, t_e, R_g, t_g, pts), rtol=0, atol=TOL_MM_PX)
    I_R, I_t = np.eye(3)[None], np.zeros((1, 3))
    np.testing.assert_allclose(mssd, REF.mssd_mm_reference(R_e, t_e, R_g, t_g, pts, I_R, I_t), rtol=0, atol=TOL_MM_PX)
    prj, mspd = M.prj_mspd_nosym_px(R_e, t_e, R_g, t_g, pts, K)
    np.testing.assert_allclose(prj, M.prj_px(R_e, t_e, R_g, t_g, pts, K), rtol=0, atol=TOL_MM_PX)
    np.testing.assert_allclose(mspd, REF.mspd_px_reference(R_e, t_e, R_g, t_g, pts, K, I_R, I_t), rtol=0,
                               atol=TOL_MM_PX)


def test_adds_tree_shape_does_not_change_the_distances():
    rng = np.random.default_rng(9)
    pts = np.asarray(make_mesh("box", detail=3).vertices, dtype=np.float64)
    R_e, t_e, R_g, t_g = random_pairs(rng, 60, 0.1, 10.0)
    new = M.adds_mm(R_e, t_e, R_g, t_g, pts, M.ModelTree(pts))
    old = M.adds_mm(R_e, t_e, R_g, t_g, pts, REF.reference_tree(pts))
    np.testing.assert_allclose(new, old, rtol=0, atol=TOL_MM_PX)


def test_pair_errors_equal_reference_for_every_error_type():
    """The whole per-pair computation the evaluator runs, objects with and without symmetries
    mixed, against the pre-issue-15 pair_errors; and the timings cover every metric."""
    rng = np.random.default_rng(21)
    models = {1: model("box", {}), 2: model("cylinder", CYLINDER_SYM), 3: model("sphere", {}),
              4: model("box", BOX_FLIPS)}
    n = 240
    R_e, t_e, R_g, t_g = random_pairs(rng, n, 0.1, 10.0)
    obj = rng.integers(1, 5, n)
    Kb = np.broadcast_to(K, (n, 3, 3)).copy()
    width = rng.choice([128.0, 640.0], n)
    timings: dict[str, float] = {}
    new = pair_errors(models, obj, R_e, t_e, R_g, t_g, Kb, width, timings_s=timings)
    old = REF.pair_errors_reference(models, obj, R_e, t_e, R_g, t_g, Kb, width)
    assert set(new) == set(old) | {"re_sym"}  # the symmetry-aware rotation error is new (issue 12)
    for name in old:
        np.testing.assert_allclose(new[name], old[name], rtol=0, atol=TOL_MM_PX, err_msg=name)
    assert set(timings) == {"add", "adds", "prj", "mssd", "mspd", "re_te"}
    assert all(v >= 0 for v in timings.values())


def test_background_adds_gives_the_same_errors_as_the_timed_sequential_path():
    rng = np.random.default_rng(4)
    models = {1: model("box", {}), 2: model("cylinder", CYLINDER_SYM)}
    n = 90
    R_e, t_e, R_g, t_g = random_pairs(rng, n, 0.1, 10.0)
    obj = rng.integers(1, 3, n)
    Kb = np.broadcast_to(K, (n, 3, 3)).copy()
    width = np.full(n, 640.0)
    overlapped = pair_errors(models, obj, R_e, t_e, R_g, t_g, Kb, width)
    sequential = pair_errors(models, obj, R_e, t_e, R_g, t_g, Kb, width, timings_s={})
    for name in overlapped:
        assert np.array_equal(overlapped[name], sequential[name]), name


def _weighted_median_reps_gather(values, unit_w):
    """The pre-issue-15 bootstrap median: gather the unit weights, then a running sum over (B, U)."""
    order = np.argsort(values, kind="stable")
    v = values[order]
    cw = np.cumsum(unit_w[:, order].astype(np.float64), axis=1)
    return v[np.argmax(cw >= cw[:, -1:] / 2.0, axis=1)]


@pytest.mark.parametrize("n_units, n_clusters", [(1, 1), (40, 3), (3000, 20)])
def test_bootstrap_median_by_matrix_product_equals_the_running_sum(n_units, n_clusters):
    rng = np.random.default_rng(n_units)
    cid = rng.integers(0, n_clusters, n_units)
    W = S.bootstrap_weights(n_clusters, 500, rng)
    for vals in (rng.normal(size=n_units), np.round(rng.normal(size=n_units), 1),
                 np.where(rng.random(n_units) < 0.3, np.inf, rng.random(n_units))):
        assert np.array_equal(S.bootstrap_weighted_medians(vals, cid, W), _weighted_median_reps_gather(vals, W[:, cid]))
