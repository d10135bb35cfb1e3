"""Small hand-built scenes (trimesh primitives) for tests, smoke checks and benchmarks.

Independent of the asset library on purpose: every number here is easy to compute by hand.
"""

from __future__ import annotations

import numpy as np
import trimesh

from lightlab.types import (DirectionalLight, Instance, MaterialSpec, ObjectModel, PartSpec, PointLight,
                            SceneSpec, SupportSpec, ViewSpec)

GREY = MaterialSpec(kind="diffuse", name="grey", base_color_rgb=(0.5, 0.5, 0.5))
WHITE = MaterialSpec(kind="diffuse", name="white", base_color_rgb=(0.8, 0.8, 0.8))


def part_from_trimesh(mesh: trimesh.Trimesh, name: str, material: MaterialSpec = GREY,
                      smooth: bool = False) -> PartSpec:
    """A PartSpec (m) from a trimesh mesh; ``smooth`` keeps its vertex normals."""
    return PartSpec(name=name, vertices_m=np.asarray(mesh.vertices, dtype=np.float64),
                    faces=np.asarray(mesh.faces, dtype=np.int64), material=material,
                    vertex_normals=np.asarray(mesh.vertex_normals, dtype=np.float64) if smooth else None)


def sphere_model(obj_id: int, radius_m: float, material: MaterialSpec = GREY,
                 subdivisions: int = 3) -> ObjectModel:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_m)
    return ObjectModel(obj_id=obj_id, name=f"sphere{obj_id}",
                       parts=(part_from_trimesh(m, "body", material, smooth=True),))


def box_model(obj_id: int, extents_m, material: MaterialSpec = GREY) -> ObjectModel:
    m = trimesh.creation.box(extents=extents_m)
    return ObjectModel(obj_id=obj_id, name=f"box{obj_id}", parts=(part_from_trimesh(m, "body", material),))


def look_at_view(im_id: int, eye_m, target_m, K: np.ndarray, width: int, height: int,
                 seed: int = 1, up=(0.0, 0.0, 1.0)) -> ViewSpec:
    """OpenCV extrinsics of a camera at ``eye_m`` looking at ``target_m`` (image-up ~ ``up``)."""
    eye = np.asarray(eye_m, dtype=np.float64)
    z = np.asarray(target_m, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    if abs(np.dot(up, z)) > 0.999:
        up = np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)  # OpenCV +X right; then +Y = Z x X points down
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_w2c = np.stack([x, y, z], axis=0)
    return ViewSpec(im_id=im_id, K=np.asarray(K, dtype=np.float64), width=width, height=height,
                    R_w2c=R_w2c, t_w2c_m=-R_w2c @ eye, render_seed=seed, noise_seed=seed + 1)


def simple_K(width: int, height: int, f_px: float, dx: float = 0.0, dy: float = 0.0) -> np.ndarray:
    """Square-pixel K with the principal point offset (dx, dy) px from the image centre."""
    return np.array([[f_px, 0.0, width / 2 - 0.5 + dx], [0.0, f_px, height / 2 - 0.5 + dy],
                     [0.0, 0.0, 1.0]])


def demo_scene(width: int = 64, height: int = 48) -> SceneSpec:
    """Two objects on a 1 m support, an envmap-free key point light and a directional fill."""
    K = simple_K(width, height, 0.9 * width)
    objs = (Instance(sphere_model(1, 0.05), np.eye(3), np.array([0.0, 0.0, 0.05]), gt_id=0),
            Instance(box_model(2, (0.08, 0.08, 0.08)), np.eye(3), np.array([0.1, 0.05, 0.04]), gt_id=1))
    lights = (PointLight(name="bulb", group="key", position_m=(0.3, -0.3, 0.6),
                        intensity_cd=100.0),
              DirectionalLight(name="fill", group="ambient", direction=(0.2, 0.3, -1.0), irradiance_lux=300.0))
    view = look_at_view(0, (0.0, -0.6, 0.4), (0.03, 0.0, 0.04), K, width, height, seed=7)
    return SceneSpec(split="test", scene_id=1, instances=objs,
                     support=SupportSpec(size_m=1.0, material=WHITE), lights=lights,
                     views=(view,), probe_position_m=np.array([0.05, 0.02, 0.05]))
