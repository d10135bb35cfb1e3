"""Deterministic tests of the model family's building blocks (models.md section 6)."""

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lightlab.models.attention import ECA, SimAM, eca_kernel_size, gate_stats, make_attention, recording_gates
from lightlab.models.backbone import VGGLite, count_parameters
from lightlab.models.data import CropSpec, sample_crop
from lightlab.models.geometry import (compose_pose, decode_detection, farthest_point_sampling, inplane_angle,
                                      kabsch, look_at_rotation, mean_shift, offsets_to_votes, reference_lookat,
                                      rot_z)


# ----------------------------------------------------------------------------- ECA
@pytest.mark.parametrize("c,k", [(16, 3), (32, 3), (64, 3), (128, 5), (256, 5), (512, 5), (1024, 5), (2048, 7)])
def test_eca_kernel_table(c, k):
    assert eca_kernel_size(c) == k
    m = ECA(c)
    assert m.k == k and count_parameters(m) == k and m.conv.bias is None


def test_eca_override_and_shape():
    m = ECA(64, k=7)
    assert m.k == 7 and count_parameters(m) == 7
    x = torch.rand(2, 64, 5, 3)
    assert m(x).shape == x.shape
    with pytest.raises(ValueError):
        ECA(64, k=4)


def test_eca_identity_kernel_gives_sigmoid_of_mean():
    m = ECA(8, k=3)
    with torch.no_grad():
        m.conv.weight.copy_(torch.tensor([[[0.0, 1.0, 0.0]]]))
    x = torch.randn(2, 8, 4, 5)
    with recording_gates():
        y = m(x)
    expect = x * torch.sigmoid(x.mean(dim=(2, 3)))[:, :, None, None]
    assert torch.allclose(y, expect, atol=1e-7)
    g = torch.sigmoid(x.mean(dim=(2, 3)))
    assert m.last_gate_stats["mean"] == pytest.approx(float(g.mean()), abs=1e-6)


def test_eca_neighbour_kernel_and_zero_padding():
    m = ECA(4, k=3)
    with torch.no_grad():
        m.conv.weight.copy_(torch.tensor([[[1.0, 0.0, 0.0]]]))  # z_c = y_{c-1}, y_0 := 0
    x = torch.ones(1, 4, 2, 2) * torch.tensor([1.0, 2.0, 3.0, 4.0])[None, :, None, None]
    gate = m.gate(x)[0, :, 0, 0]
    assert torch.allclose(gate, torch.sigmoid(torch.tensor([0.0, 1.0, 2.0, 3.0])))


def test_eca_zero_weights_halve():
    m = ECA(16)
    with torch.no_grad():
        m.conv.weight.zero_()
    x = torch.randn(3, 16, 4, 4)
    assert torch.allclose(m(x), x / 2)


# ----------------------------------------------------------------------------- SimAM
def test_simam_closed_form_2x2():
    x = torch.tensor([[[[1.0, 2.0], [3.0, 6.0]]]])
    lam = 1e-4
    mu = 3.0
    d = np.array([4.0, 1.0, 0.0, 9.0])
    v = d.sum() / 3.0  # n = HW - 1 = 3
    e_inv = d / (4 * (v + lam)) + 0.5
    expect = np.array([1.0, 2.0, 3.0, 6.0]) / (1 + np.exp(-e_inv))
    y = SimAM()(x)
    assert np.allclose(y.numpy().ravel(), expect, atol=1e-6)
    assert mu == float(x.mean())


def test_simam_constant_offset_params():
    m = SimAM()
    assert m.lam == 1e-4 and count_parameters(m) == 0
    x = torch.full((1, 2, 3, 3), 5.0)
    assert torch.allclose(m(x), x * torch.sigmoid(torch.tensor(0.5)))
    z = torch.randn(2, 3, 4, 4, dtype=torch.float64)
    off = torch.tensor([3.0, -7.0, 0.5], dtype=torch.float64)[None, :, None, None]
    assert torch.allclose(m.gate(z), m.gate(z + off), atol=1e-10)
    assert float(m.gate(z).min()) >= 1 / (1 + math.exp(-0.5)) - 1e-12


def test_make_attention_kinds():
    assert isinstance(make_attention("none", 8), torch.nn.Identity)
    assert isinstance(make_attention("eca", 8), ECA)
    assert isinstance(make_attention("simam", 8), SimAM)
    with pytest.raises(ValueError):
        make_attention("cbam", 8)


