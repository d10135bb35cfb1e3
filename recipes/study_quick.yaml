# Quick study (smoke scale): baseline vs ECA vs SimAM for both model families, 2 seeds,
# XS width, a few steps. Renders recipes/study_quick_dataset.yaml first (about a minute).
#   lightlab study recipes/study_quick.yaml --out out/study_quick
# Far too little training for any conclusion: it exercises the whole protocol end to end.
name: studyquick
dataset: {recipe: study_quick_dataset.yaml}
variants:
  - {family: rgb, attention: none}
  - {family: rgb, attention: eca}
  - {family: rgb, attention: simam}
  - {family: rgbd, attention: none}
  - {family: rgbd, attention: eca}
  - {family: rgbd, attention: simam}
seeds: [0, 1]
training: {width: XS, steps: {rgb: 12, rgbd: 12}, batch: 4, lr: 0.001, threads: 1, workers: 2, n_points: 256,
           refiner_steps: 4}
eval: {n_boot: 500, boot_seed: 0, primary_metric: ad_0.1d, secondary_metrics: [ad_auc_0.1d, rot_15deg, rot_30deg]}
cost: {runs: 50}
# the secondary camera condition: the same test poses with per-image auto exposure (the dataset's is fixed)
stress:
  - {name: auto, overrides: {camera.exposure.mode: auto}, description: Per-image auto exposure.}
