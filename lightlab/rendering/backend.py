"""Activating a Mitsuba variant and sizing Dr.Jit's thread pool in this process.

Importing this module imports Mitsuba and drjit (but selects no variant): import it only
once :func:`lightlab.rendering.variants.resolve_variant` has chosen a variant that is safe here.
"""

from __future__ import annotations

import contextlib
import gc
import threading

import drjit as dr
import mitsuba as mi

from lightlab.errors import LightlabError


def set_variant(variant: str) -> None:
    """Activate ``variant`` in this process (cheap if it is already active)."""
    if mi.variant() != variant:
        mi.set_variant(variant)


def set_thread_count(n: int | None) -> None:
    """Limit Dr.Jit's CPU worker threads (for ``--workers`` runs); None leaves the default."""
    if n is None:
        return
    if n < 1:
        raise LightlabError("thread count must be >= 1", where="workers", expected=">= 1",
                            found=str(n))
    if hasattr(dr, "set_thread_count"):
        # drjit 1.5: with one thread, mi.Bitmap's EXR loader waits forever on the pool
        dr.set_thread_count(max(2, int(n)))


_gc_lock = threading.Lock()
_gc_state = {"holders": 0, "was_enabled": True}


@contextlib.contextmanager
def gc_paused():
    """No cyclic garbage collection while Mitsuba renders: a collection that starts inside
    ``mi.render`` (in its Python-level custom-op code, or in the output thread while the render
    has released the GIL) can free Dr.Jit objects mid-render; it crashed the process once here
    (a segfault in "Garbage-collecting" under ``mi.render``). Reference counting still frees
    everything acyclic; collection resumes, as it was, when the last render ends."""
    with _gc_lock:
        if _gc_state["holders"] == 0:
            _gc_state["was_enabled"] = gc.isenabled()
            gc.disable()
        _gc_state["holders"] += 1
    try:
        yield
    finally:
        with _gc_lock:
            _gc_state["holders"] -= 1
            if _gc_state["holders"] == 0 and _gc_state["was_enabled"]:
                gc.enable()


def render(scene, **kwargs):
    """``mi.render`` with cyclic garbage collection paused (see :func:`gc_paused`)."""
    with gc_paused():
        return mi.render(scene, **kwargs)
