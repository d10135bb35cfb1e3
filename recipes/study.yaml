# The attention study: baseline vs ECA vs SimAM, RGB (Gen6D-shaped) and RGB-D (PVN-Lite),
# 3 seeds per variant, width S, training regime (i) (nominal light L3 only), paired test sweep
# L1..L5 of recipes/study_dataset.yaml (12 scenes x 10 images x 2 objects = 240 targets/level).
#   lightlab study recipes/study.yaml --out out/study          (resumable: rerun to continue)
#
# Budget (measured 2026-12-13 on the 2-core dev machine, two units training side by side,
# 1 torch thread each, batch 8, 128x96 frames; step = fwd + bwd + Adam incl. data loading):
#   rgb  S none: 0.99 s per step (8 of 16 detector and 16 of 32 selector references per step)
#   rgbd S none: 0.63 s per step;  Refiner-Lite: 0.35 s per step on the frozen backbone
#   prediction per unit (5 levels x 232 targets): rgbd ~35 s, rgb with 3 refiner iterations 170-215 s
#   (ECA/SimAM units train 6 %/22 % slower: means over variants 1.08 and 0.67 s per step)
#   work: 9 x (300 x 1.08 + 200 x 0.35 + 190) + 9 x (600 x 0.67 + 35) s ~ 9 200 s of one core
#   -> ~75 min on 2 workers, + render ~2.5 min, evaluation + cost table ~2 min: ~80 min.
#   History: the first run (commit 4f576d1, rgb 400 steps, no refiner) took 4 367 s = 73 min; turning
#   the refiner on over those units (200 steps, 2 iterations) took 1 148 s more, so rgb steps went
#   400 -> 300 to keep a from-scratch run with the refiner (3 iterations) under 90 min.
#   Measured from scratch (commit 700be59, render included): 4 837 s = 81 min. Result: README and
#   results/study_2026-12-13_refiner/.
# Metric choice (fixed before any attention variant was run): a baseline-only pilot at these
# settings (rgb 600 / rgbd 600 steps, seed 0) gave ADD-0.1d <= 0.4 % at every level for both
# families (rotation is not learned at ~1 % of the papers' training), so a comparison on
# ADD-0.1d could only ever read 0 vs 0. The primary metric is therefore the area under the
# ADD accuracy curve up to 10 cm (the continuous form of ADD that PVN3D reports; pilot
# baselines at L3: rgb 9 %, rgbd 56 %); ADD-0.1d and the others are reported beside it.
name: study
dataset: {recipe: study_dataset.yaml}
variants:
  - {family: rgb, attention: none}
  - {family: rgb, attention: eca}
  - {family: rgb, attention: simam}
  - {family: rgbd, attention: none}
  - {family: rgbd, attention: eca}
  - {family: rgbd, attention: simam}
seeds: [0, 1, 2]
training: {width: S, steps: {rgb: 300, rgbd: 600}, batch: 8, lr: 0.001, threads: 1, workers: 2,
           placement: post, det_px: 128, img_px: 128, n_points: 512, refiner_steps: 200, refine_iters: 3}
eval:
  n_boot: 2000
  boot_seed: 0
  primary_metric: add_auc_10cm
  secondary_metrics: [add_0.1d, adds_auc_10cm, prj_5, te_median_mm, re_median_deg]
cost: {runs: 50}
