"""VSD (BOP19): the vectorised formula against the pixel-by-pixel reference, hand-built cases
(perfect, far off, occluded), per-tau matching, and evaluate()/CLI with VSD on tiny datasets.

Tolerances: e_vsd is a ratio of pixel counts, so the formula and the reference agree exactly
(1e-12) on the same depth maps; against analytically ray-cast boxes the Mitsuba renders agree
to 6e-5 mm in distance and on every silhouette pixel here, so also to 1e-12 in e_vsd."""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lightlab.bop.gt_info import dist_from_depth
from lightlab.bop.reader import BopDataset
from lightlab.bop.results import HEADER, format_results_row, read_results_csv
from lightlab.cli import main
from lightlab.errors import DatasetError, LightlabError
from lightlab.eval import vsd as V
from lightlab.eval.api import METRICS, VSD_METRICS, evaluate, select_metrics
from lightlab.eval.cli import register
from lightlab.eval.gt_results import results_from_gt
from lightlab.eval.matching import ModelData, candidate_pairs, evaluate_split, match_vsd, split_units, vsd_hits
from lightlab.io.atomic import atomic_write_text
from lightlab.testing.bop_data import SyntheticImage, box_depth_mm, box_model, centred_K, make_box_dataset
from lightlab.testing.depth_data import write_depth_images
from lightlab.testing.eval_data import write_synthetic_dataset
from lightlab.testing.reference_metrics import vsd_reference

TAUS = V.VSD_TAUS_REL


# ----------------------------------------------------------------------------- formula
def _random_maps(rng, H=24, W=32):
    """Scene depth (back plane, an occluding rectangle, a hole without depth) and the model's
    depth at two poses (tilted rectangles; the estimate shifted and offset in depth)."""
    v, u = np.mgrid[0:H, 0:W].astype(float)
    test = np.full((H, W), 500.0)
    gt = np.zeros((H, W))
    est = np.zeros((H, W))
    u0, v0 = rng.integers(2, 10), rng.integers(2, 8)
    gt[v0:v0 + 12, u0:u0 + 14] = 400.0 + 2.0 * (u - u0)[v0:v0 + 12, u0:u0 + 14]
    du, dv = rng.integers(-4, 5), rng.integers(-3, 4)
    dz = rng.uniform(-40.0, 40.0)
    est[v0 + dv:v0 + dv + 12, u0 + du:u0 + du + 14] = 400.0 + dz + 1.5 * (u - u0)[v0 + dv:v0 + dv + 12,
                                                                                    u0 + du:u0 + du + 14]
    est[est < 0] = 0
    test = np.where(gt > 0, gt + rng.normal(0, 3.0, gt.shape), test)  # the object itself, noisy
    oc = rng.integers(0, 20)
    test[:, oc:oc + 6] = 350.0  # an occluder strip in front of part of the object
    hole = rng.integers(0, 24)
    test[hole:hole + 3, :] = 0.0  # no depth measured there (bop19: counts as visible)
    return est, gt, test


def test_formula_matches_pixel_reference_on_random_maps():
    rng = np.random.default_rng(0)
    K = centred_K(32, 24, 30.0)
    for _ in range(25):
        est, gt, test = _random_maps(rng)
        diam = rng.uniform(60.0, 200.0)
        got = V.vsd_errors(dist_from_depth(est, K), dist_from_depth(gt, K), dist_from_depth(test, K), diam,
                           15.0, TAUS)
        want = vsd_reference(est.tolist(), gt.tolist(), test.tolist(), K.tolist(), diam, 15.0, TAUS.tolist())
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        assert np.all(np.diff(got) <= 1e-15)  # a larger tau never costs more