# ----------------------------------------------------------------------------- backbone
@pytest.mark.parametrize("width,base,eca", [("XS", 60864, 12), ("S", 241536, 16), ("M", 962304, 18)])
def test_backbone_params(width, base, eca):
    assert count_parameters(VGGLite(width, "none")) == base
    assert count_parameters(VGGLite(width, "eca")) == base + eca
    assert count_parameters(VGGLite(width, "simam")) == base


def test_backbone_strides_and_placement():
    x = torch.rand(1, 3, 32, 48)
    for pl in ("post", "pre-bn"):
        f2, f4, f8 = VGGLite("XS", "simam", pl)(x)
        assert f2.shape == (1, 16, 16, 24) and f4.shape == (1, 32, 8, 12) and f8.shape == (1, 64, 4, 6)


def test_init_parity_across_variants():
    sds = {}
    after = {}
    for a in ("none", "eca", "simam"):
        torch.manual_seed(123)
        m = VGGLite("XS", a)
        sds[a] = {k: v for k, v in m.state_dict().items() if "attn" not in k}
        after[a] = torch.rand(3)  # the global stream after construction must agree too
    for a in ("eca", "simam"):
        assert sds[a].keys() == sds["none"].keys()
        for k in sds["none"]:
            assert torch.equal(sds[a][k], sds["none"][k]), k
        assert torch.equal(after[a], after["none"])
    torch.manual_seed(124)
    other = VGGLite("XS", "none").state_dict()
    assert not torch.equal(other["u1.conv.weight"], sds["none"]["u1.conv.weight"])


def test_gate_stats_logged():
    m = VGGLite("XS", "eca")
    m(torch.rand(1, 3, 16, 16))
    assert gate_stats(m) == []  # off by default: no cost outside predict
    with recording_gates():
        m(torch.rand(1, 3, 16, 16))
    st = gate_stats(m)
    assert len(st) == 4 and all(0 < s["mean"] < 1 for s in st)


# ----------------------------------------------------------------------------- geometry
def test_kabsch_recovers_pose():
    rng = np.random.default_rng(3)
    R = Rotation.random(random_state=4).as_matrix()
    t = rng.normal(0, 100, 3)
    A = rng.normal(0, 50, (9, 3))
    R2, t2 = kabsch(A, A @ R.T + t)
    assert np.abs(R2 - R).max() < 1e-9 and np.abs(t2 - t).max() < 1e-9
    A3 = rng.normal(0, 50, (3, 3))
    R3, t3 = kabsch(A3, A3 @ R.T + t)
    assert np.abs(R3 - R).max() < 1e-9


def test_kabsch_reflection_fix():
    rng = np.random.default_rng(5)
    A = rng.normal(0, 1, (10, 3))
    B = A * np.array([1, 1, -1])  # a mirror image: the best proper rotation is requested
    R, _ = kabsch(A, B)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_look_at_rotation():
    n = np.array([0.3, -0.2, 1.0])
    L = look_at_rotation(n)
    assert np.allclose(L @ (n / np.linalg.norm(n)), [0, 0, 1])
    assert np.allclose(look_at_rotation([0, 0, 2.0]), np.eye(3))
    assert np.linalg.det(L) == pytest.approx(1.0)


def test_gen6d_composition_round_trip():
    """A query synthesised from a reference by distance, in-plane rotation and look-at,
    fed its GT centre, scale and angle, returns the GT pose."""
    rng = np.random.default_rng(0)
    K_r = np.array([[120.0, 0, 31.5], [0, 120.0, 31.5], [0, 0, 1]])
    R_ref = Rotation.random(random_state=1).as_matrix()
    c_obj = np.array([3.0, -2.0, 5.0])
    t_ref = np.array([0.0, 0.0, 400.0]) - R_ref @ c_obj  # centre on the optical axis
    R_ref_la, d_r = reference_lookat(K_r, R_ref, R_ref @ c_obj + t_ref)
    K_q = np.array([[500.0, 0, 319.5], [0, 510.0, 239.5], [0, 0, 1]])
    angle, d_q = 0.7, 650.0
    p = np.array([410.0, 120.0])
    n = np.linalg.solve(K_q, [p[0], p[1], 1.0])
    X = d_q * n / np.linalg.norm(n)
    R_q = look_at_rotation(n).T @ rot_z(angle) @ R_ref_la
    t_q = X - R_q @ c_obj
    f_r = 120.0
    f_q = 0.5 * (500 + 510)
    f_q_eff = math.sqrt(f_q**2 + np.sum((p - K_q[:2, 2]) ** 2))
    scale = (f_q_eff / d_q) / (f_r / d_r)  # apparent size ratio query / reference
    R_e, t_e = compose_pose(K_q, p, scale, angle, R_ref_la, d_r, f_r, c_obj)
    assert np.abs(R_e - R_q).max() < 1e-9 and np.abs(t_e - t_q).max() < 1e-6
    assert inplane_angle(look_at_rotation(n) @ R_q, R_ref_la) == pytest.approx(angle)


