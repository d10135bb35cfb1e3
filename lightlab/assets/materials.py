"""Material presets (``scenes/materials/presets.yaml``) and their resolution into
:class:`~lightlab.types.MaterialSpec`.

A material is written in a recipe in one of three ways:

- a preset name: ``steel_polished``;
- a preset with overrides: ``{preset: plastic_red_glossy, alpha: 0.2}``;
- fully explicit: ``{kind: conductor, conductor: Au, alpha: 0.05}``.

``color`` is accepted as an alias of ``base_color_rgb`` (linear RGB in [0, 1]).
``roughness`` on a kind other than ``principled`` sets the GGX ``alpha = roughness**2``
(the principled convention), so one knob means the same on every kind. Setting
``alpha`` on an anisotropic preset makes it isotropic (``alpha_u``/``alpha_v`` are
dropped).
"""

from __future__ import annotations

import dataclasses
import difflib
from functools import lru_cache
from pathlib import Path

import yaml

from lightlab.assets.envmaps import scenes_root
from lightlab.errors import LightlabError
from lightlab.types import MaterialSpec

KINDS = ("diffuse", "plastic", "conductor", "dielectric", "principled")

# Mitsuba 3.9 conductor presets (data/ior/*.spd, mitsuba.md section 4); a test loads
# every preset used by lightlab through Mitsuba itself.
MITSUBA_CONDUCTORS = frozenset(
    "Ag Al Au Be Cr CsI Cu Cu2O CuO Hg HgTe Ir K Li MgO Mo Nb Rh Se SiC SnTe Ta Te ThF4 TiC "
    "TiN TiO2 VC VN W a-C d-C".split()
    + [f"{n}_palik" for n in "Ag Al Au Be Cr CsI Cu Cu2O CuO Hg HgTe Ir K Li MgO Mo Nb Rh Se "
       "SiC SnTe Ta Te ThF4 TiC TiN TiO2 VC VN W a-C d-C Na Ni V".split()]
)

_COMMON = {"kind", "name", "approximates"}
# Fields that have an effect for each kind (anything else is a mistake worth reporting).
KIND_FIELDS = {
    "diffuse": _COMMON | {"base_color_rgb"},
    "plastic": _COMMON | {"base_color_rgb", "alpha", "ior"},
    "conductor": _COMMON | {"conductor", "eta_rgb", "k_rgb", "alpha", "alpha_u", "alpha_v"},
    "dielectric": _COMMON | {"ior", "alpha", "alpha_u", "alpha_v"},
    "principled": _COMMON | {"base_color_rgb", "roughness", "metallic", "specular"},
}
_ALIASES = {"color": "base_color_rgb", "colour": "base_color_rgb", "color_rgb": "base_color_rgb"}
_FIELDS = {f.name for f in dataclasses.fields(MaterialSpec)}


def presets_path() -> Path:
    """Path of ``presets.yaml`` (under :func:`~lightlab.assets.envmaps.scenes_root`)."""
    return scenes_root() / "materials" / "presets.yaml"


@lru_cache(maxsize=4)
def _load_presets(path_str: str) -> dict[str, dict]:
    path = Path(path_str)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LightlabError("material presets file is missing (run tools/build_assets.py)",
                            file=path_str) from None
    presets = (data or {}).get("presets")
    if not isinstance(presets, dict):
        raise LightlabError("no 'presets' mapping", file=path_str, expected="presets: {name: {...}}",
                            found=type(presets).__name__)
    return presets


def material_preset_names() -> list[str]:
    """Names of all material presets, sorted."""
    return sorted(_load_presets(str(presets_path())))


def _err(msg: str, where: str, file: str | None, expected=None, found=None) -> LightlabError:
    return LightlabError(msg, file=file, where=where, expected=expected, found=found)


