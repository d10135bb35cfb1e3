"""``lightlab study``: baseline vs ECA vs SimAM over the light levels, resumable.

Steps: validate the study YAML -> render (or reuse) the dataset -> train every
(variant, seed) unit (checkpoint + done marker; a killed study resumes) -> predict every
test level -> ``evaluate`` once per (family, seed) with the family's ``none`` variant of the
same seed as baseline (scene bootstrap, paired) -> aggregate over seeds (mean with a
t-interval; per-seed paired differences vs baseline with a t-interval) -> cost table measured
in this run -> ``study.json``, ``study_report.md``, ``study_curves.png``.

Seeds are aggregated with a t-interval over seeds, not with the hierarchical (seed, scene)
bootstrap: the evaluator's per-target values are not exposed. Per-seed scene-bootstrap CIs are
kept in study.json.
"""

from __future__ import annotations

import io
import math
import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt  # the Agg backend is chosen by lightlab.eval.report
import numpy as np
import torch
from scipy import stats

from lightlab.bop.reader import BopDataset
from lightlab.errors import LightlabError
from lightlab.eval.api import evaluate
from lightlab.io.paths import ExternalPathError, resolve_recipe_file
from lightlab.io.atomic import (atomic_write_bytes, atomic_write_json, atomic_write_text, file_sha256, read_json,
                                read_png)
from lightlab.models.cost import measure_variants
from lightlab.models.kernels import kernel_status
from lightlab.models.study_spec import DATASET_NAME, family_steps, load_study, method_name
from lightlab.models.train import predict, read_checkpoint, refine_checkpoint, save_checkpoint, train
from lightlab.pipeline.run import render_recipe



def t_interval(x: np.ndarray, conf: float = 0.95) -> tuple[float, float, float]:
    """Mean and two-sided t-interval; the interval is NaN for fewer than 2 values."""
    x = np.asarray(x, float)
    m = float(np.mean(x))
    if len(x) < 2:
        return m, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + conf / 2, len(x) - 1) * np.std(x, ddof=1) / math.sqrt(len(x)))
    return m, m - half, m + half


def _fmt(v: float, pts: bool = True) -> str:
    if v is None or not np.isfinite(v):
        return "n/a"
    return f"{100 * v:+.1f}" if pts else f"{100 * v:.1f}"


def _study_file(study_path: Path, where: str, value: str, allow_external_paths: bool) -> Path:
    """A path the study names, under the same rule as recipes (:mod:`lightlab.io.paths`)."""
    try:
        return resolve_recipe_file(study_path.resolve().parent, value, (), allow_external_paths)
    except ExternalPathError as e:
        raise LightlabError("path is outside the study recipe's folder", file=str(study_path), where=where,
                            expected=e.expected, found=f"{value} -> {e.resolved}") from None


