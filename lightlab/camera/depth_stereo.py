"""Active stereo (RealSense D4xx-like): IR exposure and noise, then OpenCV StereoSGBM.

Input: the left and right IR images as in-band radiance (W m^-2 sr^-1): the scene's NIR of
one light level plus the dot pattern. The IR camera meters the left image (auto exposure:
``ir_exposure_percentile`` lands at ``ir_exposure_target`` of full well), collects electrons
with shot (Poisson) and read (Gaussian) noise, clips at full well and digitises to 8 bits.
StereoSGBM matches the pair; its ``disp12MaxDiff`` is the left-right consistency check and
its speckle filter removes small disparity blobs; an equiangular fit of SAD costs
(``subpixel_block_px``) gives the sub-pixel disparity. Depth Z = f b / d (mm); invalid pixels and
depths outside [min_depth_m, max_depth_m] are 0, as the D4xx writes them.
"""

from __future__ import annotations

import numpy as np

from lightlab.errors import LightlabError
from lightlab.plan.depth_frame import num_disparities
from lightlab.types import DepthSensorSettings

try:  # opencv-python-headless: the extra lightlab[depth]
    import cv2
except ImportError:  # pragma: no cover - reported when a sensor needs it
    cv2 = None


def _need_cv2() -> None:
    if cv2 is None:
        raise LightlabError("camera.depth.sensor active_stereo needs OpenCV", where="camera.depth.sensor",
                            expected="opencv-python-headless installed (pip install 'lightlab[depth]')",
                            found="no module cv2")


def exposure_e_per_unit(left: np.ndarray, depth: DepthSensorSettings) -> float:
    """Electrons per unit radiance that put the left image's ``ir_exposure_percentile`` at
    ``ir_exposure_target`` of full well (1.0 for an all-black image)."""
    p = float(np.percentile(np.asarray(left)[::2, ::2], depth.ir_exposure_percentile))  # a meter samples
    if not p > 0:
        return 1.0
    return depth.ir_exposure_target * depth.ir_full_well_e / p


def ir_capture(radiance: np.ndarray, e_per_unit: float, depth: DepthSensorSettings,
               rng: np.random.Generator) -> np.ndarray:
    """The IR camera's 8-bit image (H, W) uint8 of ``radiance`` (H, W) at ``e_per_unit``
    electrons per unit radiance: Poisson shot noise, Gaussian read noise, full-well clip."""
    e = np.clip(np.asarray(radiance, np.float64) * e_per_unit, 0.0, 4.0 * depth.ir_full_well_e)
    # shot noise: Poisson below 100 e-, its normal limit (mean e, variance e) above (faster)
    low = e < 100.0
    shot = e + np.sqrt(e) * rng.standard_normal(e.shape)
    if low.any():
        shot[low] = rng.poisson(e[low])
    e = shot + rng.normal(0.0, depth.ir_read_noise_e, e.shape)
    levels = (1 << depth.ir_bits) - 1
    dn = np.round(np.clip(e / depth.ir_full_well_e, 0.0, 1.0) * levels)
    return dn.astype(np.uint8)


def sgbm_disparity(left8: np.ndarray, right8: np.ndarray, f_px: float, depth: DepthSensorSettings,
                   colour_width_px: int | None = None) -> np.ndarray:
    """Disparity (H, W) float32 px of the left image (<= 0 where invalid). The disparity range
    is that of a colour frame ``colour_width_px`` wide (default: the image's width)."""
    _need_cv2()
    bs = int(depth.block_size_px)
    width = left8.shape[1] if colour_width_px is None else int(colour_width_px)
    matcher = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=num_disparities(f_px, depth, width), blockSize=bs,
        P1=8 * bs * bs, P2=32 * bs * bs, disp12MaxDiff=int(depth.lr_max_diff_px),
        uniquenessRatio=int(depth.uniqueness_ratio), speckleWindowSize=int(depth.speckle_window_px),
        # the single-threaded mode: the same bytes on any machine (3-way splits per thread)
        speckleRange=int(depth.speckle_range_px), mode=cv2.STEREO_SGBM_MODE_SGBM)
    return matcher.compute(np.ascontiguousarray(left8), np.ascontiguousarray(right8)).astype(np.float32) / 16.0


