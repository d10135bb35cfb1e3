# The attention study: baseline vs ECA vs SimAM, RGB (Gen6D-shaped) and RGB-D (PVN-Lite),
# 3 seeds per variant, width S, training regime (i) (nominal light L3 only), paired test sweep
# L1..L5 of recipes/study_dataset.yaml (48 scenes x 4 images x 2 objects = 384 targets/level,
# 256x192, auto exposure).
#   lightlab study recipes/study.yaml --out out/study          (resumable: rerun to continue)
#
# Budget from step times measured 2026-12-16 on the shared 2-core dev machine (1 torch thread
# per unit, two units side by side, other users' jobs running; batch 8; tools/check_rotation.py):
#   rgbd S none: 0.68 s per step (800-step run; localiser frames 4 + 8 object crops of 64 px)
#   rgb  S none: 0.40 s per selector-only step, ~0.72 s per joint step; Refiner-Lite ~0.35 s
#   (the refiner figure is the 2026-12-13 one at 128x96, not re-measured)
#   prediction per unit (5 levels x 384 targets): rgbd ~0.05 s per target (2 crops) -> ~100 s;
#   rgb with the refiner ~300 s (scaled from 170-215 s for 5 x 232 targets)
#   work: 9 x (600 x 0.68 + 100) + 9 x (200 x 0.40 + 100 x 0.72 + 100 x 0.35 + 300) s ~ 8 960 s
#   of one core -> ~75 min on 2 workers, + render ~7-12 min (0.64 s per view measured on a quiet
#   machine, ~1.1 s contended; 672 views), evaluation + cost table ~2 min: ~85-90 min.
# What these budgets reach (measured on 140 of the dataset's scenes, tools/check_rotation.py):
#   RGB-D 800 steps: test L3 median re 55 deg, ADD(-S)-0.1d 12 % (mug 26 deg / 20 %; the plug
#   fails, 135 deg); RGB 300 selector + 300 joint steps: selector top-1 21 % on test (chance
#   3 %), but the detector is not trained yet (median te 103 mm), ADD(-S)-0.1d 0 %. Neither
#   reaches issue 12's targets within 90 CPU minutes; see the report of the models session.
# Metric choice (fixed 2026-12-16, before any unit of these models was trained for the study):
# the primary metric is ADD(-S)-0.1d (`ad_0.1d`: ADD-S where models_info declares a symmetry),
# because it sees rotation: ground-truth translation with a uniformly random rotation scores
# < 5 % on it (tests/test_eval_rotation.py), while it scored 29 % (mug) / 83 % (plug) on ADD
# AUC@10cm, the previous primary (measured in issue 12's review), which therefore measured translation. Secondaries: the AUC of
# ADD(-S) over 0-0.1 d, rotation accuracy at 15 / 30 deg (symmetry-aware), ADD AUC@10cm (for
# continuity with the 2026-12-13 runs), median translation and rotation errors.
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
           placement: post, det_px: 128, img_px: 128, n_points: 512, crop_px: 64, localiser_frames_per_step: 4,
           selector: correlation, selector_loss: ce, sel_rot_deg: 0, selector_pretrain_steps: 200,
           refiner_steps: 100, refine_iters: 3}
eval:
  n_boot: 2000
  boot_seed: 0
  primary_metric: ad_0.1d
  secondary_metrics: [ad_auc_0.1d, rot_15deg, rot_30deg, add_auc_10cm, te_median_mm, re_median_deg]
cost: {runs: 50}