def test_step_counts_by_sorted_lookup_equal_the_per_tau_comparison():
    """The scorer counts far pixels per tau by one sorted lookup; it gives the counts of
    ``dists >= tau`` per tau, also at ties: here the taus are some of the pixel distances
    themselves, so several pixels sit exactly on a tau."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        est, gt, test = _random_maps(rng)
        test32 = test.astype(np.float32)
        diam = float(rng.uniform(40, 200))
        v_g = V.visib_mask_gt(test, gt, 15.0)
        inter = v_g & V.visib_mask_est(test, est, v_g, 15.0)
        dists = np.abs(gt[inter] - est[inter]) / diam
        taus = np.unique(np.concatenate([rng.choice(dists, 4), TAUS])) if dists.size else TAUS
        got = V._vsd_errors_f32(est, gt, test32, test == 0, diam, 15.0, taus)
        union = int((v_g | V.visib_mask_est(test, est, v_g, 15.0)).sum())
        if union == 0:
            assert got.tolist() == [1.0] * len(taus)
            continue
        want = ((dists[:, None] >= taus[None, :]).sum(axis=0) + union - int(inter.sum())) / union
        assert np.array_equal(got, want)
        # taus not ascending: the per-tau comparison, same values in that order
        assert np.array_equal(V._vsd_errors_f32(est, gt, test32, test == 0, diam, 15.0, taus[::-1]), want[::-1])


def test_scorer_converts_each_test_depth_once_across_results_files(boxes, tmp_path, monkeypatch):
    """Several results files of one split: the scorer reads each depth image once, and its
    cached whole-image float32 distances give the same e_vsd as a fresh scorer per file."""
    ds, sp = boxes, "test_L1"
    rng = np.random.default_rng(5)
    files = []
    for name, noise in (("pa", 0.05), ("pb", 0.2)):
        rows = []
        for tg in ds.test_targets():
            gt = [g for g in ds.scene_gt(sp, tg["scene_id"])[tg["im_id"]] if g["obj_id"] == tg["obj_id"]][0]
            dR = Rotation.from_rotvec(rng.normal(size=3) * noise).as_matrix()
            rows.append((tg["scene_id"], tg["im_id"], tg["obj_id"], dR @ gt["cam_R_m2c"],
                         np.asarray(gt["cam_t_m2c"], float) + rng.normal(0, 5.0, 3)))
        files.append(_write_results(ds, sp, tmp_path / f"{name}_boxes-test-L1.csv", rows))
    diam = {o: float(i["diameter"]) for o, i in ds.models_info("eval").items()}
    units = split_units(ds, sp)
    fresh = []
    for res in files:
        _, _, pe, pu = candidate_pairs(units, res)
        fresh.append(V.VsdScorer(ds, diam).pair_errors(sp, units, res, pe, pu))
    reads = []
    orig = ds.read_depth_mm
    monkeypatch.setattr(ds, "read_depth_mm", lambda *a, **k: reads.append(a[:3]) or orig(*a, **k))
    shared = V.VsdScorer(ds, diam)
    for res, want in zip(files, fresh):
        _, _, pe, pu = candidate_pairs(units, res)
        assert np.array_equal(shared.pair_errors(sp, units, res, pe, pu), want)
    assert reads and len(reads) == len(set(reads))  # each image once for both files
    # the cached distances are the window conversion's, in float32
    (sp_, sc, im, kb), dist = next(iter(shared._depth_cache.items()))
    K = np.frombuffer(kb).reshape(3, 3)
    depth = orig(sp_, sc, im, dtype=np.float32)
    assert np.array_equal(dist, V.dist_from_depth_window(depth, K, (0, depth.shape[1], 0, depth.shape[0]))
                          .astype(np.float32))


def test_visibility_rules_by_hand():
    # One row of 6 pixels, distances in mm (K = identity-like: use the distance form directly).
    test = np.array([[500.0, 0.0, 300.0, 300.0, 500.0, 500.0]])
    gt = np.array([[490.0, 490.0, 490.0, 0.0, 0.0, 0.0]])    # px0 visible, px1 (no depth) visible, px2 hidden
    est = np.array([[490.0, 0.0, 490.0, 490.0, 0.0, 505.0]])  # px2: hidden but visible at GT? no -> hidden
    v_g = V.visib_mask_gt(test, gt, 15.0)
    assert v_g.tolist() == [[True, True, False, False, False, False]]
    v_e = V.visib_mask_est(test, est, v_g, 15.0)
    assert v_e.tolist() == [[True, False, False, False, False, True]]
    # union {0, 1, 5}, intersection {0} at distance 0 -> e = 2 / 3 at every tau
    np.testing.assert_allclose(V.vsd_errors(est, gt, test, 100.0), np.full(10, 2 / 3), atol=1e-12)
    # An estimate hidden behind the GT's occluder-free surface still counts where the GT is visible.
    est2 = np.array([[560.0, 0.0, 0.0, 0.0, 0.0, 0.0]])      # 60 mm behind the scene at px0
    assert V.visib_mask_est(test, est2, v_g, 15.0)[0, 0]
    e2 = V.vsd_errors(est2, gt, test, 100.0)               # |560 - 490| / 100 = 0.7 >= every tau
    np.testing.assert_allclose(e2, np.ones(10), atol=1e-12)
    assert V.vsd_errors(np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2)), 50.0).tolist() == [1.0] * 10


def test_sphere_projection_overlap_and_ar():
    assert V.sphere_projections_overlap(50.0, [0, 0, 500], [60, 0, 500])
    assert not V.sphere_projections_overlap(50.0, [0, 0, 500], [120, 0, 500])
    assert not V.sphere_projections_overlap(50.0, [0, 0, 0], [0, 0, 500])
    e = np.array([np.zeros(10), np.ones(10), np.full(10, 0.12)])
    np.testing.assert_allclose(V.vsd_ar_per_target(e), [1.0, 0.0, 0.8])


class _Rows(SimpleNamespace):
    """The columns of :class:`~lightlab.bop.results.Results` that matching reads."""

    def __len__(self):
        return len(self.score)


def _two_instances_two_estimates(table: dict):
    """One target with two GT instances (units 0, 1) and two estimates (scores 0.9, 0.5); the
    candidate pairs and their e_vsd per tau from ``table[(estimate, unit)]``."""
    units = {"scene_id": np.array([0, 0]), "im_id": np.array([0, 0]), "obj_id": np.array([1, 1])}
    results = _Rows(scene_id=np.array([0, 0]), im_id=np.array([0, 0]), obj_id=np.array([1, 1]),
                    score=np.array([0.9, 0.5]))
    pairs = candidate_pairs(units, results)
    pair_vsd = np.array([table[(int(e), int(u))] for e, u in zip(pairs[2], pairs[3])])
    return units, results, pairs, pair_vsd


def test_match_vsd_is_per_tau():
    # One target with two instances and two estimates; the better match flips at tau index 1.
    units, results, (tkey, kept, pe, pu), pair_vsd = _two_instances_two_estimates(
        {(0, 0): [0.1, 0.6], (0, 1): [0.2, 0.3], (1, 0): [0.4, 0.4], (1, 1): [0.9, 0.9]})
    got = match_vsd(units, results, tkey, kept, pe, pu, pair_vsd)
    # tau 0: est 0 (higher score) takes unit 0 (0.1), est 1 gets unit 1 (0.9);
    # tau 1: est 0 takes unit 1 (0.3), est 1 gets unit 0 (0.4).
    np.testing.assert_allclose(got, [[0.1, 0.4], [0.9, 0.3]])


def test_vsd_ar_is_matched_per_tau_and_theta_as_bop_toolkit():
    """One target, two GT instances (units 0, 1), two estimates (scores 0.9, 0.5), two taus and
    thresholds theta = 0.2, 0.5. e_vsd per (estimate, unit), per tau:
        e0 -> u0: 0.3, 0.1     e0 -> u1: 0.6, 0.4
        e1 -> u0: 0.1, 0.05    e1 -> u1: 0.9, 0.9
    Per tau, threshold-free (lightlab before): e0 takes u0 at both taus (its lowest), e1 gets
    u1; u0's e_vsd = (0.3, 0.1), u1's = (0.9, 0.9); recalls over (tau, theta) for u0:
    0.3<0.2 no, 0.3<0.5 yes, 0.1<0.2 yes, 0.1<0.5 yes -> 3/4; u1: 0 -> AR_VSD = 3/8.
    bop_toolkit (match_poses per (tau, theta); an estimate takes only a GT below theta):
        (tau0, 0.2): e0 has no GT below 0.2 (0.3, 0.6) and takes none; e1 takes u0 (0.1) -> 1 TP
        (tau0, 0.5): e0 takes u0 (0.3); e1: u1 0.9 is not below 0.5 -> 1 TP
        (tau1, 0.2): e0 takes u0 (0.1); e1: none -> 1 TP
        (tau1, 0.5): e0: u0 0.1 and u1 0.4 both below, takes the lower, u0; e1: none -> 1 TP
    -> u0 is a TP in all 4 cells, u1 in none: AR_VSD = 4 / 8 = 0.5."""
    units, results, (tkey, kept, pe, pu), pair_vsd = _two_instances_two_estimates(
        {(0, 0): [0.3, 0.1], (0, 1): [0.6, 0.4], (1, 0): [0.1, 0.05], (1, 1): [0.9, 0.9]})
    thetas = np.array([0.2, 0.5])
    per_tau = match_vsd(units, results, tkey, kept, pe, pu, pair_vsd)
    np.testing.assert_allclose(per_tau, [[0.3, 0.1], [0.9, 0.9]], rtol=0, atol=0)
    assert V.vsd_ar_per_target(per_tau, thetas).mean() == pytest.approx(3 / 8, abs=1e-12)  # per tau
    hits = vsd_hits(units, tkey, kept, pe, pu, pair_vsd, per_tau, thetas)
    assert hits.shape == (2, 2, 2)
    assert hits[0].all() and not hits[1].any()
    assert hits.mean(axis=(-2, -1)).mean() == pytest.approx(0.5, abs=1e-12)  # bop_toolkit's AR_VSD


def test_vsd_grids_and_test_depth_are_bop_toolkits():
    # eval_bop19_pose.py: list(np.arange(0.05, 0.51, 0.05)) for taus and thetas, passed to its
    # child scripts through str() and float(); numpy's default str of a float64 is the shortest
    # round-trip form (format_float_positional, unique; called here directly because a module
    # loaded in this test process may switch the print options to legacy), so no value changes.
    ref = np.arange(0.05, 0.51, 0.05)
    assert np.array_equal(V.VSD_TAUS_REL, ref) and np.array_equal(V.VSD_THETAS, ref)
    assert [float(np.format_float_positional(x, unique=True)) for x in ref] == ref.tolist()
    assert V.VSD_DELTA_MM == 15.0
    # misc.depth_im_to_dist_im_fast: sqrt((x d)^2 + (y d)^2 + d^2), d the float32 test depth
    # (inout.load_depth *= depth_scale), bit for bit.
    rng = np.random.default_rng(3)
    d = (rng.integers(0, 65535, (24, 32)).astype(np.float32) * np.float32(0.1))
    d[3:5, 4:9] = 0
    K = centred_K(32, 24, 30.0)
    xs, ys = np.meshgrid(np.arange(32), np.arange(24))
    px, py = (xs - K[0, 2]) / np.float64(K[0, 0]), (ys - K[1, 2]) / np.float64(K[1, 1])
    want = np.sqrt(np.multiply(px, d) ** 2 + np.multiply(py, d) ** 2 + d.astype(np.float64) ** 2)
    assert np.array_equal(V.dist_from_depth_window(d, K, (0, 32, 0, 24)), want)
    assert np.array_equal(V.dist_from_depth_window(d, K, (5, 20, 2, 11)), want[2:11, 5:20])


def test_scorer_reads_the_test_depth_in_float32(boxes):
    sp = "test_L1"
    sc = boxes.scene_ids(sp)[0]
    im = sorted(boxes.scene_camera(sp, sc))[0]
    d32 = boxes.read_depth_mm(sp, sc, im, dtype=np.float32)
    d64 = boxes.read_depth_mm(sp, sc, im)
    assert d32.dtype == np.float32 and d64.dtype == np.float64
    scale = boxes.scene_camera(sp, sc)[im]["depth_scale"]
    raw = np.round(d64 / scale).astype(np.float32)
    assert np.array_equal(d32, raw * np.float32(scale))     # float32 product, as bop_toolkit
    np.testing.assert_allclose(d32, d64, rtol=1e-6, atol=0)  # and within float32 rounding of float64


# ----------------------------------------------------------------------------- datasets
def _write_results(ds, split, path, rows):
    lines = [HEADER] + [format_results_row(sc, im, obj, 1.0, R, t, -1.0) for sc, im, obj, R, t in rows]
    atomic_write_text(path, "\n".join(lines) + "\n")
    return read_results_csv(path, name=path.name, dataset=ds, split=split)


def _split_vsd(ds, split, res):
    minfo = ds.models_info("eval")
    models = {o: ModelData.from_dataset(ds, o, i) for o, i in minfo.items()}
    scorer = V.VsdScorer(ds, {o: md.diameter_mm for o, md in models.items()})
    units = split_units(ds, split)
    se = evaluate_split(ds, split, res, models, units, vsd=scorer)
    return units, se, scorer


@pytest.fixture(scope="module")
def boxes(tmp_path_factory):
    """make_box_dataset's scenes: tilted boxes, one partly outside, one partly hidden."""
    root = make_box_dataset(tmp_path_factory.mktemp("vsd") / "boxes", levels=("L1", "L2"))
    return BopDataset(root)


