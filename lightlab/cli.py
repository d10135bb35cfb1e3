"""The ``lightlab`` command line.

Every user error is a :class:`~lightlab.errors.LightlabError`: it is printed
without a traceback and the process exits with code 2.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import json
import re
import sys
import warnings

import yaml

from lightlab.version import __version__
from lightlab.errors import USER_ERROR_EXIT_CODE, LightlabError
# no Ray import here: only a --ray run loads Ray (lightlab.pipeline.cluster)
from lightlab.io.argtypes import int_in_range, positive_int
from lightlab.io.interrupt import INTERRUPT_EXIT_CODE, interrupt_requested, report_interrupt, sticky_interrupts
from lightlab.pipeline.cluster import add_ray_arguments, ray_address, ray_executor

# file-system failures the user can fix; they exit 2 with the file named, not a traceback
_USER_FIXABLE_ERRNOS = {
    errno.ENOSPC: "free disk space", errno.EDQUOT: "disk quota left", errno.EROFS: "a writable output folder",
    errno.EACCES: "permission to read/write the path", errno.EPERM: "permission to read/write the path",
    errno.ENOTDIR: "a folder where a folder is expected", errno.EISDIR: "a file where a file is expected",
    errno.EEXIST: "a path that is not already a file", errno.ENAMETOOLONG: "a shorter path",
}


# sub-commands contributed by the stage packages: module with register(subparsers)
_PLUGIN_MODULES = ("lightlab.bop.cli", "lightlab.viz.cli", "lightlab.eval.cli", "lightlab.models.cli")


def _overrides(args) -> dict:
    out = {}
    if getattr(args, "spp", None) is not None:
        out["render.spp"] = args.spp
    if getattr(args, "variant", None) is not None:
        out["render.variant"] = args.variant
    for item in getattr(args, "set", None) or []:
        if "=" not in item:
            raise LightlabError("--set needs KEY=VALUE (e.g. camera.width=320)", where="--set",
                                expected="KEY=VALUE", found=item)
        key, value = item.split("=", 1)
        if not _SET_KEY.fullmatch(key):
            raise LightlabError("--set KEY must be a dotted recipe path", where=f"--set {key}",
                                expected="names of letters, digits and _ joined by dots (e.g. camera.width)",
                                found=repr(key))
        try:
            out[key] = yaml.safe_load(value)  # safe: python tags are refused, not run
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            at = f" at column {mark.column + 1}" if mark is not None else ""
            raise LightlabError("--set value is not valid YAML", where=f"--set {key}",
                                expected="a YAML scalar, list or mapping (plain YAML: no !!python tags, no aliases "
                                         "without anchors, closed [ ] and { })",
                                found=f"{value!r}: {getattr(exc, 'problem', None) or str(exc).splitlines()[0]}{at}"
                                ) from None
    return out


_SET_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*")


def _refuse_nul_bytes(args) -> None:
    """A NUL byte cannot be in a path or a name: refuse it naming the option (exit 2)."""
    for name, value in vars(args).items():
        for v in value if isinstance(value, (list, tuple)) else [value]:
            if isinstance(v, str) and "\x00" in v:
                raise LightlabError("a value holds a NUL byte, which no path or name may contain",
                                    where=f"--{name.replace('_', '-')}", expected="text without NUL bytes",
                                    found=repr(v)[:80])


def allow_external_paths_flag(p) -> None:
    """The one flag that lets a recipe read files outside its folder and lightlab's scenes/."""
    p.add_argument("--allow-external-paths", action="store_true",
                   help="let the recipe read meshes, envmaps and patterns outside its own folder and lightlab's "
                        "scenes/ (off by default, so a recipe from elsewhere cannot read arbitrary files)")


