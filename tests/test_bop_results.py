"""BOP19 results CSV parsing and every rejection reason, with line numbers."""

import numpy as np
import pytest

from lightlab.bop.reader import BopDataset
from lightlab.errors import ResultsFileError
from lightlab.bop.results import assign_levels, format_results_row, parse_results_name, read_results_csv
from lightlab.testing.eval_data import write_synthetic_dataset
from lightlab.io.atomic import atomic_write_text

GOOD_R = "1 0 0 0 1 0 0 0 1"


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = write_synthetic_dataset(tmp_path_factory.mktemp("ds") / "synth", np.random.default_rng(0),
                                   levels=(("L1", 10.0), ("L3", 1000.0)), n_scenes=2, n_images=2, detail=0)
    return BopDataset(root)


def write(tmp_path, body, name="m1_synth-test-L1.csv"):
    p = tmp_path / name
    atomic_write_text(p, body)
    return p


def test_parse_name():
    n = parse_results_name("ecaS3_lightlab-test-L1.csv")
    assert (n.method, n.dataset, n.split, n.split_type, n.split_folder) == ("ecaS3", "lightlab", "test", "L1", "test_L1")
    n = parse_results_name("m_ds-test_run7.csv")
    assert n.split_type is None and n.run_id == "run7"
    with pytest.raises(ResultsFileError, match="BOP convention"):
        parse_results_name("my_method_lightlab-test-L1.csv")
    with pytest.raises(ResultsFileError, match="BOP convention"):
        parse_results_name("m_light-lab-test-L1.csv")


def test_reads_good_file_with_and_without_header(tmp_path, ds):
    row = f"0,0,1,0.5,{GOOD_R},1 2 800,0.25"
    for body in (f"scene_id,im_id,obj_id,score,R,t,time\n{row}\n", f"{row}\n{row.replace(',1,0.5', ',2,0.4')}\n"):
        r = read_results_csv(write(tmp_path, body), dataset=ds)
        assert r.R.shape[1:] == (3, 3) and r.t_mm[0, 2] == 800.0 and r.time_s[0] == 0.25
        assert r.name.method == "m1"


def test_format_row_roundtrips(tmp_path, ds):
    from scipy.spatial.transform import Rotation
    R = Rotation.from_rotvec([0.3, 0.2, -1.0]).as_matrix()
    p = write(tmp_path, format_results_row(1, 1, 2, 0.9, R, [1.5, -2, 700], -1) + "\n")
    r = read_results_csv(p, dataset=ds)
    np.testing.assert_allclose(r.R[0], R, atol=1e-15)


@pytest.mark.parametrize("body,line,reason", [
    ("0,0,1,0.5,{R},1 2 3\n", 1, "wrong number of fields"),
    ("scene_id,im_id,obj_id,score,R,t,time\n0,0,1,0.5,{R},1 2 3,0,extra\n", 2, "wrong number of fields"),
    ("0,0,1,0.5,1 0 0 0 1 0 0 0,1 2 3,0\n", 1, "R has the wrong number"),
    ("0,0,1,0.5,2 0 0 0 1 0 0 0 1,1 2 3,0\n", 1, "R is not a rotation"),
    ("0,0,1,0.5,-1 0 0 0 1 0 0 0 1,1 2 3,0\n", 1, "R is not a rotation"),  # det -1
    ("0,0,1,0.5,{R},1 2 3,0\n0,0,1,0.5,{R},1 nan 3,0\n", 2, "NaN"),
    ("0,0,1,nan,{R},1 2 3,0\n", 1, "NaN"),
    ("0,0,1,0.5,{R},1 2,0\n", 1, "t has the wrong number"),
    ("x,0,1,0.5,{R},1 2 3,0\n", 1, "scene_id is not an integer"),
    ("9,0,1,0.5,{R},1 2 3,0\n", 1, "unknown scene"),
    ("0,99,1,0.5,{R},1 2 3,0\n", 1, "unknown image"),
    ("0,0,7,0.5,{R},1 2 3,0\n", 1, "unknown object"),
    ("0,0,1,0.5,{R},1 2 3,0.5\n0,1,1,0.5,{R},1 2 3,0.1\n0,0,2,0.5,{R},1 2 3,0.502\n", 3, "time differs"),
])
def test_rejections_name_line_and_reason(tmp_path, ds, body, line, reason):
    p = write(tmp_path, body.replace("{R}", GOOD_R))
    with pytest.raises(ResultsFileError) as ei:
        read_results_csv(p, dataset=ds)
    msg = str(ei.value)
    assert f"line {line}" in msg and reason in msg and p.name in msg


def test_time_within_1ms_accepted(tmp_path, ds):
    p = write(tmp_path, f"0,0,1,0.5,{GOOD_R},1 2 3,0.5\n0,0,2,0.5,{GOOD_R},1 2 3,0.5009\n")
    assert len(read_results_csv(p, dataset=ds)) == 2


def test_missing_split_type_rejected_with_explanation(tmp_path):
    class R:
        def __init__(self, name):
            self.path = tmp_path / name
            self.name = parse_results_name(name)
    with pytest.raises(ResultsFileError, match="cannot be assigned to a level"):
        assign_levels([R("m_synth-test.csv")], ["test_L1", "test_L3"])
    assert assign_levels([R("m_synth-test-L3.csv")], ["test_L1", "test_L3"]) == ["test_L3"]
    with pytest.raises(ResultsFileError, match="split the dataset does not have"):
        assign_levels([R("m_synth-test-L9.csv")], ["test_L1", "test_L3"])