def test_perfect_and_far_off_estimates(boxes, tmp_path):
    ds, sp = boxes, "test_L1"
    targets = ds.test_targets()
    rows_gt, rows_far, rows_behind = [], [], []
    diam = {o: float(i["diameter"]) for o, i in ds.models_info("eval").items()}
    for tg in targets:
        gt = [g for g in ds.scene_gt(sp, tg["scene_id"])[tg["im_id"]] if g["obj_id"] == tg["obj_id"]][0]
        R, t = gt["cam_R_m2c"], np.asarray(gt["cam_t_m2c"], float)
        rows_gt.append((tg["scene_id"], tg["im_id"], tg["obj_id"], R, t))
        rows_far.append((tg["scene_id"], tg["im_id"], tg["obj_id"], R, t + [400.0, 0.0, 0.0]))
        # overlapping in the image but 0.6 diameter further away: every visible pixel is off by >= 0.5 d
        rows_behind.append((tg["scene_id"], tg["im_id"], tg["obj_id"], R,
                            t * (1.0 + 0.6 * diam[tg["obj_id"]] / np.linalg.norm(t))))
    _, se, _ = _split_vsd(ds, sp, _write_results(ds, sp, tmp_path / "gt_boxes-test-L1.csv", rows_gt))
    np.testing.assert_array_equal(se.vsd, 0.0)
    np.testing.assert_array_equal(V.vsd_ar_per_target(se.vsd), 1.0)
    _, se, scorer = _split_vsd(ds, sp, _write_results(ds, sp, tmp_path / "far_boxes-test-L1.csv", rows_far))
    np.testing.assert_array_equal(se.vsd, 1.0)
    assert scorer.n_skipped == len(targets) and scorer.n_rendered == 0  # no render when spheres do not overlap
    _, se, _ = _split_vsd(ds, sp, _write_results(ds, sp, tmp_path / "behind_boxes-test-L1.csv", rows_behind))
    np.testing.assert_allclose(se.vsd, 1.0, atol=1e-12)


