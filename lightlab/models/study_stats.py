"""The study's statistics: every seed of a model family scored together, a crossed
(seed x scene) bootstrap, level-corrected intervals, the pre-registered comparisons with
Holm's correction, and the power analysis (seed-to-seed SD, test-set SE, minimum detectable
effect, seeds needed). Pure functions of per-target metric values; see
:mod:`lightlab.eval.hierarchical` for the resampling scheme.

All fractions stay fractions here (the report prints points).
"""

from __future__ import annotations

import math

import numpy as np

from lightlab.eval import hierarchical as H
from lightlab.eval import stats as S
from lightlab.eval.api import METRICS, Scores
from lightlab.eval.detection import box_points, detection_errors


def _f(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def family_statistics(scores: Scores, methods: dict[str, list[str]], level_splits: list[tuple[str, str]],
                      ref_level: str, drops_to: list[str], metric_names: list[str], n_boot: int, boot_seed: int,
                      alpha: float) -> dict:
    """Statistics of one family. ``methods``: attention -> method names in seed order (every
    list the same length, ``none`` the baseline); ``level_splits``: (level, split) in ladder
    order. Per variant and level and metric: the mean over seeds with a crossed-bootstrap
    interval at ``1 - alpha / n_levels`` (Bonferroni over the levels), per-seed values; per
    non-baseline variant also the paired difference vs ``none`` (interval as above, raw and
    level-Holm p, the seed-to-seed SD of per-seed differences, the test-set SE). Drops from
    ``ref_level`` to each of ``drops_to`` (all metrics; differences of drops for non-baselines).
    Replicate arrays for the pre-registered contrasts are returned under ``_replicates``."""
    n_seeds = len(methods["none"])
    rng = np.random.default_rng(boot_seed)
    draws = H.crossed_draws(scores.ref_units["scene_id"], n_seeds, n_boot, rng)
    fixed_seeds = H.CrossedDraws(draws.scene_weights, np.tile(np.arange(n_seeds), (n_boot, 1)), draws.cluster_idx)
    alpha_lv = alpha / len(level_splits)
    levels = [lv for lv, _ in level_splits]
    split_of = dict(level_splits)
    out: dict = {"variants": {}, "alpha_levels": alpha_lv, "n_scenes": int(draws.scene_weights.shape[1]),
                 "n_targets": int(scores.n_units), "n_seeds": n_seeds, "_replicates": {}}
    reps: dict = {}   # (att, level, metric) -> (B,) seed-mean replicates
    reps_fixed: dict = {}  # same with the seeds held fixed (test-set part only)
    per_seed: dict = {}   # (att, level, metric) -> (n_seeds,) point values
    for att, names in methods.items():
        for lv in levels:
            for m in metric_names:
                vals = np.stack([scores.values[n][split_of[lv]][m] for n in names])
                kind = METRICS[m].kind
                ps = H.per_seed_scene_replicates(vals, draws, kind)
                reps[(att, lv, m)] = H.seed_mean_replicates(ps, draws)
                reps_fixed[(att, lv, m)] = H.seed_mean_replicates(ps, fixed_seeds)
                per_seed[(att, lv, m)] = H.per_seed_point_values(vals, draws, kind)
    for att in methods:
        var = {"levels": {}, "drops": {}}
        for lv in levels:
            var["levels"][lv] = {}
            for m in metric_names:
                ent = H.summarise(per_seed[(att, lv, m)].mean(), reps[(att, lv, m)], alpha_lv)
                ent["per_seed"] = [_f(x) for x in per_seed[(att, lv, m)]]
                if att != "none":
                    ent["diff_vs_baseline"] = _difference(per_seed, reps, reps_fixed, (att, lv, m), ("none", lv, m),
                                                          alpha_lv)
                var["levels"][lv][m] = ent
        for end in drops_to:
            name = f"{ref_level}->{end}"
            var["drops"][name] = {}
            for m in metric_names:
                d_seed = per_seed[(att, end, m)] - per_seed[(att, ref_level, m)]
                d_rep = reps[(att, end, m)] - reps[(att, ref_level, m)]
                ent = H.summarise(d_seed.mean(), d_rep, alpha)
                if att != "none":
                    base_seed = per_seed[("none", end, m)] - per_seed[("none", ref_level, m)]
                    base_rep = reps[("none", end, m)] - reps[("none", ref_level, m)]
                    dd_seed = d_seed - base_seed
                    dd_rep = d_rep - base_rep
                    dd_fixed = ((reps_fixed[(att, end, m)] - reps_fixed[(att, ref_level, m)])
                                - (reps_fixed[("none", end, m)] - reps_fixed[("none", ref_level, m)]))
                    ent["diff_vs_baseline"] = _difference_from(dd_seed, dd_rep, dd_fixed, alpha)
                    out["_replicates"][(att, name, m)] = (float(dd_seed.mean()), dd_rep, dd_fixed, dd_seed)
                var["drops"][name][m] = ent
        out["variants"][att] = var
    for att in methods:
        if att == "none":
            continue
        for m in metric_names:
            d = [out["variants"][att]["levels"][lv][m]["diff_vs_baseline"] for lv in levels]
            adj = S.holm([x["p"] if x["p"] is not None else 1.0 for x in d])
            for x, p in zip(d, adj):
                x["p_holm_levels"] = float(p)
            lv = ref_level
            out["_replicates"][(att, lv, m)] = (float((per_seed[(att, lv, m)] - per_seed[("none", lv, m)]).mean()),
                                                reps[(att, lv, m)] - reps[("none", lv, m)],
                                                reps_fixed[(att, lv, m)] - reps_fixed[("none", lv, m)],
                                                per_seed[(att, lv, m)] - per_seed[("none", lv, m)])
    return out


def _difference(per_seed, reps, reps_fixed, a, b, alpha) -> dict:
    return _difference_from(per_seed[a] - per_seed[b], reps[a] - reps[b], reps_fixed[a] - reps_fixed[b], alpha)


def _difference_from(d_seed: np.ndarray, d_rep: np.ndarray, d_fixed: np.ndarray, alpha: float) -> dict:
    """A paired difference: crossed-bootstrap summary, per-seed values, the seed-to-seed SD of
    the per-seed differences (test set fixed) and the test-set SE (seeds fixed)."""
    ent = H.summarise(d_seed.mean(), d_rep, alpha)
    ent["per_seed"] = [_f(x) for x in d_seed]
    ent["sd_seed"] = _f(np.std(d_seed, ddof=1)) if len(d_seed) > 1 else None
    fx = d_fixed[np.isfinite(d_fixed)]
    ent["se_test"] = _f(np.std(fx, ddof=1)) if fx.size > 1 else None
    return ent


def preregistered(fams: dict[str, dict], metric: str, ref_level: str, drops_to: list[str], alpha: float,
                  power: float, mde_target: float) -> dict:
    """The pre-registered comparisons of ``metric`` (every family's non-baseline variants:
    the difference at ``ref_level`` and the differences of the drops to ``drops_to``), Holm
    over all of them at family-wise ``alpha``, and the power analysis of the reference-level
    comparisons: MDE at ``alpha / m`` (Holm's first step, m comparisons) and ``power``, and the
    seeds that would bring the MDE to ``mde_target`` (a fraction)."""
    rows = []
    for fam, st in fams.items():
        for att in st["variants"]:
            if att == "none":
                continue
            for contrast in [ref_level] + [f"{ref_level}->{e}" for e in drops_to]:
                point, rep, fixed, d_seed = st["_replicates"][(att, contrast, metric)]
                ent = H.summarise(point, rep, alpha)
                ent.update({"family": fam, "attention": att, "contrast": contrast,
                            "what": (f"{metric} at {contrast}, variant - baseline" if "->" not in contrast else
                                     f"drop of {metric} {contrast}, variant - baseline (positive: smaller drop)")})
                rows.append((ent, rep, fixed, d_seed))
    m = len(rows)
    adj = S.holm([r[0]["p"] if r[0]["p"] is not None else 1.0 for r in rows]) if rows else []
    alpha_step = alpha / max(1, m)
    out = []
    for (ent, rep, fixed, d_seed), p in zip(rows, adj):
        ent["p_holm"] = float(p)
        ent["significant"] = bool(p < alpha)
        lo, hi = S.percentile_ci(rep, alpha_step)
        ent["ci_low_adjusted"], ent["ci_high_adjusted"] = _f(lo), _f(hi)
        if ent["contrast"] == ref_level:
            ent["power"] = power_analysis(d_seed, fixed, ent["se"], alpha_step, power, mde_target)
        out.append(ent)
    return {"metric": metric, "alpha": alpha, "n_comparisons": m, "alpha_per_comparison_first_holm_step": alpha_step,
            "power": power, "mde_target": mde_target, "comparisons": out}


def power_analysis(d_seed: np.ndarray, d_fixed: np.ndarray, se: float | None, alpha: float, power: float,
                   mde_target: float) -> dict:
    """Seed-to-seed SD of the per-seed paired differences, test-set SE, the MDE of this run
    (from the crossed-bootstrap SE) and the seeds needed for ``mde_target`` (``None``: the test
    set alone is too small; the factor by which its scenes would have to grow is given)."""
    n = len(d_seed)
    sd_seed = float(np.std(d_seed, ddof=1)) if n > 1 else math.nan
    fx = d_fixed[np.isfinite(d_fixed)]
    se_test = float(np.std(fx, ddof=1)) if fx.size > 1 else math.nan
    degenerate = se is None or se == 0.0 or not np.isfinite(sd_seed)
    res = {"n_seeds": n, "sd_seed": _f(sd_seed), "se_test": _f(se_test), "se": _f(se),
           "mde": None if degenerate else _f(H.mde(se, alpha, power)), "alpha": alpha, "power": power,
           "mde_target": mde_target, "seeds_needed": None, "test_scenes_factor_needed": None,
           "degenerate": degenerate}
    if degenerate:
        return res
    res["seeds_needed"] = H.seeds_for_mde(sd_seed, se_test, mde_target, alpha, power)
    if res["seeds_needed"] is None:
        z = H.mde(1.0, alpha, power)
        room = (mde_target / z) ** 2 - sd_seed ** 2 / n
        res["test_scenes_factor_needed"] = _f(se_test ** 2 / room) if room > 0 else None
    return res


def detection_summary(scores: Scores, by_method: dict, names: list[str], level_splits: list[tuple[str, str]]) -> dict:
    """Per level: mean over the given methods (seeds) of the median projected-centre error (px),
    the median box IoU and the share of targets with box IoU >= 0.5
    (:mod:`lightlab.eval.detection`)."""
    pts = {o: box_points(md.pts_mm) for o, md in scores.models.items()}
    out = {}
    for lv, sp in level_splits:
        rows = [detection_errors(scores.ref_units, by_method[n][sp], pts) for n in names if sp in by_method[n]]
        if not rows:
            continue
        out[lv] = {"centre_px_median": _f(np.mean([np.median(r["centre_px"]) for r in rows])),
                   "box_iou_median": _f(np.mean([np.median(r["box_iou"]) for r in rows])),
                   "box_iou_0.5": _f(np.mean([np.mean(r["box_iou"] >= 0.5) for r in rows]))}
    return out
