"""Recipe ``lighting`` -> :class:`~lightlab.types.LightingPlan`: the levels, the groups' roles
and, where levels are lighting conditions, each level's groups (share, colour, geometry).

The cost rule: every rendered group costs one render per view, whatever the number of levels.
A level's colour for a group is a per-channel gain at mix time (no render); a level that
changes a group's geometry (area size, sun disc, direction ranges) makes a different emitter,
rendered once as a derived group (``sun@L5``), shared by every level with the same change.
Groups that no level uses are not rendered at all.
"""

from __future__ import annotations

import dataclasses

from lightlab import types as T
from lightlab.lighting.photometry import cct_to_linear_rgb, default_ladder, group_targets_lux, ladder_2k, \
    luminance_nit
from lightlab.recipe.ladders import LADDERS
from lightlab.recipe.schema import ROLES, LevelConfig, LevelGroupConfig, Recipe

SHARE_SUM_TOLERANCE = 0.01  # a level's shares must sum to 1 within this
GEOMETRY_FIELDS = ("size_m", "sun_aperture_deg", "elevation_deg", "azimuth_deg")


def probe_normal(recipe: Recipe) -> str:
    """Which way the probe faces: the recipe's ``probe.normal``, else its ladder's, else camera."""
    if recipe.probe.normal is not None:
        return recipe.probe.normal
    ladder = recipe.lighting.ladder
    return LADDERS[ladder]["probe_normal"] if ladder else "camera"


def check_light_links(ctx, recipe: Recipe) -> None:
    """``direction_of`` names another group of the recipe."""
    groups = recipe.lighting.groups
    for gname, group in groups.items():
        for i, lc in enumerate(group.lights):
            ref = lc.direction_of
            if ref is not None and (ref not in groups or ref == gname):
                raise ctx.error(("lighting", "groups", gname, "lights", i, "direction_of"),
                                "direction_of must name another light group",
                                expected="one of: " + ", ".join(g for g in groups if g != gname), found=ref)


def _ladder_levels(lc) -> tuple[T.LightLevel, ...]:
    if lc.levels in ("decade", "2k"):
        base = default_ladder() if lc.levels == "decade" else ladder_2k()
        ref = {lv.name: lv.illuminance_lux for lv in base}.get(lc.reference)
        return tuple(T.LightLevel(lv.name, lv.illuminance_lux,
                                  f"brightness only: the reference set-up x {lv.illuminance_lux / ref:g}" if ref
                                  else "brightness only") for lv in base)
    out = []
    for name, level in lc.levels.items():
        if isinstance(level, LevelConfig):
            out.append(T.LightLevel(name, float(level.lux), level.description or ""))
        else:
            out.append(T.LightLevel(name, float(level)))
    return tuple(out)


def _roles(ctx, lc) -> list[tuple[str, str]]:
    roles = []
    for gname, group in lc.groups.items():
        role = group.role or (gname if gname in ROLES else None)
        if role is None:
            raise ctx.error(("lighting", "groups", gname), f"group `{gname}` needs a role",
                            expected="`role: ambient|key|projector` (or name the group ambient, key or projector)")
        roles.append((gname, role))
    return roles


def _group_colour(ctx, lc, gname: str) -> tuple[tuple[float, float, float] | None, float | None]:
    """The one colour of a group whose colour changes per level (None: white) and its CCT."""
    colours = []
    for i, light in enumerate(lc.groups[gname].lights):
        loc = ("lighting", "groups", gname, "lights", i)
        if light.type == "sunsky":
            raise ctx.error(loc + ("type",), "a sunsky's colour follows from the sun's elevation and the turbidity, "
                            "so a level cannot set its cct_k", expected="no cct_k for this group in lighting.levels")
        if light.cct_k is not None and light.cct_k[0] != light.cct_k[1]:
            raise ctx.error(loc + ("cct_k",), "a group whose colour a level sets needs one colour of its own "
                            "(the level's colour is applied to a white render)", expected="one cct_k, not a range",
                            found=f"[{light.cct_k[0]:g}, {light.cct_k[1]:g}]")
        if light.cct_k is not None:
            colours.append((tuple(cct_to_linear_rgb(light.cct_k[0])), light.cct_k[0]))
        elif light.color_rgb is not None:
            y = float(luminance_nit(light.color_rgb))
            colours.append((tuple(float(c) / y for c in light.color_rgb), None))
        else:
            colours.append((None, None))
    if len(set(colours)) > 1:
        raise ctx.error(("lighting", "groups", gname), "the lights of a group whose colour a level sets must share "
                        "one colour", expected="the same cct_k / color_rgb (or none) on every light of the group")
    return colours[0]


