"""numba's cache folder follows the kernels' sources (shared_control._numba_cache)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

from shared_control import _numba_cache as NC

PACKAGE = Path(NC.__file__).resolve().parent


def test_every_module_that_compiles_kernels_is_in_the_digest():
    compiling = {p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py")
                 if p.name != "_numba_cache.py" and re.search(r"@njit|njit\(|@jit\b|@vectorize", p.read_text())}
    assert compiling and compiling <= set(NC.KERNEL_MODULES)


def test_the_digest_covers_the_modules_kernels_import_constants_from():
    mods = NC.digest_modules()
    assert set(NC.KERNEL_MODULES) <= set(mods)
    assert {"estimation/sources.py", "uncertainty/se3.py"} <= set(mods)  # layouts and thresholds compiled in
    assert "trial/loop.py" not in mods and "study/runner.py" not in mods  # callers from Python are not


def test_a_change_to_any_kernel_module_changes_the_digest(tmp_path):
    copy = tmp_path / "shared_control"
    for rel in NC.digest_modules():
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(PACKAGE / rel, copy / rel)
    d0 = NC.kernel_digest(copy)
    assert d0 == NC.kernel_digest(PACKAGE)
    # a callee's module, a caller's module, a module of constants
    for rel in ("sim/_kernels.py", "teleop/_kernels.py", "estimation/sources.py"):
        p = copy / rel
        text = p.read_text()
        p.write_text(text + "\n# edited\n")
        assert NC.kernel_digest(copy) != d0
        p.write_text(text)
    assert NC.kernel_digest(copy) == d0


def _child_env(tmp_path, **extra):
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", NC._MARK)}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    env.update(extra)
    return env


def _configured(env) -> str:
    code = "import shared_control, numba; print(numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=PACKAGE.parent)
    return out.stdout.strip()


def test_numba_caches_in_a_folder_named_by_the_digest(tmp_path):
    got = _configured(_child_env(tmp_path))
    assert got == str(tmp_path / "xdg" / "shared-control" / "numba" / NC.kernel_digest())
    # a user's NUMBA_CACHE_DIR is the base; a child process keeps its parent's folder
    base = tmp_path / "mine"
    got = _configured(_child_env(tmp_path, NUMBA_CACHE_DIR=str(base)))
    assert got == str(base / NC.kernel_digest())
    got = _configured(_child_env(tmp_path, NUMBA_CACHE_DIR=got, **{NC._MARK: NC.kernel_digest()}))
    assert got == str(base / NC.kernel_digest())


def test_old_folders_of_other_versions_are_pruned(tmp_path):
    keep = tmp_path / ("a" * 16)
    old, recent = tmp_path / ("b" * 16), tmp_path / ("c" * 16)
    for p in (keep, old, recent):
        p.mkdir()
    t = time.time() - (NC.PRUNE_AFTER_DAYS + 1) * 86400.0
    os.utime(old, (t, t))
    NC._prune(keep)
    assert keep.is_dir() and recent.is_dir() and not old.exists()
