"""Blender Cycles side of ``tools/bench_vs_cycles.py``; runs with the bpy venv's python only.

bpy is never imported into the project's environment: the bench starts this script as a child
process with another interpreter (``--blender-python``), hands it the scene as a JSON file
(world-space meshes in an .npz, materials, envmap, OpenCV camera) and then sends one JSON
command per line on stdin. Blender prints its own progress on stdout, so every reply is one
line that starts with :data:`TAG` and the bench ignores the rest.

Commands (JSON objects, one per line):

- ``{"cmd": "render", "spp": 16, "seed": 3, "denoise": false, "out": "x.npy"}``: path-traced
  linear Rec.709 radiance (H, W, 3) float32, top row first, written to ``out``; replies
  ``{"seconds": render wall time}`` (``bpy.ops.render.render`` only; the EXR write and read
  back are timed apart as ``io_seconds``);
- ``{"cmd": "mask", "out": "m.npy"}``: object coverage (H, W) float32 in [0, 1] (the objects
  as white emitters, plane and world black, 64 spp box filter), for the alignment check;
- ``{"cmd": "quit"}``.

    /tmp/bpyenv/bin/python tools/_cycles_worker.py scene.json
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time

import bpy
import mathutils
import numpy as np

TAG = "@@CYCLES@@ "


def reply(obj: dict) -> None:
    """One tagged JSON line on the real stdout (Blender's own chatter goes there too)."""
    sys.stdout.write(TAG + json.dumps(obj) + "\n")
    sys.stdout.flush()


def clear_scene() -> None:
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj, do_unlink=True)
    for coll in (bpy.data.meshes, bpy.data.materials, bpy.data.cameras, bpy.data.lights):
        for block in list(coll):
            coll.remove(block)


def make_material(name: str, spec: dict):
    """A Cycles node material for one lightlab MaterialSpec (as a plain dict).

    lightlab's GGX roughness alpha is Blender's roughness squared (Blender: alpha = r^2), and
    Mitsuba's microfacet models are single-scattering GGX, hence ``distribution = 'GGX'``."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    kind = spec["kind"]
    if kind == "diffuse":
        bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
        bsdf.inputs["Color"].default_value = (*spec["base_color_rgb"], 1.0)
        bsdf.inputs["Roughness"].default_value = 0.0  # Lambertian, as Mitsuba's diffuse
    elif kind == "plastic":
        bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
        bsdf.distribution = "GGX"
        bsdf.inputs["Base Color"].default_value = (*spec["base_color_rgb"], 1.0)
        bsdf.inputs["Metallic"].default_value = 0.0
        bsdf.inputs["Roughness"].default_value = math.sqrt(spec["alpha"])
        bsdf.inputs["IOR"].default_value = spec["ior"]
        bsdf.inputs["Specular IOR Level"].default_value = 0.5  # F0 from the IOR, unscaled
    elif kind == "conductor":
        bsdf = nt.nodes.new("ShaderNodeBsdfMetallic")
        bsdf.distribution = "GGX"
        bsdf.fresnel_type = "PHYSICAL_CONDUCTOR"
        bsdf.inputs["IOR"].default_value = spec["eta_rgb"]
        bsdf.inputs["Extinction"].default_value = spec["k_rgb"]
        bsdf.inputs["Roughness"].default_value = math.sqrt(spec["alpha"])
    else:
        raise SystemExit(f"_cycles_worker: material kind {kind!r} is not mapped")
    nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    return mat


def emission_material(name: str, strength: float):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    em.inputs["Strength"].default_value = strength
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    return mat


def add_mesh(name: str, verts: np.ndarray, faces: np.ndarray, normals: np.ndarray | None, mat):
    """A mesh object from world-space arrays (m); ``normals`` (per vertex) make it smooth-shaded
    with exactly lightlab's normals, None leaves it flat."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts.tolist(), [], faces.tolist())
    me.update()
    if normals is not None:
        me.polygons.foreach_set("use_smooth", np.ones(len(me.polygons), dtype=bool))
        me.normals_split_custom_set_from_vertices(normals.tolist())
    else:
        me.polygons.foreach_set("use_smooth", np.zeros(len(me.polygons), dtype=bool))
    me.materials.append(mat)
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def setup_camera(scene, spec: dict) -> None:
    """OpenCV K, R_w2c, t (m) -> Blender camera. Blender looks down -Z with +Y up, OpenCV down +Z
    with +Y down: R_c2w_blender = R_w2c^T diag(1, -1, -1). With ``sensor_fit = 'HORIZONTAL'``
    the lens shift is in units of the image width, and Blender's pixel i spans [i, i + 1) while
    OpenCV's centre of pixel i is u = i, hence the 0.5 px terms."""
    W, H = spec["width"], spec["height"]
    K = np.asarray(spec["K"], dtype=np.float64)
    R_w2c = np.asarray(spec["R_w2c"], dtype=np.float64)
    t = np.asarray(spec["t_w2c_m"], dtype=np.float64)
    cam = bpy.data.cameras.new("cam")
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = 36.0
    cam.lens = K[0, 0] * cam.sensor_width / W
    cam.shift_x = (0.5 * W - 0.5 - K[0, 2]) / W
    cam.shift_y = (K[1, 2] + 0.5 - 0.5 * H) / W
    cam.clip_start = 0.001
    cam.clip_end = 1000.0
    obj = bpy.data.objects.new("cam", cam)
    scene.collection.objects.link(obj)
    M = np.eye(4)
    M[:3, :3] = R_w2c.T @ np.diag([1.0, -1.0, -1.0])
    M[:3, 3] = -R_w2c.T @ t
    obj.matrix_world = mathutils.Matrix(M.tolist())  # rows; a plain nested list is read as columns
    scene.camera = obj