def run_study(study_path: str | Path, out_dir: str | Path, log=print, allow_external_paths: bool = False) -> dict:
    """Run (or resume) a study; returns the ``study.json`` content. The study file is
    validated in full (metric names included) before anything is rendered. The dataset recipe
    or folder it names must lie inside the study recipe's folder unless ``allow_external_paths``."""
    study_path = Path(study_path)
    spec = load_study(study_path)
    out = Path(out_dir)
    (out / "units").mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    # 1. dataset
    if spec.dataset.dir:
        ds_dir = _study_file(study_path, "dataset.dir", spec.dataset.dir, allow_external_paths).resolve()
    else:
        ds_dir = out / "dataset"
        marker = out / "dataset.done.json"
        if not marker.is_file():

            log(f"rendering dataset from {spec.dataset.recipe} -> {ds_dir}")
            t0 = time.perf_counter()
            # the render is resumable on its own, shows progress, and uses every core
            dataset_recipe = _study_file(study_path, "dataset.recipe", spec.dataset.recipe, allow_external_paths)
            render_recipe(str(dataset_recipe), str(ds_dir), spec.dataset.overrides or None, allow_external_paths,
                          workers=max(1, min(2, os.cpu_count() or 1)), progress=True)
            atomic_write_json(marker, {"recipe": spec.dataset.recipe, "render_s": time.perf_counter() - t0}, pretty=True)
        else:
            log(f"reusing rendered dataset {ds_dir}")
    ds = BopDataset(ds_dir)
    test_splits = sorted(s for s in ds.splits() if s.startswith("test_"))
    if not test_splits:
        raise LightlabError("dataset has no test_* splits", file=str(ds_dir), expected="test_L1 .. test_L5",
                            found=", ".join(ds.splits()))
    levels = [s.split("_", 1)[1] for s in test_splits]

    # 2. train + predict, resumable per unit (a unit = one (variant, seed))
    tr = spec.training
    todo = []
    for v in spec.variants:
        for seed in spec.seeds:
            name = method_name(v.family, v.attention, seed)
            udir = out / "units" / name
            want_refiner = tr.refiner_steps if v.family == "rgb" else 0
            if (udir / "done.json").is_file() and (udir / "model.pt").is_file():
                done = read_json(udir / "done.json")
                if done.get("steps") != family_steps(tr, v.family):
                    raise LightlabError("study unit was trained with other settings", file=str(udir / "done.json"),
                                        where="training.steps", expected=f"{family_steps(tr, v.family)} steps",
                                        found=f"{done.get('steps')} steps; use a new --out, or delete {udir}")
                have = _refiner_state(done.get("refiner_steps"), done.get("refine_iters"))
                want = _refiner_state(want_refiner, tr.refine_iters)
                if have == want:
                    log(f"[{name}] trained (resumed)")
                    continue
                log(f"[{name}] trained; its refiner (steps, iterations) changes from {have} to {want}")
            cfg = tr.train_config(str(ds_dir), v, seed, want_refiner)
            todo.append((name, cfg, str(udir), str(out / "results"), list(zip(test_splits, levels))))
    if todo:
        if tr.workers > 1 and len(todo) > 1:

            log(f"training {len(todo)} units with {tr.workers} worker processes")
            with ProcessPoolExecutor(max_workers=tr.workers, mp_context=mp.get_context("spawn")) as ex:
                for name in ex.map(_train_unit, todo):
                    log(f"[{name}] trained")
        else:
            for item in todo:
                _train_unit(item, log)
    units = {}
    for v in spec.variants:
        for seed in spec.seeds:
            name = method_name(v.family, v.attention, seed)
            udir = out / "units" / name
            rec = read_json(udir / "done.json")
            files = _predict_unit(name, udir, ds_dir, out / "results", list(zip(test_splits, levels)), tr.threads, log)
            gates = {lv: read_json(str(f) + ".gates.json")["gates"] for f, lv in zip(files, levels)}
            units[name] = {"family": v.family, "attention": v.attention, "seed": seed, "files": files,
                           "gates": gates, **rec}
    log("training and prediction done")

    # 3. evaluate per (family, seed), baseline = that family's 'none' of the seed
    pm = spec.eval.primary_metric
    evals = {}
    for fam in sorted({v.family for v in spec.variants}):
        for seed in spec.seeds:
            names = [method_name(v.family, v.attention, seed) for v in spec.variants if v.family == fam]
            files = [f for n in names for f in units[n]["files"]]
            edir = out / "eval" / f"{fam}-s{seed}"
            evals[(fam, seed)] = evaluate(str(ds_dir), files, str(edir), baseline=method_name(fam, "none", seed),
                                          n_boot=spec.eval.n_boot, boot_seed=spec.eval.boot_seed)
    some = next(iter(evals.values()))  # metric names were checked when the study file loaded
    level_ids = [r["level"] for r in some["levels"]]
    ref_level = some["reference_level"]

    # 4. aggregate over seeds
    secondary = {m: {f"{v.family}-{v.attention}": _agg_metric(evals, v, spec.seeds, m, level_ids)
                     for v in spec.variants} for m in spec.eval.secondary_metrics}
    agg = {}
    for v in spec.variants:
        key = f"{v.family}-{v.attention}"
        per_level = _agg_metric(evals, v, spec.seeds, pm, level_ids)
        # headline drops L_ref -> darkest / brightest, per seed, then a t-interval
        drops = {}
        for end in (level_ids[0], level_ids[-1]):
            d = [per_level[end]["per_seed"][i]["value"] - per_level[ref_level]["per_seed"][i]["value"]
                 for i in range(len(spec.seeds))]
            m_, l_, h_ = t_interval(np.array(d, float))
            drops[f"{ref_level}->{end}"] = {"mean": m_, "t_low": l_, "t_high": h_}
        agg[key] = {"family": v.family, "attention": v.attention, "levels": per_level, "drops": drops}

    # 5. cost table, measured here with one counter and one timer
    H, W = _frame_hw(ds, test_splits[0])

    costs = measure_variants([(v.family, v.attention) for v in spec.variants], tr.width, (H, W), runs=spec.cost.runs,
                             threads=tr.threads, det_px=tr.det_px, img_px=tr.img_px, n_points=tr.n_points,
                             n_objects=len(ds.models_info("eval")), refiner=tr.refiner_steps > 0,
                             refine_iters=tr.refine_iters, crop_px=tr.crop_px)
    for v in spec.variants:
        tt = [units[method_name(v.family, v.attention, s)]["train_time_s"] +
              (units[method_name(v.family, v.attention, s)].get("refiner_train_time_s") or 0.0) for s in spec.seeds]
        costs[f"{v.family}-{v.attention}"]["train_time_s_mean"] = float(np.mean(tt))

    result = {"study": spec.model_dump(), "dataset": str(ds_dir), "levels": some["levels"], "reference_level": ref_level,
              "primary_metric": pm, "aggregate": agg, "secondary": secondary,
              "metric_units": {m: some["metrics"][m]["unit"] for m in [pm] + spec.eval.secondary_metrics},
              "costs": costs, "simam_inference": kernel_status(),
              "units": {k: {kk: vv for kk, vv in u.items() if kk != "files"} for k, u in units.items()},
              "eval_dirs": {f"{f}-s{s}": str(out / "eval" / f"{f}-s{s}") for f, s in evals},
              "seed_aggregation": "mean over seeds with t-interval; paired per-seed differences vs the family's "
                                  "'none' variant with t-interval (not the hierarchical bootstrap)",
              "torch": torch.__version__, "wall_s": time.perf_counter() - t_start}
    atomic_write_json(out / "study.json", result, pretty=True)
    _plot(result, out / "study_curves.png")
    atomic_write_text(out / "study_report.md", render_report(result))
    log(f"study written to {out}")
    return result


