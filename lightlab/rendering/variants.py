"""Choosing and activating a Mitsuba variant.

A broken libLLVM (< 16) makes the ``llvm_*`` variants *abort the process*
(``LLVM ERROR: Cannot select ... fminimum``), so JIT variants are probed in a
child process that renders a 4x4 image. This module does not import Mitsuba at
import time: the parent must not touch a JIT backend before the probe says it is
safe.

Probe results are cached per process and in ``probe/variant_probe.json`` of the user's private
cache (``lightlab.io.cache``: ``$LIGHTLAB_CACHE``, else ``~/.cache/lightlab``), keyed by the Mitsuba version, ``DRJIT_LIBLLVM_PATH``,
the libLLVM files present and the Python executable, so repeated CLI runs pay the
probe once.
"""

from __future__ import annotations

import glob
import importlib.util
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import warnings
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from lightlab.errors import LightlabError
from lightlab.io.atomic import atomic_write_text
from lightlab.io.cache import UnsafeCacheError, check_private_file, private_cache_dir

log = logging.getLogger(__name__)

FALLBACK_VARIANT = "scalar_rgb"
AUTO_ORDER = ("cuda_ad_rgb", "llvm_ad_rgb")
PROBE_TIMEOUT_S = 180.0
LLVM_FIX = ("install libLLVM >= 16 (e.g. `apt-get install -y libllvm19`) or point "
            "DRJIT_LIBLLVM_PATH at a libLLVM.so of version >= 16")
CUDA_FIX = "install an NVIDIA driver >= 535 (OptiX 8 ABI) or use a CPU variant"

# A 4x4 render exercises the whole JIT path (kernel compilation included), which is
# where a bad libLLVM aborts.
_PROBE_SCRIPT = r"""
import sys
import mitsuba as mi
mi.set_variant(sys.argv[1])
scene = mi.load_dict({
    "type": "scene",
    "integrator": {"type": "path", "max_depth": 3},
    "sensor": {"type": "perspective", "fov": 40,
               "film": {"type": "hdrfilm", "width": 4, "height": 4},
               "sampler": {"type": "independent", "sample_count": 2}},
    "shape": {"type": "sphere", "center": [0, 0, 3], "radius": 1.0},
    "light": {"type": "constant"},
})
img = mi.render(scene, seed=0)
import numpy as np
arr = np.array(img)
assert arr.shape == (4, 4, 3) and np.isfinite(arr).all(), arr.shape
print("LIGHTLAB_PROBE_OK")
"""


@dataclass(frozen=True)
class VariantChoice:
    """The variant actually used, why, and the warning text if a fallback happened."""

    variant: str
    reason: str
    warning: str | None = None


@dataclass(frozen=True)
class ProbeResult:
    ok: bool
    detail: str  # last line of the child's stderr on failure, "" on success


_process_cache: dict[str, ProbeResult] = {}
_warned: set[str] = set()


def _probe_cache_file() -> Path:
    """The probe cache in the user's private cache (raises ``UnsafeCacheError`` if unsafe)."""
    return private_cache_dir("probe") / "variant_probe.json"


def _mitsuba_version() -> str:
    try:
        return metadata.version("mitsuba")
    except metadata.PackageNotFoundError:
        return "missing"


def _llvm_fingerprint() -> str:
    # Installing libllvm19 changes this, so a cached failure does not outlive its fix.
    pats = ("/usr/lib/x86_64-linux-gnu/libLLVM*.so*", "/usr/lib/llvm-*/lib/libLLVM*.so*",
            "/usr/lib/aarch64-linux-gnu/libLLVM*.so*", "/usr/lib64/libLLVM*.so*")
    found = sorted({os.path.basename(p) for pat in pats for p in glob.glob(pat)})
    return ",".join(found)


def probe_key(variant: str, env: dict[str, str] | None = None) -> str:
    """Cache key of a probe: variant, Mitsuba version, DRJIT_LIBLLVM_PATH, libLLVM files, python."""
    env = os.environ if env is None else env
    return "|".join([variant, _mitsuba_version(), env.get("DRJIT_LIBLLVM_PATH", ""),
                     _llvm_fingerprint(), sys.executable])


def _read_file_cache() -> dict:
    try:
        path = _probe_cache_file()
        if not path.exists():
            return {}
        check_private_file(path)
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError, UnsafeCacheError) as exc:  # then probe again: a cache is only a shortcut
        log.debug("variant probe cache not used: %s", exc)
        return {}


def _write_file_cache(key: str, result: ProbeResult) -> None:
    data = _read_file_cache()
    data[key] = {"ok": result.ok, "detail": result.detail}
    try:
        atomic_write_text(_probe_cache_file(), json.dumps(data, indent=1))
    except (OSError, UnsafeCacheError) as exc:  # a read-only or unsafe cache must not break rendering
        log.debug("could not write variant probe cache: %s", exc)


def _run_probe(variant: str, env: dict[str, str], timeout_s: float) -> ProbeResult:
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE_SCRIPT, variant], env=env,
                              capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return ProbeResult(False, f"probe timed out after {timeout_s:.0f} s")
    if proc.returncode == 0 and "LIGHTLAB_PROBE_OK" in proc.stdout:
        return ProbeResult(True, "")
    lines = [ln.strip() for ln in (proc.stderr or "").splitlines() if ln.strip()]
    # LLVM's abort prints a DAG dump after the message and ends with "In function: ...",
    # so the last line alone does not say why: prefer the last line naming an error.
    errs = [ln for ln in lines if "LLVM ERROR" in ln] or \
        [ln for ln in lines if re.search(r"error|exception", ln, re.IGNORECASE)]
    cause = (errs or lines or [""])[-1][:300]
    if proc.returncode < 0:
        status = f"killed by signal {-proc.returncode}"
    else:
        status = f"exit status {proc.returncode}"
    return ProbeResult(False, f"{cause} ({status})" if cause else f"{status}, no stderr")


