"""The pure parts of ``tools/bench_vs_cycles.py``: display transform and time-to-RMSE read-off.

Blender is not needed (the worker runs only in the bench); these pin the arithmetic the
README's figures come from."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_vs_cycles", ROOT / "tools" / "bench_vs_cycles.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_display_is_srgb_of_exposed_clipped_radiance(bench):
    x = np.array([0.0, 0.001, 0.5, 1.0, 4.0])
    out = bench.display(x, exposure=0.5)
    e = np.clip(x * 0.5, 0, 1)
    expect = np.where(e <= 0.0031308, 12.92 * e, 1.055 * e ** (1 / 2.4) - 0.055)
    np.testing.assert_allclose(out, expect)
    assert out[-1] == pytest.approx(1.0)  # clipped white


def test_time_to_rmse_interpolates_in_log_log(bench):
    # RMSE = 0.08 / sqrt(t): RMSE 0.02 at t = 16 exactly, between the points t = 4 and t = 64
    t = [1.0, 4.0, 64.0]
    e = [0.08 / np.sqrt(x) for x in t]
    s, how = bench.time_to_rmse(t, e, 0.02)
    assert how == "interpolated" and s == pytest.approx(16.0)


def test_time_to_rmse_bounds_and_extrapolation(bench):
    assert bench.time_to_rmse([2.0, 4.0], [0.01, 0.005], 0.02) == (2.0, "<= lowest spp")
    s, how = bench.time_to_rmse([1.0, 4.0], [0.08, 0.04], 0.01)
    assert how == "extrapolated" and s == pytest.approx(64.0)
    assert bench.time_to_rmse([1.0, 4.0], [0.03, 0.03], 0.01) == (None, "not reached")