def _num(x) -> float:
    return math.nan if x is None else float(x)


def _agg_metric(evals: dict, v, seeds: list[int], metric: str, level_ids: list[str]) -> dict:
    """Per level: mean over seeds with a t-interval, and (non-baseline) the mean of the
    per-seed paired differences vs the same seed's baseline with a t-interval."""
    per_level = {}
    for lv in level_ids:
        vals, diffs, seed_rows = [], [], []
        for seed in seeds:
            ev = evals[(v.family, seed)]
            m = method_name(v.family, v.attention, seed)
            met = ev["methods"][m]["levels"][lv]["metrics"][metric]
            vals.append(_num(met["value"]))
            row = {"seed": seed, "value": met["value"], "ci_low": met["ci_low"], "ci_high": met["ci_high"]}
            if v.attention != "none":
                c = ev["comparisons_vs_baseline"][m][lv][metric]
                diffs.append(_num(c["diff"]))
                row["diff_vs_baseline"] = c
            seed_rows.append(row)
        mean, lo, hi = t_interval(np.array(vals, float))
        ent = {"mean": mean, "t_low": lo, "t_high": hi, "per_seed": seed_rows}
        if diffs:
            dm, dlo, dhi = t_interval(np.array(diffs, float))
            ent["diff_vs_baseline"] = {"mean": dm, "t_low": dlo, "t_high": dhi, "per_seed": diffs}
        per_level[lv] = ent
    return per_level


