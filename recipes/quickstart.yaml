# lightlab quick start: two scenes of reflective objects, five lighting conditions, two camera conditions.
# Six light groups are rendered per view (one per source of the ladder). Measured: 895 s for its 30
# images (auto condition, noise off) at load average ~20 on 2 shared CPU cores (docs/light-conditions.md).
#   lightlab render recipes/quickstart.yaml --out out/quickstart
name: quickstart
seed: 7
splits:
  test: {scenes: 2, images_per_scene: 3}
objects:
  - builtin: knife          # steel blade + plastic handle
  - builtin: mug            # glossy ceramic with a handle
  - builtin: can            # aluminium, rotationally symmetric
scene:
  table: {size_m: 1.2, material: table_wood}
  placement_area_m: [0.12, 0.12]
camera:
  width: 320
  height: 240
  fov_deg: 45
  views: {distance_m: [0.45, 0.6], elevation_deg: [30, 60], azimuth_deg: [0, 360], roll_deg: [-5, 5]}
  exposure: {auto: {region: center}}   # auto: metered per image, centre-weighted (no ground truth read)
  sensor: {noise: true}
  # one render, two cameras: splits test_L1auto .. test_L5auto (a real camera's auto exposure) and
  # test_L1fixed .. test_L5fixed (metered once at L3, as a locked robot-cell camera: L4/L5 clip)
  conditions: [auto, fixed]
  # depth/ as a RealSense D415 would measure it at each level (depth_gt/: the exact depth);
  # min_depth_m sets the disparity range (the views are 0.45-0.6 m away); docs/sensor-depth.md
  depth: {sensor: active_stereo, preset: d415, min_depth_m: 0.35}
lighting:
  # five real lighting conditions (docs/light-conditions.md): L1 night interior, one warm lamp, 10 lx;
  # L2 living room, 100 lx; L3 office, 500 lx (reference); L4 overcast window, 10 klx; L5 direct sun
  # against the light (within 30 deg of each view's direction) with blue-sky fill, 100 klx.
  # `lightlab objects --ladder conditions` prints it to copy and edit;
  # `ladder: decade` (recipes/light_sweep.yaml) is the brightness-only control.
  ladder: conditions
render: {variant: auto, spp: 32, max_depth: 8, denoise: oidn}    # OIDN per light group, before mixing
probe: {spp: 8192}
