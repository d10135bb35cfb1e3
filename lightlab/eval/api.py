"""Score BOP19 results files over the light levels of a dataset and summarise robustness.

Entry point: :func:`evaluate`. Outputs (``out_dir``): ``robustness.json``,
``robustness.csv``, ``report.md`` and PNG plots (see :mod:`lightlab.eval.report`).
"""

from __future__ import annotations

import platform
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lightlab.bop.reader import BopDataset
from lightlab.errors import DatasetError, LightlabError, ResultsFileError
from lightlab.eval import metrics as M
from lightlab.eval import stats as S
from lightlab.eval.matching import ModelData, SplitErrors, evaluate_split, split_units
from lightlab.eval.results import Results, assign_levels, parse_results_name, read_results_csv

DEFAULT_LADDER_LUX = (10.0, 100.0, 1000.0, 10000.0, 100000.0)
MAX_SYM_DISC_STEP = 0.01
AUC_T_MAX_MM = 100.0


@dataclass(frozen=True)
class MetricDef:
    """How one reported metric is computed from per-unit errors.

    ``kind``: ``binary`` (a recall; per-unit success), ``mean`` (a per-unit score in [0, 1]
    whose pooled mean is the metric) or ``median`` (lower is better)."""

    name: str
    kind: str
    unit: str
    description: str


METRICS: dict[str, MetricDef] = {m.name: m for m in [
    MetricDef("add_0.1d", "binary", "fraction", "ADD < 0.1 d (BOP diameter)"),
    MetricDef("adds_0.1d", "binary", "fraction", "ADD-S < 0.1 d"),
    MetricDef("ad_0.1d", "binary", "fraction", "ADD(-S) < 0.1 d"),
    MetricDef("prj_5", "binary", "fraction", "mean 2D projection error < 5 px (not resolution-normalised)"),
    MetricDef("rete_5deg_5cm", "binary", "fraction", "re < 5 deg and te < 50 mm"),
    MetricDef("add_auc_10cm", "mean", "fraction", "ADD AUC over 0-10 cm, exact convention"),
    MetricDef("adds_auc_10cm", "mean", "fraction", "ADD-S AUC over 0-10 cm, exact convention"),
    MetricDef("ad_auc_10cm", "mean", "fraction", "ADD(-S) AUC over 0-10 cm, exact convention"),
    MetricDef("ad_auc_0.1d", "mean", "fraction", "ADD(-S) AUC over 0-0.1 d, exact convention"),
    MetricDef("mssd_ar", "mean", "fraction", "BOP AR_MSSD: mean recall over 0.05..0.50 d"),
    MetricDef("mspd_ar", "mean", "fraction", "BOP AR_MSPD: mean recall over 5..50 px x (w/640)"),
    MetricDef("ar_mssd_mspd", "mean", "fraction", "(AR_MSSD + AR_MSPD) / 2 -- BOP AR without VSD"),
    MetricDef("re_median_deg", "median", "deg", "median rotation error (inf = missed)"),
    MetricDef("te_median_mm", "median", "mm", "median translation error (inf = missed)"),
]}
PRIMARY_METRIC = "add_0.1d"


def unit_values(se: SplitErrors) -> dict[str, np.ndarray]:
    """Per-unit values of every metric in :data:`METRICS` (binary as 0/1 floats)."""
    e = se.errors
    d = se.diameter_mm
    out = {
        "add_0.1d": (e["add"] < 0.1 * d).astype(float),
        "adds_0.1d": (e["adds"] < 0.1 * d).astype(float),
        "ad_0.1d": (e["ad"] < 0.1 * d).astype(float),
        "prj_5": (e["prj"] < 5.0).astype(float),
        "rete_5deg_5cm": ((e["re"] < 5.0) & (e["te"] < 50.0)).astype(float),
        "add_auc_10cm": np.clip(1.0 - e["add"] / AUC_T_MAX_MM, 0.0, None),
        "adds_auc_10cm": np.clip(1.0 - e["adds"] / AUC_T_MAX_MM, 0.0, None),
        "ad_auc_10cm": np.clip(1.0 - e["ad"] / AUC_T_MAX_MM, 0.0, None),
        "ad_auc_0.1d": np.clip(1.0 - e["ad"] / (0.1 * d), 0.0, None),
        "mssd_ar": M.ar_per_target(e["mssd"] / d, M.MSSD_THRESHOLDS_REL),
        "mspd_ar": M.ar_per_target(e["mspd"], M.MSPD_THRESHOLDS_PX),
        "re_median_deg": e["re"],
        "te_median_mm": e["te"],
    }
    out["ar_mssd_mspd"] = (out["mssd_ar"] + out["mspd_ar"]) / 2.0
    return out