def _refiner_state(steps, iters) -> tuple:
    """(refiner steps, test iterations) as compared on resume; (0, None) without a refiner
    (records written before the refiner existed have neither key)."""
    steps = int(steps or 0)
    return (steps, int(iters if iters is not None else 3) if steps else None)


def _train_unit(item, log=None) -> str:
    """Bring one unit to its recipe state, then predict every test level.

    Stages, each resumable: (1) the detector/selector (or PVN-Lite) -> ``model.pt`` +
    ``done.json`` (the done marker, written last); (2) RGB only, when the recipe's
    ``refiner_steps`` differs from the unit's: Refiner-Lite trained on the frozen model
    (``base.pt`` keeps the unrefined checkpoint, so the refiner can be retrained or removed);
    (3) predictions, redone when their checkpoint hash is not ``model.pt``'s."""
    name, cfg, udir, res_dir, level_splits = item
    udir = Path(udir)
    # worker processes print (their stdout is the parent's), so a parallel study shows progress too
    log = log or (lambda m: print(m, flush=True))

    def progress_for(what: str, total: int, offset: int = 0):
        every, t0 = max(1, total // 10), time.perf_counter()

        def progress(step: int, loss: float) -> None:
            k = step - offset + 1
            if k % every == 0:
                el = time.perf_counter() - t0
                log(f"[{name}] {what} step {k}/{total} loss {loss:.4f}  {el:.0f} s (eta {el / k * (total - k):.0f} s)")
        return progress

    if not ((udir / "done.json").is_file() and (udir / "model.pt").is_file()):
        log(f"[{name}] training {cfg.steps} steps x {cfg.batch}")
        ck = train(replace(cfg, refiner_steps=0), progress=progress_for("training", cfg.steps))
        save_checkpoint(ck, udir / "model.pt")
        rec = {"train_time_s": ck["train_time_s"], "loss_first": ck["losses"][0], "loss_last": ck["losses"][-1],
               "loss_first10": float(np.mean(ck["losses"][:10])), "loss_last10": float(np.mean(ck["losses"][-10:])),
               "versions": ck["versions"], "steps": cfg.steps, "refiner_steps": 0}
        atomic_write_json(udir / "done.json", rec, pretty=True)
    rec = read_json(udir / "done.json")
    if _refiner_state(rec.get("refiner_steps"), rec.get("refine_iters")) != _refiner_state(cfg.refiner_steps,
                                                                                          cfg.refine_iters):
        base = udir / "base.pt"
        if not base.is_file():  # model.pt is still the unrefined checkpoint
            atomic_write_bytes(base, (udir / "model.pt").read_bytes())
        base_ck = read_checkpoint(base)
        rec.update({"refiner_steps": cfg.refiner_steps, "refine_iters": cfg.refine_iters, "refiner_train_time_s": 0.0,
                    "refiner_loss_first10": None, "refiner_loss_last10": None})
        if cfg.refiner_steps > 0:
            log(f"[{name}] refiner {cfg.refiner_steps} steps x {cfg.batch} on the frozen model")
            n0 = len(base_ck["losses"])
            ck = refine_checkpoint(base_ck, cfg.refiner_steps, cfg.refine_iters, cfg.threads,
                                   progress=progress_for("refiner", cfg.refiner_steps, n0), dataset=cfg.dataset)
            save_checkpoint(ck, udir / "model.pt")
            rec.update({"refiner_train_time_s": ck["refiner_train_time_s"],
                        "refiner_loss_first10": float(np.mean(ck["losses"][n0:n0 + 10])),
                        "refiner_loss_last10": float(np.mean(ck["losses"][-10:]))})
        else:  # the unrefined checkpoint, byte for byte
            atomic_write_bytes(udir / "model.pt", base.read_bytes())
        atomic_write_json(udir / "done.json", rec, pretty=True)
    _predict_unit(name, udir, cfg.dataset, res_dir, level_splits, cfg.threads, log)
    return name


def _predict_unit(name, udir, ds_dir, res_dir, level_splits, threads, log=None) -> list[str]:
    model = Path(udir) / "model.pt"
    sha = file_sha256(model)
    files = []
    for sp, lv in level_splits:
        csv = Path(res_dir) / f"{name}_{DATASET_NAME}-test-{lv}.csv"
        side = Path(str(csv) + ".gates.json")
        current = csv.is_file() and side.is_file()
        if current:  # a prediction from another checkpoint (e.g. before the refiner) is redone
            made_by = read_json(side).get("checkpoint_sha256")
            current = made_by == sha if made_by else csv.stat().st_mtime >= model.stat().st_mtime
        if not current:
            t0 = time.perf_counter()
            summ = predict(model, ds_dir, sp, csv, threads=threads)
            if log:
                log(f"[{name}] predicted {sp}: {summ['n_estimates']} estimates in {time.perf_counter() - t0:.0f} s")
        files.append(str(csv))
    return files


def _frame_hw(ds, split: str) -> tuple[int, int]:
    sid = ds.scene_ids(split)[0]
    im = sorted(ds.scene_camera(split, sid))[0]
    a = read_png(ds.image_path(split, sid, im, "rgb"))
    return int(a.shape[0]), int(a.shape[1])


def _plot(res: dict, path: Path) -> None:
    fams = sorted({a["family"] for a in res["aggregate"].values()})
    lv = [r["level"] for r in res["levels"]]
    ev = [r.get("ev100") for r in res["levels"]]
    x = ev if all(e is not None for e in ev) else list(range(len(lv)))
    units = res.get("metric_units", {})
    rows = [(res["primary_metric"], {k: a["levels"] for k, a in res["aggregate"].items()})]
    rows += [(m, per) for m, per in res.get("secondary", {}).items() if units.get(m) == "fraction"][:1]
    fig, axes = plt.subplots(len(rows), len(fams), figsize=(5 * len(fams), 3.4 * len(rows)), squeeze=False)
    for ri, (metric, per_var) in enumerate(rows):
        for ax, fam in zip(axes[ri], fams):
            for key, levels_ in per_var.items():
                f, att = key.split("-", 1)
                if f != fam:
                    continue
                m = np.array([levels_[l]["mean"] for l in lv], float)
                lo = np.array([levels_[l]["t_low"] for l in lv], float)
                hi = np.array([levels_[l]["t_high"] for l in lv], float)
                col = {"none": "C0", "eca": "C1", "simam": "C2"}[att]
                ax.plot(x, 100 * m, marker="o", label=att, color=col)
                if np.all(np.isfinite(lo)):
                    ax.fill_between(x, 100 * lo, 100 * hi, alpha=0.2, color=col)
            ax.set_xticks(x, lv)
            ax.set_ylim(-2, 102)
            ax.set_xlabel("light level (EV100 spacing)" if x is ev else "light level")
            ax.set_ylabel(f"{metric} (%)")
            ax.set_title(f"{fam}: {metric}, mean over seeds, 95% t-CI", fontsize=9)
            ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _steps_text(steps) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(steps.items())) if isinstance(steps, dict) else str(steps)


