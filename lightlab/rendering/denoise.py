"""Denoising light-group renders in linear HDR, before they are mixed and developed.

Monte Carlo noise at 16-64 spp shows as speckles (fireflies: caustic paths off chrome and
glass) that a real camera never has and that, at dim levels, look like the sensor noise
lightlab models on purpose. Each group's unit-scale render is therefore denoised on its own
with Intel Open Image Denoise (OIDN, the ``RT`` filter in HDR mode), guided by the view's
first-hit albedo and shading-normal AOVs (:meth:`SceneRenderer.render_aux`). Groups are
denoised before mixing because the mix is linear: the level sweep then stays paired.

OIDN comes from the ``pyoidn`` binding (optional extra ``denoise``). It is loaded only when a
recipe asks for it, because importing it imports torch when torch is installed (about 2 s
and hundreds of MB for a render that needs neither); that is this module's one function-body
import (allowed in ``tests/test_import_floors.py``). Without it, ``render.denoise: oidn``
falls back to the raw renders with one warning, and the provenance records what was used.

Determinism: OIDN on the CPU gave bit-identical output for 1, 2 and 4 threads on this
machine (x86-64, AVX2); its kernels are chosen per instruction set, so other CPUs may differ
in the last bits. The thread count is left to OIDN.
"""

from __future__ import annotations

import logging
import threading
import warnings
from collections.abc import Mapping

import numpy as np

from lightlab.errors import LightlabError

log = logging.getLogger(__name__)

DENOISERS = ("none", "oidn")
_warned = False
_lock = threading.Lock()


def _load_pyoidn():
    """The ``pyoidn`` module, or None (with one warning per process) if it cannot be loaded."""
    global _warned
    try:
        import pyoidn  # optional and heavy: see the module docstring
    except Exception as exc:  # ImportError, or a broken shared library (OSError)
        if not _warned:
            _warned = True
            warnings.warn(f"render.denoise: oidn needs the pyoidn package ({type(exc).__name__}: {exc}); "
                          "rendering without denoising. Fix: pip install 'lightlab[denoise]' "
                          "(or tools/setup.sh)", RuntimeWarning, stacklevel=3)
        return None
    return pyoidn


class Denoiser:
    """One OIDN CPU device and ``RT`` filter, reused for every image of a renderer.

    ``method`` is ``none`` or ``oidn``; :attr:`used` says what actually runs (``oidn`` falls
    back to ``none`` when pyoidn is missing) and :meth:`record` what the provenance says."""

    def __init__(self, method: str):
        if method not in DENOISERS:
            raise LightlabError("unknown denoiser", where="render.denoise", expected=" | ".join(DENOISERS),
                                found=repr(method))
        self.requested = method
        self._oidn = _load_pyoidn() if method == "oidn" else None
        self.used = "oidn" if self._oidn is not None else "none"
        self.version = str(self._oidn.version.oidn_version) if self._oidn is not None else None
        self._device = None
        self._filter = None

    @property
    def active(self) -> bool:
        return self.used != "none"

    def record(self) -> dict:
        """Provenance: requested and used denoiser, OIDN version and filter settings."""
        rec = {"requested": self.requested, "used": self.used}
        if self.active:
            rec.update({"library": "Intel Open Image Denoise", "oidn": self.version, "filter": "RT",
                        "hdr": True, "quality": "high", "aux": ["albedo", "sh_normal"], "clean_aux": False,
                        "device": "cpu"})
        return rec

    def _ensure(self) -> None:
        if self._filter is not None:
            return
        oidn = self._oidn
        dev = oidn.Device(oidn.OIDN_DEVICE_TYPE_CPU)
        dev.set_bool("setAffinity", False)  # the renderer and other processes share the cores
        dev.commit()
        self._check(dev, "device")
        flt = oidn.Filter(dev, oidn.OIDN_FILTER_TYPE_RT)
        self._check(dev, "filter creation")
        self._device, self._filter = dev, flt

    def _check(self, dev, what: str) -> None:
        err = dev.get_error()
        if err:
            raise LightlabError(f"Open Image Denoise failed ({what})", where="render.denoise",
                                expected="a working OIDN CPU device", found=str(err))

    def denoise(self, color: np.ndarray, albedo: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """Denoised copy of ``color`` (H, W, 3) float32 linear radiance (any positive scale:
        HDR mode meters it itself), guided by ``albedo`` (H, W, 3) in [0, 1] and ``normal``
        (H, W, 3) unit shading normals (world space). Returns ``color`` itself when inactive."""
        if not self.active:
            return color
        oidn = self._oidn
        col = np.ascontiguousarray(color, dtype=np.float32)
        alb = np.ascontiguousarray(np.clip(albedo, 0.0, 1.0), dtype=np.float32)
        nrm = np.ascontiguousarray(np.clip(normal, -1.0, 1.0), dtype=np.float32)
        if not (col.shape == alb.shape == nrm.shape) or col.ndim != 3 or col.shape[2] != 3:
            raise LightlabError("denoiser inputs must be matching (H, W, 3) images", where="render.denoise",
                                expected=str(col.shape), found=f"albedo {alb.shape}, normal {nrm.shape}")
        out = np.empty_like(col)
        with _lock:  # one filter object; OIDN itself is multi-threaded
            self._ensure()
            flt = self._filter
            fmt = oidn.OIDN_FORMAT_FLOAT3
            flt.set_image(oidn.OIDN_IMAGE_COLOR, col, fmt)
            flt.set_image(oidn.OIDN_IMAGE_ALBEDO, alb, fmt)
            flt.set_image(oidn.OIDN_IMAGE_NORMAL, nrm, fmt)
            flt.set_image(oidn.OIDN_IMAGE_OUTPUT, out, fmt)
            flt.set_bool("hdr", True)
            flt.set_bool("cleanAux", False)  # first-hit AOVs say nothing of what glass and chrome show
            flt.set_quality(oidn.OIDN_QUALITY_HIGH)
            flt.commit()
            flt.execute()
            self._check(self._device, "execute")
        # OIDN may return tiny negative values around dark edges; radiance is >= 0
        return np.maximum(out, 0.0)

    def denoise_groups(self, images: Mapping[str, np.ndarray], albedo: np.ndarray,
                       normal: np.ndarray) -> dict[str, np.ndarray]:
        """Each group's render denoised on its own (same aux for all: one geometry per view)."""
        return {g: self.denoise(img, albedo, normal) for g, img in images.items()}
