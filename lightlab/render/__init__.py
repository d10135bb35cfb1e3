"""Mitsuba 3 backend. Mitsuba/drjit are imported lazily (only once a variant is chosen),
so importing this package never touches a JIT backend before the variant probe."""

from lightlab.render.scene import GroundTruth, SceneRenderer, luminance
from lightlab.render.variants import VariantChoice, resolve_variant, set_thread_count, set_variant

__all__ = ["GroundTruth", "SceneRenderer", "VariantChoice", "luminance", "resolve_variant",
           "set_thread_count", "set_variant"]