def test_detector_decoding_synthetic_peak():
    score = np.zeros((6, 8))
    score[2, 5] = 1.0
    score[4, 1] = 0.5
    log2s = np.zeros((6, 8))
    log2s[2, 5] = 0.5
    off = np.zeros((2, 6, 8))
    off[:, 2, 5] = [0.25, -0.5]
    px, scale, peak = decode_detection(score, log2s, off, stride=8)
    assert np.allclose(px, [(5 + 0.25 + 0.5) * 8 - 0.5, (2 - 0.5 + 0.5) * 8 - 0.5])
    assert scale == pytest.approx(2**0.5) and peak == 1.0


def test_votes_and_mean_shift():
    rng = np.random.default_rng(2)
    pts = rng.normal(0, 10, (50, 3))
    kp = np.array([1.0, 2.0, 3.0])
    off = pts - kp
    assert np.allclose(offsets_to_votes(pts, off), kp)
    off2 = np.stack([pts - kp, pts + kp], 1)
    v2 = offsets_to_votes(pts, off2)
    assert np.allclose(v2[:, 0], kp) and np.allclose(v2[:, 1], -kp)
    blob = rng.normal([10, 20, 30], 0.5, (60, 3))
    outl = rng.uniform(-100, 100, (25, 3))
    mode, inl = mean_shift(np.vstack([blob, outl]), bandwidth=3.0)
    assert np.linalg.norm(mode - blob.mean(0)) < 0.3
    assert inl[:60].mean() > 0.95 and inl[60:].mean() < 0.1


def test_fps_deterministic():
    rng = np.random.default_rng(7)
    pts = rng.normal(0, 1, (200, 3))
    a = farthest_point_sampling(pts, 8, 0)
    b = farthest_point_sampling(pts, 8, 0)
    assert np.array_equal(a, b) and len(set(a.tolist())) == 8 and a[0] == 0
    # the second point is the farthest from the first
    assert a[1] == int(np.argmax(np.linalg.norm(pts - pts[0], axis=1)))
    line = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [10, 0, 0]])
    assert farthest_point_sampling(line, 3, 0).tolist() == [0, 3, 2]


def test_crop_sampling_matches_mapping():
    img = np.zeros((40, 50, 3), np.float32)
    img[12, 31] = 1.0
    spec = CropSpec((30.0, 14.0), 16.0, (16, 16), 0.4)
    crop = sample_crop(img, spec, mode="nearest")[0].numpy()
    v, u = np.unravel_index(np.argmax(crop), crop.shape)
    uv = spec.to_crop(np.array([[31.0, 12.0]]))[0]
    assert abs(u - uv[0]) <= 0.75 and abs(v - uv[1]) <= 0.75
    spec0 = CropSpec((30.0, 14.0), 32.0, (16, 16))
    K = np.array([[100.0, 0, 24.5], [0, 100.0, 19.5], [0, 0, 1]])
    X = np.array([10.0, -3.0, 200.0])
    p = (K @ X)[:2] / X[2]
    assert np.allclose(spec0.to_crop(p)[0], (spec0.K_crop(K) @ X)[:2] / X[2])


def test_simam_inference_path_equals_training_formula():
    m = SimAM()
    x = torch.randn(2, 5, 6, 7) * 3 + 1
    with torch.no_grad():
        fast = m(x.clone())
    slow = x * m.gate(x)
    assert torch.allclose(fast, slow, rtol=1e-6, atol=1e-6)


def test_depth_normals_tilted_plane_and_edges():
    """Normals of a plane z = 500 + 0.5 x (mm) point towards the camera; pixels beside a depth
    jump or a hole get a zero normal instead of a bogus one."""
    from lightlab.models.data import depth_normals

    K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])
    vv, uu = np.mgrid[0:48, 0:64].astype(float)
    z = 500 / (1 - 0.5 * (uu - 32) / 100)  # the ray X = (u - cx) / f * z meets the plane
    expected = np.array([0.5, 0.0, -1.0]) / np.linalg.norm([0.5, 0.0, -1.0])
    n = depth_normals(K, z.astype(np.float32))
    assert np.abs(n - expected).max() < 1e-4
    z2 = z.copy()
    z2[:, 40:] += 200  # occlusion edge between columns 39 and 40
    z2[10, 10] = 0  # hole
    n2 = depth_normals(K, z2.astype(np.float32))
    assert np.all(n2[:, 39] == 0) and np.all(n2[:, 40] == 0)
    assert np.all(n2[10, 9:12] == 0) and np.all(n2[9:12, 10] == 0)
    assert np.abs(n2[13:, :38] - expected).max() < 1e-3
    assert np.allclose(np.linalg.norm(n2[:, 42:], axis=-1), 1, atol=1e-5)
    assert np.all(n2[:, 42:, 2] < 0)  # still facing the camera