def test_pipeline_matches_reference_on_analytic_renders(boxes, tmp_path):
    """Perturbed estimates: the scorer's e_vsd (Mitsuba renders, windows) equals the reference
    formula on analytically ray-cast box depths and the dataset's depth PNG."""
    ds, sp = boxes, "test_L1"
    rng = np.random.default_rng(3)
    halves = {o: np.ptp(ds.model_mesh_mm(o, "eval")[0], axis=0) / 2 for o in ds.models_info("eval")}
    rows = []
    for tg in ds.test_targets():
        gt = [g for g in ds.scene_gt(sp, tg["scene_id"])[tg["im_id"]] if g["obj_id"] == tg["obj_id"]][0]
        dR = Rotation.from_rotvec(rng.normal(size=3) * 0.15).as_matrix()
        rows.append((tg["scene_id"], tg["im_id"], tg["obj_id"], dR @ gt["cam_R_m2c"],
                     np.asarray(gt["cam_t_m2c"], float) + rng.normal(0, 8.0, 3)))
    res = _write_results(ds, sp, tmp_path / "noisy_boxes-test-L1.csv", rows)
    units, se, _ = _split_vsd(ds, sp, res)
    assert 0.0 < se.vsd.mean() < 1.0
    diam = {o: float(i["diameter"]) for o, i in ds.models_info("eval").items()}
    for u in range(len(units["obj_id"])):
        sc, im, obj = int(units["scene_id"][u]), int(units["im_id"][u]), int(units["obj_id"][u])
        e = [i for i in range(len(res.score)) if (res.scene_id[i], res.im_id[i], res.obj_id[i]) == (sc, im, obj)][0]
        K = units["K"][u]
        test = ds.read_depth_mm(sp, sc, im)
        H, W = test.shape
        d_est = box_depth_mm(K, W, H, res.R[e], res.t_mm[e], halves[obj])
        d_gt = box_depth_mm(K, W, H, units["R"][u], units["t"][u], halves[obj])
        want = vsd_reference(d_est.tolist(), d_gt.tolist(), test.tolist(), K.tolist(), diam[obj], 15.0, TAUS.tolist())
        np.testing.assert_allclose(se.vsd[u], want, rtol=0, atol=1e-12, err_msg=f"unit {u}")


