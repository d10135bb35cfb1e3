"""Does a rendered study dataset carry pose? Object size in pixels and clipped object pixels.

    python3 tools/study_data_stats.py DATASET [--json OUT.json]

Per split (every ``train_L*`` / ``test_L*`` folder present) and object:
- apparent size: the projected diameter of the object's bounding sphere (f' D / |c|, px), and
  the longer side of the visible-mask bounding box (px), as medians and 5th percentiles;
- clipped fraction: the share of ``mask_visib`` pixels with any RGB channel at the PNG's
  maximum value (255 or 65535), pooled over all images of the split, and the median per image;
- the median object pixel's largest channel, as a fraction of full scale
  (:mod:`lightlab.models.data_stats`).

The issue's data targets (issue 12, item 2): every object >= 64 px across, <= 5 % of the
visible object pixels clipped at the reference level L3.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lightlab.bop.reader import BopDataset
from lightlab.models.data import load_objects
from lightlab.models.data_stats import split_stats


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--json", help="also write the statistics here")
    args = ap.parse_args(argv)
    ds = BopDataset(args.dataset)
    objects = load_objects(ds)
    res = {}
    for split in sorted(s for s in ds.splits() if s.startswith(("train_L", "test_L"))):
        res[split] = split_stats(ds, split, objects)
        for oid, s in res[split].items():
            print(f"{split:9s} obj {oid}: n {s['n_instances']:4d}  sphere {s['sphere_px_median']:6.1f} px "
                  f"(p5 {s['sphere_px_p5']:5.1f})  mask bbox {s['bbox_px_median']:6.1f} px (p5 {s['bbox_px_p5']:5.1f})  "
                  f"visible {s['visib_px_median']:6.0f} px  clipped {100 * s['clipped_frac_pooled']:5.1f} % pooled, "
                  f"{100 * s['clipped_frac_median_img']:5.1f} % median image, median value "
                  f"{100 * s['value_median']:5.1f} % of full scale")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
