"""Render a recipe into a BOP dataset: resumable, parallel, shardable.

Layout of lightlab's bookkeeping (all at the dataset root, never beside scene
folders, so bop_toolkit's scene discovery is unaffected):

- ``.lightlab/state.json``: the plan hash; a rerun into the same folder must
  come from the same recipe (or pass ``overwrite``).
- ``.lightlab/done/<split>_<scene>.json``: written *last* for each finished unit.
  A unit without its marker is rendered again from scratch (every file is
  written atomically, and rendering is deterministic, so the bytes are the same).
- ``lightlab_info.json``: provenance (recipe as given and resolved, seed,
  versions, variant, level table, conventions, manifest with checksums); fully
  deterministic. ``lightlab_run.json``: per-stage timings and run facts (not
  deterministic by nature).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
from importlib.metadata import PackageNotFoundError, version as package_version
import multiprocessing as mp
import os
import pickle
import platform
import queue as queue_mod
import re
import shutil
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import yaml

from lightlab.version import __version__
from lightlab import types as T
from lightlab.bop import layout
from lightlab.bop.files import load
from lightlab.bop.gt_info import enumerate_test_targets
from lightlab.bop.lightlab_files import parse_state
from lightlab.bop.reader import BopDataset
from lightlab.bop.writer import MODEL_DIRS, write_camera_json, write_models, write_test_targets
from lightlab.errors import LightlabError
from lightlab.io.atomic import TMP_SUFFIX, atomic_write_json, atomic_write_text, file_sha256, read_json, sweep_temp_files
from lightlab.io.interrupt import children_ignore_sigint, ignore_sigint, raise_if_interrupted
from lightlab.pipeline.progress import ProgressReporter, render_header
from lightlab.pipeline.unit import STATE_DIR, render_unit
from lightlab.plan.conditions import ladder_record
from lightlab.plan.build import plan_from_file
from lightlab.rendering.backend import set_thread_count, set_variant
from lightlab.rendering.variants import resolve_variant



@dataclass(frozen=True)
class Shard:
    index: int
    count: int

    @staticmethod
    def parse(text: str) -> "Shard":
        try:
            i, n = (int(x) for x in text.split("/"))
        except ValueError:
            raise LightlabError("--shard must look like i/n (e.g. 0/4)", found=text) from None
        if not (n >= 1 and 0 <= i < n):
            raise LightlabError("--shard i/n needs 0 <= i < n", found=text)
        return Shard(i, n)


def plan_hash(plan: T.DatasetPlan) -> str:
    """Hash of what determines the output bytes: the resolved recipe and the
    lightlab version."""
    blob = json.dumps({"recipe": plan.recipe_resolved, "lightlab": __version__}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _marker(root: Path, scene: T.UnitKey | T.SceneSpec) -> Path:
    return root / STATE_DIR / "done" / f"{scene.split}_{layout.scene_dir_name(scene.scene_id)}.json"


def select_units(plan: T.DatasetPlan, shard: Shard | None = None, limit: int | None = None) -> list[T.UnitKey]:
    """The units this invocation is responsible for: the first ``limit`` scenes
    of each split (all when None), then every n-th of those for shard i/n. Keys only:
    nothing is planned here."""
    chosen = []
    per_split: dict[str, int] = defaultdict(int)
    for scene in plan.units:
        if limit is not None and per_split[scene.split] >= limit:
            continue
        per_split[scene.split] += 1
        chosen.append(scene)
    if shard is not None and shard.count > 1:
        chosen = [s for k, s in enumerate(chosen) if k % shard.count == shard.index]
    return chosen


# Entries lightlab writes at a dataset root (besides split folders); --overwrite clears only these.
DATASET_INFO_MD, RECIPE_COPY = "dataset_info.md", "recipe.yaml"
ROOT_FILES = frozenset({layout.CAMERA_JSON, DATASET_INFO_MD, RECIPE_COPY, layout.LIGHTLAB_INFO, layout.LIGHTLAB_RUN,
                        layout.TEST_TARGETS_BOP19, layout.TEST_TARGETS_BOP24})
ROOT_DIRS = frozenset({STATE_DIR, *MODEL_DIRS})
# Pictures `lightlab show DIR` writes into a dataset by default (lightlab/viz/cli.py), and
# `make quickstart` writes there: contact_sheet.png and show_SCENE_IMAGE.png.
ROOT_PICTURES = re.compile(r"contact_sheet\.png|show_\d{6}_\d{6}\.png")


def _is_split_folder(path: Path) -> bool:
    """A BOP split folder: a directory holding only numeric scene folders (and temp files)."""
    return path.is_dir() and not path.is_symlink() and all(
        (c.is_dir() and not c.is_symlink() and c.name.isdigit()) or c.name.endswith(TMP_SUFFIX)
        for c in path.iterdir())


def foreign_entries(root: Path) -> list[str]:
    """Names at ``root`` that lightlab did not write: anything but its root files, model and
    state folders, split folders of numeric scenes, the pictures ``lightlab show`` writes there
    by default (``contact_sheet.png``, ``show_SCENE_IMAGE.png``) and its temporary files."""
    foreign = []
    for child in sorted(root.iterdir()):
        if child.is_symlink():
            foreign.append(child.name)
        elif child.name in ROOT_FILES and child.is_file() or child.name.endswith(TMP_SUFFIX):
            continue
        elif ROOT_PICTURES.fullmatch(child.name) and child.is_file():
            continue
        elif child.name in ROOT_DIRS and child.is_dir() or _is_split_folder(child):
            continue
        else:
            foreign.append(child.name)
    return foreign


def _check_clearable(root: Path, recipe_path: str) -> None:
    """Refuse to clear a folder that holds the recipe, the working directory or the home folder,
    or any file lightlab did not write (``--overwrite`` must never delete a user's files)."""
    target = root.resolve()
    cwd = Path.cwd().resolve()
    protected = {cwd, *cwd.parents, Path.home().resolve(), Path(target.anchor)}
    recipe = Path(recipe_path).resolve()
    why = None
    if target in protected:
        why = "it is the working directory, one of its parents, the home folder or a filesystem root"
    elif target in recipe.parents:
        why = f"it holds the recipe {recipe}"
    if why is None:
        foreign = foreign_entries(root)
        if foreign:
            shown = ", ".join(foreign[:8]) + (f" and {len(foreign) - 8} more" if len(foreign) > 8 else "")
            why = f"it holds files lightlab did not write: {shown}"
    if why:
        raise LightlabError(f"--overwrite will not clear {root}: {why}",
                            expected="a dataset folder that lightlab wrote (marked by .lightlab/state.json) and "
                                     "that holds nothing else; move your files out, or render into a new --out")


def check_dataset_folder_name(root: Path) -> None:
    """Refuse a dataset folder name with '_' or '-' before anything is rendered: BOP takes the
    folder name as DATASET in result files ``METHOD_DATASET-SPLIT.csv``, so bop_toolkit and
    ``lightlab validate`` reject such names."""
    name = root.resolve().name
    if "_" in name or "-" in name:
        suggestion = re.sub(r"[_-]+", "", name) or "dataset"
        raise LightlabError(f"dataset folder name {name!r} contains '_' or '-'", file=str(root),
                            expected="letters and digits only (BOP result files are METHOD_DATASET-SPLIT.csv), "
                                     f"e.g. --out {root.parent / suggestion}", found=name)


def _prepare_root(plan: T.DatasetPlan, root: Path, overwrite: bool) -> None:
    state_path = root / STATE_DIR / "state.json"
    h = plan_hash(plan)
    if state_path.exists():
        state = load(state_path, parse_state, what="state.json").strict(LightlabError)  # typed: not a list
        if state.plan_hash != h:
            if not overwrite:
                raise LightlabError(
                    f"{root} holds a dataset rendered from a different recipe "
                    f"(plan {state.plan_hash} from {state.recipe_path}, now {h})",
                    expected="the same recipe and lightlab version to resume, or --overwrite to start again")
            _check_clearable(root, plan.recipe_path)
            for child in root.iterdir():
                if child.is_dir():
                    shutil.rmtree(child)
                else:
                    child.unlink()
    elif root.exists() and any(p for p in root.iterdir() if p.name != STATE_DIR):
        raise LightlabError(f"{root} exists and is not a lightlab dataset folder",
                            expected="a new or empty folder (--overwrite only clears folders lightlab "
                                     "rendered, marked by .lightlab/state.json)")
    root.mkdir(parents=True, exist_ok=True)
    sweep_temp_files(root)
    atomic_write_json(state_path, {"plan_hash": h, "recipe_path": plan.recipe_path, "lightlab": __version__},
                      pretty=True)


def _write_root_files(plan: T.DatasetPlan, root: Path) -> None:
    write_camera_json(root, plan.K, plan.width, plan.height, plan.output.depth_scale)
    write_models(root, list(plan.models))
    lines = [f"# {plan.name}", "", "Rendered by lightlab from `{}`.".format(Path(plan.recipe_path).name), "",
             "Objects:"]
    lines += [f"- {Path(layout.model_file_name(m.obj_id)).stem}: {m.name} "
              f"({', '.join(p.material.name for p in m.parts)})" for m in plan.models]
    if plan.lighting is not None:
        lines += ["", "Light levels (illuminance at the objects):"]
        lines += [f"- {lv.name}: {lv.illuminance_lux:g} lux (EV100 {lv.ev100:.2f})" for lv in plan.lighting.levels]
    atomic_write_text(root / DATASET_INFO_MD, "\n".join(lines) + "\n")
    # the recipe exactly as given, beside the data it produced
    atomic_write_text(root / RECIPE_COPY, yaml.safe_dump(plan.recipe_given, sort_keys=False))


def _versions() -> dict:
    out = {"lightlab": __version__, "python": platform.python_version()}
    for mod in ("mitsuba", "drjit", "numpy", "trimesh"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # pragma: no cover
            out[mod] = None
    try:  # colour-science's version without importing it (it imports matplotlib.pyplot: seconds)
        out["colour"] = package_version("colour-science")
    except PackageNotFoundError:  # pragma: no cover
        out["colour"] = None
    return out


def _manifest(root: Path) -> dict:
    files = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if (p.is_file() and not rel.startswith(STATE_DIR) and rel not in (layout.LIGHTLAB_INFO, layout.LIGHTLAB_RUN)
                and not p.name.endswith(TMP_SUFFIX)):
            files[rel] = file_sha256(p)
    return files


def finalize(plan: T.DatasetPlan, root: Path, variant: str, units: list[T.UnitKey]) -> None:
    """Write the dataset-level files once every unit of ``units`` is done."""
    # a worker killed mid-write during this run (Ray retries it) leaves its temporary file:
    # the start-of-run sweep came before it, so sweep again before the manifest is written
    sweep_temp_files(root)
    ds = BopDataset(root)
    split = _targets_split(plan, units)
    scene_ids = [sid for sid in ds.scene_ids(split)] if split in ds.splits() else []
    targets = enumerate_test_targets({sid: ds.scene_gt(split, sid) for sid in scene_ids},
                                     {sid: ds.scene_gt_info(split, sid) for sid in scene_ids})
    write_test_targets(root, targets)
    info = {
        "name": plan.name,
        "recipe_path": Path(plan.recipe_path).name,
        "recipe_given": plan.recipe_given,
        "recipe_resolved": plan.recipe_resolved,
        "plan_hash": plan_hash(plan),
        "seed": plan.seed,
        "versions": _versions(),
        "variant": variant,
        "object_names": {str(m.obj_id): m.name for m in plan.models},  # obj_id -> name, for plots and sheets
        "delta_mm": plan.output.delta_mm,
        "depth_scale": plan.output.depth_scale,
        "units": {"length": "m in scenes, mm in BOP files", "photometric": "linear Y = 1 <=> 1 cd/m^2",
                  "point_spot": "cd", "directional_projector": "lux", "envmap": "cd/m^2",
                  "camera_frame": "OpenCV (+X right, +Y down, +Z forward)",
                  "pixel_centres": "integer coordinates (cx = W/2 - 0.5 is centred)"},
        "levels": ([{"id": lv.name, "lux": lv.illuminance_lux, "ev100": round(lv.ev100, 4)}
                    for lv in plan.lighting.levels] if plan.lighting else None),
        "reference_level": plan.lighting.reference if plan.lighting else None,
        "ladder": ladder_record(plan.lighting),  # each level's condition and groups
        "key_to_ambient_stops": plan.lighting.key_to_ambient_stops if plan.lighting else None,
        "projector_fraction": plan.lighting.projector_fraction if plan.lighting else None,
        "exposure": asdict(plan.exposure),
        # with several camera conditions each one's splits are test_<level><name> (absent: one condition)
        **({"conditions": [asdict(c) for c in plan.conditions]} if plan.conditions else {}),
        "sensor": asdict(plan.sensor),
        "splits": sorted({n for s in units for n in plan.split_names(s.split)}),
        "scenes": len(units),
        "images_per_split": sum(u.n_views for u in units),
    }
    info["manifest_sha256"] = _manifest(root)
    layout.write_lightlab_info(root, info)


def _targets_split(plan: T.DatasetPlan, units: list[T.UnitKey]) -> str:
    """The split whose visibility gives test_targets_bop19.json: the (first) test split
    at the reference level; visibility is geometric, so one level serves all levels."""
    bases = sorted({s.split for s in units})
    base = ([b for b in bases if b.startswith("test")] or bases)[0]
    return plan.output_split(base, plan.lighting.reference if plan.lighting else None, plan.camera_conditions()[0])


# --------------------------------------------------------------------------- workers
_WORKER: dict = {}


def _worker_init(plan_bytes: bytes, variant: str, threads: int, queue) -> None:
    ignore_sigint()  # the parent reports a Ctrl-C once and terminates the pool
    _WORKER["plan"] = pickle.loads(plan_bytes)
    _WORKER["variant"] = variant
    _WORKER["queue"] = queue
    set_variant(variant)
    set_thread_count(threads)


@contextlib.contextmanager
def _file_lock(path: Path, wait: bool):
    """An advisory ``flock`` on ``path``: yields True when held, False at once when another
    process holds it and ``wait`` is False. Released when the process dies."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def unit_lock(root: Path, scene: T.UnitKey, wait: bool):
    """The lock of one unit, so two runs into one folder split the work instead of both
    rendering every scene (see :func:`_file_lock`)."""
    return _file_lock(root / STATE_DIR / "locks" / f"{scene.split}_{layout.scene_dir_name(scene.scene_id)}.lock", wait)


def render_unit_once(plan: T.DatasetPlan, unit: T.UnitKey, root: Path, variant: str, on_image,
                     wait: bool = False) -> dict | None:
    """Plan and render one unit under its lock and write its marker. Returns the unit's
    result, or None when another run holds the unit (``wait=False``) or finished it meanwhile.
    The scene is planned here, in the process that renders it (:meth:`DatasetPlan.scene_of`)."""
    with unit_lock(root, unit, wait) as held:
        if not held or _marker(root, unit).exists():
            return None
        scene = plan.scene_of(unit)
        res = render_unit(plan, scene, root, variant, on_image=on_image)
        _write_marker(plan, root, scene, res)
        return asdict(res)


def _worker_run(unit: T.UnitKey, root: str, wait: bool):
    q = _WORKER["queue"]
    res = render_unit_once(_WORKER["plan"], unit, Path(root), _WORKER["variant"], lambda n: q.put(n), wait)
    return res if res is not None else {"deferred": unit}


def _unit_files(plan: T.DatasetPlan, root: Path, scene: T.UnitKey | T.SceneSpec) -> dict[str, tuple[int, str]]:
    """Every file the unit wrote (all its level splits): relative path -> (bytes, SHA-256)."""
    files = {}
    for split_dir in plan.split_names(scene.split):
        folder = layout.scene_dir(root, split_dir, scene.scene_id)
        for p in sorted(folder.rglob("*")):
            if p.is_file() and not p.name.endswith(TMP_SUFFIX):
                files[p.relative_to(root).as_posix()] = (p.stat().st_size, file_sha256(p))
    return files


def _write_marker(plan: T.DatasetPlan, root: Path, scene: T.SceneSpec, res) -> None:
    """The unit's done marker, written last: its files with sizes and hashes, so a resume can
    tell a finished unit from one whose files were damaged or removed since."""
    files = {k: {"bytes": n, "sha256": h} for k, (n, h) in _unit_files(plan, root, scene).items()}
    atomic_write_json(_marker(root, scene), {"unit": scene.unit_id, "images": res.n_images,
                                             "timings_s": res.timings_s, "files": files}, pretty=True)


def unit_is_intact(plan: T.DatasetPlan, root: Path, scene: T.UnitKey) -> bool:
    """True when the unit's marker exists and its files are exactly the ones it records
    (same names, sizes and SHA-256). Anything else means: render the unit again."""
    marker = _marker(root, scene)
    if not marker.exists():
        return False
    try:
        recorded = read_json(marker).get("files")
    except (ValueError, AttributeError):
        return False
    if not isinstance(recorded, dict):
        return False
    folders = [layout.scene_dir(root, d, scene.scene_id) for d in plan.split_names(scene.split)]
    on_disk = {p.relative_to(root).as_posix() for f in folders for p in f.rglob("*")
               if p.is_file() and not p.name.endswith(TMP_SUFFIX)}
    if on_disk != set(recorded):
        return False
    for rel, rec in recorded.items():
        p = root / rel
        if not isinstance(rec, dict) or p.stat().st_size != rec.get("bytes") or file_sha256(p) != rec.get("sha256"):
            return False
    return True


def _units_to_render(plan: T.DatasetPlan, root: Path, units: list[T.UnitKey], log=None) -> list[T.UnitKey]:
    """The units of ``units`` that are not finished and intact; a damaged one loses its
    marker (and is named) so that it is rendered again from scratch."""
    todo = []
    for scene in units:
        marker = _marker(root, scene)
        if marker.exists() and not unit_is_intact(plan, root, scene):
            marker.unlink()
            if log:
                log(f"{scene.unit_id}: its files changed since it finished (damaged or removed); rendering it again")
        if not marker.exists():
            todo.append(scene)
    return todo


def _drain(queue, reporter) -> None:
    while True:
        try:
            reporter.advance(queue.get_nowait())
        except queue_mod.Empty:
            return


@dataclass
class RunSummary:
    root: Path
    variant: str
    variant_warning: str | None
    rendered_units: int
    skipped_units: int
    images: int
    wall_s: float
    timings_s: dict
    finalized: bool
    remaining_units: int
    calibration_error_ev: dict
    clip_frac: dict
    dark_frac: dict
    depth_clipped_px: int


def _render_units(plan: T.DatasetPlan, root: Path, variant: str, units: list[T.UnitKey], workers: int, reporter,
                  results: list, wait: bool) -> list[T.UnitKey]:
    """Render ``units`` (in this process or a spawn pool), appending results; returns the
    units another run held (only with ``wait=False``)."""
    deferred = []
    if workers <= 1 or len(units) <= 1:
        set_variant(variant)
        for scene in units:
            raise_if_interrupted()
            res = render_unit_once(plan, scene, root, variant, reporter.advance, wait)
            if res is not None:
                results.append(res)
            elif not _marker(root, scene).exists():
                deferred.append(scene)
        return deferred
    # spawn, never fork: forking a process that runs drjit's thread pool can deadlock
    ctx = mp.get_context("spawn")
    # at least 2: with a single drjit thread, mi.Bitmap's EXR loader deadlocks (drjit 1.5)
    threads = max(2, (os.cpu_count() or 2) // workers)
    queue = ctx.Queue()
    with children_ignore_sigint() as started:  # Ctrl-C: reported once, by this process, never by a worker
        pool = ctx.Pool(workers, initializer=_worker_init, initargs=(pickle.dumps(plan), variant, threads, queue))
        with pool:
            started()  # from here a Ctrl-C terminates the pool (its __exit__)
            pending = [pool.apply_async(_worker_run, (u, str(root), wait)) for u in units]
            while pending:
                _drain(queue, reporter)
                still = []
                for job in pending:
                    if not job.ready():
                        still.append(job)
                        continue
                    res = job.get()  # re-raises a worker's error here
                    if "deferred" not in res:
                        results.append(res)
                    elif not _marker(root, res["deferred"]).exists():
                        deferred.append(res["deferred"])
                pending = still
                time.sleep(0.05)
            _drain(queue, reporter)
    return deferred


# An executor renders a list of units: (plan, root, variant, units, reporter, results, wait) ->
# the units another run held; it appends each finished unit's result dict to ``results``.
Executor = Callable[[T.DatasetPlan, Path, str, list, ProgressReporter, list, bool], list]


def local_executor(workers: int) -> Executor:
    """This machine: in-process for one worker, else a spawn pool of ``workers`` processes."""
    return lambda plan, root, variant, units, reporter, results, wait: _render_units(
        plan, root, variant, units, workers, reporter, results, wait)


def render_plan(plan: T.DatasetPlan, out_dir: str | os.PathLike, *, workers: int = 1, shard: Shard | None = None,
                limit: int | None = None, overwrite: bool = False, progress: bool = True,
                executor: Executor | None = None, check_root: Callable[[Path], None] | None = None) -> RunSummary:
    """Render (or resume) ``plan`` into ``out_dir``; see the module docstring. ``executor``
    renders the units (default: :func:`local_executor` of ``workers``); ``check_root(root)``
    runs once the folder is prepared, before any unit (Ray: every node must see it)."""
    root = Path(out_dir)
    if shard is None:  # a shard folder is merged under another name; the dataset's own must follow BOP
        check_dataset_folder_name(root)
    t_start = time.perf_counter()
    choice = resolve_variant(plan.render.variant, recipe_file=plan.recipe_path)
    variant = choice.variant
    _prepare_root(plan, root, overwrite)
    _write_root_files(plan, root)
    if check_root is not None:
        check_root(root)
    executor = executor or local_executor(workers)

    all_units = select_units(plan, None, limit)
    mine = select_units(plan, shard, limit)
    todo = _units_to_render(plan, root, mine, log=lambda m: print(f"lightlab: {m}", file=sys.stderr))
    skipped = len(mine) - len(todo)
    n_levels = len(plan.lighting.levels) if plan.lighting else 1
    # every view gives one image per (level, camera condition)
    total_images = sum(u.n_views for u in todo) * n_levels * len(plan.camera_conditions())

    results = []
    header = render_header(plan.name, len(mine), sum(u.n_views for u in mine), n_levels, len(plan.camera_conditions()),
                           skipped, sum(u.n_views for u in mine) - sum(u.n_views for u in todo))
    reporter = ProgressReporter(total_images, enabled=progress, description=header)
    with reporter:
        deferred = executor(plan, root, variant, todo, reporter, results, False)
        if deferred:
            # another run holds these units: wait for it, and render any it did not finish
            print(f"lightlab: {len(deferred)} scenes are being rendered by another run into {root}; "
                  "waiting for them", file=sys.stderr)
            executor(plan, root, variant, deferred, reporter, results, True)

    remaining = [s for s in all_units if not _marker(root, s).exists()]
    finalized = False
    if not remaining:
        with _file_lock(root / STATE_DIR / "locks" / "finalize.lock", wait=True):  # one run at a time
            finalize(plan, root, variant, all_units)
        finalized = True
    timings: dict[str, float] = defaultdict(float)
    cal, clip, dark = defaultdict(list), defaultdict(list), defaultdict(list)
    depth_clipped = 0
    for r in results:
        for k, v in r["timings_s"].items():
            timings[k] += v
        for k, v in r["achieved_error_ev"].items():
            cal[k] += v
        for k, v in r["clip_frac"].items():
            clip[k] += v
        for k, v in r["dark_frac"].items():
            dark[k] += v
        depth_clipped += r["depth_clipped_px"]
    wall = time.perf_counter() - t_start
    summary = RunSummary(root=root, variant=variant, variant_warning=choice.warning, rendered_units=len(results),
                         skipped_units=skipped, images=sum(r["n_images"] for r in results), wall_s=wall,
                         timings_s=dict(timings), finalized=finalized, remaining_units=len(remaining),
                         calibration_error_ev=dict(cal), clip_frac=dict(clip), dark_frac=dict(dark),
                         depth_clipped_px=depth_clipped)
    _append_run_record(root, summary, workers, shard)
    return summary


def _append_run_record(root: Path, summary: RunSummary, workers: int, shard: Shard | None) -> None:
    path = root / layout.LIGHTLAB_RUN
    with _file_lock(root / STATE_DIR / "locks" / "run_record.lock", wait=True):
        _append_locked(path, summary, workers, shard)


def _append_locked(path: Path, summary: RunSummary, workers: int, shard: Shard | None) -> None:
    runs = read_json(path).get("runs", []) if path.exists() else []
    runs.append({"finished_unix": round(time.time(), 3), "host": platform.node(), "workers": workers,
                 "shard": f"{shard.index}/{shard.count}" if shard else None, "variant": summary.variant,
                 "rendered_units": summary.rendered_units, "skipped_units": summary.skipped_units,
                 "images": summary.images, "wall_s": round(summary.wall_s, 3),
                 "timings_s": {k: round(v, 4) for k, v in summary.timings_s.items()}})
    atomic_write_json(path, {"runs": runs}, pretty=True)


def render_recipe(recipe_path: str, out_dir: str, overrides: dict | None = None, allow_external_paths: bool = False,
                  **kwargs) -> Path:
    """Plan and render a recipe file; returns the dataset root (see render_plan)."""
    plan = plan_from_file(recipe_path, overrides, allow_external_paths)
    kwargs.setdefault("progress", False)
    summary = render_plan(plan, out_dir, **kwargs)
    if not summary.finalized:
        raise LightlabError(f"{out_dir}: {summary.remaining_units} scenes are still to be rendered")
    return Path(out_dir)
