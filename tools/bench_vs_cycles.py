"""lightlab (Mitsuba 3) vs Blender Cycles: time to reach a display-referred RMSE, same scene.

One scene on both sides: a glossy plastic figurine (``plastic_blue_glossy``, GGX alpha 0.05)
and a polished aluminium can (``aluminium_polished``, alpha 0.01; Cycles gets Mitsuba's own
RGB eta/k of Al) on a grey diffuse plane, lit only by a shipped env map (``studio`` by
default), one OpenCV camera at 320x240. lightlab renders through its own path
(:class:`~lightlab.rendering.scene.SceneRenderer`: ``render_group``, ``render_aux`` and the OIDN
:class:`~lightlab.rendering.denoise.Denoiser`). Cycles runs in ``tools/_cycles_worker.py``
under the bpy venv's python (``--blender-python``), so bpy never enters this environment; it
gets the very same world-space triangles and vertex normals (an .npz), the camera converted
from K (lens shift for the principal point), path tracing on the CPU, adaptive sampling,
clamping and glossy blur off, box pixel filter, the same bounce limit, and its OIDN denoiser
(albedo + normal) for the denoised arm.

Each engine is compared with its own reference (``--ref-spp``, rendered in passes of
``--ref-pass-spp`` with distinct seeds; the reference's own RMSE is half the RMSE between its
two halves and is printed). Both sides' linear radiance goes through one display transform:
one exposure (0.18 / median luminance of lightlab's reference, applied to both), sRGB OETF,
clip to [0, 1]. Per spp of the ladder: wall time of the render (lightlab denoised: render +
aux + OIDN; Cycles denoised: its render with denoising on), RMSE against the reference. Time to
RMSE 0.02 / 0.01 (with the reference's own error removed in quadrature) is interpolated log-log
between ladder points; ratios are Cycles time /
lightlab time (> 1: lightlab faster). The engines run interleaved (lightlab spp s, Cycles spp s,
...) so both see the same load on a shared machine; one-off costs (scene build, JIT, BVH) are
taken before the ladder by warm-up renders and reported apart. Alignment: IoU of the object
masks (lightlab's ray-cast instance mask vs Cycles' coverage of white-emitting objects > 0.5),
also with the Cycles mask shifted by one pixel, which must score lower.

    python tools/bench_vs_cycles.py [--blender-python /tmp/bpyenv/bin/python] [--out bench_out]
        [--spp 1 2 4 8 16 32 64 128 256] [--ref-spp 4096] [--repeats 2] [--envmap studio]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lightlab.assets.envmaps import scenes_root  # noqa: E402
from lightlab.assets.library import load_builtin_object  # noqa: E402
from lightlab.lighting.photometry import luminance_nit  # noqa: E402
from lightlab.rendering.scene import SceneRenderer  # noqa: E402
from lightlab.rendering.variants import resolve_variant  # noqa: E402
from lightlab.testing.simple_scene import look_at_view, simple_K  # noqa: E402
from lightlab.types import EnvmapLight, Instance, MaterialSpec, RenderSettings, SceneSpec, SupportSpec  # noqa: E402

TAG = "@@CYCLES@@ "
TARGETS_RMSE = (0.02, 0.01)
GROUP = "env"
PLANE = MaterialSpec(kind="diffuse", name="table_grey", base_color_rgb=(0.3, 0.3, 0.3))


# ---------------------------------------------------------------------------- scene
def build_scene(width: int, height: int, envmap: str, max_depth: int) -> tuple[SceneSpec, RenderSettings]:
    """The benchmark scene: figurine (glossy plastic) and can (polished Al) standing on a 0.8 m
    plane, the env map only, one view with the principal point off centre (tests the shift)."""
    figurine = load_builtin_object("figurine", 1)
    can = load_builtin_object("can", 2)
    instances = []
    for gt_id, (model, xy, yaw_deg) in enumerate(((figurine, (-0.06, 0.0), 30.0), (can, (0.08, 0.03), 0.0))):
        c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        z_min = min(float((p.vertices_m @ R.T)[:, 2].min()) for p in model.parts)
        instances.append(Instance(model, R, np.array([xy[0], xy[1], -z_min]), gt_id=gt_id))
    K = simple_K(width, height, 0.95 * width, dx=4.0, dy=-3.0)
    view = look_at_view(0, (0.05, -0.42, 0.26), (0.01, 0.01, 0.05), K, width, height, seed=11)
    light = EnvmapLight(name="env", group=GROUP, envmap_path=str(scenes_root() / "envmaps" / f"{envmap}.exr"),
                        envmap_source=f"builtin:{envmap}", yaw_deg=0.0, scale=1.0)
    scene = SceneSpec(split="test", scene_id=1, instances=tuple(instances),
                      support=SupportSpec(size_m=0.8, material=PLANE), lights=(light,), views=(view,),
                      probe_position_m=np.array([0.0, 0.0, 0.05]))
    settings = RenderSettings(variant=resolve_variant("auto").variant, spp=16, max_depth=max_depth,
                              rfilter="box", denoise="oidn")
    return scene, settings


def material_for_cycles(m: MaterialSpec) -> dict:
    """The MaterialSpec as plain numbers for the worker; a conductor preset becomes the RGB
    eta/k Mitsuba itself uses in this variant (read back from the loaded BSDF)."""
    if m.kind == "diffuse":
        return {"kind": "diffuse", "base_color_rgb": list(m.base_color_rgb)}
    if m.kind == "plastic":
        return {"kind": "plastic", "base_color_rgb": list(m.base_color_rgb), "alpha": float(m.alpha),
                "ior": float(m.ior)}
    if m.kind == "conductor" and m.alpha_u is None:
        import mitsuba as mi

        params = mi.traverse(mi.load_dict({"type": "conductor", "material": m.conductor}))
        return {"kind": "conductor", "alpha": float(m.alpha),
                "eta_rgb": [float(x) for x in np.array(params["eta.value"]).ravel()],
                "k_rgb": [float(x) for x in np.array(params["k.value"]).ravel()]}
    raise SystemExit(f"bench_vs_cycles: material {m.name!r} ({m.kind}) has no Cycles mapping here")


def export_for_cycles(scene: SceneSpec, settings: RenderSettings, width: int, height: int, threads: int,
                      out: Path) -> Path:
    """scene.json + meshes.npz for the worker: world-space vertices (m), faces and normals of
    every part exactly as SceneRenderer builds them, the plane as two triangles."""
    arrays, meshes = {}, []
    for inst in scene.instances:
        for part in inst.model.parts:
            i = len(meshes)
            arrays[f"v{i}"] = part.vertices_m @ inst.R_m2w.T + inst.t_m2w_m
            arrays[f"f{i}"] = np.asarray(part.faces, dtype=np.int64)
            smooth = part.vertex_normals is not None
            if smooth:
                n = part.vertex_normals @ inst.R_m2w.T
                arrays[f"n{i}"] = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            meshes.append({"name": f"{inst.model.name}_{part.name}", "smooth": smooth, "role": "object",
                           "material": material_for_cycles(part.material)})
    h = 0.5 * scene.support.size_m
    i = len(meshes)
    arrays[f"v{i}"] = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    arrays[f"f{i}"] = np.array([[0, 1, 2], [0, 2, 3]])
    meshes.append({"name": "plane", "smooth": False, "role": "plane",
                   "material": material_for_cycles(scene.support.material)})
    np.savez(out / "meshes.npz", **arrays)
    view, light = scene.views[0], scene.lights[0]
    spec = {"width": width, "height": height, "K": view.K.tolist(), "R_w2c": view.R_w2c.tolist(),
            "t_w2c_m": view.t_w2c_m.tolist(), "max_depth": settings.max_depth, "threads": threads,
            "meshes_npz": str(out / "meshes.npz"), "meshes": meshes,
            "envmap": {"path": light.envmap_path, "yaw_deg": light.yaw_deg, "scale": light.scale}}
    path = out / "cycles_scene.json"
    path.write_text(json.dumps(spec, indent=1), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------- Cycles worker
class CyclesWorker:
    """The bpy child process; :meth:`call` sends one command and waits for its tagged reply."""

    def __init__(self, python: str, scene_json: Path, log_path: Path):
        self._log = open(log_path, "w", encoding="utf-8")
        t0 = time.perf_counter()
        self._proc = subprocess.Popen(["nice", "-n", "19", python, str(ROOT / "tools" / "_cycles_worker.py"),
                                       str(scene_json)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=self._log, text=True, bufsize=1)
        self.info = self._read()
        self.startup_s = time.perf_counter() - t0

    def _read(self) -> dict:
        for line in self._proc.stdout:
            if line.startswith(TAG):
                return json.loads(line[len(TAG):])
            self._log.write(line)
        raise RuntimeError(f"the Cycles worker exited (rc {self._proc.wait()}); see {self._log.name}")

    def call(self, **cmd) -> dict:
        self._proc.stdin.write(json.dumps(cmd) + "\n")
        self._proc.stdin.flush()
        rep = self._read()
        if "error" in rep:
            raise RuntimeError(rep["error"])
        return rep

    def render(self, spp: int, seed: int, denoise: bool, tmp: Path) -> tuple[np.ndarray, float]:
        out = tmp / "cycles_frame.npy"
        rep = self.call(cmd="render", spp=spp, seed=seed, denoise=denoise, out=str(out))
        return np.load(out), float(rep["seconds"])

    def close(self) -> None:
        try:
            self.call(cmd="quit")
        finally:
            self._proc.wait(timeout=60)
            self._log.close()


# ---------------------------------------------------------------------------- metrics
def display(linear: np.ndarray, exposure: float) -> np.ndarray:
    """Display-referred sRGB in [0, 1]: exposure, clip, sRGB OETF (IEC 61966-2-1)."""
    x = np.clip(np.asarray(linear, dtype=np.float64) * exposure, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def time_to_rmse(times_s: list[float], errors: list[float], target: float) -> tuple[float | None, str]:
    """(seconds, how) to reach RMSE ``target``: log-log interpolation between consecutive ladder
    points (ordered by spp) at the first crossing, how = ``"interpolated"``; ``"<= lowest spp"``
    when the first point is already below (its time is an upper bound); ``"extrapolated"`` beyond
    the ladder along its last two points (only while they still fall); else (None, "not reached")."""
    t = np.log(np.asarray(times_s, dtype=np.float64))
    e = np.log(np.asarray(errors, dtype=np.float64))
    lt = np.log(target)
    if e[0] <= lt:
        return float(np.exp(t[0])), "<= lowest spp"
    for i in range(1, len(e)):
        if e[i] <= lt:
            w = (lt - e[i - 1]) / (e[i] - e[i - 1])
            return float(np.exp(t[i - 1] + w * (t[i] - t[i - 1]))), "interpolated"
    if len(e) >= 2 and e[-1] < e[-2] and t[-1] > t[-2]:
        slope = (e[-1] - e[-2]) / (t[-1] - t[-2])
        return float(np.exp(t[-1] + (lt - e[-1]) / slope)), "extrapolated"
    return None, "not reached"


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sum(a & b) / max(np.sum(a | b), 1))


def save_png(path: Path, img01: np.ndarray) -> None:
    Image.fromarray(np.round(np.clip(img01, 0, 1) * 255).astype(np.uint8)).save(path)


# ---------------------------------------------------------------------------- main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--blender-python", default="/tmp/bpyenv/bin/python",
                    help="python of the venv holding the bpy wheel (default: %(default)s)")
    ap.add_argument("--out", default="bench_vs_cycles_out", help="folder for the JSON, PNGs and logs")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--spp", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32, 64, 128, 256])
    ap.add_argument("--ref-spp", type=int, default=4096, help="reference spp per engine (default: %(default)s)")
    ap.add_argument("--ref-pass-spp", type=int, default=256,
                    help="the reference is rendered in passes of this many spp (default: %(default)s)")
    ap.add_argument("--repeats", type=int, default=2,
                    help="ladder repeats with new seeds; time = median, RMSE = root mean square (default: %(default)s)")
    ap.add_argument("--envmap", default="studio", help="shipped env map in scenes/envmaps (default: %(default)s)")
    ap.add_argument("--max-depth", type=int, default=12, help="Mitsuba max_depth (Cycles gets max_depth - 2 bounces)")
    ap.add_argument("--threads", type=int, default=2, help="Cycles render threads (default: %(default)s)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ladder = sorted(args.spp)
    n_pass = max(1, args.ref_spp // args.ref_pass_spp)
    if n_pass % 2:
        raise SystemExit("--ref-spp / --ref-pass-spp must be even (two halves)")

    import drjit as dr
    import mitsuba as mi

    W, H = args.width, args.height
    scene, settings = build_scene(W, H, args.envmap, args.max_depth)
    view = scene.views[0]
    t0 = time.perf_counter()
    ll = SceneRenderer(scene, settings, settings.variant, W, H)
    ll_build_s = time.perf_counter() - t0
    denoiser = ll.denoiser
    if not denoiser.active:
        raise SystemExit("pyoidn is not installed: pip install 'lightlab[denoise]'")
    scene_json = export_for_cycles(scene, settings, W, H, args.threads, out)
    cy = CyclesWorker(args.blender_python, scene_json, out / "cycles_worker.log")
    print(f"lightlab {settings.variant} (Mitsuba {mi.__version__}, {dr.thread_count()} Dr.Jit threads), Blender {cy.info['blender']} Cycles CPU "
          f"({cy.info['cycles_threads']} threads), {W}x{H}, env map {args.envmap}, max_depth {args.max_depth}; "
          f"machine: {platform.processor() or platform.machine()}, shared with other jobs "
          "(the engines run interleaved so both see the same load)", flush=True)

    def ll_render(spp: int, seed: int) -> tuple[np.ndarray, float]:
        v = _with_seed(view, seed)
        t = time.perf_counter()
        img = ll.render_group(v, GROUP, spp=spp)
        return img, time.perf_counter() - t

    def ll_denoise(img: np.ndarray, spp: int, seed: int) -> tuple[np.ndarray, float]:
        # the aux AOVs at the colour render's spp, as SceneRenderer.denoise_groups does with render.spp
        v = _with_seed(view, seed)
        t = time.perf_counter()
        ll.settings = _with_spp(settings, spp)
        albedo, normal = ll.render_aux(v)
        den = denoiser.denoise(img, albedo, normal)
        return den, time.perf_counter() - t

    # ---- one-off costs: JIT of every ladder spp, the aux kernels, OIDN; Cycles BVH/kernels, its OIDN
    t0 = time.perf_counter()
    for spp in ladder:
        img, _ = ll_render(spp, 1)
        ll_denoise(img, spp, 1)
    ll_warm_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    cy.render(1, 1, False, out)
    cy.render(1, 1, True, out)
    cy_warm_s = time.perf_counter() - t0
    print(f"one-off: lightlab scene build {ll_build_s:.1f} s + warm-up of {len(ladder)} spp (JIT) {ll_warm_s:.1f} s; "
          f"Cycles worker start + scene {cy.startup_s:.1f} s + first renders (BVH, kernels, OIDN) {cy_warm_s:.1f} s",
          flush=True)

    # ---- references, interleaved pass by pass
    ref_sum = {"lightlab": [np.zeros((H, W, 3)), np.zeros((H, W, 3))], "cycles": [np.zeros((H, W, 3)), np.zeros((H, W, 3))]}
    ref_t = {"lightlab": 0.0, "cycles": 0.0}
    for k in range(n_pass):
        seed = 100_000 + k
        img, dt = ll_render(args.ref_pass_spp, seed)
        ref_sum["lightlab"][k % 2] += img
        ref_t["lightlab"] += dt
        img, dt = cy.render(args.ref_pass_spp, seed, False, out)
        ref_sum["cycles"][k % 2] += img
        ref_t["cycles"] += dt
        print(f"  reference pass {k + 1}/{n_pass} ({args.ref_pass_spp} spp each)", flush=True)
    halves = {e: [s / (n_pass // 2) for s in ref_sum[e]] for e in ref_sum}
    ref_lin = {e: 0.5 * (h[0] + h[1]) for e, h in halves.items()}
    exposure = 0.18 / float(np.median(luminance_nit(ref_lin["lightlab"])))
    ref = {e: display(ref_lin[e], exposure) for e in ref_lin}
    floor = {e: rmse(display(h[0], exposure), display(h[1], exposure)) / 2.0 for e, h in halves.items()}
    for e in ref:
        save_png(out / f"reference_{e}.png", ref[e])
        np.save(out / f"reference_{e}.npy", ref_lin[e].astype(np.float32))
    cross = {"rmse_display": rmse(ref["lightlab"], ref["cycles"]),
             "mean_luminance_cycles_over_lightlab": float(luminance_nit(ref_lin["cycles"]).mean()
                                                          / luminance_nit(ref_lin["lightlab"]).mean())}

    # ---- alignment: object masks
    gt = ll.ground_truth(view)
    m_ll = gt.instance_index >= 0
    cy.call(cmd="mask", out=str(out / "cycles_mask.npy"))
    m_cy = np.load(out / "cycles_mask.npy") > 0.5
    align = {"iou": iou(m_ll, m_cy), "object_px_lightlab": int(m_ll.sum()), "object_px_cycles": int(m_cy.sum())}
    for name, (dy, dx) in {"cycles_shift_right_1px": (0, 1), "cycles_shift_left_1px": (0, -1),
                           "cycles_shift_down_1px": (1, 0), "cycles_shift_up_1px": (-1, 0)}.items():
        align[name] = iou(m_ll, np.roll(m_cy, (dy, dx), axis=(0, 1)))
    if args.ref_spp < 4096:
        print(f"NOTE: references at {args.ref_spp} spp, not 4096 (CPU time on the shared machine); their own "
              "RMSE below says how much they add", flush=True)
    print(f"references: {args.ref_spp} spp each ({n_pass} passes of {args.ref_pass_spp}): lightlab "
          f"{ref_t['lightlab']:.0f} s, Cycles {ref_t['cycles']:.0f} s; own RMSE (half the RMSE between halves): "
          f"lightlab {floor['lightlab']:.4f}, Cycles {floor['cycles']:.4f}; exposure {exposure:.3g} / nit for both",
          flush=True)
    print(f"lightlab vs Cycles reference: display RMSE {cross['rmse_display']:.4f}, mean luminance ratio "
          f"Cycles/lightlab {cross['mean_luminance_cycles_over_lightlab']:.3f} (BSDF models differ: Mitsuba "
          "roughplastic vs Principled, Mitsuba's RGB eta/k in Cycles' Metallic BSDF)")
    print(f"alignment: object-mask IoU {align['iou']:.4f} ({align['object_px_lightlab']} vs "
          f"{align['object_px_cycles']} px); Cycles mask shifted 1 px right/left/down/up: "
          f"{align['cycles_shift_right_1px']:.4f} / {align['cycles_shift_left_1px']:.4f} / "
          f"{align['cycles_shift_down_1px']:.4f} / {align['cycles_shift_up_1px']:.4f}", flush=True)

    # ---- ladder, interleaved per spp: lightlab raw (+ aux + OIDN), Cycles raw, Cycles denoised
    arms = ("lightlab_raw", "lightlab_oidn", "cycles_raw", "cycles_oidn")
    samples = {a: {s: {"t": [], "e2": []} for s in ladder} for a in arms}
    for rep in range(args.repeats):
        for spp in ladder:
            seed = 1000 * (rep + 1) + spp
            img, t_r = ll_render(spp, seed)
            den, t_d = ll_denoise(img, spp, seed)
            samples["lightlab_raw"][spp]["t"].append(t_r)
            samples["lightlab_raw"][spp]["e2"].append(rmse(display(img, exposure), ref["lightlab"]) ** 2)
            samples["lightlab_oidn"][spp]["t"].append(t_r + t_d)
            samples["lightlab_oidn"][spp]["e2"].append(rmse(display(den, exposure), ref["lightlab"]) ** 2)
            for arm, dn in (("cycles_raw", False), ("cycles_oidn", True)):
                cimg, t_c = cy.render(spp, seed, dn, out)
                samples[arm][spp]["t"].append(t_c)
                samples[arm][spp]["e2"].append(rmse(display(cimg, exposure), ref["cycles"]) ** 2)
            cells = " | ".join(f"{samples[a][spp]['t'][-1]:.2f} s {np.sqrt(samples[a][spp]['e2'][-1]):.4f}" for a in arms)
            print(f"  repeat {rep + 1}/{args.repeats} spp {spp}: {cells} (lightlab raw, + OIDN, Cycles raw, + OIDN)",
                  flush=True)
            if rep == 0 and spp == 16:
                save_png(out / "lightlab_16spp_raw.png", display(img, exposure))
                save_png(out / "lightlab_16spp_oidn.png", display(den, exposure))
                save_png(out / "cycles_16spp_oidn.png", display(cimg, exposure))
    cy.close()

    # the reference's own noise is independent of the render's: measured RMSE^2 ~ true^2 + floor^2,
    # so the read-off uses the RMSE with the engine's own reference error removed in quadrature
    eng = lambda a: a.split("_")[0]
    table = {a: [{"spp": s, "seconds": float(np.median(samples[a][s]["t"])),
                  "rmse": float(np.sqrt(np.mean(samples[a][s]["e2"]))),
                  "rmse_less_ref": float(np.sqrt(max(np.mean(samples[a][s]["e2"]) - floor[eng(a)] ** 2, 1e-12)))}
                 for s in ladder] for a in arms}
    reach = {}
    for a in arms:
        reach[a] = {}
        for target in TARGETS_RMSE:
            t, how = time_to_rmse([r["seconds"] for r in table[a]], [r["rmse_less_ref"] for r in table[a]], target)
            reach[a][str(target)] = {"seconds": t, "how": how}
    ratios = {}
    for target in TARGETS_RMSE:
        key = str(target)
        for side in ("raw", "oidn"):
            tl, tc = reach[f"lightlab_{side}"][key]["seconds"], reach[f"cycles_{side}"][key]["seconds"]
            ratios[f"{side}@{key}"] = None if tl is None or tc is None else tc / tl
        best = lambda eng: min((x for x in (reach[f"{eng}_raw"][key]["seconds"], reach[f"{eng}_oidn"][key]["seconds"])
                                if x is not None), default=None)
        tl, tc = best("lightlab"), best("cycles")
        ratios[f"best@{key}"] = None if tl is None or tc is None else tc / tl

    print(f"\nPer render (median of {args.repeats} over interleaved runs), RMSE of display sRGB vs own reference "
          "(in brackets: less the reference's own error, in quadrature):")
    print("| spp | lightlab raw s | RMSE | lightlab + OIDN s | RMSE | Cycles raw s | RMSE | Cycles + OIDN s | RMSE |")
    print("|---|---|---|---|---|---|---|---|---|")
    for i, s in enumerate(ladder):
        cells = " | ".join(f"{table[a][i]['seconds']:.2f} | {table[a][i]['rmse']:.4f} ({table[a][i]['rmse_less_ref']:.4f})"
                           for a in arms)
        print(f"| {s} | {cells} |")
    fmt = lambda r: "-" if r["seconds"] is None else f"{r['seconds']:.2f} s" + ("" if r["how"] == "interpolated" else f" ({r['how']})")
    fr = lambda x: "-" if x is None else f"{x:.2f}x"
    print("\nTime to reach RMSE (display sRGB, less the reference's own error), and Cycles time / lightlab time "
          "(> 1: lightlab faster):")
    print("| RMSE | lightlab raw | Cycles raw | ratio raw | lightlab + OIDN | Cycles + OIDN | ratio OIDN | ratio best arm each |")
    print("|---|---|---|---|---|---|---|---|")
    for target in TARGETS_RMSE:
        k = str(target)
        print(f"| {target} | {fmt(reach['lightlab_raw'][k])} | {fmt(reach['cycles_raw'][k])} | {fr(ratios['raw@' + k])} | "
              f"{fmt(reach['lightlab_oidn'][k])} | {fmt(reach['cycles_oidn'][k])} | {fr(ratios['oidn@' + k])} | "
              f"{fr(ratios['best@' + k])} |")
    met = [r >= 1.5 for r in ratios.values() if r is not None]
    print(f"goal lightlab >= 1.5x faster at equal RMSE: met in {sum(met)} of {len(met)} comparisons")

    result = {"date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
              "machine": f"{platform.processor() or platform.machine()}, shared CPU (other jobs running); engines interleaved",
              "lightlab_variant": settings.variant, "mitsuba": str(mi.__version__), "drjit": str(dr.__version__),
              "drjit_threads": int(dr.thread_count()), "blender": cy.info["blender"], "cycles_threads": cy.info["cycles_threads"], "oidn_lightlab": denoiser.version,
              "width": W, "height": H, "envmap": args.envmap, "max_depth": args.max_depth, "ladder_spp": ladder,
              "repeats": args.repeats, "ref_spp": args.ref_spp, "ref_pass_spp": args.ref_pass_spp,
              "reference_seconds": ref_t, "reference_own_rmse": floor, "exposure_per_nit": exposure,
              "references_cross": cross, "alignment": align,
              "one_off_seconds": {"lightlab_scene_build": ll_build_s, "lightlab_warmup_jit": ll_warm_s,
                                  "cycles_worker_start": cy.startup_s, "cycles_first_renders": cy_warm_s},
              "per_spp": table, "time_to_rmse": reach, "ratio_cycles_over_lightlab": ratios}
    (out / "bench_vs_cycles.json").write_text(json.dumps(result, indent=1), encoding="utf-8")
    print(f"wrote {out / 'bench_vs_cycles.json'}")


def _with_seed(view, seed: int):
    return dataclasses.replace(view, render_seed=int(seed) % (2 ** 32))


def _with_spp(settings: RenderSettings, spp: int) -> RenderSettings:
    return dataclasses.replace(settings, spp=int(spp))


if __name__ == "__main__":
    main()
