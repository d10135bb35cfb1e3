"""Variant resolution: child-process probe, one warning on fallback, caching."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import pytest

from lightlab.errors import LightlabError
from lightlab.rendering import backend, variants


@pytest.fixture()
def fresh(monkeypatch, tmp_path):
    """Empty per-process cache and warning memory, and a private cache dir."""
    monkeypatch.setattr(variants, "_process_cache", {})
    monkeypatch.setattr(variants, "_warned", set())
    monkeypatch.setenv("LIGHTLAB_CACHE", str(tmp_path))
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    return tmp_path


def test_import_does_not_import_mitsuba():
    code = "import sys, lightlab.rendering.variants as v; v.known_variants(); " \
           "print('mitsuba' in sys.modules, 'drjit' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert out.stdout.split() == ["False", "False"]


def test_known_variants_lists_wheel_variants():
    names = variants.known_variants()
    assert {"scalar_rgb", "llvm_ad_rgb", "cuda_ad_rgb", "scalar_spectral"} <= set(names)


def test_auto_resolves_to_llvm_here(fresh, monkeypatch):
    monkeypatch.setattr(variants, "nvidia_gpu_visible", lambda: False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        choice = variants.resolve_variant("auto")
    assert choice.variant == "llvm_ad_rgb"
    assert choice.warning is None
    cache = json.loads((fresh / "probe" / "variant_probe.json").read_text())
    (key, entry), = cache.items()
    assert key.startswith("llvm_ad_rgb|3.9.") and sys.executable in key
    assert entry == {"ok": True, "detail": ""}


def test_broken_llvm_falls_back_with_exactly_one_warning(fresh, monkeypatch):
    monkeypatch.setattr(variants, "nvidia_gpu_visible", lambda: False)
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/nonexistent/libLLVM.so")
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        a = variants.resolve_variant("auto")
        b = variants.resolve_variant("auto")
    assert a.variant == b.variant == "scalar_rgb"
    msgs = [str(w.message) for w in rec if issubclass(w.category, RuntimeWarning)]
    assert len(msgs) == 1
    text = msgs[0]
    assert text == a.warning
    assert "libLLVM" in text  # the cause, from the child's stderr
    assert "apt-get install -y libllvm19" in text and "DRJIT_LIBLLVM_PATH" in text
    assert "falling back to scalar_rgb" in text


def test_probe_result_cached_on_disk(fresh, monkeypatch):
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/nonexistent/libLLVM.so")
    first = variants.probe_variant("llvm_ad_rgb")
    assert not first.ok
    # A new process (simulated) must read the file and not run the child again.
    monkeypatch.setattr(variants, "_process_cache", {})

    def boom(*a, **k):
        raise AssertionError("probe ran twice")

    monkeypatch.setattr(variants, "_run_probe", boom)
    again = variants.probe_variant("llvm_ad_rgb")
    assert again == first
    # A different DRJIT_LIBLLVM_PATH is a different key.
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/other/libLLVM.so")
    with pytest.raises(AssertionError, match="probe ran twice"):
        variants.probe_variant("llvm_ad_rgb")


def test_explicit_broken_variant_is_an_error(fresh, monkeypatch):
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/nonexistent/libLLVM.so")
    with pytest.raises(LightlabError) as exc:
        variants.resolve_variant("llvm_ad_rgb")
    assert "apt-get install -y libllvm19" in str(exc.value)


def test_explicit_and_unknown_variants(fresh):
    assert variants.resolve_variant("scalar_rgb").variant == "scalar_rgb"
    with pytest.raises(LightlabError, match="unknown Mitsuba variant"):
        variants.resolve_variant("llvm_rgb_typo")


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/usr/lib/x86_64-linux-gnu/libLLVM-15.so"),
                    reason="needs Debian's libLLVM 15 to reproduce the real abort")
def test_real_llvm15_abort_is_caught(fresh, monkeypatch):
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM-15.so")
    res = variants.probe_variant("llvm_ad_rgb")
    assert not res.ok
    assert "LLVM ERROR: Cannot select" in res.detail and "signal 6" in res.detail


def test_thread_count():
    import drjit as dr

    before = dr.thread_count()
    try:
        backend.set_thread_count(3)
        assert dr.thread_count() == 3
        backend.set_thread_count(None)  # leaves it alone
        assert dr.thread_count() == 3
        # one drjit thread deadlocks mi.Bitmap's EXR loader (drjit 1.5): 2 is the floor
        backend.set_thread_count(1)
        assert dr.thread_count() == 2
    finally:
        dr.set_thread_count(before)
    with pytest.raises(LightlabError):
        backend.set_thread_count(0)


@pytest.mark.skipif(variants.nvidia_gpu_visible(), reason="this checks the no-GPU error path")
def test_explicit_cuda_without_gpu_is_an_error(fresh):
    with pytest.raises(LightlabError) as exc:
        variants.resolve_variant("cuda_ad_rgb")
    assert "cuda_ad_rgb failed its probe render" in str(exc.value)
    assert "NVIDIA driver" in str(exc.value)


def test_gc_is_paused_during_renders_and_restored_after():
    pytest.importorskip("mitsuba")
    import gc

    from lightlab.rendering.backend import gc_paused

    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
        with gc_paused():  # nested (or another thread's render)
            assert not gc.isenabled()
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with gc_paused():
            pass
        assert not gc.isenabled()  # a caller's own choice is kept
    finally:
        gc.enable()