def probe_variant(variant: str, *, env: dict[str, str] | None = None, use_cache: bool = True,
                  timeout_s: float = PROBE_TIMEOUT_S) -> ProbeResult:
    """Render a 4x4 image with ``variant`` in a child process; cached per process and on disk.

    ``env`` replaces the child's environment (default: this process's), which also
    enters the cache key through ``DRJIT_LIBLLVM_PATH``.
    """
    env = dict(os.environ if env is None else env)
    key = probe_key(variant, env)
    if use_cache:
        if key in _process_cache:
            return _process_cache[key]
        cached = _read_file_cache().get(key)
        if isinstance(cached, dict) and "ok" in cached:
            res = ProbeResult(bool(cached["ok"]), str(cached.get("detail", "")))
            _process_cache[key] = res
            return res
    res = _run_probe(variant, env, timeout_s)
    _process_cache[key] = res
    if use_cache:
        _write_file_cache(key, res)
    return res


def nvidia_gpu_visible() -> bool:
    """True if an NVIDIA driver/GPU is visible (``nvidia-smi`` on PATH or /dev/nvidia0)."""
    return shutil.which("nvidia-smi") is not None or os.path.exists("/dev/nvidia0")


def _warn_once(text: str) -> None:
    if text in _warned:
        return
    _warned.add(text)
    warnings.warn(text, RuntimeWarning, stacklevel=3)


def _fix_for(variant: str) -> str:
    return CUDA_FIX if variant.startswith("cuda") else LLVM_FIX


def resolve_variant(requested: str = "auto", *, env: dict[str, str] | None = None,
                    use_cache: bool = True, recipe_file: str | None = None) -> VariantChoice:
    """Resolve ``requested`` ("auto" or a Mitsuba variant name) to a working variant.

    "auto" tries ``cuda_ad_rgb`` (only if an NVIDIA GPU is visible), then
    ``llvm_ad_rgb``, each probed in a child process, then falls back to
    ``scalar_rgb`` with one warning per process naming the cause, the fix and the
    fallback. An explicit JIT variant that fails its probe raises LightlabError, located
    in ``recipe_file`` at ``render.variant`` when given.
    """
    try:
        return _resolve_variant(requested, env, use_cache)
    except LightlabError as exc:
        for p in exc.problems:
            p.file = p.file or recipe_file
        raise


def _resolve_variant(requested: str, env: dict[str, str] | None, use_cache: bool) -> VariantChoice:
    known = set(known_variants())
    if not known:
        raise LightlabError("Mitsuba 3 is not installed (no variant modules found)",
                            expected="mitsuba>=3.9,<3.10", found="none")
    if requested != "auto":
        if requested not in known:
            raise LightlabError("unknown Mitsuba variant", where="render.variant",
                                expected="auto or one of " + ", ".join(sorted(known)),
                                found=requested)
        if requested.startswith(("llvm_", "cuda_")):
            res = probe_variant(requested, env=env, use_cache=use_cache)
            if not res.ok:
                raise LightlabError(
                    f"Mitsuba variant {requested} failed its probe render ({res.detail}); "
                    f"fix: {_fix_for(requested)}", where="render.variant",
                    expected=f"a working {requested}", found=res.detail)
        return VariantChoice(requested, "requested explicitly", None)

    failures: list[str] = []
    for cand in AUTO_ORDER:
        if cand not in known:
            continue
        if cand.startswith("cuda") and not nvidia_gpu_visible():
            continue
        res = probe_variant(cand, env=env, use_cache=use_cache)
        if res.ok:
            reason = f"auto: {cand} passed the probe render"
            if not failures:
                return VariantChoice(cand, reason, None)
            # Only CUDA can have failed before a working LLVM: a visible GPU that does
            # not work deserves a warning too.
            text = f"lightlab: {'; '.join(failures)}; fix: {CUDA_FIX}; using {cand} instead"
            _warn_once(text)
            return VariantChoice(cand, f"{reason} ({'; '.join(failures)})", text)
        failures.append(f"{cand} failed its probe render: {res.detail}")
    llvm_failed = any(f.startswith("llvm") for f in failures)
    fix = LLVM_FIX if llvm_failed else CUDA_FIX
    text = (f"lightlab: {'; '.join(failures) or 'no JIT variant available'}; fix: {fix}; "
            f"falling back to {FALLBACK_VARIANT} (slower)")
    _warn_once(text)
    return VariantChoice(FALLBACK_VARIANT, "auto: fallback", text)


def known_variants() -> list[str]:
    """Variants shipped by the installed Mitsuba, read from its files (no import, so no JIT init)."""
    if "mitsuba" in sys.modules:  # already imported: ask it (its module spec is replaced)
        return sorted(sys.modules["mitsuba"].variants())
    spec = importlib.util.find_spec("mitsuba")
    if spec is None or not spec.submodule_search_locations:
        return []
    names = set()
    for loc in spec.submodule_search_locations:
        for f in Path(loc).glob("*.so"):
            m = re.match(r"^((?:scalar|llvm|cuda|metal)_[a-z_]+?)\.cpython", f.name)
            if m:
                names.add(m.group(1))
        for f in Path(loc).glob("*.pyd"):
            m = re.match(r"^((?:scalar|llvm|cuda|metal)_[a-z_]+?)\.cp", f.name)
            if m:
                names.add(m.group(1))
    return sorted(names)
