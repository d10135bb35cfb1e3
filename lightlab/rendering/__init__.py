"""Mitsuba 3 backend: the only package that imports Mitsuba and drjit.

- :mod:`.variants`: choosing a variant (JIT variants probed in a child process); it does not
  import Mitsuba, so choosing never touches a JIT backend before the probe says it is safe.
- :mod:`.frames`: the OpenCV <-> Mitsuba camera conversion and world-frame helpers.
- :mod:`.materials`: MaterialSpec -> BSDF dicts.
- :mod:`.emitters`: plan lights -> emitter dicts (one builder per light class).
- :mod:`.scene`: :class:`~lightlab.rendering.scene.SceneRenderer` (scene building, light-group renders).
- :mod:`.raycast`: pixel-centre ground truth; :mod:`.probe`: the calibration probe.

Submodules are imported by their users, so that importing this package imports no Mitsuba.
"""