def _suggest(name: str, names) -> str:
    close = difflib.get_close_matches(str(name), list(names), n=1, cutoff=0.4)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _as_float(v, key: str, where: str, file, lo=None, hi=None, lo_open=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(f"'{key}' must be a number", f"{where}.{key}", file, "a number", repr(v))
    x = float(v)
    bad = (x != x) or (lo is not None and (x <= lo if lo_open else x < lo)) or (hi is not None and x > hi)
    if bad:
        rng = f"{'(' if lo_open else '['}{lo}, {hi if hi is not None else 'inf'}]"
        raise _err(f"'{key}' is out of range", f"{where}.{key}", file, f"a number in {rng}", repr(v))
    return x


def _as_rgb(v, key: str, where: str, file, hi: float | None = 1.0) -> tuple[float, float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise _err(f"'{key}' must be 3 numbers", f"{where}.{key}", file, "[r, g, b]", repr(v))
    return tuple(_as_float(c, key, where, file, 0.0, hi) for c in v)  # type: ignore[return-value]


def _check(fields: dict, where: str, file) -> MaterialSpec:
    """Validate a flat field dict (already merged with its preset) and build the spec."""
    kind = fields.get("kind")
    if kind not in KINDS:
        raise _err(f"unknown material kind '{kind}'{_suggest(kind, KINDS)}", f"{where}.kind", file,
                   " | ".join(KINDS), repr(kind))
    out: dict = {"kind": kind}
    for key, v in fields.items():
        if key in ("kind",):
            continue
        if key in ("name", "approximates"):
            if v is not None and not isinstance(v, str):
                raise _err(f"'{key}' must be text", f"{where}.{key}", file, "a string", repr(v))
            out[key] = v
        elif key == "base_color_rgb":
            out[key] = _as_rgb(v, key, where, file)
        elif key in ("alpha", "alpha_u", "alpha_v"):
            out[key] = None if v is None and key != "alpha" else _as_float(v, key, where, file, 0.0, 1.0)
        elif key == "ior":
            out[key] = _as_float(v, key, where, file, 1.0, 4.0, lo_open=True)
        elif key in ("roughness", "metallic", "specular"):
            out[key] = _as_float(v, key, where, file, 0.0, 1.0)
        elif key == "conductor":
            if v is not None and v not in MITSUBA_CONDUCTORS:
                raise _err(f"unknown Mitsuba conductor '{v}'{_suggest(v, MITSUBA_CONDUCTORS)}",
                           f"{where}.conductor", file,
                           "a Mitsuba preset such as Al, Cr, Cu, Au, Ag, W, Ni_palik", repr(v))
            out[key] = v
        elif key in ("eta_rgb", "k_rgb"):
            out[key] = None if v is None else _as_rgb(v, key, where, file, hi=None)
    if (out.get("alpha_u") is None) != (out.get("alpha_v") is None):
        raise _err("give both 'alpha_u' and 'alpha_v' (anisotropic) or neither", where, file,
                   "alpha_u and alpha_v", f"alpha_u={out.get('alpha_u')}, alpha_v={out.get('alpha_v')}")
    if kind == "conductor":
        has_named = out.get("conductor") is not None
        has_eta = out.get("eta_rgb") is not None or out.get("k_rgb") is not None
        if has_named and has_eta:
            raise _err("give either 'conductor' (a preset) or 'eta_rgb'/'k_rgb', not both", where, file)
        if has_eta and (out.get("eta_rgb") is None or out.get("k_rgb") is None):
            raise _err("an explicit conductor needs both 'eta_rgb' and 'k_rgb'", where, file)
        if not has_named and not has_eta:
            raise _err("a conductor needs 'conductor' (e.g. Al, Cr) or 'eta_rgb' + 'k_rgb'", where, file,
                       "conductor: <Mitsuba preset>", "neither")
    return MaterialSpec(**out)


def _normalise_keys(d: dict, where: str, file, allowed: set[str]) -> dict:
    out = {}
    for k, v in d.items():
        key = _ALIASES.get(k, k)
        if key not in allowed:
            raise _err(f"unknown material field '{k}'{_suggest(k, sorted(allowed))}", f"{where}.{k}",
                       file, ", ".join(sorted(allowed)), repr(k))
        if key in out:
            raise _err(f"'{k}' given twice (as an alias too)", f"{where}.{k}", file)
        out[key] = v
    return out


def _preset_fields(name, where: str, file) -> dict:
    presets = _load_presets(str(presets_path()))
    if not isinstance(name, str) or name not in presets:
        raise _err(f"unknown material preset '{name}'{_suggest(name, presets)}", where, file,
                   "a preset name (" + ", ".join(sorted(presets)) + ")", repr(name))
    fields = dict(presets[name])
    fields.setdefault("name", name)
    return fields


def resolve_material(spec: "str | dict | MaterialSpec", where: str, *, file: str | None = None) -> MaterialSpec:
    """Resolve a recipe material entry into a :class:`MaterialSpec`.

    ``where`` is the YAML path for error messages (e.g. ``objects[2].material``) and
    ``file`` the recipe file. Raises :class:`LightlabError` for an unknown preset
    (suggesting the nearest name), an unknown field, a field that has no effect on
    the kind, or a value out of range.
    """
    if isinstance(spec, MaterialSpec):
        return _check({k: v for k, v in dataclasses.asdict(spec).items()}, where, file)
    if isinstance(spec, str):
        return _check(_preset_fields(spec, where, file), where, file)
    if not isinstance(spec, dict):
        raise _err("a material must be a preset name or a mapping", where, file,
                   "a preset name, {preset: ..., overrides} or {kind: ..., ...}", type(spec).__name__)
    allowed = _FIELDS | {"preset"}
    given = _normalise_keys(spec, where, file, allowed)
    if "preset" in given and "kind" in given:
        raise _err("give 'preset' (with overrides) or 'kind' (explicit), not both", where, file)
    if "preset" in given:
        base = _preset_fields(given.pop("preset"), f"{where}.preset", file)
        overridden = bool(given)
    elif "kind" in given:
        base, overridden = {}, False
    else:
        raise _err("a material mapping needs 'preset' or 'kind'", where, file,
                   "preset: <name> or kind: diffuse|plastic|conductor|dielectric|principled",
                   "keys " + ", ".join(sorted(map(str, spec))))
    kind = given.get("kind", base.get("kind"))
    if kind not in KINDS:
        raise _err(f"unknown material kind '{kind}'{_suggest(kind, KINDS)}", f"{where}.kind", file,
                   " | ".join(KINDS), repr(kind))
    if "roughness" in given and kind != "principled":
        if "alpha" in given:
            raise _err("give 'roughness' or 'alpha', not both", where, file)
        r = _as_float(given.pop("roughness"), "roughness", where, file, 0.0, 1.0)
        given["alpha"] = r * r
    for key in given:
        if key not in KIND_FIELDS[kind]:
            raise _err(f"'{key}' has no effect on a {kind} material", f"{where}.{key}", file,
                       "one of " + ", ".join(sorted(KIND_FIELDS[kind] - {'kind'})), repr(key))
    if "alpha" in given and "alpha_u" not in given:
        base.pop("alpha_u", None)
        base.pop("alpha_v", None)
    fields = {**base, **given}
    if overridden and "name" not in given:
        fields["name"] = f"{fields.get('name', 'custom')}+custom"
    return _check(fields, where, file)