def _weights(ctx, loc, groups: dict) -> dict[str, float]:
    """Group -> share of the level from ``share``, ``stops`` or ``true``."""
    on = {g: c for g, c in groups.items() if c is not False}
    if not on:
        raise ctx.error(loc, "a level needs at least one group that is on", expected="a group with a share > 0")
    shares = {g: (c.share if isinstance(c, LevelGroupConfig) else None) for g, c in on.items()}
    stops = {g: (c.stops if isinstance(c, LevelGroupConfig) else None) for g, c in on.items()}
    if any(v is not None for v in shares.values()):
        if any(v is not None for v in stops.values()):
            raise ctx.error(loc, "a level gives its groups either shares or stops, not both")
        if len(on) > 1 and any(v is None for v in shares.values()):
            missing = [g for g, v in shares.items() if v is None]
            raise ctx.error(loc, "every group of a level with shares needs its share",
                            expected="share: <fraction> for " + ", ".join(missing))
        out = {g: float(1.0 if v is None else v) for g, v in shares.items()}
        total = sum(out.values())
        if abs(total - 1.0) > SHARE_SUM_TOLERANCE:
            raise ctx.error(loc, "the shares of a level's groups must sum to 1",
                            expected=f"1 (within {SHARE_SUM_TOLERANCE})", found=f"{total:g}")
        return {g: v / total for g, v in out.items() if v > 0}
    w = {g: 2.0 ** float(stops[g] or 0.0) for g in on}
    total = sum(w.values())
    return {g: v / total for g, v in w.items()}


def _overrides(ctx, loc, lc, gname: str, cfg) -> tuple[tuple[str, object], ...]:
    if not isinstance(cfg, LevelGroupConfig):
        return ()
    out = []
    types = {light.type for light in lc.groups[gname].lights}
    for field in GEOMETRY_FIELDS:
        value = getattr(cfg, field)
        if value is None:
            continue
        if field == "size_m" and types != {"area"}:
            raise ctx.error(loc + (field,), "size_m at a level applies to groups of area lights only",
                            found=", ".join(sorted(types)))
        if field == "azimuth_deg" and any(light.azimuth_from_camera_deg is not None
                                          for light in lc.groups[gname].lights):
            raise ctx.error(loc + (field,), "this group's azimuth is drawn per view, relative to the camera "
                            "(azimuth_from_camera_deg), so a level cannot set azimuth_deg",
                            expected="no azimuth_deg for this group in lighting.levels", found=str(value))
        if field == "sun_aperture_deg" and types != {"sunsky"}:
            raise ctx.error(loc + (field,), "sun_aperture_deg at a level applies to sunsky groups only",
                            found=", ".join(sorted(types)))
        out.append((field, tuple(value) if isinstance(value, tuple) else float(value)))
    return tuple(out)


