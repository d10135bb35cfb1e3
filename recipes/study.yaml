# The attention study: baseline vs ECA vs SimAM, RGB (Gen6D-shaped) and RGB-D (PVN-Lite),
# 3 seeds per variant, width S, training regime (i) (nominal light L3 only), paired test sweep
# L1..L5 of recipes/study_dataset.yaml (12 scenes x 10 images x 2 objects = 240 targets/level).
#   lightlab study recipes/study.yaml --out out/study          (resumable: rerun to continue)
#
# Budget (measured 2026-12-13 on the shared 2-core dev machine, 1 torch thread per process,
# batch 8, 128x96 frames; step s = fwd + bwd + Adam incl. data loading):
#   rgb  S none / eca / simam: 1.24 / 1.34 / 1.57 s per step
#   rgbd S none / eca / simam: 0.63 / 0.64 / 0.75 s per step
#   training: 3 seeds x 300 steps x (sum 6.17 s) = 5 553 s of one core; 2 workers -> ~46 min
#   render of study_dataset.yaml: 2 min 15 s (measured)
#   prediction: 34 s per unit for 5 levels (measured, rgbd S) -> 18 units on 2 workers ~6 min
#   evaluation: 14 s for 2 methods x 5 levels, 2 000 bootstrap (measured) -> 6 calls ~2-3 min
#   cost table: 6 variants x 50 interleaved runs ~1 min
#   total ~57 min, under the 90 min limit with ~35 % margin for load.
# 300 steps x 8 images is ~100x less training than Gen6D/PVN3D: in the pilot (S, 300 steps) the
# RGB-D model located objects (median te ~15 mm at L3) but not their rotation (ADD-0.1d = 0), so
# the primary metric is expected at its floor; secondary metrics are reported alongside.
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
training: {width: S, steps: 300, batch: 8, lr: 0.001, threads: 1, workers: 2, placement: post,
           det_px: 128, img_px: 128, n_points: 512}
eval:
  n_boot: 2000
  boot_seed: 0
  primary_metric: add_0.1d
  secondary_metrics: [add_auc_10cm, te_median_mm, re_median_deg, prj_5]
cost: {runs: 50}