def refine_subpixel(disp: np.ndarray, left8: np.ndarray, right8: np.ndarray, block_px: int) -> np.ndarray:
    """Sub-pixel disparity: SGBM's integer disparity plus an equiangular (V) fit through the
    SAD costs of a ``block_px`` box at that disparity and its two neighbours. SGBM's own
    parabola through its smoothed cost locks to whole pixels (measured 0.17-0.20 px RMS about
    a plane); the V fit of SAD is the unbiased one for that cost (Shimizu & Okutomi 2005).
    Invalid (<= 0) pixels stay as they are; ``block_px`` 0 returns ``disp`` unchanged."""
    ok = disp > 0
    if block_px <= 0 or not ok.any():
        return disp
    L, R = np.asarray(left8, np.float32), np.asarray(right8, np.float32)
    width = L.shape[1]
    di = np.rint(disp).astype(np.int64)
    flat = np.flatnonzero(ok)
    order = flat[np.argsort(di.ravel()[flat], kind="stable")]
    values, starts = np.unique(di.ravel()[order], return_index=True)
    groups = dict(zip(values.tolist(), np.split(order, starts[1:])))
    costs = {k: np.zeros(L.size, np.float32) for k in (-1, 0, 1)}
    for d in range(max(0, int(values[0]) - 1), min(width - 1, int(values[-1]) + 1) + 1):
        shifted = np.zeros_like(R)
        shifted[:, d:] = R[:, :width - d]
        c = cv2.blur(np.abs(L - shifted), (block_px, block_px)).ravel()
        for k in (-1, 0, 1):  # pixels whose integer disparity is d - k see cost(d) as their k-th
            idx = groups.get(d - k)
            if idx is not None:
                costs[k][idx] = c[idx]
    cm, c0, cp = (costs[k].reshape(L.shape) for k in (-1, 0, 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(cm > cp, 0.5 * (cm - cp) / (cm - c0), 0.5 * (cm - cp) / (cp - c0))
    out = disp.copy()
    out[ok] = (di + np.clip(np.nan_to_num(delta), -0.5, 0.5))[ok]
    return out.astype(np.float32)


def disparity_to_depth_mm(disp: np.ndarray, f_px: float, depth: DepthSensorSettings) -> np.ndarray:
    """Z (mm) = f b / d; 0 where the disparity is invalid or Z lies outside the range."""
    z = np.zeros(disp.shape, np.float64)
    ok = disp > 0
    z[ok] = f_px * depth.baseline_m * 1000.0 / disp[ok]
    z[(z < depth.min_depth_m * 1000.0) | (z > depth.max_depth_m * 1000.0)] = 0.0
    return z


def stereo_depth_mm(ambient_left: np.ndarray, ambient_right: np.ndarray, pattern_left: np.ndarray,
                    pattern_right: np.ndarray, f_px: float, depth: DepthSensorSettings,
                    rng: np.random.Generator, extra_left_px: int = 0) -> tuple[np.ndarray, dict]:
    """The sensor's depth (H, W - ``extra_left_px``) float64 mm (0 = invalid) from the IR
    radiance (H, W) of the scene's NIR (``ambient_*``) and of the pattern (``pattern_*``), and
    its record: fill rate, the ambient-to-pattern ratio (means over the colour frame) and the
    IR exposure. The IR frame holds ``extra_left_px`` columns left of the colour frame
    (:mod:`lightlab.plan.depth_frame`); the IR camera meters and matches its whole frame,
    and the depth aligned to colour is the crop."""
    left = np.asarray(ambient_left, np.float64) + pattern_left
    right = np.asarray(ambient_right, np.float64) + pattern_right
    k = exposure_e_per_unit(left, depth)
    left8, right8 = ir_capture(left, k, depth, rng), ir_capture(right, k, depth, rng)
    colour_width = left8.shape[1] - int(extra_left_px)
    disp = refine_subpixel(sgbm_disparity(left8, right8, f_px, depth, colour_width), left8, right8,
                           depth.subpixel_block_px)
    z = disparity_to_depth_mm(disp[:, int(extra_left_px):], f_px, depth)
    pattern_c = np.asarray(pattern_left)[:, int(extra_left_px):]
    ambient_c = np.asarray(ambient_left)[:, int(extra_left_px):]
    mean_pat = float(np.mean(pattern_c))
    record = {"fill_rate": float(np.count_nonzero(z) / z.size),
              "ambient_to_pattern": float(np.mean(ambient_c) / mean_pat) if mean_pat > 0 else None,
              "ir_e_per_unit": float(k), "ir_saturated_frac": float(np.mean(left8 == (1 << depth.ir_bits) - 1))}
    return z, record