def lighting_plan(ctx, recipe: Recipe) -> T.LightingPlan | None:
    """The recipe's lighting plan (None without levels: lights at their absolute strengths);
    recipe errors name the YAML path (``ctx`` is the planner's locating context)."""
    lc = recipe.lighting
    check_light_links(ctx, recipe)
    if lc.levels is None:
        return None
    levels = _ladder_levels(lc)
    names = [lv.name for lv in levels]
    if lc.reference not in names:
        raise ctx.error(("lighting", "reference"), f"reference level `{lc.reference}` is not a level",
                        expected="one of: " + ", ".join(names), found=lc.reference)
    roles = _roles(ctx, lc)
    configs = lc.levels if isinstance(lc.levels, dict) else {}
    per_level = any(isinstance(c, LevelConfig) and c.groups is not None for c in configs.values())
    by_role = [n for n in names if not (isinstance(configs.get(n), LevelConfig) and configs[n].groups is not None)]
    role_set = {r for _, r in roles}
    if by_role and lc.projector_fraction > 0 and "projector" not in role_set:
        raise ctx.error(("lighting", "projector_fraction"), "projector_fraction > 0 but no projector group",
                        expected="a group with role projector, or projector_fraction: 0")
    if by_role and "projector" in role_set and lc.projector_fraction == 0:
        raise ctx.error(("lighting", "projector_fraction"),
                        "a projector group is present but projector_fraction is 0, so it would be scaled to 0 lux",
                        expected="a fraction in (0, 1)")
    lighting = T.LightingPlan(levels=levels, reference=lc.reference, key_to_ambient_stops=lc.key_to_ambient_stops,
                              projector_fraction=lc.projector_fraction, group_roles=tuple(roles),
                              tolerance_ev=recipe.probe.tolerance_ev, ladder=lc.ladder)
    if not per_level:
        return lighting
    return _with_level_lighting(ctx, recipe, lighting, configs)


def _with_level_lighting(ctx, recipe: Recipe, lighting: T.LightingPlan, configs: dict) -> T.LightingPlan:
    lc = recipe.lighting
    roles = dict(lighting.group_roles)
    coloured = set()  # groups whose colour some level sets: rendered white, coloured at mix time
    for name, cfg in configs.items():
        for g, gc in ((cfg.groups or {}).items() if isinstance(cfg, LevelConfig) else ()):
            loc = ("lighting", "levels", name, "groups", g)
            if g not in lc.groups:
                raise ctx.error(loc, f"level {name} names group `{g}`, which the recipe does not have",
                                expected="one of: " + ", ".join(lc.groups), found=g)
            if isinstance(gc, LevelGroupConfig) and gc.cct_k is not None:
                coloured.add(g)
    base_colour = {g: _group_colour(ctx, lc, g) for g in sorted(coloured)}
    if coloured and "spectral" in recipe.render.variant:
        g = sorted(coloured)[0]
        raise ctx.error(("render", "variant"), f"a level sets the colour of group `{g}`, which lightlab applies to "
                        "the RGB renders when it mixes them (exact in RGB variants only)",
                        expected="an RGB variant (llvm_ad_rgb, scalar_rgb, cuda_ad_rgb), or no cct_k in levels",
                        found=recipe.render.variant)
    derived: dict[tuple, str] = {}  # (group, overrides) -> rendered name (the first level that needs it)
    out = []
    for level in lighting.levels:
        cfg = configs.get(level.name)
        loc = ("lighting", "levels", level.name, "groups")
        if isinstance(cfg, LevelConfig) and cfg.groups is not None:
            shares = _weights(ctx, loc, cfg.groups)
            settings = cfg.groups
        else:  # a brightness level inside a condition ladder: the groups by their roles
            shares = {g: s for g, s in group_targets_lux(1.0, lc.key_to_ambient_stops, lc.projector_fraction,
                                                          roles).items() if s > 0}
            settings = {}
        groups = []
        for g, share in shares.items():
            gc = settings.get(g)
            overrides = _overrides(ctx, loc + (g,), lc, g, gc)
            rendered = g if not overrides else derived.setdefault((g, overrides),
                                                                  f"{g}{T.DERIVED_GROUP_SEP}{level.name}")
            cct = gc.cct_k if isinstance(gc, LevelGroupConfig) else None
            gain = None
            if g in coloured:
                gain = tuple(cct_to_linear_rgb(cct)) if cct is not None else base_colour[g][0]
                cct = cct if cct is not None else base_colour[g][1]
            groups.append(T.GroupAtLevel(group=g, rendered=rendered, share=float(share), cct_k=cct, rgb_gain=gain,
                                         overrides=overrides))
        out.append(T.LevelLighting(level.name, tuple(groups)))
    return dataclasses.replace(lighting, level_lighting=tuple(out))


