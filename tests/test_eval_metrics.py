"""Metric definitions on constructed poses with hand-computed answers."""

import math

import numpy as np
import pytest
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from lightlab.eval import metrics as M


def rz(deg):
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def box_corners(ex=100.0, ey=70.0, ez=40.0):
    s = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return s * np.array([ex, ey, ez]) / 2


def ring(n=16, r=30.0, h=100.0):
    a = np.arange(n) * 2 * np.pi / n
    top = np.stack([r * np.cos(a), r * np.sin(a), np.full(n, h / 2)], 1)
    return np.concatenate([top, top * [1, 1, -1]])


I3 = np.eye(3)
T0 = np.array([0.0, 0.0, 800.0])
K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])


def test_identity_gives_zero_errors():
    pts = box_corners()
    R = rz(30)
    assert M.add_mm(R, T0, R, T0, pts)[0] == 0.0
    assert M.adds_mm(R, T0, R, T0, pts)[0] == pytest.approx(0.0, abs=1e-9)
    assert M.te_mm(T0, T0)[0] == 0.0
    assert M.re_deg(R, R)[0] == pytest.approx(0.0, abs=1e-5)
    assert M.prj_px(R, T0, R, T0, pts, K)[0] == 0.0


def test_pure_translation():
    pts = box_corners()
    d = np.array([0.0, 0.0, 10.0])
    assert M.add_mm(I3, T0 + d, I3, T0, pts)[0] == pytest.approx(10.0)
    assert M.te_mm(T0 + d, T0)[0] == pytest.approx(10.0)
    assert M.re_deg(I3, I3)[0] == pytest.approx(0.0, abs=1e-5)
    S_R, S_t = M.symmetry_transforms({})
    assert M.mssd_mm(I3, T0 + d, I3, T0, pts, S_R, S_t)[0] == pytest.approx(10.0)


def test_prj_translation_of_planar_model():
    # All points at the same depth: the projection shifts by fx * dx / Z exactly.
    pts = np.array([[x, y, 0.0] for x in (-20, 0, 20) for y in (-20, 20)])
    t_e = T0 + [4.0, 0.0, 0.0]
    assert M.prj_px(I3, t_e, I3, T0, pts, K)[0] == pytest.approx(600 * 4 / 800)


@pytest.mark.parametrize("theta", [1.0, 5.0, 45.0, 170.0])
def test_re_of_rz(theta):
    assert M.re_deg(rz(theta), I3)[0] == pytest.approx(theta, abs=1e-6)


def test_rotation_about_cylinder_axis():
    pts = ring(16)
    R_e = rz(360 / 16 * 3)  # maps the vertex ring onto itself
    assert M.adds_mm(R_e, T0, I3, T0, pts)[0] == pytest.approx(0.0, abs=1e-9)
    assert M.add_mm(R_e, T0, I3, T0, pts)[0] == pytest.approx(2 * 30 * math.sin(math.radians(67.5 / 2)), rel=1e-9)  # chord
    sym = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
    S_R, S_t = M.symmetry_transforms(sym, 0.01)
    assert len(S_R) == 315
    # Nearest of the 315 steps is within half a step: displacement <= r * pi / 315.
    assert M.mssd_mm(R_e, T0, I3, T0, pts, S_R, S_t)[0] <= 30 * math.pi / 315 + 1e-9
    assert M.ad_mm(R_e, T0, I3, T0, pts, M.is_symmetric(sym))[0] == pytest.approx(0.0, abs=1e-9)


def test_adds_is_bop_direction():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(40, 3)) * [50, 20, 5]
    R_e, t_e = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix(), T0 + [5, -3, 8]
    R_g = rz(10)
    gt = pts @ R_g.T + T0
    est = pts @ R_e.T + t_e
    d = cdist(gt, est)
    expected = d.min(axis=1).mean()  # for each GT point, the nearest estimated point
    other = d.min(axis=0).mean()
    assert abs(expected - other) > 1e-3  # the two directions differ on this case
    assert M.adds_mm(R_e, t_e, R_g, T0, pts)[0] == pytest.approx(expected, rel=1e-12)


def test_batched_equals_single():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 3)) * 30
    R_e = Rotation.from_rotvec(rng.normal(size=(6, 3)) * 0.1).as_matrix()
    R_g = Rotation.from_rotvec(rng.normal(size=(6, 3))).as_matrix()
    t_e = T0 + rng.normal(size=(6, 3)) * 5
    t_g = np.tile(T0, (6, 1))
    batch = M.add_mm(R_e, t_e, R_g, t_g, pts)
    single = [M.add_mm(R_e[i], t_e[i], R_g[i], t_g[i], pts)[0] for i in range(6)]
    np.testing.assert_allclose(batch, single)