def render_report(res: dict) -> str:
    pm = res["primary_metric"]
    lv = [r["level"] for r in res["levels"]]
    seeds = res["study"]["seeds"]
    L = [f"# Study {res['study']['name']}: attention vs light level", "",
         f"Dataset: `{res['dataset']}`. Primary metric: **{pm}**, in points (%). "
         f"Seeds: {seeds} ({len(seeds)} per variant, paired: identical data order, augmentation and shared "
         f"initial weights). Training: {_steps_text(res['study']['training']['steps'])} steps x batch "
         f"{res['study']['training']['batch']}, width {res['study']['training']['width']}, nominal light only "
         f"({res['study']['training']['split']}). Reference level: {res['reference_level']}.", "",
         "CIs: mean over seeds with a 95% t-interval (n/a with one seed). Per-seed scene-bootstrap CIs and "
         "McNemar tests are in `study.json` and the evaluator folders.", "",
         "## Robustness curves", "", "![curves](study_curves.png)", "",
         "| variant | " + " | ".join(lv) + " |", "|---|" + "---|" * len(lv)]
    for key, a in res["aggregate"].items():
        cells = []
        for l in lv:
            e = a["levels"][l]
            ci = "" if not np.isfinite(e["t_low"]) else f" [{_fmt(e['t_low'], False)}, {_fmt(e['t_high'], False)}]"
            cells.append(f"{_fmt(e['mean'], False)}{ci}")
        L.append(f"| {key} | " + " | ".join(cells) + " |")
    L += ["", "## Paired differences vs the family's baseline (points, mean of per-seed differences, 95% t-CI)", "",
          "| variant | " + " | ".join(lv) + " |", "|---|" + "---|" * len(lv)]
    verdicts = []
    for key, a in res["aggregate"].items():
        if a["attention"] == "none":
            continue
        cells, helped, hurt = [], [], []
        for l in lv:
            d = a["levels"][l]["diff_vs_baseline"]
            ci = "" if not np.isfinite(d["t_low"]) else f" [{_fmt(d['t_low'])}, {_fmt(d['t_high'])}]"
            cells.append(f"{_fmt(d['mean'])}{ci}")
            if np.isfinite(d["t_low"]) and d["t_low"] > 0:
                helped.append(l)
            if np.isfinite(d["t_high"]) and d["t_high"] < 0:
                hurt.append(l)
        L.append(f"| {key} | " + " | ".join(cells) + " |")
        halves = [(a["levels"][l]["diff_vs_baseline"]["t_high"] - a["levels"][l]["diff_vs_baseline"]["t_low"]) / 2
                  for l in lv]
        halves = [h for h in halves if np.isfinite(h)]
        res_note = (f" Resolution: the CI half-width is {100 * min(halves):.1f}-{100 * max(halves):.1f} points, so "
                    f"smaller effects cannot be seen." if halves else "")
        base = res["aggregate"][f"{a['family']}-none"]
        allv = [_num(r["value"]) for x in (a, base) for l in lv for r in x["levels"][l]["per_seed"]]
        if allv and (max(allv) == min(allv)) and min(allv) in (0.0, 1.0):
            verdicts.append(f"- **{key}**: {pm} is {min(allv):.0f} for every seed and level of both this variant and "
                            f"the baseline ({'floor' if min(allv) == 0 else 'ceiling'}): **the study cannot tell "
                            f"whether it helped**; see the secondary metrics.")
            continue
        if len(seeds) < 2:
            verdicts.append(f"- **{key}**: one seed only, so no seed-level CI: no claim is made.")
        elif not helped and not hurt:
            verdicts.append(f"- **{key}**: no level where the 95% CI of the paired difference excludes 0: "
                            f"**it did not measurably help or hurt** with {len(seeds)} seeds." + res_note)
        else:
            parts = []
            if helped:
                parts.append(f"helped at {', '.join(helped)}")
            if hurt:
                parts.append(f"hurt at {', '.join(hurt)}")
            verdicts.append(f"- **{key}**: {' and '.join(parts)} (95% t-CI over {len(seeds)} seeds excludes 0); "
                            f"no difference resolvable at the other levels. Uncorrected for multiple levels." + res_note)
    L += ["", "## Verdict", ""] + verdicts
    L += ["", "Drops from the reference level (points, mean over seeds, 95% t-CI):", ""]
    for key, a in res["aggregate"].items():
        s = "; ".join(f"{k}: {_fmt(v['mean'])}" + ("" if not np.isfinite(v["t_low"]) else
                      f" [{_fmt(v['t_low'])}, {_fmt(v['t_high'])}]") for k, v in a["drops"].items())
        L.append(f"- {key}: {s}")
    L += ["", "## Secondary metrics (mean over seeds; paired difference vs baseline with 95% t-CI)", ""]
    for m, per_var in res.get("secondary", {}).items():
        unit = res.get("metric_units", {}).get(m, "")
        rate = unit == "fraction"
        L += [f"**{m}** ({'points' if rate else unit}; 'inf' medians mean more than half the targets were missed)", "",
              "| variant | " + " | ".join(lv) + " |", "|---|" + "---|" * len(lv)]
        for key, levels_ in per_var.items():
            cells = []
            for l in lv:
                e = levels_[l]
                val = _fmt(e["mean"], False) if rate else (f"{e['mean']:.1f}" if np.isfinite(e["mean"]) else "inf")
                d = e.get("diff_vs_baseline")
                if d is not None:
                    if rate:
                        ds_ = _fmt(d["mean"]) + ("" if not np.isfinite(d["t_low"]) else
                                                 f" [{_fmt(d['t_low'])}, {_fmt(d['t_high'])}]")
                    else:
                        ds_ = (f"{d['mean']:+.1f}" if np.isfinite(d["mean"]) else "n/a") + (
                            "" if not np.isfinite(d["t_low"]) else f" [{d['t_low']:+.1f}, {d['t_high']:+.1f}]")
                    val += f" ({ds_})"
                cells.append(val)
            L.append(f"| {key} | " + " | ".join(cells) + " |")
        L.append("")
    L += ["", "## Cost (measured in this run)", "",
          f"Batch 1, {res['costs'][next(iter(res['costs']))]['threads']} threads, median of "
          f"{res['costs'][next(iter(res['costs']))]['runs']} warm runs per stage; MACs count conv/linear "
          "(+ attention elementwise FLOPs separately)." +
          (f" {res['simam_inference']}." if res.get("simam_inference") else ""), "",
          "| variant | params | MACs (M) | attn FLOPs (M) | latency per stage (ms) | total (ms) | train time (s, mean) |",
          "|---|---|---|---|---|---|---|"]
    for key, c in res["costs"].items():
        st = ", ".join(f"{k} {v['latency_ms']:.2f}" for k, v in c["stages"].items())
        L.append(f"| {key} | {c['params']} | {c['macs_total'] / 1e6:.1f} | {c['attn_flops_total'] / 1e6:.2f} | {st} | "
                 f"{c['latency_ms_total']:.2f} | {c['train_time_s_mean']:.1f} |")
    L += ["", "## Attention gates per level (mean over seeds and modules)", ""]
    for key, a in res["aggregate"].items():
        if a["attention"] == "none":
            continue
        units = [u for u in res["units"].values() if f"{u['family']}-{u['attention']}" == key]
        row = []
        for l in lv:
            g = [m["mean"] for u in units for m in u["gates"].get(l, [])]
            row.append(f"{l} {np.mean(g):.3f}" if g else f"{l} n/a")
        L.append(f"- {key}: " + ", ".join(row))
    n_ref = res["study"]["training"].get("refiner_steps", 0)
    refiner = (f"RGB poses refined by Refiner-Lite ({n_ref} training steps)" if n_ref else
               "RGB poses not refined: Refiner-Lite was off (training.refiner_steps: 0)")
    L += ["", "## Scope", "",
          "These numbers are on lightlab renders with CPU-sized models trained from scratch "
          f"({refiner}; see `lightlab/models/rgb.py`). They do not reproduce the papers' figures.", ""]
    return "\n".join(L)
