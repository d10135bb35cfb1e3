# The attention study: baseline vs ECA vs SimAM, RGB (Gen6D-shaped) and RGB-D (PVN-Lite),
# 3 seeds per variant, width S, training regime (i) (nominal light L3 only), paired test sweep
# L1..L5 of recipes/study_dataset.yaml (12 scenes x 10 images x 2 objects = 240 targets/level).
#   lightlab study recipes/study.yaml --out out/study          (resumable: rerun to continue)
#
# Budget (measured 2026-12-13 on the 2-core dev machine, two units training side by side,
# 1 torch thread each, batch 8, 128x96 frames; step = fwd + bwd + Adam incl. data loading):
#   rgb  S none: 0.99 s per step (8 of 16 detector and 16 of 32 selector references per step)
#   rgbd S none: 0.63 s per step
#   training: 3 seeds x 3 variants x (400 x ~1.0 s + 600 x ~0.63 s) ~ 7 000 s of one core
#   -> ~60 min on 2 workers; render ~2.5 min; prediction ~35 s per unit (inside the worker);
#   evaluation + cost table ~5 min: ~70 min in all, under the 90 min limit.
#   Measured run (2026-12-13, commit 4f576d1): 4 367 s = 73 min wall; mean train time per unit
#   rgb 394-481 s, rgbd 376-441 s (SimAM units the slowest). Result: README and results/.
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
training: {width: S, steps: {rgb: 400, rgbd: 600}, batch: 8, lr: 0.001, threads: 1, workers: 2,
           placement: post, det_px: 128, img_px: 128, n_points: 512, refiner_steps: 200, refine_iters: 2}
eval:
  n_boot: 2000
  boot_seed: 0
  primary_metric: add_auc_10cm
  secondary_metrics: [add_0.1d, adds_auc_10cm, prj_5, te_median_mm, re_median_deg]
cost: {runs: 50}