def test_mssd_mspd_two_element_symmetry():
    pts = box_corners()
    sym = {"symmetries_discrete": [np.block([[rz(180), np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]).reshape(16).tolist()]}
    S_R, S_t = M.symmetry_transforms(sym)
    assert len(S_R) == 2
    # An estimate equal to GT composed with the symmetry scores 0.
    R_g = Rotation.from_rotvec([0.2, 0.1, -0.3]).as_matrix()
    R_e = R_g @ rz(180)
    assert M.mssd_mm(R_e, T0, R_g, T0, pts, S_R, S_t)[0] == pytest.approx(0.0, abs=1e-9)
    assert M.mspd_px(R_e, T0, R_g, T0, pts, K, S_R, S_t)[0] == pytest.approx(0.0, abs=1e-9)
    assert M.add_mm(R_e, T0, R_g, T0, pts)[0] > 50
    # 90 deg about z: both symmetry elements give sqrt(2) * r_xy at the corners.
    expected = math.sqrt(2 * (50 ** 2 + 35 ** 2))
    assert M.mssd_mm(rz(90), T0, I3, T0, pts, S_R, S_t)[0] == pytest.approx(expected)
    # MSPD equals brute force over both elements.
    def proj(X):
        uvw = X @ K.T
        return uvw[:, :2] / uvw[:, 2:]
    pe = proj(pts @ rz(90).T + T0)
    brute = min(np.linalg.norm(pe - proj(pts @ (I3 @ SR).T + St + T0), axis=1).max() for SR, St in zip(S_R, S_t))
    assert M.mspd_px(rz(90), T0, I3, T0, pts, K, S_R, S_t)[0] == pytest.approx(brute)


def test_symmetry_offset_keeps_axis_fixed():
    sym = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [10, 0, 0]}]}
    S_R, S_t = M.symmetry_transforms(sym, 0.1)
    assert len(S_R) == math.ceil(math.pi / 0.1)
    on_axis = np.array([10.0, 0.0, 7.0])
    np.testing.assert_allclose(S_R @ on_axis + S_t, np.tile(on_axis, (len(S_R), 1)), atol=1e-9)
    np.testing.assert_allclose(S_R[0], I3)


def test_mssd_hull_equals_all_points():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(300, 3)) * [40, 30, 20]
    S_R, S_t = M.symmetry_transforms({})
    R_e = Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix()
    full = np.linalg.norm(pts @ R_e.T + [1, 2, 3] - pts, axis=1).max()
    assert M.mssd_mm(R_e, T0 + [1, 2, 3], I3, T0, pts, S_R, S_t)[0] == pytest.approx(full)


def test_mspd_640_scaling():
    np.testing.assert_allclose(M.mspd_normalised([10.0, 3.0], [320, 1280]), [20.0, 1.5])


def test_auc_test_vector():
    e = [10.0, 30.0, 50.0, 200.0]  # mm, t_max = 100 mm
    assert M.auc_exact(e, 100.0) == pytest.approx(0.525)
    assert M.auc_voc(e, 100.0) == pytest.approx(0.65)
    assert M.auc_gen6d(e, 100.0) == pytest.approx(0.5875)
    assert M.auc_bop_grid(e, 100.0) == pytest.approx(0.525)


def test_recall_is_strict():
    assert M.recall([5.0, 4.999, np.inf], 5.0) == pytest.approx(1 / 3)
    np.testing.assert_allclose(M.ar_per_target([0.05, 0.5, np.inf], M.MSSD_THRESHOLDS_REL), [0.9, 0.0, 0.0])


def _brute_min_max(R_e, t_e, R_g, t_g, pts, S_R, S_t, K=None):
    def P(X):
        uvw = X @ K.T
        return uvw[:, :2] / uvw[:, 2:]
    vals = []
    for SR, St in zip(S_R, S_t):
        e = pts @ R_e.T + t_e
        g = pts @ (R_g @ SR).T + R_g @ St + t_g
        if K is not None:
            e, g = P(e), P(g)
        vals.append(np.linalg.norm(e - g, axis=1).max())
    return min(vals)


def test_branch_and_bound_equals_brute_force():
    rng = np.random.default_rng(7)
    pts = ring(100)  # 200 points > 2 x 64: the bound path is used
    sym = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
           "symmetries_discrete": [np.diag([1.0, -1.0, -1.0, 1.0]).reshape(16).tolist()]}
    S_R, S_t = M.symmetry_transforms(sym, 0.05)
    n = 6
    R_g = Rotation.from_rotvec(rng.normal(size=(n, 3))).as_matrix()
    R_e = Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.3).as_matrix() @ R_g
    t_g = np.tile(T0, (n, 1))
    t_e = t_g + rng.normal(size=(n, 3)) * 10
    mssd = M.mssd_mm(R_e, t_e, R_g, t_g, pts, S_R, S_t)
    mspd = M.mspd_px(R_e, t_e, R_g, t_g, pts, K, S_R, S_t)
    for i in range(n):
        assert mssd[i] == pytest.approx(_brute_min_max(R_e[i], t_e[i], R_g[i], t_g[i], pts, S_R, S_t), rel=1e-12)
        assert mspd[i] == pytest.approx(_brute_min_max(R_e[i], t_e[i], R_g[i], t_g[i], pts, S_R, S_t, K), rel=1e-12)
