# Dataset for recipes/study.yaml: two non-symmetric objects (ADD is well defined), a
# nominal-light training split (train_L3 is used; regime (i)) and a paired five-level test
# sweep (decade ladder, fixed exposure metered at L3, sensor noise on) at 128x96.
name: studyds
seed: 23
splits:
  train: {scenes: 24, images_per_scene: 10}
  test: {scenes: 12, images_per_scene: 10}
objects:
  - builtin: mug
  - builtin: plug
scene:
  table: {size_m: 1.2, material: table_wood}
  placement_area_m: [0.12, 0.12]
camera:
  width: 128
  height: 96
  fov_deg: 40
  views: {distance_m: [0.45, 0.6], elevation_deg: [25, 65], azimuth_deg: [0, 360], roll_deg: [-10, 10]}
  exposure: {mode: fixed}
  sensor: {noise: true}
lighting:
  groups:
    ambient: {type: envmap, map: studio, yaw_deg: [0, 360]}
    key: {type: spot, distance_m: [0.8, 1.0], elevation_deg: [40, 65], cct_k: 4000, cutoff_deg: 30}
  levels: decade
  reference: L3
  key_to_ambient_stops: 3
render: {variant: auto, spp: 16, max_depth: 8}
probe: {spp: 8192, tolerance_ev: 0.1}
