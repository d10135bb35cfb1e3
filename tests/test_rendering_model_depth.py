"""Model-alone distance images (the renders of VSD) against the exact ray/box intersection of
:mod:`lightlab.testing.bop_data` at the same OpenCV pixel centres.

Tolerance: Mitsuba intersects in float32 with the mesh in mm, so distances agree to ~1e-4 mm at
300-800 mm (1e-3 asserted); the silhouettes agree on every pixel (box edges do not pass through
pixel centres in these poses)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lightlab.bop.gt_info import dist_from_depth
from lightlab.errors import LightlabError
from lightlab.rendering.model_depth import ModelDistanceCaster
from lightlab.testing.bop_data import _BOX_FACES, box_depth_mm, centred_K

HALF_MM = np.array([20.0, 15.0, 25.0])


def _box_mesh_mm():
    bits = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=np.float64)
    return (bits * 2.0 - 1.0) * HALF_MM, _BOX_FACES


@pytest.mark.parametrize("variant,size", [("llvm_ad_rgb", (160, 120)), ("scalar_rgb", (24, 18))])
def test_box_distance_matches_exact_raycast(variant, size):
    W, H = size
    caster = ModelDistanceCaster({7: _box_mesh_mm()}, variant)
    K = centred_K(W, H, W * 0.9)
    rng = np.random.default_rng(2)
    for _ in range(3):
        R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
        t = np.array([rng.uniform(-20, 20), rng.uniform(-15, 15), rng.uniform(250, 400)])
        got = caster.distance(7, R, t, K, W, H)
        assert got.window is not None and got.window != (0, W, 0, H)  # only the model's box is cast
        full = got.full(W, H)
        want = dist_from_depth(box_depth_mm(K, W, H, R, t, HALF_MM), K)
        assert ((full > 0) == (want > 0)).all() and (want > 0).sum() >= 5
        np.testing.assert_allclose(full[want > 0], want[want > 0], rtol=0, atol=1e-3)


def test_off_image_and_errors():
    caster = ModelDistanceCaster({7: _box_mesh_mm()}, "llvm_ad_rgb")
    K = centred_K(64, 48, 60.0)
    off = caster.distance(7, np.eye(3), np.array([5000.0, 0.0, 300.0]), K, 64, 48)
    assert off.window is None and not off.full(64, 48).any()
    with pytest.raises(LightlabError, match="no model"):
        caster.distance(3, np.eye(3), np.array([0.0, 0.0, 300.0]), K, 64, 48)
    with pytest.raises(LightlabError, match="face index"):
        ModelDistanceCaster({1: (np.zeros((3, 3)), np.array([[0, 1, 5]]))}, "llvm_ad_rgb")


def test_kernel_rays_are_bit_equal_to_the_numpy_rays():
    """The rays built inside the Dr.Jit kernel (many poses, one launch) equal, bit for bit in
    float32, frames.pixel_rays_world_window's float64 rays rounded to float32: e_vsd cannot
    move by where the rays are built."""
    from lightlab.rendering import frames
    from lightlab.rendering.model_depth import _jit_rays

    ModelDistanceCaster({7: _box_mesh_mm()}, "llvm_ad_rgb")  # sets the variant
    rng = np.random.default_rng(5)
    cams = []
    for i in range(12):
        u0, v0 = int(rng.integers(0, 100)), int(rng.integers(0, 80))
        K = np.array([[rng.uniform(150, 300), 0, rng.uniform(60, 70)], [0, rng.uniform(150, 300), 47.3], [0, 0, 1]])
        t = rng.normal(size=3) * 40 + [0, 0, 500.0]
        cams.append(((u0, u0 + 1 + i * 5, v0, v0 + 3 + i), Rotation.random(random_state=i).as_matrix(), t, K))
    o, d, n = _jit_rays(cams)
    want = [frames.pixel_rays_world_window(K, w, R, t) for w, R, t, K in cams]
    want_d = np.concatenate([w[0] for w in want]).astype(np.float32)
    want_o = np.concatenate([np.broadcast_to(w[1], w[0].shape) for w in want]).astype(np.float32)
    got_d = np.stack([np.array(c) for c in (d.x, d.y, d.z)], axis=1)
    got_o = np.stack([np.array(c) for c in (o.x, o.y, o.z)], axis=1)
    assert n == len(want_d) > 1000
    assert np.array_equal(got_d, want_d) and np.array_equal(got_o, want_o)


def test_spans_of_the_enclosing_polytope_lose_no_hit():
    """The Dr.Jit caster casts only the row spans that a polytope enclosing the model can cover:
    on a thin, non-convex model (a flat L of two boxes) in many poses, its distances are bit
    for bit those of casting every pixel of the projected box of the vertices."""
    from lightlab.rendering import model_depth as M

    a, f = _box_mesh_mm()
    a = a * [2.0, 0.2, 0.1]  # 80 x 6 x 5 mm
    b = a[:, [1, 0, 2]] + [37.0, 37.0, 0.0]  # the L's other arm
    verts, faces = np.concatenate([a, b]), np.concatenate([f, f + 8])
    caster = ModelDistanceCaster({3: (verts, faces)}, "llvm_ad_rgb")
    poly = caster._models[3][3]
    assert poly is not None and len(poly) < 200
    # the polytope holds every vertex (its support along its own directions is the model's)
    assert np.all(poly.min(axis=0) <= verts.min(axis=0) + 1e-9) and np.all(poly.max(axis=0) >= verts.max(axis=0) - 1e-9)
    W, H = 96, 72
    K = centred_K(W, H, 80.0)
    rng = np.random.default_rng(9)
    poses = [(Rotation.random(random_state=i).as_matrix(), np.array([*rng.uniform(-30, 30, 2), rng.uniform(150, 300)]),
              K) for i in range(40)]
    # the long arm along the optical axis, partly behind the camera: the whole image, no spans
    poses.append((Rotation.from_euler("y", 90, degrees=True).as_matrix(), np.array([0.0, 0.0, 20.0]), K))
    got = caster.distances(3, poses, W, H)
    wins, spans = M._windows(verts, poses, W, H, poly=poly)
    assert spans[-1] is None and wins[-1] == (0, W, 0, H)
    cast = [sum(int((s[1] - s[0]).sum()) for s in spans[:-1])]
    full = 0
    for md, (R, t, K_) in zip(got[:-1], poses[:-1]):
        ref = M._windows(verts, [(R, t, K_)], W, H)[0][0]  # the vertices' box, every pixel cast
        want = caster._cast_jit(caster._models[3][0], *M._jit_rays([(ref, R, t, K_)]))
        u0, u1, v0, v1 = ref
        full += (u1 - u0) * (v1 - v0)
        want_img = np.zeros((H, W))
        want_img[v0:v1, u0:u1] = np.where(np.isfinite(want), want, 0.0).reshape(v1 - v0, u1 - u0)
        assert np.array_equal(md.full(W, H), want_img)
    assert (np.concatenate([m.full(W, H).ravel() for m in got[:-1]]) > 0).sum() > 1000
    assert cast[0] < 0.8 * full  # the spans skip part of the boxes
