#!/usr/bin/env python3
"""Cost and figures of a sensor-depth sweep: the recipe rendered with ``camera.depth.sensor``
(default active_stereo) and once more with ``ideal`` (the RGB-only run).

Reports the IR renders and the matching per level as a share of the RGB render, the whole
sweep's time against the RGB-only run (target <= 1.5x), and per object (BOP obj_id, mask from
exact geometry) at every level: the share of valid pixels, the median |error| as a share of
Z, the share within 5 mm of the exact depth, and the share of object pixels whose depth
differs between the first and the last level.

    python tools/bench_depth.py [--recipe recipes/depth_sensor.yaml] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _render(recipe: str, out: Path, overrides: dict) -> tuple[float, dict]:
    from lightlab.pipeline.run import render_plan
    from lightlab.plan.build import plan_from_file

    plan = plan_from_file(recipe, overrides)
    t0 = time.perf_counter()
    render_plan(plan, out, progress=False)
    wall = time.perf_counter() - t0
    run = json.loads((out / "lightlab_run.json").read_text())["runs"][-1]
    return wall, dict(run.get("timings_s") or {})


def object_figures(root: Path) -> dict:
    """Per level and obj_id: valid share, median |err| / Z, share within 5 mm; and per obj_id
    the share of pixels whose depth differs between the first and last level."""
    import numpy as np

    from lightlab.io.atomic import read_png

    splits = sorted(p.name for p in root.iterdir() if p.is_dir() and p.name.startswith("test_"))
    per: dict = {}
    depth_of: dict = {}
    for split in splits:
        level = split.split("_", 1)[1]
        for scene in sorted(p for p in (root / split).iterdir() if p.is_dir()):
            gt = json.loads((scene / "scene_gt.json").read_text())
            cam = json.loads((scene / "scene_camera.json").read_text())
            light = json.loads((scene / "scene_light.json").read_text())
            for im, entries in gt.items():
                scale = float(cam[im]["depth_scale"])
                d = np.asarray(read_png(scene / "depth" / f"{int(im):06d}.png"), float) * scale
                exact = np.asarray(read_png(scene / "depth_gt" / f"{int(im):06d}.png"), float) * scale
                band = _left_band_px(light[im].get("depth_sensor", {}), cam[im]["cam_K"][0], d.shape[1])
                right_of_band = np.zeros(d.shape, bool)
                right_of_band[:, band:] = True
                for gt_id, e in enumerate(entries):
                    m = np.asarray(read_png(scene / "mask_visib" / f"{int(im):06d}_{gt_id:06d}.png")) > 0
                    if not m.any():
                        continue
                    acc = per.setdefault(level, {}).setdefault(e["obj_id"], {"n": 0, "valid": 0, "within5": 0,
                                                                             "rel_err": [], "n_out": 0, "valid_out": 0})
                    dv, ev = d[m], exact[m]
                    ok = dv > 0
                    acc["n"] += int(m.sum())
                    acc["valid"] += int(ok.sum())
                    acc["n_out"] += int((m & right_of_band).sum())
                    acc["valid_out"] += int((m & right_of_band & (d > 0)).sum())
                    acc["within5"] += int((np.abs(dv - ev) <= 5.0).sum())
                    acc["rel_err"] += (np.abs(dv[ok] - ev[ok]) / ev[ok]).tolist()
                    depth_of.setdefault((scene.name, im, gt_id, e["obj_id"]), {})[level] = dv
    out = {"levels": {}}
    for level, objs in per.items():
        out["levels"][level] = {str(o): {"valid": a["valid"] / a["n"], "within_5mm": a["within5"] / a["n"],
                                         "valid_right_of_band": a["valid_out"] / a["n_out"] if a["n_out"] else None,
                                         "median_rel_err": float(np.median(a["rel_err"])) if a["rel_err"] else None,
                                         "pixels": a["n"]} for o, a in sorted(objs.items())}
    levels = sorted(per)
    if len(levels) >= 2:
        lo, hi = levels[0], levels[-1]
        diff, total = {}, {}
        for (_, _, _, obj), by_level in depth_of.items():
            if lo in by_level and hi in by_level:
                diff[obj] = diff.get(obj, 0) + int(np.count_nonzero(by_level[lo] != by_level[hi]))
                total[obj] = total.get(obj, 0) + by_level[lo].size
        out["differ"] = {"levels": [lo, hi], **{str(o): diff[o] / total[o] for o in sorted(total)},
                         "all": sum(diff.values()) / max(1, sum(total.values()))}
    return out


def _left_band_px(record: dict, f_px: float, width: int) -> int:
    """Width (px) of active stereo's invalid band at the colour frame's left edge: the record's
    ``ir_frame.band_in_frame_px`` (0 where the IR frame's extra columns took it all), else (older
    datasets) SGBM's disparity range; 0 for other sensors."""
    if record.get("sensor") != "active_stereo":
        return 0
    frame = record.get("ir_frame")
    if frame is not None:
        return int(frame["band_in_frame_px"])
    settings = record.get("settings") or {}
    from lightlab.plan.depth_frame import num_disparities
    from lightlab.types import DepthSensorSettings

    return num_disparities(f_px, DepthSensorSettings(baseline_m=settings["baseline_m"],
                                                     min_depth_m=settings["min_depth_m"]), width)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="recipes/depth_sensor.yaml")
    ap.add_argument("--sensor", default="active_stereo", choices=["active_stereo", "tof"])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="recipe override (YAML value), e.g. splits.test.scenes=1")
    ap.add_argument("--repeats", type=int, default=1,
                    help="render both runs this many times, interleaved, and keep the fastest of each (shared CPUs)")
    ap.add_argument("--no-figures", action="store_true", help="timings only (no per-object figures)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    import yaml

    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = yaml.safe_load(value)
    work = Path(tempfile.mkdtemp(prefix="lightlab-benchdepth-"))
    runs: dict = {"ideal": [], "sensor": []}
    figures: dict = {"levels": {}}
    try:
        for k in range(max(1, args.repeats)):
            for name, sensor in (("ideal", "ideal"), ("sensor", args.sensor)):
                folder = work / f"{name}{k}"
                runs[name].append(_render(args.recipe, folder, {**overrides, "camera.depth.sensor": sensor}))
                if name == "sensor" and k == 0 and not args.no_figures:
                    figures = object_figures(folder)
                shutil.rmtree(folder, ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    wall_rgb, t_rgb = min(runs["ideal"], key=lambda r: r[0])
    wall_s, t_s = min(runs["sensor"], key=lambda r: r[0])
    rgb = t_s.get("mitsuba_render_only") or t_s.get("render") or 0.0
    result = {"recipe": args.recipe, "sensor": args.sensor, "overrides": overrides, "repeats": args.repeats,
              "walls_s": {name: [r[0] for r in rs] for name, rs in runs.items()},
              "wall_s": {"ideal": wall_rgb, "sensor": wall_s, "ratio": wall_s / wall_rgb if wall_rgb else None},
              "rgb_render_s": rgb, "ir_render_s": t_s.get("depth_ir_render", 0.0),
              "matching_s": t_s.get("depth_matching", 0.0),
              "ir_share_of_rgb": t_s.get("depth_ir_render", 0.0) / rgb if rgb else None,
              "matching_share_of_rgb": t_s.get("depth_matching", 0.0) / rgb if rgb else None,
              "timings_s": {"ideal": t_rgb, "sensor": t_s}, "objects": figures}
    print(f"recipe {args.recipe}, sensor {args.sensor}")
    print(f"whole sweep: ideal {wall_rgb:.1f} s, {args.sensor} {wall_s:.1f} s, ratio {result['wall_s']['ratio']:.2f} "
          f"(target <= 1.5)")
    print(f"IR renders {result['ir_render_s']:.2f} s = {result['ir_share_of_rgb']:.2f} of the RGB render "
          f"({rgb:.2f} s); matching {result['matching_s']:.2f} s = {result['matching_share_of_rgb']:.2f}")
    for level, objs in sorted(figures["levels"].items()):
        for obj, f in objs.items():
            med = f["median_rel_err"]
            out_band = f["valid_right_of_band"]
            print(f"  {level} obj {obj}: valid {f['valid']:.2f} ({'-' if out_band is None else f'{out_band:.2f}'} "
                  f"right of the left band)  median |err|/Z "
                  f"{'-' if med is None else f'{med:.4f}'}  within 5 mm {f['within_5mm']:.2f}  ({f['pixels']} px)")
    if "differ" in figures:
        print(f"  {figures['differ']['levels'][0]} vs {figures['differ']['levels'][1]} differ on "
              f"{figures['differ']['all']:.2f} of object pixels")
    if args.json:
        from lightlab.io.atomic import atomic_write_json

        atomic_write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
