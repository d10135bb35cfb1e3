"""The active-stereo sensor's own IR frame: wider than the colour frame on the left, so that the
matcher's invalid band falls outside the colour frame.

SGBM leaves the left ``num_disparities`` columns of its left image invalid: no column of the
right image can match them. A D4xx's depth frame has its own field of view (``depth_hfov_deg``:
D415 65 deg, D435 87 deg), wider than a typical colour camera's, and depth aligned to the
colour frame crops it. So the IR pair is rendered with ``extra_left_px`` more columns on the
left (the left IR camera keeps the colour camera's centre, focal and pose: the colour frame is
columns ``extra_left_px ..`` of the IR frame), as many as the band needs but at most the depth
frame's margin beyond the colour frame's left edge, ``f tan(depth_hfov / 2) - (cx + 0.5)`` px.
Where the colour frame is as wide as the depth frame or wider, the margin is 0 and the band
stays in the colour frame; :meth:`IRFrame.record` says so.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from lightlab.types import DepthSensorSettings, ViewSpec


def num_disparities(f_px: float, depth: DepthSensorSettings, width: int) -> int:
    """SGBM's disparity range (a multiple of 16) covering depths down to ``min_depth_m``, for a
    colour frame ``width`` px wide (at most half of it)."""
    d_max = f_px * depth.baseline_m / depth.min_depth_m
    n = int(math.ceil(d_max / 16.0)) * 16
    return max(16, min(n, (max(16, width // 2) // 16) * 16))


@dataclasses.dataclass(frozen=True)
class IRFrame:
    """Where the IR frame lies around the colour frame (px at the colour camera's focal).

    ``band_needed_px``: columns the matcher cannot use at the left edge of its image (the
    disparity range plus half the sub-pixel window, whose SAD box must not reach past the
    right image's edge); ``margin_px``: the depth frame's reach beyond the colour frame's left
    edge (negative: the colour frame is the wider); ``extra_left_px``: columns rendered left of
    the colour frame, ``min(band_needed_px, floor(margin_px))``, 0 when the margin is."""

    extra_left_px: int
    band_needed_px: int
    margin_px: float
    colour_hfov_deg: float
    depth_hfov_deg: float

    @property
    def band_in_frame_px(self) -> int:
        """Columns of the colour frame's left edge that stay invalid (0: the band lies outside)."""
        return max(0, self.band_needed_px - self.extra_left_px)

    def record(self) -> dict:
        """The ``scene_light.json`` record of the frame (under ``depth_sensor.ir_frame``)."""
        rec = {"extra_left_px": int(self.extra_left_px), "band_needed_px": int(self.band_needed_px),
               "band_in_frame_px": int(self.band_in_frame_px), "margin_px": round(float(self.margin_px), 3),
               "colour_hfov_deg": round(float(self.colour_hfov_deg), 3),
               "depth_hfov_deg": float(self.depth_hfov_deg)}
        if self.band_in_frame_px > 0:
            rec["band_note"] = (
                f"the left {self.band_in_frame_px} px of the colour frame are the matcher's invalid band: "
                + ("the colour frame (HFOV {:.1f} deg) is wider than the depth frame ({:.1f} deg)".format(
                    self.colour_hfov_deg, self.depth_hfov_deg) if self.margin_px <= 0 else
                   "the depth frame reaches only {:.1f} px beyond the colour frame's left edge".format(self.margin_px)))
        return rec


def ir_frame(K: np.ndarray, width: int, depth: DepthSensorSettings) -> IRFrame:
    """The IR frame of ``depth`` for a colour camera ``K`` (OpenCV, px) ``width`` px wide.
    Only active stereo has a band; other sensors get a frame equal to the colour frame."""
    f = float(K[0, 0])
    cx = float(K[0, 2])
    left_px, right_px = cx + 0.5, width - 0.5 - cx  # the colour frame's reach either side of the axis
    colour_hfov = math.degrees(math.atan(left_px / f) + math.atan(right_px / f))
    if depth.sensor != "active_stereo":
        return IRFrame(0, 0, 0.0, colour_hfov, float(depth.depth_hfov_deg))
    needed = num_disparities(f, depth, width) + int(depth.subpixel_block_px) // 2
    margin = f * math.tan(math.radians(depth.depth_hfov_deg) / 2.0) - left_px
    extra = max(0, min(needed, int(math.floor(margin + 1e-9))))
    return IRFrame(extra, needed, margin, colour_hfov, float(depth.depth_hfov_deg))


def ir_view(view: ViewSpec, extra_left_px: int) -> ViewSpec:
    """The left IR camera of ``view``: the same pose and focal, ``extra_left_px`` more columns on
    the left (principal point moved right by as many), so ``[:, extra_left_px:]`` is the view."""
    if extra_left_px == 0:
        return view
    K = np.array(view.K, dtype=np.float64, copy=True)
    K[0, 2] += extra_left_px
    return dataclasses.replace(view, K=K, width=int(view.width) + int(extra_left_px))
