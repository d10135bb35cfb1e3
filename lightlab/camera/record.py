"""The per-image ``scene_light.json`` entry (``lighting-and-sensor.md`` section 8).

Floats are rounded to 6 significant digits and non-finite values become None, so the
JSON is stable, deterministic and valid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from lightlab.camera.exposure import Exposure
from lightlab.lighting.photometry import ev100_from_lux
from lightlab.types import LightLevel, LightSpec

SIGNIFICANT_DIGITS = 6


def round_floats(value, digits: int = SIGNIFICANT_DIGITS):
    """Recursively round floats to ``digits`` significant digits; NaN/inf -> None;
    numpy scalars/arrays and tuples -> plain Python numbers and lists."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not math.isfinite(v):
            return None
        return float(f"{v:.{digits}g}")
    if isinstance(value, np.ndarray):
        return round_floats(value.tolist(), digits)
    if isinstance(value, Mapping):
        return {str(k): round_floats(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [round_floats(v, digits) for v in value]
    return value


def exposure_record(exposure: Exposure) -> dict:
    """The ``exposure`` block: section 8's fields, plus the requested EV100, the metering
    region actually used (and whether ``object`` fell back to ``average``) and the key."""
    return {
        "mode": exposure.mode, "ev100": exposure.ev100, "f_number": exposure.f_number,
        "exposure_time_s": exposure.exposure_time_s, "iso": exposure.iso, "gain": exposure.gain,
        "bias_ev": exposure.bias_ev, "metering": exposure.metering,
        "ev100_requested": exposure.ev100_requested, "metering_region": exposure.metering_region,
        "metering_fallback": exposure.metering_fallback, "key_nit": exposure.key_nit,
    }


def group_record(lights: Sequence[LightSpec], role: str | None, probe_unit_lux: float, scale: float) -> dict:
    """One entry of ``groups``: the type of its (first) emitter, its role (None without a
    lighting plan), the unit-scale probe illuminance (lux), the solved scale and every
    emitter's own record (:meth:`lightlab.types.PointLight.record` and siblings)."""
    return {"type": lights[0].type, "role": role, "probe_unit_lux": probe_unit_lux, "scale": scale,
            "lights": [light.record() for light in lights]}


def light_record(level: LightLevel | None, target_lux: float | None, achieved_lux: float | None,
                 groups: Mapping[str, dict], exposure: Exposure, capture_record: dict, optics: dict,
                 tone: str, stats: dict, render: dict, key_to_ambient_stops: float | None,
                 projector_fraction: float | None, probe: dict | None = None) -> dict:
    """The ``scene_light.json`` entry of one image. ``achieved_error_ev`` =
    log2(achieved / target) (None when either is missing or not positive). ``level`` is
    None for a dataset rendered without a lighting plan. ``probe`` (optional): the probe's
    samples and its estimated Monte Carlo error (``sigma_ev``, 1 sigma, EV) per view."""
    error_ev = None
    if target_lux is not None and achieved_lux is not None and target_lux > 0 and achieved_lux > 0:
        error_ev = math.log2(achieved_lux / target_lux)
    entry = {
        "level": level.name if level is not None else None,
        "target_illuminance_lux": target_lux,
        "achieved_illuminance_lux": achieved_lux,
        # incident-meter EV100 of the illuminance at the objects: E = 2.5 * 2^EV100
        "target_ev100": float(ev100_from_lux(target_lux)) if target_lux and target_lux > 0 else None,
        "achieved_ev100": float(ev100_from_lux(achieved_lux)) if achieved_lux and achieved_lux > 0 else None,
        "achieved_error_ev": error_ev,
        "key_to_ambient_stops": key_to_ambient_stops,
        "projector_fraction": projector_fraction,
        "groups": dict(groups),
        "exposure": exposure_record(exposure),
        "sensor": dict(capture_record),
        "optics": dict(optics),
        "tone": tone,
        "stats": dict(stats),
        "render": dict(render),
    }
    if probe is not None:
        entry["probe"] = dict(probe)
    return round_floats(entry)