def cmd_render(args) -> int:
    from lightlab.pipeline.estimate import CALIBRATE_ABOVE_PIXEL_SAMPLES, estimate_plan, over_limits, pixel_samples
    from lightlab.pipeline.run import Shard, render_plan
    from lightlab.pipeline.summary import print_summary
    from lightlab.plan.build import plan_from_file
    from lightlab.rendering.variants import resolve_variant

    if args.ray is not None and args.workers > 1:
        raise LightlabError("--workers and --ray exclude each other (Ray schedules the scenes on its nodes)",
                            expected="--ray-cpus N for the CPUs (render threads) of each scene", found="--workers")
    plan = plan_from_file(args.recipe, _overrides(args), args.allow_external_paths)
    shard = Shard.parse(args.shard) if args.shard else None
    if not args.yes:
        # the cost model (this machine's cached calibration, else built-in constants) prices the run
        big = pixel_samples(plan) > CALIBRATE_ABOVE_PIXEL_SAMPLES
        variant = resolve_variant(plan.render.variant, recipe_file=plan.recipe_path).variant if big else None
        est = estimate_plan(plan, variant)
        if shard is not None:
            est.render_s = (est.render_s or 0.0) / shard.count
        if args.ray is not None:
            # a cluster's size is unknown before it is joined: only the per-unit memory is checked
            est.render_s = None
        reasons = over_limits(est, args.workers if args.ray is None else 1)
        if reasons:
            raise LightlabError(f"{args.recipe}: this run is beyond what lightlab starts unasked: " + "; ".join(reasons),
                                expected="a smaller plan, or --yes to start it anyway")
    ray_exec = None
    if args.ray is not None:
        ray_exec = ray_executor(ray_address(args.ray)[1], args.ray_cpus)
    try:
        summary = render_plan(plan, args.out, workers=args.workers, shard=shard, limit=args.limit,
                              overwrite=args.overwrite, progress=not args.quiet, executor=ray_exec,
                              check_root=ray_exec.check_root if ray_exec else None)
    finally:
        if ray_exec is not None:
            ray_exec.shutdown()
    if args.quiet:  # one line for scripts and logs instead of the table
        state = "finalised" if summary.finalized else f"{summary.remaining_units} scenes left for other shards"
        print(f"{summary.root}: {summary.images} images in {summary.wall_s:.1f} s ({state})")
    else:
        print_summary(plan, summary)
    return 0


def cmd_merge(args) -> int:
    from lightlab.pipeline.merge import check_out_apart, merge_datasets
    from lightlab.plan.build import plan_from_file
    from lightlab.rendering.variants import resolve_variant

    check_out_apart(args.sources, args.out)  # before planning: a refusal needs no recipe work
    plan = plan_from_file(args.recipe, _overrides(args), args.allow_external_paths)
    root = merge_datasets(args.sources, args.out, plan, resolve_variant(plan.render.variant, recipe_file=plan.recipe_path).variant)
    print(f"merged {len(args.sources)} shard folders into {root}")
    return 0


def is_study_mapping(raw: dict) -> bool:
    """Study YAMLs live beside dataset recipes; they are the ones with ``variants``."""
    return "variants" in raw


def cmd_check(args) -> int:
    from lightlab.plan.build import plan_from_file
    from lightlab.recipe.load import read_recipe_text
    from lightlab.rendering.variants import resolve_variant

    raw, _ = read_recipe_text(args.recipe)
    if is_study_mapping(raw):
        return _check_study(args)
    from lightlab.pipeline.estimate import describe, estimate_plan

    plan = plan_from_file(args.recipe, _overrides(args), args.allow_external_paths)
    n_img = sum(u.n_views for u in plan.units)
    levels = len(plan.lighting.levels) if plan.lighting else 1
    conditions = len(plan.camera_conditions())
    choice = resolve_variant(plan.render.variant, recipe_file=plan.recipe_path)
    print(f"{args.recipe}: valid. {len(plan.units)} scenes, {n_img} views x {levels} levels"
          + (f" x {conditions} camera conditions" if conditions > 1 else "")
          + f", {len(plan.models)} objects, {plan.width}x{plan.height} at {plan.render.spp} spp, "
          f"variant {choice.variant} ({choice.reason})")
    est = estimate_plan(plan, None if args.no_calibration else choice.variant, calibrate=args.calibrate)
    for line in describe(est):
        print("  " + line)
    return 0


def _check_study(args) -> int:
    """``check`` of a study YAML: the study schema, then its dataset recipe's plan."""
    from pathlib import Path

    from lightlab.models.study import load_study, stress_render_overrides
    from lightlab.plan.build import plan_from_file

    spec = load_study(args.recipe)
    units = len(spec.variants) * len(spec.seeds)
    line = f"{args.recipe}: valid study. {len(spec.variants)} variants x {len(spec.seeds)} seeds = {units} units"
    if spec.dataset.recipe:
        dataset_recipe = Path(args.recipe).parent / spec.dataset.recipe
        plan = plan_from_file(dataset_recipe, dict(spec.dataset.overrides or {}, **_overrides(args)),
                              args.allow_external_paths)
        n_img = sum(u.n_views for u in plan.units)
        line += (f"; dataset {spec.dataset.recipe}: valid, {len(plan.units)} scenes, {n_img} views x "
                 f"{len(plan.lighting.levels) if plan.lighting else 1} levels")
    else:
        line += f"; dataset folder {spec.dataset.dir}"
    print(line)
    for cond in spec.stress:  # each stress condition's overrides must make a valid plan too
        recipe = Path(args.recipe).parent / spec.dataset.recipe
        overrides = stress_render_overrides(recipe, spec.dataset.overrides, cond.overrides)
        plan = plan_from_file(recipe, dict(overrides, **_overrides(args)), args.allow_external_paths)
        print(f"  stress condition {cond.name} ({', '.join(f'{k}: {v}' for k, v in cond.overrides.items())}): valid, "
              f"{len(plan.units)} scenes, {sum(u.n_views for u in plan.units)} views (test splits; training "
              "splits cut to one image)")
    return 0


