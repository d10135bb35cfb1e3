"""Test-data builders, kept apart from production code (as Mitsuba keeps ``mitsuba/testing.py``).

- :mod:`.bop_data`: tiny BOP datasets written without rendering (box/mesh models, analytic GT).
- :mod:`.eval_data`: multi-level synthetic datasets for the evaluator and its benchmark.
- :mod:`.toy_pose_data`: a ray-cast toy dataset for the pose models' tests.
- :mod:`.simple_scene`: a minimal :class:`lightlab.types.SceneSpec` for renderer tests.

Nothing in ``lightlab`` outside this package imports it.
"""
