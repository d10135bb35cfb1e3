"""Where lightlab keeps files it can rebuild (builtin patterns, compiled kernels)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_dir(kind: str) -> Path:
    """``$LIGHTLAB_CACHE/<kind>`` (default: ``<tmp>/lightlab-cache/<kind>``); not created here."""
    return Path(os.environ.get("LIGHTLAB_CACHE", Path(tempfile.gettempdir()) / "lightlab-cache")) / kind
