"""BOP writer: round trip through the reader, deterministic bytes, PLY, models_info, links."""

import os

import numpy as np
import pytest
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation

from lightlab.bop.reader import BopDataset
from lightlab.testing.bop_data import box_model
from lightlab.bop.writer import (SceneWriter, link_or_copy, mesh_diameter, model_info, ply_bytes,
                                 write_camera_json, write_models, write_test_targets)
from lightlab.io.atomic import read_exr, read_json, read_png
from lightlab.types import MaterialSpec, ObjectModel, PartSpec

W, H = 12, 9
K = np.array([[90.0, 0.0, W / 2 - 0.5], [0.0, 91.0, H / 2 - 0.5], [0.0, 0.0, 1.0]])


def _image_data(rng):
    R1 = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    R2 = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    gt = [(3, R1, rng.normal(size=3) * 100 + [0, 0, 500]), (1, R2, rng.normal(size=3) * 100 + [0, 0, 700])]
    m1 = np.zeros((H, W), bool)
    m1[2:6, 3:9] = True
    mv1 = m1.copy()
    mv1[2:4, 3:5] = False
    m2 = np.zeros((H, W), bool)
    infos = [{"bbox_obj": [3, 2, 5, 3], "bbox_visib": [3, 2, 5, 3], "px_count_all": 24, "px_count_valid": 24,
              "px_count_visib": 20, "visib_fract": 20 / 24},
             {"bbox_obj": [-1] * 4, "bbox_visib": [-1] * 4, "px_count_all": 0, "px_count_valid": 0,
              "px_count_visib": 0, "visib_fract": 0.0}]
    depth = rng.integers(0, 65536, size=(H, W)).astype(np.uint16)
    rgb = rng.integers(0, 256, size=(H, W, 3)).astype(np.uint8)
    hdr = (rng.random((H, W, 3)) * 1e6).astype(np.float32)
    return gt, infos, [m1, m2], [mv1, m2], depth, rgb, hdr


def _write(root, seed=0):
    rng = np.random.default_rng(seed)
    R_w2c = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    t_w2c = np.array([1.25, -3.5, 812.0])
    w = SceneWriter(root, "test_L3", 2)
    data = {}
    for im_id in (0, 7):
        gt, infos, masks, masks_visib, depth, rgb, hdr = _image_data(rng)
        w.add_image(im_id, K, R_w2c, t_w2c, 0.1, gt, infos, masks, masks_visib, depth, rgb_uint8=rgb,
                    hdr_float32=hdr, light_record={"level": "L3", "illuminance_lux": 1000.0, "ev100": 8.64})
        data[im_id] = (gt, infos, masks, masks_visib, depth, rgb, hdr)
    w.finish()
    return data, R_w2c, t_w2c


def test_scene_round_trip_through_reader(tmp_path):
    data, R_w2c, t_w2c = _write(tmp_path)
    ds = BopDataset(tmp_path)
    assert ds.splits() == ["test_L3"] and ds.scene_ids("test_L3") == [2]
    cams = ds.scene_camera("test_L3", 2)
    gts = ds.scene_gt("test_L3", 2)
    infos = ds.scene_gt_info("test_L3", 2)
    light = ds.scene_light("test_L3", 2)
    assert sorted(cams) == sorted(gts) == sorted(infos) == sorted(light) == [0, 7]
    raw_cam = read_json(tmp_path / "test_L3/000002/scene_camera.json")
    assert sorted(raw_cam["0"]) == ["cam_K", "cam_R_w2c", "cam_t_w2c", "depth_scale"]
    for im_id, (gt, info, masks, masks_visib, depth, rgb, hdr) in data.items():
        np.testing.assert_array_equal(cams[im_id]["cam_K"], K)
        np.testing.assert_array_equal(cams[im_id]["cam_R_w2c"], R_w2c)  # full repr precision
        np.testing.assert_array_equal(cams[im_id]["cam_t_w2c"], t_w2c)
        assert cams[im_id]["depth_scale"] == 0.1
        for g, (obj_id, R, t) in zip(gts[im_id], gt):
            assert g["obj_id"] == obj_id
            np.testing.assert_array_equal(g["cam_R_m2c"], R)
            np.testing.assert_array_equal(g["cam_t_m2c"], t)
        assert infos[im_id] == info
        assert light[im_id]["illuminance_lux"] == 1000.0
        dpng = read_png(ds.image_path("test_L3", 2, im_id, "depth"))
        assert dpng.dtype == np.uint16
        np.testing.assert_array_equal(dpng, depth)
        np.testing.assert_allclose(ds.read_depth_mm("test_L3", 2, im_id), depth * 0.1)
        np.testing.assert_array_equal(read_png(ds.image_path("test_L3", 2, im_id, "rgb")), rgb)
        np.testing.assert_array_equal(read_exr(tmp_path / f"test_L3/000002/hdr/{im_id:06d}.exr"), hdr)
        for gt_id in range(2):
            for visib, ref in ((False, masks[gt_id]), (True, masks_visib[gt_id])):
                m = read_png(ds.mask_path("test_L3", 2, im_id, gt_id, visib))
                assert m.dtype == np.uint8 and set(np.unique(m)) <= {0, 255}
                np.testing.assert_array_equal(m > 0, ref)
    coco = read_json(tmp_path / "test_L3/000002/scene_gt_coco.json")
    assert [im["file_name"] for im in coco["images"]] == ["rgb/000000.png", "rgb/000007.png"]
    assert [c["id"] for c in coco["categories"]] == [1, 3]
    assert len(coco["annotations"]) == 2  # the invisible instances get none
    assert coco["annotations"][0]["bbox"] == [3, 2, 6, 4] and coco["annotations"][0]["area"] == 20
    assert [a["id"] for a in coco["annotations"]] == [0, 1]