def setup_world(scene, env: dict):
    """The equirect map as the world background. lightlab turns Mitsuba's map (Y-up) by rotX(90)
    then yaw: a world direction of azimuth phi = atan2(y, x) reads column u = (90 - phi + yaw) / 360
    (deg). Cycles reads u = (180 - phi') / 360 for its lookup vector, so that vector is the world
    direction turned by 90 - yaw deg about Z (the Mapping node of type VECTOR rotates it)."""
    world = bpy.data.worlds.new("env")
    world.use_nodes = True
    nt = world.node_tree
    nt.nodes.clear()
    coord = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.vector_type = "VECTOR"
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(90.0 - env["yaw_deg"]))
    tex = nt.nodes.new("ShaderNodeTexEnvironment")
    tex.image = bpy.data.images.load(env["path"])
    tex.image.colorspace_settings.name = "Linear Rec.709"
    tex.interpolation = "Linear"  # Mitsuba's envmap is bilinear too
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = env["scale"]
    out = nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], bg.inputs["Color"])
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    scene.world = world
    return bg


def setup_render(scene, spec: dict) -> None:
    """Path tracing on the CPU with nothing that biases or adapts: no adaptive sampling, no
    clamping, no glossy blur, box pixel filter (as lightlab's ``rfilter: box``), bounce limits
    from Mitsuba's max_depth (path vertices; Cycles counts bounces after the first hit)."""
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.use_adaptive_sampling = False
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.blur_glossy = 0.0
    c.caustics_reflective = True
    c.caustics_refractive = True
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    bounces = max(int(spec["max_depth"]) - 2, 0)
    for attr in ("max_bounces", "diffuse_bounces", "glossy_bounces", "transmission_bounces",
                 "transparent_max_bounces", "volume_bounces"):
        setattr(c, attr, bounces)
    c.use_animated_seed = False
    c.denoiser = "OPENIMAGEDENOISE"
    c.denoising_input_passes = "RGB_ALBEDO_NORMAL"
    c.denoising_use_gpu = False
    scene.render.threads_mode = "FIXED"
    scene.render.threads = int(spec["threads"])
    scene.render.use_persistent_data = True  # keep the BVH between renders, as lightlab keeps its scene
    scene.render.resolution_x = spec["width"]
    scene.render.resolution_y = spec["height"]
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    scene.render.film_transparent = False
    scene.view_settings.view_transform = "Standard"  # the bench tone-maps the linear EXR itself
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    s = scene.render.image_settings
    s.file_format = "OPEN_EXR"
    s.color_depth = "32"
    s.exr_codec = "NONE"
    s.color_mode = "RGB"


def read_exr(path: str, width: int, height: int) -> np.ndarray:
    """(H, W, 3) float32 linear radiance, top row first (Blender images are bottom-up)."""
    img = bpy.data.images.load(path)
    img.colorspace_settings.name = "Linear Rec.709"
    px = np.empty(width * height * img.channels, dtype=np.float32)
    img.pixels.foreach_get(px)
    arr = px.reshape(height, width, img.channels)[::-1, :, :3].copy()
    bpy.data.images.remove(img)
    return arr


def main() -> None:
    spec = json.loads(open(sys.argv[1], encoding="utf-8").read())
    clear_scene()
    scene = bpy.context.scene
    setup_render(scene, spec)
    setup_camera(scene, spec)
    bg = setup_world(scene, spec["envmap"])
    geo = np.load(spec["meshes_npz"])
    objects, materials = [], []
    for i, m in enumerate(spec["meshes"]):
        mat = make_material(f"mat{i}", m["material"])
        normals = geo[f"n{i}"] if m["smooth"] else None
        objects.append(add_mesh(m["name"], geo[f"v{i}"], geo[f"f{i}"], normals, mat))
        materials.append(mat)
    white, black = emission_material("mask_white", 1.0), emission_material("mask_black", 0.0)
    tmp = tempfile.mkdtemp(prefix="cycles_worker_")
    exr = os.path.join(tmp, "frame.exr")
    W, H = spec["width"], spec["height"]
    reply({"ready": True, "blender": bpy.app.version_string,
           "cycles_threads": scene.render.threads})
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        cmd = json.loads(line)
        if cmd["cmd"] == "quit":
            reply({"bye": True})
            break
        if cmd["cmd"] == "render":
            c = scene.cycles
            c.samples = int(cmd["spp"])
            c.seed = int(cmd["seed"])
            c.use_denoising = bool(cmd["denoise"])
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=False)
            t1 = time.perf_counter()
            bpy.data.images["Render Result"].save_render(exr)
            np.save(cmd["out"], read_exr(exr, W, H))
            reply({"seconds": t1 - t0, "io_seconds": time.perf_counter() - t1})
        elif cmd["cmd"] == "mask":
            # objects white emitters, plane and world black: coverage per pixel
            for obj, m in zip(objects, spec["meshes"]):
                obj.data.materials[0] = black if m["role"] == "plane" else white
            strength = bg.inputs["Strength"].default_value
            bg.inputs["Strength"].default_value = 0.0
            c = scene.cycles
            c.samples, c.seed, c.use_denoising = 64, 1, False
            bpy.ops.render.render(write_still=False)
            bpy.data.images["Render Result"].save_render(exr)
            np.save(cmd["out"], read_exr(exr, W, H)[..., 0])
            for obj, mat in zip(objects, materials):
                obj.data.materials[0] = mat
            bg.inputs["Strength"].default_value = strength
            reply({"done": True})
        else:
            reply({"error": f"unknown command {cmd['cmd']!r}"})


if __name__ == "__main__":
    main()
