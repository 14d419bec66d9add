"""numba's cache folder follows the kernels' sources (shared_control._numba_cache), configured by the
process entry points and never by an import."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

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


def _python(code: str, env) -> str:
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=PACKAGE.parent)
    return out.stdout.strip().splitlines()[-1] if out.stdout.strip() else ""


#: The process entry points that configure the cache: the command line's main and the library call.
ENTRY_POINTS = {
    "cli": "from shared_control import cli\ntry:\n    cli.main(['--version'])\nexcept SystemExit:\n    pass\n",
    "library": "import shared_control\nshared_control.configure_numba_cache()\n",
}


def _configured(env, entry: str = "cli") -> str:
    """numba's cache folder in a fresh process after ``entry``, then a kernel module, were run."""
    code = ENTRY_POINTS[entry] + "import shared_control.sim._kernels, numba\nprint(numba.config.CACHE_DIR)"
    return _python(code, env)


@pytest.mark.parametrize("entry", sorted(ENTRY_POINTS))
def test_numba_caches_in_a_folder_named_by_the_digest(tmp_path, entry):
    got = _configured(_child_env(tmp_path), entry)
    assert got == str(tmp_path / "xdg" / "shared-control" / "numba" / NC.kernel_digest())
    # a user's NUMBA_CACHE_DIR is the base; a child process keeps its parent's folder
    base = tmp_path / "mine"
    got = _configured(_child_env(tmp_path, NUMBA_CACHE_DIR=str(base)), entry)
    assert got == str(base / NC.kernel_digest())
    got = _configured(_child_env(tmp_path, NUMBA_CACHE_DIR=got, **{NC._MARK: NC.kernel_digest()}), entry)
    assert got == str(base / NC.kernel_digest())
    # a child of a process of another version of the kernels: its own folder under the same base
    other = str(base / ("0" * 16))
    got = _configured(_child_env(tmp_path, NUMBA_CACHE_DIR=other, **{NC._MARK: "0" * 16}), entry)
    assert got == str(base / NC.kernel_digest())


def test_importing_the_package_leaves_the_environment_unchanged(tmp_path):
    code = ("import os\nbefore = dict(os.environ)\nimport shared_control\n"
            "print(dict(os.environ) == before)")
    assert _python(code, _child_env(tmp_path)) == "True"


def test_importing_every_module_changes_neither_the_environment_nor_the_disk(tmp_path):
    """Every module of the package imported: os.environ as before, numba's own default, no cache folder.

    MuJoCo is imported first: it sets ``PYOPENGL_PLATFORM`` from ``MUJOCO_GL`` itself."""
    code = (
        "import importlib, os, pkgutil\n"
        "import mujoco\n"
        "before = dict(os.environ)\n"
        "import shared_control\n"
        "for m in pkgutil.walk_packages(shared_control.__path__, 'shared_control.'):\n"
        "    importlib.import_module(m.name)\n"
        "import numba\n"
        "assert dict(os.environ) == before, set(os.environ.items()) ^ set(before.items())\n"
        "print(repr(numba.config.CACHE_DIR))"
    )
    env = _child_env(tmp_path)
    default = _python("import numba; print(repr(numba.config.CACHE_DIR))", env)
    assert _python(code, env) == default
    assert not (tmp_path / "xdg" / "shared-control").exists()


def test_a_worker_configures_only_as_its_parent_did(tmp_path):
    code = ("import os, numba\nfrom shared_control import _numba_cache\n"
            "print(_numba_cache.inherit(), repr(numba.config.CACHE_DIR), os.environ.get('NUMBA_CACHE_DIR'))")
    default = _python("import numba; print(repr(numba.config.CACHE_DIR))", _child_env(tmp_path))
    assert _python(code, _child_env(tmp_path)) == f"None {default} None"  # the parent kept numba's default
    folder = tmp_path / "mine" / NC.kernel_digest()
    env = _child_env(tmp_path, NUMBA_CACHE_DIR=str(folder), **{NC._MARK: NC.kernel_digest()})
    assert _python(code, env) == f"{folder} {str(folder)!r} {folder}"


def test_configuring_after_a_kernel_module_was_imported_warns(tmp_path):
    code = ("import warnings\nimport shared_control.sim._kernels\nimport shared_control\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    shared_control.configure_numba_cache()\n"
            "print([str(x.message) for x in w if issubclass(x.category, RuntimeWarning)])")
    out = _python(code, _child_env(tmp_path))
    assert "shared_control.sim._kernels" in out and "keep the cache folder numba chose then" in out


def test_old_folders_of_other_versions_are_pruned(tmp_path):
    keep = tmp_path / ("a" * 16)
    old, recent = tmp_path / ("b" * 16), tmp_path / ("c" * 16)
    for p in (keep, old, recent):
        p.mkdir()
    t = time.time() - (NC.PRUNE_AFTER_DAYS + 1) * 86400.0
    os.utime(old, (t, t))
    NC._prune(keep)
    assert keep.is_dir() and recent.is_dir() and not old.exists()


def test_dask_workers_configure_as_the_submitting_process_did(tmp_path):
    pytest.importorskip("distributed")
    code = ("import os, pickle\nfrom shared_control.study._dask import NumbaCachePlugin\n"
            "pickle.loads(pickle.dumps(NumbaCachePlugin(configure=False))).setup(None)\n"
            "print(os.environ.get('NUMBA_CACHE_DIR'))\n"
            "pickle.loads(pickle.dumps(NumbaCachePlugin(configure=True))).setup(None)\n"
            "print(os.environ.get('NUMBA_CACHE_DIR'))")
    out = subprocess.run([sys.executable, "-c", code], env=_child_env(tmp_path), capture_output=True, text=True,
                         check=True, cwd=PACKAGE.parent).stdout.split()
    assert out == ["None", str(tmp_path / "xdg" / "shared-control" / "numba" / NC.kernel_digest())]
