"""The package map of README's design section, checked from the source: every package imports
only its own floor's modules and lower floors, and no function body imports (except in the
CLI modules, which keep ``--help`` fast)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / "lightlab"

# Lowest first. A package may import packages of lower floors only (and itself).
FLOORS = [
    {"errors", "types", "lights", "io", "version"},  # ground floor: no lightlab imports but these
    {"recipe"},
    {"lighting"},
    {"assets"},
    {"plan"},
    {"camera", "rendering", "bop"},
    {"pipeline", "eval"},
    {"models", "viz"},
    {"testing", "cli", "api"},  # api: the Python face of what cli does
    {"lightlab", "__main__"},  # lightlab/__init__.py: the package's face, loads the API on first use
]
FLOOR_OF = {pkg: i for i, floor in enumerate(FLOORS) for pkg in floor}
# Function-body imports allowed, each with a one-line comment saying what it keeps out: CLI modules
# (fast --help) and the package's __getattr__, which
# loads the Python API on first use so that `import lightlab` needs neither Mitsuba nor torch;
# rendering/denoise.py loads the optional pyoidn only when a recipe asks for OIDN (pyoidn imports
# torch whenever torch is installed: ~2 s and hundreds of MB in every render process otherwise);
# eval/vsd.py loads the model renderer (Mitsuba) only when VSD is asked for, so the evaluator and
# its metric code stay usable and testable without Mitsuba; pipeline/cluster.py loads Ray (the
# optional extra lightlab[ray]) only when a render or study is given --ray / ray=.
BODY_IMPORTS_ALLOWED = {"__main__.py", "cli.py", "bop/cli.py", "eval/cli.py", "models/cli.py", "viz/cli.py", "__init__.py",
                        "rendering/denoise.py", "eval/vsd.py", "pipeline/cluster.py",
                        "lighting/nir.py"}
# lightlab/<name>.py and lightlab/<name>/: `from lightlab import <name>` imports that module
SUBMODULES = {p.stem for p in PACKAGE_ROOT.glob("*.py")} | {p.name for p in PACKAGE_ROOT.iterdir() if p.is_dir()}


def _package(rel: Path) -> str:
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem if rel.stem != "__init__" else "lightlab"


def _imported_packages(tree: ast.AST) -> set[str]:
    out = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from lightlab import types` imports the submodule; `from lightlab import X` of anything
            # else (a name of lightlab/__init__.py) imports the package's face
            names = [f"lightlab.{a.name}" if a.name in SUBMODULES else "lightlab" for a in node.names] \
                if node.module == "lightlab" else [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "lightlab":
                out.add(parts[1] if len(parts) > 1 else "lightlab")
    return out


def _sources():
    return sorted(PACKAGE_ROOT.rglob("*.py"))


def test_every_package_has_a_floor():
    packages = {_package(p.relative_to(PACKAGE_ROOT)) for p in _sources()}
    assert packages <= set(FLOOR_OF), sorted(packages - set(FLOOR_OF))


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(PACKAGE_ROOT)))
def test_no_import_runs_back_up(path: Path):
    rel = path.relative_to(PACKAGE_ROOT)
    own = _package(rel)
    for target in _imported_packages(ast.parse(path.read_text())):
        if target == own or target not in FLOOR_OF:
            continue
        assert FLOOR_OF[target] < FLOOR_OF[own] or (FLOOR_OF[target] == 0 and FLOOR_OF[own] == 0), \
            f"lightlab/{rel} ({own}, floor {FLOOR_OF[own]}) imports {target} (floor {FLOOR_OF[target]})"


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(PACKAGE_ROOT)))
def test_no_function_body_imports(path: Path):
    rel = path.relative_to(PACKAGE_ROOT).as_posix()
    if rel in BODY_IMPORTS_ALLOWED:
        return
    tree = ast.parse(path.read_text())
    found = []
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            found += [f"line {n.lineno}" for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert not found, f"lightlab/{rel}: function-body imports at {', '.join(found)}"


@pytest.mark.parametrize("rel", ["__init__.py", "rendering/denoise.py", "eval/vsd.py", "pipeline/cluster.py",
                                 "lighting/nir.py"])
def test_each_allowed_body_import_says_what_it_keeps_out(rel: str):
    """Outside the CLI modules a function-body import is there only to keep a heavy dependency
    (Mitsuba, torch, Ray, pyoidn) out of `import lightlab`, with a one-line comment saying so."""
    path = PACKAGE_ROOT / rel
    lines = path.read_text().splitlines()
    tree = ast.parse(path.read_text())
    body = [n for fn in ast.walk(tree) if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef))
            for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert body, f"lightlab/{rel} no longer imports in a function body: drop it from BODY_IMPORTS_ALLOWED"
    for n in body:
        line = lines[n.lineno - 1]
        assert "#" in line and len(line.split("#", 1)[1].strip()) > 10, f"lightlab/{rel}:{n.lineno}: {line.strip()}"