def cmd_schema(args) -> int:
    from lightlab.recipe.reference import recipe_reference_markdown
    from lightlab.recipe.schema import Recipe

    if args.markdown:
        print(recipe_reference_markdown())
        return 0
    schema = Recipe.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "lightlab recipe"
    print(json.dumps(schema, indent=2))
    return 0


def cmd_preview(args) -> int:
    from lightlab.viz.preview import preview

    out = preview(args.recipe, args.out, views=args.views, spp=args.spp, width=args.width,
                  overrides=_overrides(argparse.Namespace(spp=None, variant=args.variant, set=args.set)),
                  allow_external_paths=args.allow_external_paths)
    print(f"wrote {out} and {out.with_suffix('.pdf').name}")
    return 0


def cmd_objects(args) -> int:
    from lightlab.assets.envmaps import builtin_envmap_names
    from lightlab.assets.library import builtin_object_entry, builtin_object_names
    from lightlab.assets.materials import material_preset_names
    from lightlab.recipe.ladders import LADDERS, ladder_yaml

    if getattr(args, "ladder", None):
        if args.ladder not in LADDERS:
            print(f"lightlab objects: error: unknown ladder {args.ladder!r}\n    expected: one of "
                  + ", ".join(LADDERS) + f"\n    found:    {args.ladder}", file=sys.stderr)
            return 2
        print(ladder_yaml(args.ladder), end="")
        return 0
    names = builtin_object_names()
    print("objects:   " + ", ".join(names))
    print("parts (PART: default material; a recipe sets them with objects[].materials: {PART: MATERIAL}):")
    width = max(len(n) for n in names)
    for name in names:
        parts = builtin_object_entry(name)["parts"]
        print(f"  {name:<{width}}  " + ", ".join(f"{p['name']}: {p.get('material', '-')}" for p in parts))
    print("materials: " + ", ".join(material_preset_names()))
    print("envmaps:   " + ", ".join(builtin_envmap_names()))
    print("patterns:  stripes, dots, checker, uniform")
    print("ladders:   " + ", ".join(LADDERS) + "  (lighting.ladder; --ladder NAME prints one as YAML)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lightlab", description="Physically-based BOP datasets and illumination stress tests "
                                     "for 6D pose estimation.")
    parser.add_argument("--version", action="version", version=f"lightlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def common_overrides(p):
        p.add_argument("--spp", type=positive_int, help="samples per pixel (overrides render.spp)")
        p.add_argument("--variant", help="Mitsuba variant: auto, llvm_ad_rgb, scalar_rgb, cuda_ad_rgb, ...")
        p.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override any recipe value by its dotted path, e.g. camera.width=320 (repeatable)")
        allow_external_paths_flag(p)

    p = sub.add_parser("render", help="render a recipe into a BOP dataset (resumable)")
    p.add_argument("recipe", help="recipe YAML")
    p.add_argument("--out", required=True, help="dataset root folder")
    common_overrides(p)
    p.add_argument("--limit", type=positive_int, help="render at most N scenes per split (N >= 1)")
    p.add_argument("--workers", type=positive_int, default=1, help="parallel render processes on this machine")
    p.add_argument("--shard", help="render part i of n (e.g. 0/4); merge with `lightlab merge`")
    add_ray_arguments(p, "each scene", "CPUs each scene task reserves on its node, = its render threads")
    p.add_argument("--overwrite", action="store_true", help="replace a dataset from a different recipe")
    p.add_argument("--quiet", action="store_true", help="no progress bar, and a one-line summary instead of the table")
    p.add_argument("--yes", action="store_true",
                   help="start even when the estimate (time > 24 h, or memory > 80 %% of RAM) says it is huge; "
                        "also skips that estimate")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("merge", help="merge shard folders (rendered with --shard) into one dataset")
    p.add_argument("recipe")
    p.add_argument("sources", nargs="+", help="shard dataset folders")
    p.add_argument("--out", required=True)
    common_overrides(p)
    p.set_defaults(func=cmd_merge)

    p = sub.add_parser("check", help="validate a recipe (or a study YAML and its dataset recipe), plan it, and "
                                     "estimate its cost (time, disk, memory) and obvious mistakes")
    p.add_argument("recipe")
    common_overrides(p)
    p.add_argument("--calibrate", action="store_true",
                   help="render a small calibration view: a measured time and disk estimate and the clipped / "
                        "black share of every level (slower: seconds to a minute); cached for later checks")
    p.add_argument("--no-calibration", action="store_true",
                   help="no time or disk estimate at all (by default they come from a model of cost, without "
                        "rendering)")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("preview", help="low-spp look at the sweep: light levels as rows, camera conditions "
                                            "(grouped by view) as columns; PNG and PDF")
    p.add_argument("recipe", help="recipe YAML")
    p.add_argument("--out", default=None, metavar="PNG", help="PNG path (default: out/<recipe stem>-preview.png; the PDF goes beside it)")
    p.add_argument("--views", type=int_in_range(1, 64), default=3,
                   help="views of the first scene, side by side (default 3, at most 64)")
    p.add_argument("--spp", type=int_in_range(1, 4096), default=8,
                   help="samples per pixel of the preview, 1 .. 4096 (default 8)")
    p.add_argument("--width", type=int_in_range(1, 8192), default=256,
                   help="tile width in px, 1 .. 8192; height keeps the aspect (default 256)")
    p.add_argument("--variant", default=None, help="Mitsuba variant (default: the recipe's render.variant)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override any recipe value by its dotted path (repeatable)")
    allow_external_paths_flag(p)
    p.set_defaults(func=cmd_preview)

    p = sub.add_parser("schema", help="print the JSON Schema of recipes (for editors), or --markdown a readable "
                                      "reference of every key with its unit, default and bounds")
    p.add_argument("--markdown", action="store_true", help="a Markdown reference instead of JSON Schema")
    p.set_defaults(func=cmd_schema)

    p = sub.add_parser("objects", help="list built-in objects, materials, envmaps, patterns and light ladders")
    p.add_argument("--ladder", metavar="NAME", help="print shipped ladder NAME as a recipe's lighting block")
    p.set_defaults(func=cmd_objects)

    for mod_name in _PLUGIN_MODULES:
        try:
            mod = importlib.import_module(mod_name)
        except ImportError as exc:  # torch missing for the models, say
            q = sub.add_parser(mod_name.split(".")[1], help=f"(unavailable: {exc})")
            q.set_defaults(func=lambda a, e=exc: _unavailable(e))
            continue
        mod.register(sub)
    return parser


def _unavailable(exc: Exception) -> int:
    raise LightlabError(f"this command needs an optional dependency: {exc}",
                        expected="pip install 'lightlab[eval]' (torch==2.13.0)")


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` or any exception it was raised from or during is a KeyboardInterrupt."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    """Run one ``lightlab`` command; its exit code (0, 1 for findings, 2 for bad input, 130 for Ctrl-C)."""
    try:
        with sticky_interrupts():
            parser = build_parser()
            args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("lightlab: interrupted while starting; nothing was written", file=sys.stderr, flush=True)
        return INTERRUPT_EXIT_CODE
    if not getattr(args, "command", None):
        parser.print_help()
        return USER_ERROR_EXIT_CODE
    warnings.simplefilter("default")

    def interrupted() -> int:
        return report_interrupt(args.command, list(sys.argv[1:] if argv is None else argv), getattr(args, "out", None))

    try:
        with sticky_interrupts():
            _refuse_nul_bytes(args)
            code = int(args.func(args) or 0)
        # a Ctrl-C that a library swallowed (the command then ran on) is still reported
        return interrupted() if interrupt_requested() else code
    except LightlabError as exc:
        if interrupt_requested() or _caused_by_interrupt(exc):  # e.g. "Mitsuba could not build" from a Ctrl-C
            return interrupted()
        print(f"lightlab {args.command}: error: {exc.format()}", file=sys.stderr)
        return USER_ERROR_EXIT_CODE
    except KeyboardInterrupt:
        return interrupted()
    except RuntimeError as exc:
        if not (interrupt_requested() or _caused_by_interrupt(exc)):
            raise
        # drjit re-raises a Ctrl-C inside mi.render as a RuntimeError caused by the KeyboardInterrupt
        return interrupted()
    except OSError as exc:
        if interrupt_requested():  # e.g. a pipe to a worker that the interrupt stopped
            return interrupted()
        if exc.errno not in _USER_FIXABLE_ERRNOS:
            raise
        # every file is written under a temporary name and renamed, so what is on disk stays whole
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"lightlab {args.command}: error: {exc.strerror or exc}{where}\n"
              f"    expected: {_USER_FIXABLE_ERRNOS[exc.errno]}; nothing half-written was left; "
              "run the same command again to resume", file=sys.stderr)
        return USER_ERROR_EXIT_CODE
    except Exception:
        if interrupt_requested():  # any other failure on the way out of an interrupted command
            return interrupted()
        raise


if __name__ == "__main__":
    sys.exit(main())
