#!/usr/bin/env python
"""Write a BOP19 results CSV from a dataset's GT (optionally perturbed / with dropped estimates).

    python tools/results_from_gt.py DATASET --split test_L1 --method gt --out DIR \
        [--rot-noise-deg 2] [--trans-noise-mm 5] [--drop-frac 0.1] [--random-rotation] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path as _P

import numpy as np

sys.path.insert(0, str(_P(__file__).resolve().parents[1]))  # run from a checkout without install

from lightlab.bop.reader import BopDataset
from lightlab.errors import LightlabError
from lightlab.eval.gt_results import results_from_gt


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset")
    p.add_argument("--split", nargs="+", required=True, help="split folder(s), e.g. test_L1 test_L2")
    p.add_argument("--method", required=True, help="method name (letters and digits)")
    p.add_argument("--out", required=True)
    p.add_argument("--dataset-name", default=None, help="DATASET part of the file name (default: folder name)")
    p.add_argument("--rot-noise-deg", type=float, default=0.0, help="rotation noise about a random axis, deg")
    p.add_argument("--trans-noise-mm", type=float, default=0.0, help="translation noise per axis, mm")
    p.add_argument("--drop-frac", type=float, default=0.0, help="fraction of estimates left out")
    p.add_argument("--random-rotation", action="store_true",
                   help="GT translation with a uniformly random rotation (the sanity case: should score ~0)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    try:
        ds = BopDataset(a.dataset)
        rng = np.random.default_rng(a.seed)
        for split in a.split:
            path = results_from_gt(ds, split, a.out, a.method, rng, dataset_name=a.dataset_name,
                                   rot_noise_deg=a.rot_noise_deg, trans_noise_mm=a.trans_noise_mm,
                                   drop_frac=a.drop_frac, random_rotation=a.random_rotation)
            print(path)
    except LightlabError as exc:
        print(exc.format(), file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
