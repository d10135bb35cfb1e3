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


def _light_fields(light: LightSpec) -> dict:
    if light.type in ("envmap",):
        source = light.envmap_source or (f"file:{light.envmap_path}" if light.envmap_path else "")
    elif light.type == "sunsky":
        source = "sunsky"
    elif light.type == "projector":
        source = f"file:{light.pattern_path}" if light.pattern_path else "uniform"
    else:
        source = None
    rec = {"type": light.type, "source": source, "yaw_deg": light.yaw_deg if light.type == "envmap" else None,
           "position_m": list(light.position_m) if light.position_m is not None else None,
           "cct_k": light.cct_k}
    return rec


def group_record(lights: Sequence[LightSpec], role: str, probe_unit_lux: float, scale: float) -> dict:
    """One entry of ``groups``: the emitter description (type, source, yaw_deg, position_m,
    cct_k; a ``lights`` list when the group has several emitters), its role, the unit-scale
    probe illuminance (lux) and the solved scale."""
    rec: dict = {"role": role}
    if len(lights) == 1:
        rec.update(_light_fields(lights[0]))
    else:
        rec["lights"] = [{"name": lt.name, **_light_fields(lt)} for lt in lights]
    rec["probe_unit_lux"] = probe_unit_lux
    rec["scale"] = scale
    return rec


def light_record(level: LightLevel | None, target_lux: float | None, achieved_lux: float | None,
                 groups: Mapping[str, dict], exposure: Exposure, capture_record: dict, optics: dict,
                 tone: str, stats: dict, render: dict, key_to_ambient_stops: float | None,
                 projector_fraction: float | None) -> dict:
    """The ``scene_light.json`` entry of one image. ``achieved_error_ev`` =
    log2(achieved / target) (None when either is missing or not positive). ``level`` is
    None for a dataset rendered without a lighting plan."""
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
    return round_floats(entry)
