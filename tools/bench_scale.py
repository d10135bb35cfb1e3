#!/usr/bin/env python3
"""How lightlab scales: up-front planning time against scene count, and images/s of local Ray
against the local process pool.

1. Planning: ``plan_from_file`` of the quick start at 10 / 100 / 1 000 / 10 000 scenes. Scenes are
   planned lazily (each unit plans its own), so only unit keys and a validation sample of
   ``VALIDATION_SAMPLE_SCENES`` scenes are planned up front: the time should stay flat. For scale,
   the time of planning one scene (what the eager planner paid per scene) is printed too.
2. Throughput: the same small plan rendered by ``lightlab render --workers 2`` (spawn pool) and
   ``--ray`` (a local Ray instance of ``os.cpu_count()`` CPUs) with 1 worker (``--ray-cpus 2``)
   and 2 workers (``--ray-cpus 1``; each task still runs 2 Dr.Jit threads). Wall time of each cold
   command (interpreter, planning, Ray's start and worker imports included; Dr.Jit's kernel cache
   is warmed once first); the three datasets are compared byte for byte.

    python tools/bench_scale.py [--recipe recipes/quickstart.yaml] [--scenes 4] [--width 128]

Needs the extra lightlab[ray] for part 2 (skipped without it).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _hashes(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and ".lightlab" not in p.parts
            and p.name != "lightlab_run.json"}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="recipes/quickstart.yaml")
    ap.add_argument("--sizes", default="10,100,1000,10000", help="scene counts to plan")
    ap.add_argument("--scenes", type=int, default=4, help="scenes of the throughput runs")
    ap.add_argument("--views", type=int, default=2, help="views per scene of the throughput runs")
    ap.add_argument("--width", type=int, default=128, help="image width (height = 3/4 of it)")
    ap.add_argument("--spp", type=int, default=8)
    args = ap.parse_args()

    from lightlab.plan.build import VALIDATION_SAMPLE_SCENES, plan_from_file

    print(f"machine: {os.cpu_count()} CPUs (shared: other jobs contaminate every figure)")
    print(f"\n1. up-front planning of {args.recipe} (validation sample: {VALIDATION_SAMPLE_SCENES} scenes)")
    print(f"{'scenes':>8} {'plan s':>8} {'vs 10':>6} {'eager (est.) s':>15}")
    plan_from_file(args.recipe, {"splits.test.scenes": 1})  # warm-up: built-in models and meshes load once
    per_scene_s = None
    base = None
    for n in (int(x) for x in args.sizes.split(",")):
        t0 = time.perf_counter()
        plan = plan_from_file(args.recipe, {"splits.test.scenes": n})
        dt = time.perf_counter() - t0
        if per_scene_s is None:
            t1 = time.perf_counter()
            for u in plan.units[:5]:
                plan.scenes.planner.scene(u.split, u.scene_id)
            per_scene_s = (time.perf_counter() - t1) / min(5, len(plan.units))
        base = base or dt
        print(f"{n:>8} {dt:>8.2f} {dt / base:>6.2f} {n * per_scene_s:>15.1f}")
    print(f"(one scene plans in {per_scene_s:.3f} s; 'eager' = scenes x that, what planning all scenes up front costs)")

    try:
        import ray  # noqa: F401
    except ImportError as exc:
        print(f"\n2. skipped: {exc} (pip install 'lightlab[ray]')")
        return 0

    h = args.width * 3 // 4
    overrides = {"splits.test.scenes": args.scenes, "splits.test.images_per_scene": args.views,
                 "camera.width": args.width, "camera.height": h, "render.spp": args.spp, "probe.spp": 512,
                 "render.denoise": "none"}
    print(f"\n2. throughput: {args.scenes} scenes x {args.views} views, {args.width}x{h} at {args.spp} spp "
          "(each a cold `lightlab render` process: interpreter, planning and, for Ray, its local instance included)")
    runs = [("--workers 2", ["--workers", "2"]), ("ray, 1 worker (2 CPUs/task)", ["--ray", "--ray-cpus", "2"]),
            ("ray, 2 workers (1 CPU/task)", ["--ray", "--ray-cpus", "1"])]
    tmp = Path(tempfile.mkdtemp(prefix="llscale"))
    sets = [x for k, v in overrides.items() for x in ("--set", f"{k}={v}")]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    rates, hashes = {}, {}
    try:
        # warm-up: Dr.Jit's on-disk kernel cache is filled once, so no configuration pays the compiles
        subprocess.run([sys.executable, "-m", "lightlab", "render", args.recipe, "--out", str(tmp / "warm"),
                        "--limit", "1", "--quiet", "--yes", *sets], env=env, check=True, capture_output=True)
        for k, (name, flags) in enumerate(runs):
            out = tmp / f"run{k}"
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            run = subprocess.run([sys.executable, "-m", "lightlab", "render", args.recipe, "--out", str(out),
                                  "--quiet", "--yes", *sets, *flags], env=env, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if run.returncode != 0:
                print(f"  {name}: failed (exit {run.returncode}): {run.stderr[-800:]}")
                return 1
            images = int(run.stdout.split(": ", 1)[1].split(" images")[0])
            rates[name] = images / wall
            hashes[name] = _hashes(out)
            print(f"  {name:<30} {images} images in {wall:6.1f} s = {rates[name]:.2f} img/s "
                  f"(load average {load:.1f} at start)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    ref = runs[0][0]
    for name, _ in runs[1:]:
        print(f"  {name} / {ref}: {rates[name] / rates[ref]:.2f}x")
    same = all(h == hashes[ref] for h in hashes.values())
    print(f"  datasets byte-identical: {'yes' if same else 'NO'} ({len(hashes[ref])} files each)")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
