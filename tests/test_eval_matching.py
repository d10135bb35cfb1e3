"""Greedy BOP matching: top-k by score, lowest error, duplicates and missing estimates."""

import numpy as np
import pytest

from lightlab.bop.reader import BopDataset
from lightlab.eval import metrics as M
from lightlab.eval.api import unit_values
from lightlab.eval.matching import ModelData, evaluate_split, greedy_match, split_units, threshold_match
from lightlab.bop.results import HEADER, format_results_row, read_results_csv
from lightlab.testing.eval_data import write_synthetic_dataset
from lightlab.io.atomic import atomic_write_text


def test_greedy_topk_lowest_error():
    scores = np.array([0.9, 0.8, 0.7])
    errors = np.array([[5.0, 1.0], [2.0, 10.0], [0.1, 0.1]])
    # e0 takes GT1 (its lowest), e1 the remaining GT0; e2 is cut by k = 2.
    np.testing.assert_array_equal(greedy_match(scores, errors, 2), [1, 0])
    # Sorted by score, not by input order.
    np.testing.assert_array_equal(greedy_match(scores[::-1], errors[::-1], 2), [1, 2])  # same matches, reversed indices


def test_greedy_missing_estimates():
    np.testing.assert_array_equal(greedy_match(np.array([0.5]), np.array([[3.0, 1.0]]), 2), [-1, 0])
    np.testing.assert_array_equal(greedy_match(np.zeros(0), np.zeros((0, 2)), 2), [-1, -1])


def test_threshold_match_is_bop_match_poses_per_threshold():
    # Rows: kept estimates in decreasing score; columns: GT instances.
    errors = np.array([[0.4, 0.6],    # e0: wrong at th 0.2 for both GT
                       [0.1, 0.9]])   # e1
    hits = threshold_match(errors, [0.2, 0.5])
    # th 0.2: e0 takes nothing (bop: its running best starts at 0.2); e1 takes GT0 -> GT0 TP.
    # th 0.5: e0 takes GT0 (0.4); e1: GT1 0.9 not below 0.5 -> GT0 TP, GT1 not.
    np.testing.assert_array_equal(hits, [[True, True], [False, False]])
    # Threshold-free greedy (errors of the AUCs): e0 -> GT0 (0.4), e1 -> GT1 (0.9): at 0.2 no TP.
    np.testing.assert_array_equal(greedy_match(np.array([0.9, 0.5]), errors, 2), [0, 1])
    # Strict <, ties to the lower GT index, inf and NaN never match.
    np.testing.assert_array_equal(threshold_match(np.array([[0.5, 0.3, 0.3]]), [0.3, 0.31]),
                                  [[False, False], [False, True], [False, False]])
    np.testing.assert_array_equal(threshold_match(np.array([[np.inf, np.nan]]), [1e9]), [[False], [False]])
    # Extra axes (VSD's tau) are matched independently: (E, G, T) -> (G, T, n).
    assert threshold_match(np.zeros((3, 2, 4)), [0.1, 0.2, 0.3]).shape == (2, 4, 3)
    assert threshold_match(np.zeros((0, 2)), [0.1]).tolist() == [[False], [False]]


def test_mssd_thresholds_are_bop_toolkits():
    # eval_bop19_pose.py: np.arange(0.05, 0.51, 0.05) (its 6th value is 0.3 exactly, where
    # np.arange(1, 11) * 0.05 gives 0.30000000000000004) and np.arange(5, 51, 5).
    assert np.array_equal(M.MSSD_THRESHOLDS_REL, np.arange(0.05, 0.51, 0.05))
    assert M.MSSD_THRESHOLDS_REL[5] == 0.3
    assert np.array_equal(M.MSPD_THRESHOLDS_PX, np.arange(5, 51, 5))
    # an MSSD of exactly 0.3 d fails 0.05..0.30 and passes 0.35, 0.40, 0.45, 0.50: 4 / 10 (the
    # old grid passed 0.30000000000000004 too: 5 / 10)
    assert M.ar_per_target([0.3], M.MSSD_THRESHOLDS_REL)[0] == pytest.approx(0.4, abs=1e-15)
    assert M.ar_per_target([0.3], np.arange(1, 11) * 0.05)[0] == pytest.approx(0.5, abs=1e-15)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = write_synthetic_dataset(tmp_path_factory.mktemp("m") / "synth", np.random.default_rng(1),
                                   levels=(("L1", 10.0),), n_scenes=2, n_images=2, duplicate_obj=1, detail=0)
    return BopDataset(root)


def _models(ds):
    return {o: ModelData.from_dataset(ds, o, i) for o, i in ds.models_info().items()}