def _bar_scene(root, with_occluders: bool):
    """A long box across the view at 400 mm; optionally two plates at 300 mm hide both of its ends
    and leave a window in the middle."""
    bar, plate = box_model(1, (0.12, 0.03, 0.03)), box_model(2, (0.06, 0.08, 0.004))
    poses = [(1, np.eye(3), np.array([0.0, 0.0, 400.0]))]
    if with_occluders:
        poses += [(2, np.eye(3), np.array([-49.4, 0.0, 300.0])), (2, np.eye(3), np.array([49.4, 0.0, 300.0]))]
    make_box_dataset(root, levels=("L1",), models=(bar, plate), scenes={0: [SyntheticImage(0, tuple(poses))]})
    return BopDataset(root)


def test_occluded_part_is_not_scored(tmp_path):
    """The bar slid 8 mm along its axis: with its ends hidden the visible surface is unchanged
    (e_vsd = 0 at every tau); in the open the ends show the shift."""
    errs = {}
    for occluded in (True, False):
        ds = _bar_scene(tmp_path / f"bar{int(occluded)}", occluded)
        res = _write_results(ds, "test_L1", tmp_path / f"m{int(occluded)}_bar{int(occluded)}-test-L1.csv",
                             [(0, 0, 1, np.eye(3), np.array([8.0, 0.0, 400.0]))])
        units, se, _ = _split_vsd(ds, "test_L1", res)
        u = int(np.flatnonzero(units["obj_id"] == 1)[0])
        errs[occluded] = se.vsd[u]
        if occluded:
            info = ds.scene_gt_info("test_L1", 0)[0][0]
            assert 0.2 < info["visib_fract"] < 0.7  # the bar really is partly hidden
    np.testing.assert_allclose(errs[True], 0.0, atol=1e-12)
    assert np.all(errs[False] > 0.05)


