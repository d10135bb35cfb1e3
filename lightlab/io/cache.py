"""Where lightlab keeps files it can rebuild (builtin patterns, compiled kernels, variant probes).

One folder per user: ``$LIGHTLAB_CACHE`` if set, else ``$XDG_CACHE_HOME/lightlab``, else
``~/.cache/lightlab``. It is never a shared folder such as ``/tmp``: a compiled kernel is loaded
into the process, so a file another user could plant or replace there would run as this user.
:func:`private_cache_dir` creates the folders with mode 0700 and refuses any that another user
owns or may write; :func:`check_private_file` does the same for a file before it is used.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from lightlab.errors import LightlabError

CACHE_ENV = "LIGHTLAB_CACHE"


class UnsafeCacheError(LightlabError):
    """A cache folder or file is owned by another user, writable by others, or not a plain entry."""


def cache_root() -> Path:
    """The user's lightlab cache folder (not created here)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "lightlab"


def cache_dir(kind: str) -> Path:
    """``<cache root>/<kind>`` (not created or checked here; see :func:`private_cache_dir`)."""
    return cache_root() / kind


def _check_entry(path: Path, want_dir: bool, st: os.stat_result) -> None:
    what = "folder" if want_dir else "file"
    if want_dir and not stat.S_ISDIR(st.st_mode) or not want_dir and not stat.S_ISREG(st.st_mode):
        raise UnsafeCacheError(f"cache {what} is not a plain {what}", file=str(path),
                               expected=f"a {what} (not a link or device)", found=stat.filemode(st.st_mode))
    if st.st_uid != os.geteuid():
        raise UnsafeCacheError(f"cache {what} belongs to another user", file=str(path),
                               expected=f"owner uid {os.geteuid()} (set ${CACHE_ENV} to a folder of your own)",
                               found=f"owner uid {st.st_uid}")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise UnsafeCacheError(f"cache {what} may be written by other users", file=str(path),
                               expected="no group/other write permission (chmod go-w, or remove it)",
                               found=stat.filemode(st.st_mode))


def private_cache_dir(kind: str) -> Path:
    """``<cache root>/<kind>``, created with mode 0700 where missing; raises
    :class:`UnsafeCacheError` when the root or the folder is owned by another user, writable
    by group or others, or (the kind folder) a symbolic link."""
    root = cache_root()
    root.mkdir(mode=0o700, parents=True, exist_ok=True)
    # the root may be a link the user chose ($LIGHTLAB_CACHE); what it points at is checked
    _check_entry(root, True, root.stat())
    folder = root / kind
    try:
        folder.mkdir(mode=0o700)
    except FileExistsError:
        pass
    _check_entry(folder, True, folder.lstat())
    return folder


def check_private_file(path: Path) -> None:
    """Raise :class:`UnsafeCacheError` unless ``path`` is a regular file (not a link) owned by
    this user and not writable by group or others."""
    _check_entry(path, False, path.lstat())