def _write(ds, path, rows):
    atomic_write_text(path, "\n".join([HEADER] + rows) + "\n")
    return read_results_csv(path, dataset=ds)


def test_split_units_counts_inst_count(ds):
    u = split_units(ds, "test_L1")
    # 2 scenes x 2 images x (obj1 twice + obj2 once)
    assert len(u["obj_id"]) == 12
    assert sorted(u["k"].tolist()) == [1] * 4 + [2] * 4


def test_duplicates_and_missing(ds, tmp_path):
    gt = ds.scene_gt("test_L1", 0)[0]
    far = gt[0]["cam_t_m2c"] + [0, 0, 500.0]
    rows = [
        # obj 1 has two GT instances (gt 0 and gt 2): three estimates, k = 2.
        format_results_row(0, 0, 1, 0.9, gt[2]["cam_R_m2c"], gt[2]["cam_t_m2c"], -1),   # exact for gt 2
        format_results_row(0, 0, 1, 0.8, gt[0]["cam_R_m2c"], gt[0]["cam_t_m2c"], -1),   # exact for gt 0
        format_results_row(0, 0, 1, 0.1, gt[0]["cam_R_m2c"], far, -1),                   # cut by top-k
        # obj 2: a bad high-score duplicate beats a good low-score one (top-1 kept).
        format_results_row(0, 0, 2, 0.9, gt[1]["cam_R_m2c"], gt[1]["cam_t_m2c"] + [0, 0, 500.0], -1),
        format_results_row(0, 0, 2, 0.2, gt[1]["cam_R_m2c"], gt[1]["cam_t_m2c"], -1),
    ]
    res = _write(ds, tmp_path / "m_synth-test-L1.csv", rows)
    se = evaluate_split(ds, "test_L1", res, _models(ds))
    sel = (se.scene_id == 0) & (se.im_id == 0)
    add = dict(zip(zip(se.obj_id[sel], se.gt_id[sel]), se.errors["add"][sel]))
    assert add[(1, 0)] == 0.0 and add[(1, 2)] == 0.0
    assert add[(2, 1)] == pytest.approx(500.0)
    # Everything else has no estimate -> inf.
    assert np.isinf(se.errors["add"][~sel]).all()
    assert np.isinf(se.errors["re"][~sel]).all()
    assert se.n_estimates_used == 3


def test_recalls_rematch_per_threshold_on_two_instances(ds, tmp_path):
    """obj 1 has two GT instances (gt 0, gt 2) in scene 0 image 0. The higher-scored estimate is
    far from both but nearer gt 0; the lower-scored one is gt 0 exactly. Threshold-free, the first
    takes gt 0 and the second gets gt 2: no success at 0.1 d. bop_toolkit: the first is below
    0.1 d for no GT and takes none; the second takes gt 0 -> gt 0 succeeds at 0.1 d and at every
    MSSD threshold."""
    gt = ds.scene_gt("test_L1", 0)[0]
    models = _models(ds)
    d = models[1].diameter_mm
    far = np.asarray(gt[0]["cam_t_m2c"], dtype=float) + [0.0, 0.0, 0.6 * d]
    rows = [format_results_row(0, 0, 1, 0.9, gt[0]["cam_R_m2c"], far, -1),
            format_results_row(0, 0, 1, 0.8, gt[0]["cam_R_m2c"], gt[0]["cam_t_m2c"], -1)]
    res = _write(ds, tmp_path / "m_synth-test-L1.csv", rows)
    se = evaluate_split(ds, "test_L1", res, models)
    u0 = np.flatnonzero((se.scene_id == 0) & (se.im_id == 0) & (se.obj_id == 1) & (se.gt_id == 0))[0]
    u2 = np.flatnonzero((se.scene_id == 0) & (se.im_id == 0) & (se.obj_id == 1) & (se.gt_id == 2))[0]
    # threshold-free errors (AUCs): the far estimate holds gt 0 (0.6 d), the exact one gt 2
    assert se.errors["add"][u0] == pytest.approx(0.6 * d, rel=1e-9)
    assert se.errors["add"][u2] > 0.1 * d
    v = unit_values(se)
    assert v["add_0.1d"][u0] == 1.0 and v["add_0.1d"][u2] == 0.0
    assert v["mssd_ar"][u0] == 1.0 and v["mspd_ar"][u0] == 1.0
    assert v["add_auc_10cm"][u0] == pytest.approx(max(0.0, 1.0 - 0.6 * d / 100.0), abs=1e-9)
    others = np.ones(len(se.obj_id), bool)
    others[[u0, u2]] = False
    assert not v["add_0.1d"][others].any()