def test_json_bytes_identical_when_written_twice(tmp_path):
    _write(tmp_path / "a")
    _write(tmp_path / "b")
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) == 4 + 1 + 2 * (3 + 4)  # 4 JSONs + light; per image depth, rgb, hdr, 2+2 masks
    for rel in files:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    assert not list(tmp_path.rglob("*.lightlab-tmp"))
    text = (tmp_path / "a/test_L3/000002/scene_gt.json").read_text()
    assert text.startswith('{\n  "0": [{"cam_R_m2c": [') and text.count("\n") == 4  # "{", two images, "}"


def test_writer_rejects_inconsistent_input(tmp_path):
    w = SceneWriter(tmp_path, "test", 0)
    z = np.zeros((H, W), np.uint16)
    with pytest.raises(ValueError):
        w.add_image(0, K, None, None, 1.0, [(1, np.eye(3), np.zeros(3))], [], [], [], z)
    with pytest.raises(ValueError):
        w.add_image(0, K, None, None, 1.0, [], [], [], [], z.astype(np.int32))
    w.add_image(0, K, None, None, 1.0, [], [], [], [], z, light_record={"level": "L1"})
    w.add_image(1, K, None, None, 1.0, [], [], [], [], z)
    with pytest.raises(ValueError):
        w.add_image(1, K, None, None, 1.0, [], [], [], [], z)
    with pytest.raises(ValueError):
        w.finish()  # image 1 has no light record


def test_geometry_links_across_levels(tmp_path):
    z = np.full((H, W), 4000, np.uint16)
    m = np.zeros((H, W), bool)
    m[1:3, 1:4] = True
    info = {"bbox_obj": [1, 1, 2, 1], "bbox_visib": [1, 1, 2, 1], "px_count_all": 6, "px_count_valid": 6,
            "px_count_visib": 6, "visib_fract": 1.0}
    gt = [(1, np.eye(3), np.array([0.0, 0.0, 400.0]))]
    w1 = SceneWriter(tmp_path, "test_L1", 0)
    w1.add_image(0, K, None, None, 0.1, gt, [info], [m], [m], z)
    w1.finish()
    w2 = SceneWriter(tmp_path, "test_L2", 0, geometry_from=tmp_path / "test_L1/000000")
    z2 = z.copy()
    z2[0, 0] = 1  # depth differs -> written, not linked
    w2.add_image(0, K, None, None, 0.1, gt, [info], [m], [m], z2)
    w2.finish()
    a, b = tmp_path / "test_L1/000000", tmp_path / "test_L2/000000"
    assert os.path.samefile(a / "mask/000000_000000.png", b / "mask/000000_000000.png")
    assert os.path.samefile(a / "mask_visib/000000_000000.png", b / "mask_visib/000000_000000.png")
    assert not os.path.samefile(a / "depth/000000.png", b / "depth/000000.png")
    assert read_png(b / "depth/000000.png")[0, 0] == 1
    assert (a / "scene_gt.json").read_bytes() == (b / "scene_gt.json").read_bytes()


def test_link_or_copy_replaces_atomically(tmp_path):
    src = tmp_path / "src.bin"
    src.write_bytes(b"abc")
    dst = tmp_path / "sub" / "dst.bin"
    dst.parent.mkdir()
    dst.write_bytes(b"old")
    link_or_copy(src, dst)
    assert dst.read_bytes() == b"abc" and os.path.samefile(src, dst)
    assert sorted(p.name for p in dst.parent.iterdir()) == ["dst.bin"]


def _parse_binary_ply(blob):
    """Independent reader of the layout bop_toolkit's load_ply expects."""
    end = blob.index(b"end_header\n") + len(b"end_header\n")
    header = blob[:end].decode().splitlines()
    assert header[:2] == ["ply", "format binary_little_endian 1.0"]
    nv = int(header[2].split()[-1])
    props = [ln.split()[-1] for ln in header if ln.startswith("property float")]
    nf = int([ln for ln in header if ln.startswith("element face")][0].split()[-1])
    assert "property list uchar int vertex_indices" in header
    v = np.frombuffer(blob, dtype="<f4", count=nv * len(props), offset=end).reshape(nv, len(props))
    f = np.frombuffer(blob, dtype=np.dtype([("n", "u1"), ("i", "<i4", (3,))]), count=nf,
                      offset=end + v.nbytes)
    assert end + v.nbytes + f.nbytes == len(blob)
    return props, v, f


