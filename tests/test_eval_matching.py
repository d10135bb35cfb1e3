"""Greedy BOP matching: top-k by score, lowest error, duplicates and missing estimates."""

import numpy as np
import pytest

from lightlab.bop.reader import BopDataset
from lightlab.eval.matching import ModelData, evaluate_split, greedy_match, split_units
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
