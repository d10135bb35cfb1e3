"""Activating a Mitsuba variant and sizing Dr.Jit's thread pool in this process.

Importing this module imports Mitsuba and drjit (but selects no variant): import it only
once :func:`lightlab.rendering.variants.resolve_variant` has chosen a variant that is safe here.
"""

from __future__ import annotations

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
