"""Metrics that see rotation: the symmetry-aware rotation accuracy, and the sanity case of the
study issue -- ground-truth translation with a uniformly random rotation must score near 0 on
ADD(-S)-0.1d (the study's primary metric), while ADD AUC@10cm does not see it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lightlab.bop.reader import BopDataset
from lightlab.eval import metrics as M
from lightlab.eval.api import evaluate
from lightlab.eval.gt_results import results_from_gt
from lightlab.testing.eval_data import write_synthetic_dataset


def test_symmetry_aware_rotation_error():
    R_g = Rotation.random(5, random_state=1).as_matrix()
    turn = Rotation.from_euler("z", 40, degrees=True).as_matrix()
    R_e = R_g @ turn
    assert M.re_deg(R_e, R_g) == pytest.approx(np.full(5, 40.0))
    identity = np.eye(3)[None]
    assert M.re_sym_deg(R_e, R_g, identity) == pytest.approx(np.full(5, 40.0))  # no symmetry: plain re
    about_z = Rotation.from_euler("z", np.arange(0, 360, 5)[:, None], degrees=True).as_matrix()
    assert np.all(M.re_sym_deg(R_e, R_g, about_z) < 1e-4)  # a symmetry of the object: no error (arccos round-off)


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("rot") / "synth", np.random.default_rng(3),
                                   levels=(("L1", 10.0), ("L3", 1000.0)), n_scenes=6, n_images=4,
                                   objects=("box", "sphere"), width=160, height=120)


def test_random_rotation_scores_near_zero_on_the_primary_metric(synth, tmp_path):
    ds = BopDataset(synth)
    rng = np.random.default_rng(0)
    files = [str(results_from_gt(ds, s, tmp_path / "res", "randrot", rng, random_rotation=True))
             for s in ("test_L1", "test_L3")]
    files += [str(results_from_gt(ds, s, tmp_path / "res", "gt")) for s in ("test_L1", "test_L3")]
    rep = evaluate(synth, files, tmp_path / "rep", n_boot=100, plots=False)
    rand = rep["methods"]["randrot"]["levels"]["L3"]["metrics"]
    gt = rep["methods"]["gt"]["levels"]["L3"]["metrics"]
    assert rand["ad_0.1d"]["value"] < 0.05 and rand["rot_15deg"]["value"] < 0.05
    assert rand["rot_30deg"]["value"] < 0.15  # a random rotation is within 30 deg with p ~ 1.3 %
    assert gt["ad_0.1d"]["value"] == 1.0 and gt["rot_15deg"]["value"] == 1.0
    # why ADD AUC@10cm is no primary metric: it rewards the right translation alone
    assert rand["add_auc_10cm"]["value"] > 0.1