# ---------------------------------------------------------------------------- levels
def level_table(ds: BopDataset) -> tuple[list[dict], str]:
    """Test levels of the dataset: ``[{split, level, lux, ev100}]`` in ladder order, and the
    reference level name.

    Levels are the split types of the ``test_*`` splits. Lux comes from
    ``lightlab_info.json`` (``levels``: list of ``{id|name, illuminance_lux|lux, ev100}`` or a
    ``{name: lux | {...}}`` dict), else the median target/achieved lux of ``scene_light.json``,
    else the default decade ladder when the splits are named L1..L5. Splits without any lux
    are sorted by name and get lux/EV100 None."""
    splits = [s for s in ds.splits() if s.startswith("test_")]
    if not splits:
        raise DatasetError("dataset has no test_* split", file=str(ds.root),
                           expected="folders test_L1 .. test_L5 (split type = light level)",
                           found=", ".join(ds.splits()) or "no splits")
    info = ds.lightlab_info() or {}
    table: dict[str, float] = {}
    raw = info.get("levels") or info.get("level_table")
    if isinstance(raw, dict):
        raw = [dict(v, id=k) if isinstance(v, dict) else {"id": k, "illuminance_lux": v} for k, v in raw.items()]
    for row in raw or []:
        if isinstance(row, dict):
            name = row.get("id", row.get("name"))
            lux = row.get("illuminance_lux", row.get("lux"))
            if name is not None and lux is not None:
                table[str(name)] = float(lux)
    rows = []
    for sp in splits:
        lv = sp.split("_", 1)[1]
        lux = table.get(lv)
        if lux is None:
            lux = _lux_from_scene_light(ds, sp)
        if lux is None and lv in ("L1", "L2", "L3", "L4", "L5") and len(splits) <= 5:
            lux = DEFAULT_LADDER_LUX[int(lv[1]) - 1]
        rows.append({"split": sp, "level": lv, "lux": lux,
                     "ev100": float(np.log2(0.4 * lux)) if lux else None})
    if all(r["lux"] is not None for r in rows):
        rows.sort(key=lambda r: r["lux"])
    else:
        rows.sort(key=lambda r: r["level"])
    ref = info.get("reference") or info.get("reference_level")
    names = [r["level"] for r in rows]
    if ref not in names:
        ref = "L3" if "L3" in names else names[len(names) // 2]
    return rows, ref


def _lux_from_scene_light(ds: BopDataset, split: str) -> float | None:
    vals = []
    for sc in ds.scene_ids(split):
        sl = ds.scene_light(split, sc)
        for rec in (sl or {}).values():
            v = rec.get("target_illuminance_lux", rec.get("achieved_illuminance_lux"))
            if v is not None:
                vals.append(float(v))
    return float(np.median(vals)) if vals else None


def level_covariates(ds: BopDataset, split: str) -> dict:
    """Median achieved lux, clip_frac, dark_frac and dr_captured_stops over the images of a
    split (from ``scene_light.json``); None where absent."""
    acc = {"achieved_lux_median": [], "clip_frac_median": [], "dark_frac_median": [], "dr_captured_stops_median": []}
    n_img = 0
    for sc in ds.scene_ids(split):
        for rec in (ds.scene_light(split, sc) or {}).values():
            n_img += 1
            st = rec.get("stats", {}) or {}
            for key, val in (("achieved_lux_median", rec.get("achieved_illuminance_lux")),
                             ("clip_frac_median", st.get("clip_frac")),
                             ("dark_frac_median", st.get("dark_frac")),
                             ("dr_captured_stops_median", st.get("dr_captured_stops"))):
                if val is not None:
                    acc[key].append(float(val))
    out = {k: (float(np.median(v)) if v else None) for k, v in acc.items()}
    out["n_images_with_light_record"] = n_img
    return out


# ---------------------------------------------------------------------------- evaluate
def _weighted_median_reps(values: np.ndarray, unit_w: np.ndarray) -> np.ndarray:
    """Lower weighted median per replicate: values (U,), unit weights (B, U) -> (B,)."""
    order = np.argsort(values, kind="stable")
    v = values[order]
    out = np.empty(unit_w.shape[0])
    step = max(1, 4_000_000 // max(1, len(v)))
    for s in range(0, unit_w.shape[0], step):
        w = unit_w[s:s + step][:, order].astype(np.float64)
        cw = np.cumsum(w, axis=1)
        half = cw[:, -1:] / 2.0
        idx = np.argmax(cw >= half, axis=1)
        out[s:s + step] = v[idx]
    return out


def _finite(x):
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def evaluate(dataset_dir, results_files: list[str], out_dir, names: list[str] | None = None,
             baseline: str | None = None, n_boot: int = S.DEFAULT_B, boot_seed: int = 0,
             metrics: list[str] | None = None, plots: bool = True) -> dict:
    """Score BOP19 result CSVs (one per method and light level) and write the robustness report.

    ``names[i]``, when given, replaces the file name of ``results_files[i]`` for the
    ``METHOD_DATASET-SPLIT-SPLITTYPE`` convention. ``baseline`` is a method name (default: the
    first method). Bootstrap: ``n_boot`` scene resamples from
    ``numpy.random.default_rng(boot_seed)``, shared by all methods, levels and metrics (so
    every difference is paired). ``plots=False`` skips the PNGs. Returns the
    ``robustness.json`` content."""
    from lightlab.eval import report as R

    ds = BopDataset(dataset_dir)
    out_dir = Path(out_dir)
    metric_names = list(metrics) if metrics else list(METRICS)
    for m in metric_names:
        if m not in METRICS:
            raise LightlabError("unknown metric", where="metrics", expected=", ".join(METRICS), found=m)
    if not results_files:
        raise ResultsFileError("no results files given", expected="at least one METHOD_DATASET-test-Lx.csv",
                               found="none")
    if names is not None and len(names) != len(results_files):
        raise LightlabError("--name must be given once per results file", where="names",
                            expected=f"{len(results_files)} names", found=f"{len(names)}")
    levels, ref_level = level_table(ds)
    level_splits = [r["split"] for r in levels]

    # Parse names first so a bad name fails before any scoring.
    parsed = []
    for i, f in enumerate(results_files):
        nm = names[i] if names else Path(f).name
        rn = parse_results_name(nm if nm.lower().endswith(".csv") else nm + ".csv")
        parsed.append((f, nm, rn))

    class _N:  # minimal stand-in so assign_levels can report names before reading rows
        def __init__(self, path, name):
            self.path, self.name = Path(path), name
    folders = assign_levels([_N(f, rn) for f, _, rn in parsed], level_splits)

    by_method: dict[str, dict[str, Results]] = {}
    for (f, nm, rn), folder in zip(parsed, folders):
        res = read_results_csv(f, name=nm if nm.lower().endswith(".csv") else nm + ".csv", dataset=ds, split=folder)
        per = by_method.setdefault(rn.method, {})
        if folder in per:
            raise ResultsFileError("two results files for the same method and level", file=str(f),
                                   expected=f"one file per (method, level); {rn.method}/{folder} also in",
                                   found=str(per[folder].path))
        per[folder] = res
    methods = list(by_method)
    baseline = baseline or methods[0]
    if baseline not in by_method:
        raise LightlabError("baseline is not one of the methods", where="baseline",
                            expected=", ".join(methods), found=baseline)

    # Geometry.
    minfo = ds.models_info("eval")
    models = {o: ModelData.from_dataset(ds, o, info, MAX_SYM_DISC_STEP) for o, info in minfo.items()}
    units = {sp: split_units(ds, sp) for sp in level_splits if any(sp in v for v in by_method.values())}
    ref_units = next(iter(units.values()))
    for sp, u in units.items():
        if not (np.array_equal(u["scene_id"], ref_units["scene_id"]) and np.array_equal(u["im_id"], ref_units["im_id"])
                and np.array_equal(u["gt_id"], ref_units["gt_id"])):
            raise DatasetError("levels do not share the same targets", file=str(ds.root / sp),
                               expected="identical scene_gt across test levels", found="different GT instances")

    # Errors and per-unit values.
    values: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    n_est: dict[str, dict[str, int]] = {}
    for m, per in by_method.items():
        values[m], n_est[m] = {}, {}
        for sp, res in per.items():
            se = evaluate_split(ds, sp, res, models, units[sp])
            values[m][sp] = unit_values(se)
            n_est[m][sp] = se.n_estimates_used

    # Shared bootstrap over scenes.
    scene_labels, cidx = S.cluster_index(ref_units["scene_id"])
    rng = np.random.default_rng(boot_seed)
    W = S.bootstrap_weights(len(scene_labels), n_boot, rng)
    unit_W = W[:, cidx]
    reps: dict = {}
    point: dict = {}
    for m in methods:
        for sp in values[m]:
            for name in metric_names:
                v = values[m][sp][name]
                if METRICS[name].kind == "median":
                    point[(m, sp, name)] = float(np.median(v))
                    reps[(m, sp, name)] = _weighted_median_reps(v, unit_W)
                else:
                    point[(m, sp, name)] = float(np.mean(v))
                    reps[(m, sp, name)] = S.bootstrap_means(v, cidx, W)[:, 0]

    n_units = len(ref_units["scene_id"])
    ev = [r["ev100"] for r in levels]
    ref_idx = [r["level"] for r in levels].index(ref_level)
    all_levels_known = all(e is not None for e in ev)
    rate_metrics = [n for n in metric_names if METRICS[n].kind != "median"]
    binary_metrics = [n for n in metric_names if METRICS[n].kind == "binary"]

    def paired(name: str, a: tuple[str, str], b: tuple[str, str]) -> dict:
        """Paired bootstrap difference a - b of metric ``name`` for ``(method, split)`` keys
        (same units, same bootstrap weights), plus McNemar of b vs a for binary metrics."""
        d = reps[(*a, name)] - reps[(*b, name)]
        lo, hi = S.percentile_ci(d)
        ent = {"diff": _finite(point[(*a, name)] - point[(*b, name)]), "ci_low": _finite(lo), "ci_high": _finite(hi)}
        if name in binary_metrics:
            ent["mcnemar"] = S.mcnemar(values[b[0]][b[1]][name] > 0.5, values[a[0]][a[1]][name] > 0.5)
        elif METRICS[name].kind == "median":
            # continuous per-target errors: a rank test beside the bootstrap CI of the medians
            ent["wilcoxon"] = S.wilcoxon_signed_rank(values[b[0]][b[1]][name], values[a[0]][a[1]][name])
        return ent

    out_methods = {}
    for m in methods:
        lv_out = {}
        for r in levels:
            sp = r["split"]
            if sp not in values[m]:
                continue
            met = {}
            for name in metric_names:
                lo, hi = S.percentile_ci(reps[(m, sp, name)])
                met[name] = {"value": _finite(point[(m, sp, name)]), "ci_low": _finite(lo), "ci_high": _finite(hi),
                             "n": n_units}
            lv_out[r["level"]] = {"split": sp, "n_estimates_used": n_est[m][sp], "metrics": met}
        summ = {}
        complete = all(r["split"] in values[m] for r in levels)
        if complete and all_levels_known:
            for name in rate_metrics:
                A = np.array([point[(m, r["split"], name)] for r in levels])
                Ab = np.stack([reps[(m, r["split"], name)] for r in levels], axis=1)
                s_pt = S.robustness_summaries(A, np.array(ev), ref_idx)
                s_bt = S.robustness_summaries(Ab, np.array(ev), ref_idx)
                ent = {}
                for key in ("mA", "A_min", "mRR", "mRR_dark", "mRR_bright", "aurc", "raurc"):
                    lo, hi = S.percentile_ci(s_bt[key])
                    ent[key] = {"value": _finite(s_pt[key]), "ci_low": _finite(lo), "ci_high": _finite(hi)}
                ent["argmin_level"] = levels[int(s_pt["argmin"])]["level"]
                rho_lo, rho_hi = S.percentile_ci(s_bt["rho"])
                ent["retention"] = {r["level"]: {"value": _finite(s_pt["rho"][i]), "ci_low": _finite(rho_lo[i]),
                                                 "ci_high": _finite(rho_hi[i])} for i, r in enumerate(levels)}
                ent["degradation"] = {r["level"]: _finite(s_pt["D"][i]) for i, r in enumerate(levels)}
                ent["useful_range"] = S.useful_range_stops(A, np.array(ev), ref_idx)
                if m != baseline and all(r["split"] in values[baseline] for r in levels):
                    Abase = np.array([point[(baseline, r["split"], name)] for r in levels])
                    ent["ce_vs_baseline"] = S.corruption_error(A, Abase)
                    ent["relce_vs_baseline"] = S.relative_corruption_error(A, Abase, ref_idx)
                summ[name] = ent
        # Level vs reference within the method: paired bootstrap diff + McNemar (Holm within method).
        vs_ref = {}
        ref_sp = levels[ref_idx]["split"]
        if ref_sp in values[m]:
            fam = []
            for r in levels:
                sp = r["split"]
                if sp == ref_sp or sp not in values[m]:
                    continue
                for name in metric_names:
                    ent = paired(name, (m, sp), (m, ref_sp))
                    if "mcnemar" in ent:
                        fam.append(ent["mcnemar"])
                    vs_ref.setdefault(r["level"], {})[name] = ent
            for mc, ph in zip(fam, S.holm([x["p"] for x in fam])):
                mc["p_holm"] = float(ph)
        cq = {}
        if complete:
            for name in binary_metrics:
                mat = np.stack([values[m][r["split"]][name] > 0.5 for r in levels], axis=1)
                cq[name] = S.cochran_q(mat)
        out_methods[m] = {"levels": lv_out, "summaries": summ, "vs_reference": vs_ref, "cochran_q": cq,
                          "files": {sp: str(res.path) for sp, res in by_method[m].items()}}

    # Method vs baseline, per level; Holm across (methods x levels x binary metrics).
    comparisons = {}
    fam = []
    for m in methods:
        if m == baseline:
            continue
        comp = {}
        for r in levels:
            sp = r["split"]
            if sp not in values[m] or sp not in values[baseline]:
                continue
            for name in metric_names:
                ent = paired(name, (m, sp), (baseline, sp))
                if "mcnemar" in ent:
                    fam.append(ent["mcnemar"])
                comp.setdefault(r["level"], {})[name] = ent
        comparisons[m] = comp
    for mc, ph in zip(fam, S.holm([x["p"] for x in fam])):
        mc["p_holm"] = float(ph)

    # Per-object breakdown (point values).
    per_object = {}
    for m in methods:
        for r in levels:
            sp = r["split"]
            if sp not in values[m]:
                continue
            for obj in sorted(models):
                sel = ref_units["obj_id"] == obj
                if not sel.any():
                    continue
                for name in metric_names:
                    v = values[m][sp][name][sel]
                    val = np.median(v) if METRICS[name].kind == "median" else np.mean(v)
                    per_object.setdefault(m, {}).setdefault(r["level"], {}).setdefault(str(obj), {})[name] = _finite(val)

    import scipy
    cam = ds.root / "camera.json"
    im_size = None
    if cam.is_file():
        from lightlab.io.atomic import read_json
        c = read_json(cam)
        im_size = [c.get("width"), c.get("height")]
    try:
        from importlib.metadata import version
        ll_version = version("lightlab")
    except Exception:
        ll_version = None
    report = {
        "dataset": str(ds.root),
        # lightlab_info.json minus its file manifest: recipe hash, versions, variant, spp, seeds...
        "dataset_provenance": {k: v for k, v in (ds.lightlab_info() or {}).items() if k not in ("manifest", "files")},
        "levels": levels,
        "reference_level": ref_level,
        "methods": out_methods,
        "baseline": baseline,
        "comparisons_vs_baseline": comparisons,
        "covariates": {r["level"]: level_covariates(ds, r["split"]) for r in levels},
        "per_object": per_object,
        "metrics": {n: {"kind": METRICS[n].kind, "unit": METRICS[n].unit, "description": METRICS[n].description}
                    for n in metric_names},
        "objects": {str(o): {"diameter_mm": md.diameter_mm, "symmetric": md.symmetric, "n_points": len(md.pts_mm),
                             "n_symmetries": len(md.S_R)} for o, md in models.items()},
        "settings": {
            "n_boot": n_boot, "boot_seed": boot_seed, "bootstrap_unit": "scene", "ci": "percentile 95%",
            "auc_convention": "exact", "auc_t_max_mm": AUC_T_MAX_MM, "max_sym_disc_step": MAX_SYM_DISC_STEP,
            "recall_thresholds": "strict <", "visib_min_targets": 0.1, "image_size_px": im_size,
            "mspd_normalisation": "x 640 / image width",
            "vsd": "not computed: ar_mssd_mspd = (AR_MSSD + AR_MSPD) / 2 is reported instead of BOP AR",
            "matching": "per error type, greedy by score, top-k = inst_count, lowest error, threshold-free",
            "holm_family_vs_baseline": "non-baseline methods x levels x binary metrics",
            "holm_family_vs_reference": "per method: levels x binary metrics",
            "n_units": n_units, "n_scenes": int(len(scene_labels)),
        },
        "versions": {"lightlab": ll_version, "numpy": np.__version__, "scipy": scipy.__version__,
                     "python": platform.python_version()},
    }
    R.write_outputs(report, out_dir, plots=plots)
    return report