# ----------------------------------------------------------------------------- evaluate, CLI
def test_evaluate_with_vsd_reports_bop_ar(boxes, tmp_path):
    ds = boxes
    files = [results_from_gt(ds, sp, tmp_path / "res", "gt") for sp in ("test_L1", "test_L2")]
    files.append(results_from_gt(ds, "test_L1", tmp_path / "res", "noisy", np.random.default_rng(1),
                                 rot_noise_deg=6, trans_noise_mm=10))
    rep = evaluate(ds.root, [str(f) for f in files], tmp_path / "rep", n_boot=50, plots=False, vsd=True)
    for lv in ("L1", "L2"):
        met = rep["methods"]["gt"]["levels"][lv]["metrics"]
        assert met["vsd_ar"]["value"] == pytest.approx(1.0) and met["ar"]["value"] == pytest.approx(1.0)
    met = rep["methods"]["noisy"]["levels"]["L1"]["metrics"]
    assert met["vsd_ar"]["value"] < 1.0
    assert met["ar"]["value"] == pytest.approx((met["vsd_ar"]["value"] + met["mssd_ar"]["value"]
                                                + met["mspd_ar"]["value"]) / 3, abs=1e-12)
    st = rep["settings"]
    # the three results files' pairs, and the trivial floor's (scored by VSD too: each draw at both levels)
    n = len(ds.test_targets())
    assert st["vsd"].startswith("BOP19 VSD") and st["vsd_pairs"] == 3 * n + st["floor_draws"] * 2 * n
    assert "VSD computed" in (tmp_path / "rep" / "report.md").read_text()
    assert "vsd_ar" in (tmp_path / "rep" / "robustness.csv").read_text()
    # Without VSD the default list leaves its metrics out, and the report says so.
    rep2 = evaluate(ds.root, [str(f) for f in files[:2]], tmp_path / "rep2", n_boot=20, plots=False)
    assert "ar" not in rep2["methods"]["gt"]["levels"]["L1"]["metrics"]
    assert rep2["settings"]["vsd"].startswith("not computed")


