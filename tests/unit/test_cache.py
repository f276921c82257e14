"""The compile cache is keyed on the package's sources (tubefly/_cache.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from tubefly._cache import PACKAGE_ROOT, cache_dir, sources_hash


def test_the_hash_follows_every_source_and_nothing_else(tmp_path: Path) -> None:
    tree = tmp_path / "pkg"
    (tree / "sub").mkdir(parents=True)
    (tree / "a.py").write_text("X = 1\n")
    (tree / "sub" / "b.py").write_text("def f():\n    return 2\n")
    first = sources_hash(tree)
    copy = tmp_path / "copy"
    shutil.copytree(tree, copy)
    assert sources_hash(copy) == first  # the same sources elsewhere: the same cache
    (tree / "notes.txt").write_text("not a source")
    assert sources_hash(tree) == first
    (tree / "sub" / "b.py").write_text("def f():\n    return 3\n")  # a kernel another calls
    assert sources_hash(tree) != first
    (tree / "sub" / "b.py").write_text("def f():\n    return 2\n")
    (tree / "sub" / "b.py").rename(tree / "b.py")  # the same text under another name
    assert sources_hash(tree) != first


def test_the_cache_folder_is_named_by_the_hash_once(tmp_path: Path) -> None:
    name = f"tubefly-{sources_hash()[:16]}"
    assert cache_dir(environ={"NUMBA_CACHE_DIR": str(tmp_path)}) == tmp_path / name
    # a child of a configured process keeps its parent's folder, not a folder inside it
    assert cache_dir(environ={"NUMBA_CACHE_DIR": str(tmp_path / name)}) == tmp_path / name
    got = cache_dir(environ={"XDG_CACHE_HOME": str(tmp_path)})
    assert got == tmp_path / "tubefly" / "numba" / name


def test_a_process_compiles_into_its_versions_folder(tmp_path: Path) -> None:
    """A kernel called in a fresh process is cached under <NUMBA_CACHE_DIR>/tubefly-<hash>,
    whether numba was imported before tubefly or not."""
    code = (
        "import numba, numpy as np\n"
        "from tubefly.planning.guide import rasterize_blocked\n"
        "rasterize_blocked(np.zeros((1, 2)), 0.0, 0.0, 0.5, 4, 4, 0.3)\n"
        "print(numba.config.CACHE_DIR)\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    folder = tmp_path / f"tubefly-{sources_hash(PACKAGE_ROOT)[:16]}"
    assert Path(out.stdout.strip()) == folder
    assert any(folder.rglob("guide.rasterize_blocked*.nbi"))
    assert not any(p for p in tmp_path.iterdir() if p != folder)