def rendered_groups(lighting: T.LightingPlan | None, recipe_groups) -> dict[str, tuple[str, dict]]:
    """Every group to render, in render order: name -> (recipe group, geometry overrides).
    The recipe's groups that some level uses as they are (all of them in a brightness-only
    sweep or without levels), then the derived groups in the order the levels need them."""
    if lighting is None or not lighting.level_lighting:
        return {g: (g, {}) for g in recipe_groups}
    used = {ga.rendered: (ga.group, dict(ga.overrides)) for ll in lighting.level_lighting for ga in ll.groups}
    out = {g: (g, {}) for g in recipe_groups if g in used}
    out.update({r: v for r, v in used.items() if r not in out})
    return out


def white_groups(lighting: T.LightingPlan | None) -> set[str]:
    """Recipe groups rendered white because a level gives them their colour at mix time."""
    if lighting is None:
        return set()
    return {ga.group for ll in lighting.level_lighting for ga in ll.groups if ga.rgb_gain is not None}


def scene_light_configs(recipe: Recipe, lighting: T.LightingPlan | None):
    """The lights to draw for one scene, in draw order: (rendered group, recipe group, light
    index, light config with the level's geometry, emit, white). Every recipe light is drawn
    whether or not a level uses it (``emit`` False: not rendered), so each light's draws do
    not depend on the levels; derived groups (``sun@L5``) come after, drawn from the same
    per-scene stream, so every level of a scene sees the same placements. ``white``: the
    group is rendered white and coloured when mixed."""
    groups = recipe.lighting.groups
    rendered = rendered_groups(lighting, groups)
    white = white_groups(lighting)
    out = []
    for gname, group in groups.items():
        for i, lc in enumerate(group.lights):
            out.append((gname, gname, i, lc, gname in rendered, gname in white))
    for rname, (gname, overrides) in rendered.items():
        if rname == gname:
            continue
        for i, lc in enumerate(groups[gname].lights):
            out.append((rname, gname, i, lc.model_copy(update=overrides), True, gname in white))
    return out


def probe_weights(lighting: T.LightingPlan, groups) -> dict[str, float]:
    """Each rendered group's weight for the probe's error budget: its largest share over the
    levels (the estimated error of every level is then at most the budgeted one, since each
    level's variance is sum_g share_g^2 var_g)."""
    if not lighting.level_lighting:
        return group_targets_lux(1.0, lighting.key_to_ambient_stops, lighting.projector_fraction,
                                 {g: lighting.role_of(g) for g in groups})
    out = {g: 0.0 for g in groups}
    for ll in lighting.level_lighting:
        for ga in ll.groups:
            if ga.rendered in out:
                out[ga.rendered] = max(out[ga.rendered], ga.share)
    return out


def ladder_record(lighting: T.LightingPlan | None) -> dict | None:
    """The ``ladder`` entry of ``lightlab_info.json``: the shipped ladder's name (None for a
    recipe's own levels), every level's lux (at the objects), condition in words and groups
    (share of the lux, CCT in K, the level's geometry changes, the render it mixes), and the
    groups rendered once per view (the sweep's cost in renders)."""
    if lighting is None:
        return None
    levels = []
    for lv in lighting.levels:
        ll = lighting.lighting_of(lv.name)
        entry = {"id": lv.name, "lux": lv.illuminance_lux, "description": lv.description}
        if ll is not None:
            entry["groups"] = {ga.group: {"share": round(ga.share, 6), "cct_k": ga.cct_k, "rendered": ga.rendered,
                                          **({"geometry": {k: v for k, v in ga.overrides}} if ga.overrides else {})}
                               for ga in ll.groups}
        else:
            entry["groups"] = {g: {"role": r} for g, r in lighting.group_roles}
        levels.append(entry)
    used = [g for g, _ in lighting.group_roles] if not lighting.level_lighting else \
        list(dict.fromkeys(ga.rendered for ll in lighting.level_lighting for ga in ll.groups))
    return {"name": lighting.ladder, "brightness_only": not lighting.level_lighting, "levels": levels,
            "rendered_groups": used}
