"""Built-in projector patterns (stripes, dots, checker) as small PNG textures.

The projector casts hard-edged structured light onto glossy and metal parts --
the "projected light sources" of the motivating paper. Patterns are generated
deterministically and written once to a cache folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lightlab.io.atomic import atomic_write_bytes, png_bytes
from lightlab.io.cache import check_private_file, private_cache_dir

BUILTIN_PATTERNS = ("stripes", "dots", "checker", "uniform")


def pattern_image(name: str, size_px: int = 256) -> np.ndarray:
    """A (size, size) uint8 pattern with mean brightness about 0.5."""
    v, u = np.mgrid[0:size_px, 0:size_px].astype(np.float64) / size_px
    if name == "stripes":
        img = (np.floor(u * 16) % 2 == 0).astype(np.float64)
    elif name == "checker":
        img = ((np.floor(u * 8) + np.floor(v * 8)) % 2 == 0).astype(np.float64)
    elif name == "dots":
        cu, cv = (u * 12) % 1.0 - 0.5, (v * 12) % 1.0 - 0.5
        img = (cu * cu + cv * cv < 0.32 ** 2).astype(np.float64)
    elif name == "uniform":
        img = np.ones_like(u)
    else:
        raise ValueError(f"unknown pattern {name!r}; builtin: {', '.join(BUILTIN_PATTERNS)}")
    return np.round(img * 255).astype(np.uint8)


def builtin_pattern_path(name: str) -> Path:
    """Path of the cached PNG for a builtin pattern in the user's private cache. The file is
    (re)written whenever its bytes differ from the pattern's, so a damaged or replaced file
    is never rendered."""

    expected = png_bytes(np.repeat(pattern_image(name)[..., None], 3, axis=2))
    path = private_cache_dir("patterns") / f"{name}.png"
    if path.exists():
        check_private_file(path)
        if path.read_bytes() == expected:
            return path
    atomic_write_bytes(path, expected)
    return path
