"""lightlab from Python (notebooks, scripts): the same functions the command line runs.

    import lightlab
    plan = lightlab.check("recipes/quickstart.yaml")             # validate + plan, no rendering
    summary = lightlab.render("recipes/quickstart.yaml", "out/qs", overrides={"render.spp": 8})
    ds = lightlab.load("out/qs")                                  # any BOP dataset
    for image in ds.images("test_L3"):
        rgb, depth_mm = image.rgb(), image.depth_mm()
        for obj in image.objects:
            obj.obj_id, obj.R_m2c, obj.t_m2c_mm, obj.visib_fract, image.mask(obj.gt_id)
    report = lightlab.evaluate("out/qs", ["results/m_qs-test-L3.csv"], "report/")

A recipe is a YAML file or a dict with the same keys (paths in a dict resolve against
``base_dir``, default the working directory). Errors are :class:`lightlab.errors.LightlabError`
with the same located messages as the CLI.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from lightlab import types as T
from lightlab.bop.reader import BopDataset
from lightlab.errors import LightlabError
from lightlab.io.atomic import read_png
from lightlab.pipeline.cluster import ray_address, ray_executor
from lightlab.pipeline.run import RunSummary, Shard, render_plan
from lightlab.eval.api import evaluate as _evaluate_results
from lightlab.plan.build import plan_from_file, plan_from_mapping


def _plan(recipe: str | Path | dict, overrides: dict | None, allow_external_paths: bool,
          base_dir: str | Path | None) -> T.DatasetPlan:
    if isinstance(recipe, dict):
        return plan_from_mapping(recipe, base_dir, overrides, allow_external_paths)
    return plan_from_file(recipe, overrides, allow_external_paths)


def check(recipe: str | Path | dict, overrides: dict | None = None, *, allow_external_paths: bool = False,
          base_dir: str | Path | None = None) -> T.DatasetPlan:
    """Validate and plan a recipe (file or dict) without rendering; returns the plan
    (scenes, views, lights, levels in lux). ``overrides`` are dotted keys, as ``--set``."""
    return _plan(recipe, overrides, allow_external_paths, base_dir)


def render(recipe: str | Path | dict, out_dir: str | Path, overrides: dict | None = None, *, workers: int = 1,
           limit: int | None = None, shard: str | None = None, overwrite: bool = False, progress: bool = True,
           allow_external_paths: bool = False, base_dir: str | Path | None = None, ray: bool | str | None = None,
           ray_cpus: int = 2) -> RunSummary:
    """Render (or resume) a recipe into a BOP dataset at ``out_dir``, as ``lightlab render``.
    ``shard`` is ``"i/n"``; ``limit`` caps scenes per split. Returns the run summary
    (images, wall time in s, achieved-level errors in EV, clipped fractions).

    ``ray`` (as ``render --ray``, extra ``lightlab[ray]``): ``True`` or ``"local"`` renders every
    scene as a task on a local Ray instance started for this call, ``"HOST:PORT"`` (or
    ``"auto"``) on that running cluster; each task reserves ``ray_cpus`` CPUs (its render
    threads). ``out_dir`` must then be a folder every node sees at the same path (checked
    first); the bytes equal a local run's. ``workers`` and ``ray`` exclude each other."""
    use_ray, address = ray_address(ray)
    if use_ray and workers > 1:
        raise LightlabError("workers and ray exclude each other (Ray schedules the scenes on its nodes)",
                            where="workers", expected="workers=1 with ray=, and ray_cpus=N for each scene's CPUs",
                            found=str(workers))
    plan = _plan(recipe, overrides, allow_external_paths, base_dir)
    executor = ray_executor(address, ray_cpus) if use_ray else None
    try:
        return render_plan(plan, out_dir, workers=workers, shard=Shard.parse(shard) if shard else None, limit=limit,
                           overwrite=overwrite, progress=progress, executor=executor,
                           check_root=executor.check_root if executor else None)
    finally:
        if executor is not None:
            executor.shutdown()


@dataclass(frozen=True)
class ObjectAnnotation:
    """One ground-truth instance of an image: BOP's ``scene_gt`` and ``scene_gt_info`` entries."""

    gt_id: int
    obj_id: int
    R_m2c: np.ndarray  # (3, 3), model to OpenCV camera
    t_m2c_mm: np.ndarray  # (3,) mm
    info: dict  # scene_gt_info: bbox_obj, bbox_visib ([x, y, w, h] px), px_count_*, visib_fract

    @property
    def visib_fract(self) -> float:
        return float(self.info.get("visib_fract", float("nan")))