# --------------------------------------------------------------- fused SimAM kernel (inference)
def _fused_or_skip():
    from lightlab.models import kernels

    if kernels._library() is None:
        pytest.skip(f"no fused SimAM kernel here: {kernels._state['reason']}")
    return kernels


@pytest.mark.parametrize("shape", [(1, 32, 128, 128), (2, 5, 6, 7), (1, 3, 1, 1), (1, 2, 1, 33), (3, 4, 31, 17)])
def test_fused_simam_matches_eager_formula(shape):
    """The C kernel (polynomial exp, blocked sums) agrees with the eager definition in float64
    to 2e-6 relative, on sizes that are and are not multiples of its 32-wide blocks, on
    HW = 1 (n clamps to 1), and on activations with an offset and a large range."""
    kernels = _fused_or_skip()
    g = torch.Generator().manual_seed(3)
    x = torch.relu(torch.randn(shape, generator=g) * 4 + 0.5) + torch.randn(shape, generator=g) * 1e-3
    x[0, 0] = 7.25  # a constant plane: v = 0, so lambda alone bounds the gate
    ref = (x.double() * SimAM().gate(x.double())).float()
    y = kernels.simam_forward(x, 1e-4)
    assert y is not None and y.shape == x.shape and y.data_ptr() != x.data_ptr()
    err = (y - ref).abs() / ref.abs().clamp_min(1e-30)
    assert float(err[ref != 0].max()) < 2e-6
    assert torch.equal(y[ref == 0], ref[ref == 0])


def test_fused_simam_used_only_for_inference_and_switchable(monkeypatch):
    kernels = _fused_or_skip()
    m = SimAM()
    x = torch.rand(1, 4, 9, 9)
    with torch.no_grad():
        fused = m(x)
        assert torch.equal(fused, kernels.simam_forward(x, m.lam))
        monkeypatch.setenv("LIGHTLAB_FUSED_SIMAM", "0")
        assert kernels.simam_forward(x, m.lam) is None
        eager = m(x)
        assert "LIGHTLAB_FUSED_SIMAM=0" in kernels.kernel_status()
    assert torch.allclose(fused, eager, rtol=2e-6, atol=0)
    monkeypatch.delenv("LIGHTLAB_FUSED_SIMAM")
    # autograd, float64 and non-contiguous inputs take the eager path
    assert kernels.simam_forward(x.double(), m.lam) is None
    assert kernels.simam_forward(x.transpose(2, 3), m.lam) is None
    xg = x.clone().requires_grad_(True)
    m(xg).sum().backward()
    assert xg.grad is not None


def test_fused_simam_records_the_same_gate_statistics(monkeypatch):
    """predict records gate statistics; with the kernel that costs no eager pass, and the
    statistics match the eager gate's mean and population std."""
    _fused_or_skip()
    m = SimAM()
    x = torch.relu(torch.randn(2, 8, 33, 20, generator=torch.Generator().manual_seed(5)))
    with torch.no_grad(), recording_gates():
        fused = m(x)
        fused_stats = dict(m.last_gate_stats)
        monkeypatch.setenv("LIGHTLAB_FUSED_SIMAM", "0")
        eager = m(x)
        eager_stats = dict(m.last_gate_stats)
    assert torch.allclose(fused, eager, rtol=2e-6, atol=0)
    assert abs(fused_stats["mean"] - eager_stats["mean"]) < 1e-6
    assert abs(fused_stats["std"] - eager_stats["std"]) < 1e-5


def test_fused_simam_missing_compiler_falls_back_with_one_warning(monkeypatch, tmp_path):
    from lightlab.models import kernels

    monkeypatch.setattr(kernels, "_state", {"lib": None, "tried": False, "reason": None})
    monkeypatch.setenv("LIGHTLAB_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "no-such-compiler")
    monkeypatch.setattr(kernels, "_compiler", lambda: None)
    x = torch.rand(1, 2, 5, 5)
    with pytest.warns(RuntimeWarning, match="fused CPU kernel is unavailable"):
        assert kernels.simam_forward(x, 1e-4) is None
    with torch.no_grad():
        y = SimAM()(x)  # no second warning, eager result
    assert torch.allclose(y, x * SimAM().gate(x), rtol=1e-6)
    assert "unavailable" in kernels.kernel_status()
