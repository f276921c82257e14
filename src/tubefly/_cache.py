"""numba's compile cache: one folder per version of tubefly's sources.

numba checks a cached kernel against its own source file only (that file's modification
time and size). A kernel compiled with another file's kernel or constant inlined is
served stale after that other file changes: a world-2 flight in a development tree flew
differently until the caches were deleted. So tubefly's kernels are cached under a folder
named by a hash of all the package's sources (:func:`cache_dir`): any change to any
source compiles afresh, and identical sources share one cache across processes,
worktrees and installs. The base folder is ``NUMBA_CACHE_DIR`` if set, else the user's
cache folder (``$XDG_CACHE_HOME`` or ``~/.cache``) under ``tubefly/numba``; old versions'
folders are left for the user to delete.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import tempfile
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent


def sources_hash(root: Path = PACKAGE_ROOT) -> str:
    """SHA-256 (hex) of the Python sources under ``root``.

    Each ``.py`` file's path relative to ``root`` and its bytes, in sorted order
    (``__pycache__`` skipped).
    """
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


@functools.cache
def package_hash() -> str:
    """:func:`sources_hash` of the tubefly package, computed once a process.

    Also the sources' part of a sweep's flight key (:mod:`tubefly.experiments.sweeps.keys`).
    """
    return sources_hash(PACKAGE_ROOT)


def cache_dir(environ: dict[str, str] | None = None) -> Path:
    """The folder numba caches tubefly's kernels in: ``<base>/tubefly-<sources hash>``.

    A ``NUMBA_CACHE_DIR`` that already names this version's folder (a child process of
    a configured one) is kept as it is.
    """
    env = os.environ if environ is None else environ
    name = f"tubefly-{package_hash()[:16]}"
    given = env.get("NUMBA_CACHE_DIR")
    if given:
        base = Path(given)
        return base if base.name == name else base / name
    xdg = env.get("XDG_CACHE_HOME")
    user = Path(xdg) if xdg else Path.home() / ".cache"
    return user / "tubefly" / "numba" / name


def configure() -> Path:
    """Point numba's cache at :func:`cache_dir`, and return that folder.

    The folder is made if missing; if it cannot be, one under the system's temporary
    folder is used.
    """
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        folder = Path(tempfile.gettempdir()) / "tubefly-numba" / folder.name
        folder.mkdir(parents=True, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    numba = sys.modules.get("numba")
    if numba is not None:  # imported before tubefly: its config has read the environment
        numba.config.CACHE_DIR = str(folder)
    return folder
