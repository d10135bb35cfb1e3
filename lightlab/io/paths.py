"""Which files a recipe may name: the rule behind ``--allow-external-paths``.

A recipe (or study) file names meshes, envmaps, patterns and dataset recipes by path. Relative
paths are relative to the recipe's folder. Unless the user passes ``--allow-external-paths``, the
path must resolve (links followed) inside the recipe's folder or one of the given trusted roots
(lightlab's built-in ``scenes/``), so a recipe from elsewhere cannot make lightlab read, render or
copy arbitrary files of the user's (``../../etc/passwd`` as a projector pattern).
"""

from __future__ import annotations

from pathlib import Path


class ExternalPathError(ValueError):
    """A recipe path resolves outside the folders it may read; ``expected`` says which."""

    def __init__(self, value: str, resolved: Path, allowed: tuple[Path, ...]):
        self.value, self.resolved, self.allowed = value, resolved, allowed
        self.expected = ("a path inside " + " or ".join(str(a) for a in allowed)
                         + " (or pass --allow-external-paths to read files elsewhere)")
        super().__init__(f"{value} resolves to {resolved}, outside {', '.join(map(str, allowed))}")


def resolve_recipe_file(base_dir: Path, value: str, trusted_roots: tuple[Path, ...] = (),
                        allow_external: bool = False) -> Path:
    """``value`` resolved against ``base_dir`` (the recipe's folder). Raises
    :class:`ExternalPathError` when it leaves ``base_dir`` and every ``trusted_roots`` folder and
    ``allow_external`` is False. Existence is not checked here."""
    path = Path(value).expanduser()
    if not path.is_absolute():
        path = Path(base_dir) / path
    if allow_external:
        return path
    allowed = tuple(Path(r).resolve() for r in (base_dir, *trusted_roots))
    real = path.resolve()
    if not any(real.is_relative_to(root) for root in allowed):
        raise ExternalPathError(value, real, allowed)
    return path
