"""Optional compiled CPU kernels for inference, built on first use with the system C compiler.

Only SimAM has one (``simam.c``; why: see its header). The shared library is compiled once per
source/compiler/CPU into the user's private cache (``lightlab.io.cache``: created 0700, refused
when another user owns it or may write it), written under a temporary name and renamed, so
concurrent workers never load a half-written file. Its SHA-256 is recorded beside it at build
time and checked before every load; a library that does not match is rebuilt, never loaded.
Where no compiler works, the cache is unsafe, or ``LIGHTLAB_FUSED_SIMAM=0``, callers get ``None``
and use the eager PyTorch formula, which gives the same result to float rounding; one warning
says so.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import threading
import warnings
from pathlib import Path

import torch

from lightlab.io.atomic import atomic_write_text
from lightlab.io.cache import UnsafeCacheError, check_private_file, private_cache_dir

SOURCE = Path(__file__).with_name("simam.c")
CFLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fno-trapping-math", "-fopenmp-simd", "-shared", "-fPIC")
_lock = threading.Lock()
_state: dict = {"lib": None, "tried": False, "reason": None}


def fused_simam_enabled() -> bool:
    """False when ``LIGHTLAB_FUSED_SIMAM`` is set to 0/false/no/off."""
    return os.environ.get("LIGHTLAB_FUSED_SIMAM", "1").strip().lower() not in ("0", "false", "no", "off")


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _cpu_signature() -> str:
    # -march=native code must not be loaded on another CPU sharing the same cache folder
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _verified(library: Path, digest_path: Path) -> bool:
    """True when ``library`` exists, is this user's private file and its SHA-256 equals the one
    recorded when it was built (raises :class:`UnsafeCacheError` for a foreign or writable file)."""
    if not library.exists() or not digest_path.exists():
        return False
    check_private_file(library)
    check_private_file(digest_path)
    return hashlib.sha256(library.read_bytes()).hexdigest() == digest_path.read_text().strip()


def _compile(cc: str, out: Path, digest_path: Path) -> None:
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        r = subprocess.run([cc, *CFLAGS, str(SOURCE), "-o", str(tmp)], capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            raise RuntimeError(f"{Path(cc).name} failed: {(r.stderr or r.stdout).strip()[-300:]}")
        os.chmod(tmp, 0o700)
        # the digest first: a reader that finds the new library also finds its digest
        atomic_write_text(digest_path, hashlib.sha256(tmp.read_bytes()).hexdigest() + "\n")
        os.chmod(digest_path, 0o600)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)


def _build() -> ctypes.CDLL:
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (tried $CC, cc, gcc, clang)")
    src = SOURCE.read_bytes()
    key = hashlib.sha256(b"\0".join([src, cc.encode(), " ".join(CFLAGS).encode(), _cpu_signature().encode()]))
    folder = private_cache_dir("kernels")
    out = folder / f"simam-{key.hexdigest()[:16]}.so"
    digest_path = out.with_name(out.name + ".sha256")
    if not _verified(out, digest_path):
        _compile(cc, out, digest_path)
        if not _verified(out, digest_path):
            raise RuntimeError(f"{out} does not match the SHA-256 recorded when it was built; not loaded")
    lib = ctypes.CDLL(str(out))
    fn = lib.lightlab_simam_forward
    fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_float,
                   ctypes.POINTER(ctypes.c_double)]
    fn.restype = None
    return lib


def _library() -> ctypes.CDLL | None:
    if not _state["tried"]:
        with _lock:
            if not _state["tried"]:
                try:
                    _state["lib"] = _build()
                except (OSError, RuntimeError, subprocess.SubprocessError, UnsafeCacheError) as e:
                    _state["reason"] = str(e)
                    warnings.warn(f"SimAM: the fused CPU kernel is unavailable ({e}); using the eager PyTorch "
                                  "formula (same result, slower inference)", RuntimeWarning, stacklevel=3)
                _state["tried"] = True
    return _state["lib"]


def simam_forward(x: torch.Tensor, lam: float, gate_stats: bool = False):
    """SimAM of an NCHW float32 CPU tensor with the fused kernel (no autograd), or ``None``
    where the kernel does not apply (other dtype/device/layout, disabled, or unavailable).
    With ``gate_stats``: ``(out, {"mean", "std"})`` of the gate (population std)."""
    if (x.device.type != "cpu" or x.dtype != torch.float32 or x.dim() != 4 or not x.is_contiguous()
            or x.numel() == 0 or not fused_simam_enabled()):
        return None
    lib = _library()
    if lib is None:
        return None
    out = torch.empty_like(x)
    moments = (ctypes.c_double * 2)(0.0, 0.0) if gate_stats else None
    lib.lightlab_simam_forward(x.data_ptr(), out.data_ptr(), x.shape[0] * x.shape[1], x.shape[2] * x.shape[3], lam,
                               moments)
    if not gate_stats:
        return out
    mean = moments[0] / x.numel()
    return out, {"mean": mean, "std": max(moments[1] / x.numel() - mean * mean, 0.0) ** 0.5}


def kernel_status() -> str:
    """One line for reports and benchmarks: whether SimAM inference runs fused or eager."""
    if not fused_simam_enabled():
        return "SimAM inference: eager PyTorch (LIGHTLAB_FUSED_SIMAM=0)"
    lib = _library()
    return ("SimAM inference: fused C kernel (lightlab/models/kernels/simam.c)" if lib is not None else
            f"SimAM inference: eager PyTorch (fused kernel unavailable: {_state['reason']})")
