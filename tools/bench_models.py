#!/usr/bin/env python
"""Per-variant parameters, MACs and median batch-1 latency of lightlab's pose models, with
the overhead of ECA and SimAM relative to each family's baseline (paper (a): +7.2 % for ECA;
target < 10 %). One counter and one timer, interleaved across variants, in one run.
``--rgbd-options`` adds seed 001's RGB-D options (ODConv point convs, CondenseNet-Lite backbone;
baseline attention), compared with the VGG + MLP RGB-D baseline.

    python tools/bench_models.py [--width S] [--runs 50] [--threads 1] [--hw 240 320]
                                 [--family rgbd] [--rgbd-options odconv condensenet]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing


# --rgbd-options value -> the variant's RGB-D options (lightlab.models.cost.measure_variants)
RGBD_OPTION_VARIANTS = {"odconv": {"point_conv": "odconv"}, "condensenet": {"rgbd_backbone": "condensenet"},
                        "odconv+condensenet": {"point_conv": "odconv", "rgbd_backbone": "condensenet"}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", default="S", choices=["XS", "S", "M"])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--hw", type=int, nargs=2, default=[240, 320], metavar=("H", "W"), help="frame size, px")
    ap.add_argument("--det-px", type=int, default=128)
    ap.add_argument("--img-px", type=int, default=128)
    ap.add_argument("--n-points", type=int, default=512)
    ap.add_argument("--crop-px", type=int, default=64, help="RGB-D object crop side, px")
    ap.add_argument("--refiner", action="store_true", help="include Refiner-Lite (3 iterations) in the RGB model")
    ap.add_argument("--family", choices=["rgb", "rgbd", "both"], default="both", help="families to measure")
    ap.add_argument("--rgbd-options", nargs="*", default=[], choices=sorted(RGBD_OPTION_VARIANTS),
                    help="also measure these RGB-D variants (attention none): odconv = ODConv point convs, "
                         "condensenet = CondenseNet-Lite backbone, odconv+condensenet = both")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    a = ap.parse_args(argv)
    if a.runs < 50:
        ap.error("--runs must be >= 50")
    from lightlab.models.cost import measure_variants

    if a.rgbd_options and a.family == "rgb":
        ap.error("--rgbd-options needs --family rgbd or both")
    families = ("rgb", "rgbd") if a.family == "both" else (a.family,)
    variants = [(f, m) for f in families for m in ("none", "eca", "simam")]
    variants += [("rgbd", "none", RGBD_OPTION_VARIANTS[o]) for o in a.rgbd_options]
    res = measure_variants(variants, a.width, tuple(a.hw), runs=a.runs, threads=a.threads, det_px=a.det_px,
                           img_px=a.img_px, n_points=a.n_points, refiner=a.refiner, crop_px=a.crop_px)
    from lightlab.models.kernels import kernel_status

    print(f"width {a.width}, frame {a.hw[1]}x{a.hw[0]}, batch 1, {a.threads} thread(s), median of {a.runs} warm runs")
    print(kernel_status() + "  (LIGHTLAB_FUSED_SIMAM=0 measures the eager formula)")
    print(f"{'variant':<27} {'params':>9} {'MACs (M)':>9} {'attn FLOPs (M)':>14} {'latency (ms)':>13} "
          f"{'d params':>9} {'d MACs+FLOPs':>12} {'d latency':>10} {'d net lat.':>10}  stages (ms)")
    for key, r in res.items():
        base = res[f"{r['family']}-none"]
        dp = r["params"] - base["params"]
        dm = 100 * ((r["macs_total"] + r["attn_flops_total"]) / (base["macs_total"] + base["attn_flops_total"]) - 1)
        dl = 100 * (r["latency_ms_total"] / base["latency_ms_total"] - 1)

        def net(x):  # network stages only (voting/composition do not contain attention)
            return sum(v["latency_ms"] for v in x["stages"].values() if v["macs"] > 0)
        dn = 100 * (net(r) / net(base) - 1)
        st = ", ".join(f"{k} {v['latency_ms']:.2f}" for k, v in r["stages"].items())
        print(f"{key:<27} {r['params']:>9} {r['macs_total'] / 1e6:>9.1f} {r['attn_flops_total'] / 1e6:>14.2f} "
              f"{r['latency_ms_total']:>13.2f} {dp:>+9d} {dm:>+11.2f}% {dl:>+9.1f}% {dn:>+9.1f}%  {st}")
        r["overhead_vs_baseline"] = {"params": dp, "macs_flops_pct": dm, "latency_pct": dl, "network_latency_pct": dn}
    print("paper (a): ECA +7.19 % inference time on an RTX 3070; target here < 10 %")
    if a.json:
        from lightlab.io.atomic import atomic_write_json
        atomic_write_json(a.json, res, pretty=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