def test_select_metrics_and_errors(tmp_path):
    assert select_metrics(None, None) == ([m for m in METRICS if m not in VSD_METRICS], False)
    assert select_metrics(None, True) == (list(METRICS), True)
    assert select_metrics(["ar", "add_0.1d"], None) == (["ar", "add_0.1d"], True)
    with pytest.raises(LightlabError, match="need VSD"):
        select_metrics(["vsd_ar"], False)
    with pytest.raises(LightlabError, match="unknown metric"):
        select_metrics(["vsd"], None)
    # A dataset without depth images: a located error, not a crash.
    root = write_synthetic_dataset(tmp_path / "nodepth", np.random.default_rng(0), levels=(("L1", 10.0),),
                                   n_scenes=1, n_images=1, width=64, height=48, detail=0)
    ds = BopDataset(root)
    f = results_from_gt(ds, "test_L1", tmp_path / "res", "gt")
    with pytest.raises(DatasetError, match="VSD needs the scene's depth images"):
        evaluate(root, [str(f)], tmp_path / "rep", n_boot=10, plots=False, metrics=["ar"])


def test_cli_flag_is_discoverable():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    p = register(sub)
    text = p.format_help()
    assert "--vsd" in text and "--no-vsd" in text
    assert parser.parse_args(["eval", "--dataset", "d", "--results", "r", "--out", "o", "--vsd"]).vsd is True
    assert parser.parse_args(["eval", "--dataset", "d", "--results", "r", "--out", "o"]).vsd is None


def test_symmetric_object_needs_no_symmetry_loop(tmp_path):
    """A cylinder (64 sections) turned by 5 sections about its axis shows the same surface:
    e_vsd = 0 though the rotation error is 28 deg; depth images come from
    :func:`lightlab.testing.depth_data.write_depth_images`."""
    root = write_synthetic_dataset(tmp_path / "cyl", np.random.default_rng(4), levels=(("L1", 10.0),), n_scenes=1,
                                   n_images=2, objects=("cylinder",), width=160, height=120, detail=0)
    assert write_depth_images(root) == 2
    ds = BopDataset(root)
    turn = Rotation.from_rotvec([0.0, 0.0, 2 * np.pi * 5 / 64]).as_matrix()
    rows = []
    for im, gts in sorted(ds.scene_gt("test_L1", 0).items()):
        rows.append((0, im, 1, gts[0]["cam_R_m2c"] @ turn, gts[0]["cam_t_m2c"]))
    units, se, _ = _split_vsd(ds, "test_L1", _write_results(ds, "test_L1", tmp_path / "sym_cyl-test-L1.csv", rows))
    assert np.all(se.errors["re"] > 27.0)
    np.testing.assert_allclose(se.vsd, 0.0, atol=1e-12)


def test_window_distance_equals_full_image_conversion():
    rng = np.random.default_rng(7)
    depth = rng.uniform(0, 900, (30, 40)) * (rng.random((30, 40)) > 0.2)
    K = centred_K(40, 30, 35.0)
    full = dist_from_depth(depth, K)
    for win in [(0, 40, 0, 30), (3, 17, 5, 29), (39, 40, 0, 1)]:
        u0, u1, v0, v1 = win
        np.testing.assert_allclose(V.dist_from_depth_window(depth, K, win), full[v0:v1, u0:u1], rtol=1e-15, atol=0)


def test_cli_vsd_end_to_end(boxes, tmp_path, capsys):
    f = results_from_gt(boxes, "test_L1", tmp_path / "res", "gt")
    assert main(["eval", "--dataset", str(boxes.root), "--results", str(f), "--out", str(tmp_path / "rep"),
                 "--no-plots", "--n-boot", "20", "--vsd"]) == 0
    out = capsys.readouterr().out
    assert "gt: ar L1 100.0%" in out
    assert main(["eval", "--dataset", str(boxes.root), "--results", str(f), "--out", str(tmp_path / "rep2"),
                 "--no-plots", "--n-boot", "20", "--no-vsd", "--metrics", "ar"]) == 2
    assert "need VSD" in capsys.readouterr().err


def test_depth_image_of_another_size_is_a_located_error(boxes):
    models = {o: ModelData.from_dataset(boxes, o, i) for o, i in boxes.models_info("eval").items()}
    scorer = V.VsdScorer(boxes, {o: md.diameter_mm for o, md in models.items()})
    assert scorer.image_size == (64, 48)  # camera.json's
    scorer.image_size = (32, 24)
    with pytest.raises(DatasetError, match="depth image size differs") as err:
        scorer._test_depth("test_L1", 0, 0)
    assert "000000.png" in str(err.value) and "64 x 48" in str(err.value)