def test_ply_round_trip_and_layout(tmp_path):
    import trimesh

    model = box_model(4, (0.04, 0.02, 0.03))
    infos = write_models(tmp_path, [model])
    verts_mm, faces = model.merged_mesh_mm()
    for sub in ("models", "models_eval"):
        path = tmp_path / sub / "obj_000004.ply"
        mesh = trimesh.load(path, process=False, force="mesh")
        np.testing.assert_allclose(mesh.vertices, verts_mm, atol=1e-4)
        np.testing.assert_array_equal(mesh.faces, faces)
        props, v, f = _parse_binary_ply(path.read_bytes())
        assert props == ["x", "y", "z", "nx", "ny", "nz"]
        assert (f["n"] == 3).all()
        np.testing.assert_array_equal(f["i"], faces)
        np.testing.assert_allclose(np.linalg.norm(v[:, 3:], axis=1), 1.0, atol=1e-6)
        # Corner normals of a box point outwards, along the corner's octant.
        assert (np.sign(v[:, 3:]) == np.sign(v[:, :3])).all()
        info = read_json(tmp_path / sub / "models_info.json")
        assert list(info) == ["4"]
        assert info["4"]["diameter"] == pytest.approx(np.sqrt(40**2 + 20**2 + 30**2), abs=1e-4)
        assert info["4"]["min_x"] == pytest.approx(-20.0, abs=1e-5)
        assert info["4"]["size_y"] == pytest.approx(20.0, abs=1e-5)
        assert info["4"] == infos[4]
    assert (tmp_path / "models/obj_000004.ply").read_bytes() == ply_bytes(
        verts_mm, faces, np.asarray(trimesh.load(tmp_path / "models/obj_000004.ply", process=False).vertex_normals))


def test_models_info_symmetries_and_errors(tmp_path):
    base = box_model(2, (0.01, 0.01, 0.02))
    sym = ObjectModel(2, "cyl", base.parts, symmetries_discrete=((1.0, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1),),
                      symmetries_continuous=({"axis": (0, 0, 1), "offset": (0, 0, 0)},))
    info = write_models(tmp_path, [sym])[2]
    assert info["symmetries_discrete"] == [[1.0, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]]
    assert info["symmetries_continuous"] == [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}]
    with pytest.raises(ValueError):
        write_models(tmp_path, [sym, sym])
    distractor = ObjectModel(0, "clutter", base.parts)
    assert list(write_models(tmp_path / "d", [distractor, base])) == [2]
    assert sorted(p.name for p in (tmp_path / "d/models").iterdir()) == ["models_info.json", "obj_000002.ply"]
    with pytest.raises(ValueError):
        ply_bytes(np.zeros((3, 3)), np.array([[0, 1, 3]]))


def test_diameter_matches_brute_force():
    rng = np.random.default_rng(11)
    pts = rng.normal(size=(400, 3)) * [30.0, 10.0, 5.0]
    assert mesh_diameter(pts) == pytest.approx(pdist(pts).max(), rel=1e-12)
    flat = np.c_[rng.random((50, 2)) * 10, np.zeros(50)]  # coplanar: hull fails, brute force
    assert mesh_diameter(flat) == pytest.approx(pdist(flat).max(), rel=1e-12)
    info = model_info(pts)
    assert info["size_x"] == pytest.approx(np.ptp(pts[:, 0])) and info["min_z"] == pts[:, 2].min()


def test_camera_json_and_targets(tmp_path):
    write_camera_json(tmp_path, K, W, H, 0.1)
    cam = read_json(tmp_path / "camera.json")
    assert cam == {"cx": 5.5, "cy": 4.0, "depth_scale": 0.1, "fx": 90.0, "fy": 91.0, "height": 9, "width": 12}
    t = [{"scene_id": 1, "im_id": 3, "obj_id": 2, "inst_count": 1},
         {"scene_id": 0, "im_id": 5, "obj_id": 1, "inst_count": 2},
         {"scene_id": 1, "im_id": 3, "obj_id": 1, "inst_count": 1}]
    write_test_targets(tmp_path, t)
    t19 = read_json(tmp_path / "test_targets_bop19.json")
    assert [(x["scene_id"], x["im_id"], x["obj_id"]) for x in t19] == [(0, 5, 1), (1, 3, 1), (1, 3, 2)]
    assert read_json(tmp_path / "test_targets_bop24.json") == [{"im_id": 5, "scene_id": 0},
                                                               {"im_id": 3, "scene_id": 1}]


def test_part_normals_are_used(tmp_path):
    v = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]], float)
    n = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 1]], float)
    part = PartSpec("tri", v, np.array([[0, 1, 2]]), MaterialSpec(kind="diffuse"), vertex_normals=n)
    write_models(tmp_path, [ObjectModel(1, "tri", (part,))])
    _, arr, _ = _parse_binary_ply((tmp_path / "models/obj_000001.ply").read_bytes())
    np.testing.assert_array_equal(arr[:, 3:], n)
    np.testing.assert_allclose(arr[:, :3], v * 1000, atol=1e-5)
