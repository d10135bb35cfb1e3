"""Pose models for lightlab's attention study (the only package that imports torch).

- :mod:`.attention`: ECA, SimAM, ``make_attention`` (exact definitions of models.md 2-3).
- :mod:`.backbone`: ``VGGLite(width, attention, placement)``, VGG11 stages 1-3.
- :mod:`.odconv`: ``ODConv1d`` (dynamic per-point conv); :mod:`.condensenet`: ``CondenseNetLite``
  (learned group convs) -- seed 001's RGB-D options.
- :mod:`.geometry`: Kabsch, Gen6D pose composition, detector decoding, FPS, mean-shift (numpy).
- :mod:`.rgb`: Detector-Lite + Selector-Lite + composition (Gen6D structure, no refiner).
- :mod:`.rgbd`: PVN-Lite (PVN3D structure: localiser, per-point RGB + geometry features on an
  object crop, keypoint/centre offsets, voting + Kabsch); :mod:`.rgbd_data`: its inputs,
  batches and prediction.
- :mod:`.train`: ``train``/``predict`` (deterministic), :mod:`.study_spec`: the study YAML's schema,
  :mod:`.study`: ``run_study``,
  :mod:`.cost`: parameters, MACs, latency; :mod:`.cli`: ``train``, ``predict``, ``study``.

Importing ``lightlab.models`` itself imports nothing; its submodules import torch.
"""