@dataclass(frozen=True)
class ImageRecord:
    """One image of a scene with its camera, ground truth and (lightlab datasets) lighting record."""

    dataset: "Dataset"
    split: str
    scene_id: int
    im_id: int
    K: np.ndarray  # (3, 3) px, OpenCV convention (integer coordinates are pixel centres)
    depth_scale: float  # mm per depth PNG unit
    objects: tuple[ObjectAnnotation, ...]
    light: dict | None = field(default=None)  # scene_light.json entry: level, lux, EV100, exposure, clipping

    def rgb(self) -> np.ndarray:
        """The RGB image as uint8 (H, W, 3)."""
        return read_png(self.dataset.reader.image_path(self.split, self.scene_id, self.im_id, "rgb"))

    def depth_mm(self) -> np.ndarray:
        """Depth as float64 mm along the optical axis (Z, not ray length); 0 = no depth."""
        return self.dataset.reader.read_depth_mm(self.split, self.scene_id, self.im_id)

    def mask(self, gt_id: int, visible: bool = True) -> np.ndarray:
        """The instance's ``mask_visib`` (visible part, default) or amodal ``mask`` as bool (H, W)."""
        return read_png(self.dataset.reader.mask_path(self.split, self.scene_id, self.im_id, gt_id, visible)) > 0


class Dataset:
    """Read access to any BOP dataset folder (lightlab's or another's), scene by scene."""

    def __init__(self, root: str | Path):
        self.reader = BopDataset(root)
        self.root = Path(root)

    @property
    def splits(self) -> list[str]:
        """Split folders, e.g. ``['test_L1', ..., 'test_L5']``."""
        return self.reader.splits()

    @property
    def info(self) -> dict | None:
        """``lightlab_info.json`` (recipe, levels in lux, versions), or None for other datasets."""
        return self.reader.lightlab_info()

    def models_info(self) -> dict[int, dict]:
        """``models_eval/models_info.json`` (diameter in mm, symmetries) by obj_id."""
        return self.reader.models_info()

    def scene_ids(self, split: str) -> list[int]:
        return self.reader.scene_ids(split)

    def images(self, split: str, scene_id: int | None = None) -> Iterator[ImageRecord]:
        """Every image of ``split`` (or of one scene), in scene and im_id order."""
        for sid in ([scene_id] if scene_id is not None else self.scene_ids(split)):
            cams = self.reader.scene_camera(split, sid)
            gts = self.reader.scene_gt(split, sid)
            infos = self.reader.scene_gt_info(split, sid)
            lights = self.reader.scene_light(split, sid) or {}
            for im_id in sorted(cams):
                objs = tuple(ObjectAnnotation(k, g["obj_id"], g["cam_R_m2c"], g["cam_t_m2c"],
                                              (infos.get(im_id) or [{}] * (k + 1))[k])
                             for k, g in enumerate(gts.get(im_id, [])))
                yield ImageRecord(self, split, sid, im_id, cams[im_id]["cam_K"], cams[im_id]["depth_scale"], objs,
                                  lights.get(im_id))

    def image(self, split: str, scene_id: int, im_id: int) -> ImageRecord:
        """One image by its ids."""
        for rec in self.images(split, scene_id):
            if rec.im_id == im_id:
                return rec
        raise KeyError(f"{split}/{scene_id:06d} has no image {im_id}")

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, splits={self.splits})"


def load(dataset_dir: str | Path) -> Dataset:
    """Open a BOP dataset folder for reading (:class:`Dataset`)."""
    return Dataset(dataset_dir)


def evaluate(dataset_dir: str | Path, results_files: list[str | Path], out_dir: str | Path, **options) -> dict:
    """Score BOP19 results CSVs (one per method and light level) and write the robustness report
    into ``out_dir``, as ``lightlab eval``; returns ``robustness.json``'s content. ``options``:
    names, baseline, n_boot, boot_seed, metrics, plots, condition, vsd (VSD and BOP AR; see
    :func:`lightlab.eval.api.evaluate`)."""
    return _evaluate_results(dataset_dir, [str(f) for f in results_files], out_dir, **options)
