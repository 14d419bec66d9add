"""Input checks for the public boundary, in one place.

Each check takes the argument's ``name`` so its message can say which argument is wrong, what was
received and what is allowed. Checks return a fresh float64 array (never a view of the caller's),
so the result can be frozen or modified without touching the input.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_control.errors import InputError, InputTypeError

#: Tolerance on ``R^T R - I`` (max abs entry) and on ``|det R - 1|`` for a rotation matrix.
ROTATION_TOL = 1e-6
#: Relative tolerance on ``|C - C^T|`` for a covariance (against its largest entry).
SYMMETRY_RTOL = 1e-9
#: Smallest eigenvalue allowed for a covariance, relative to its largest: round-off below zero.
PSD_RTOL = 1e-10


def read_only(value: ArrayLike) -> NDArray[np.float64]:
    """A read-only float64 copy of ``value``, returned as a read-only view of a read-only owner.

    For the array fields of frozen value types: the owner's write flag could be set back by whoever
    holds it, a view's cannot (numpy refuses to make a view writable when its base is not).
    """
    owner = np.array(value, dtype=float)
    owner.setflags(write=False)
    view = owner.view()
    view.setflags(write=False)
    return view


def as_float_array(name: str, value: ArrayLike, shape: Sequence[int | None]) -> NDArray[np.float64]:
    """``value`` as a new float64 array of ``shape`` (``None`` matches any length), all finite."""
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise InputTypeError(f"{name}: expected an array of numbers, got {type(value).__name__}") from exc
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise InputError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{name}: contains a non-finite value ({arr[tuple(bad)]}) at index {tuple(int(i) for i in bad)}")
    return arr


def as_transform(name: str, value: ArrayLike, tol: float = ROTATION_TOL) -> NDArray[np.float64]:
    """A validated 4x4 homogeneous transform in SE(3): orthonormal rotation, det +1, last row 0 0 0 1."""
    T = as_float_array(name, value, (4, 4))
    check_transforms(name, T[None], tol)
    return T


def as_transforms(name: str, value: ArrayLike, tol: float = ROTATION_TOL) -> NDArray[np.float64]:
    """A validated stack of transforms, shape (N, 4, 4)."""
    T = as_float_array(name, value, (None, 4, 4))
    check_transforms(name, T, tol)
    return T


def check_transforms(name: str, T: NDArray[np.float64], tol: float = ROTATION_TOL) -> None:
    """Raise :class:`InputError` unless every ``T[i]`` (shape (N, 4, 4)) is in SE(3)."""
    R = T[:, :3, :3]
    ortho = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    last = np.abs(T[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    for i in range(T.shape[0]):
        where = f"{name}[{i}]" if T.shape[0] > 1 else name
        if ortho[i] > tol:
            raise InputError(f"{where}: rotation part is not orthonormal (max |R^T R - I| = {ortho[i]:.3g}, allowed {tol:g})")
        if abs(det[i] - 1.0) > tol:
            raise InputError(f"{where}: rotation part has determinant {det[i]:.6g}, a rotation needs +1")
        if last[i] > 0.0:
            raise InputError(f"{where}: last row must be [0 0 0 1], got {T[i, 3].tolist()}")


def as_covariance(name: str, value: ArrayLike, dim: int = 6) -> NDArray[np.float64]:
    """A validated ``dim`` x ``dim`` covariance: finite, symmetric, positive semi-definite.

    Round-off asymmetry (below :data:`SYMMETRY_RTOL` of the largest entry) is symmetrised; anything
    larger is refused, as is an eigenvalue below ``-PSD_RTOL`` times the largest.
    """
    C = as_float_array(name, value, (dim, dim))
    check_covariances(name, C[None])
    return 0.5 * (C + C.T)


def as_covariances(name: str, value: ArrayLike, dim: int = 6) -> NDArray[np.float64]:
    """A validated stack of covariances, shape (N, dim, dim)."""
    C = as_float_array(name, value, (None, dim, dim))
    check_covariances(name, C)
    return 0.5 * (C + np.swapaxes(C, 1, 2))


def check_covariances(name: str, C: NDArray[np.float64]) -> None:
    """Raise :class:`InputError` unless every ``C[i]`` (shape (N, d, d)) is symmetric PSD."""
    scale = np.maximum(np.abs(C).max(axis=(1, 2)), np.finfo(float).tiny)
    asym = np.abs(C - np.swapaxes(C, 1, 2)).max(axis=(1, 2)) / scale
    for i in np.flatnonzero(asym > SYMMETRY_RTOL):
        where = f"{name}[{i}]" if C.shape[0] > 1 else name
        raise InputError(f"{where}: covariance is not symmetric (max |C - C^T| / max |C| = {asym[i]:.3g})")
    eig_min = np.linalg.eigvalsh(0.5 * (C + np.swapaxes(C, 1, 2)))[:, 0]
    for i in np.flatnonzero(eig_min < -PSD_RTOL * scale):
        where = f"{name}[{i}]" if C.shape[0] > 1 else name
        raise InputError(
            f"{where}: covariance is not positive semi-definite (smallest eigenvalue {eig_min[i]:.3g})"
        )


def as_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """A finite float > 0 (or >= 0 with ``allow_zero``)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputTypeError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        allowed = ">= 0" if allow_zero else "> 0"
        raise InputError(f"{name}: expected a finite number {allowed}, got {value!r}")
    return v


def check_within_bounds(prefix: str, obj: object, bounds: dict[str, tuple[float, float, str]]) -> None:
    """Each field ``key`` of ``obj`` named in ``bounds`` (``key: (low, high, unit)``) is a number in [low, high].

    The error names ``prefix.key``, the range with its unit and the value received.
    """
    for key, (lo, hi, unit) in bounds.items():
        v = getattr(obj, key)
        if not (isinstance(v, (int, float)) and lo <= v <= hi):
            raise InputError(f"{prefix}.{key}: expected a number in [{lo:g}, {hi:g}] {unit}, got {v!r}")


# ------------------------------------------------------------------------------ output folders
def _probe(folder: Path) -> str | None:
    """Create and remove a file in existing ``folder``; None if that worked, else why not."""
    try:
        fd, name = tempfile.mkstemp(prefix=".shared-control-probe-", dir=folder)
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    os.close(fd)
    os.unlink(name)
    return None


def check_writable_folder(name: str, folder: str | Path) -> Path:
    """``folder`` as a Path, if files can be written there (it exists, or can be created); else an InputError.

    Nothing is left behind: an existing folder gets a probe file created and removed; a missing one
    is probed at its nearest existing parent (which must be a folder). ``name`` is the argument the
    message names (``--out``, ``--record``). Call it before any work whose result goes there.
    """
    p = Path(folder)
    what = f"{name} {p}"
    advice = "nothing was run; give a folder you can write to, or fix its permissions"
    if p.exists() and not p.is_dir():
        raise InputError(f"{what}: exists and is not a folder; {advice}")
    here = p
    while not here.exists():
        if here.parent == here:
            break
        here = here.parent
    if here.exists() and not here.is_dir():
        raise InputError(f"{what}: cannot be created, {here} is a file, not a folder; {advice}")
    why = _probe(here) if here.exists() else "no existing parent folder"
    if why is not None:
        where = "" if here == p else f" (its parent {here} is not writable)"
        raise InputError(f"{what}: cannot write there{where}: {why}; {advice}")
    return p


def check_writable_file(name: str, file: str | Path) -> Path:
    """``file`` as a Path, if it can be written: its folder passes :func:`check_writable_folder` and
    ``file`` is not a folder."""
    p = Path(file)
    if p.is_dir():
        raise InputError(f"{name} {p}: is a folder; expected a file name")
    check_writable_folder(name, p.parent if str(p.parent) else Path("."))
    return p


def fallback_folder() -> Path:
    """Where a result that could not be written to its folder is kept instead: a fresh folder under
    the system's temporary directory (``$TMPDIR``, /tmp)."""
    return Path(tempfile.mkdtemp(prefix="shared-control-kept-"))


def write_text_or_keep(path: Path, text: str, name: str) -> tuple[Path, str]:
    """Write ``text`` to ``path``; if that fails (the folder became unwritable, the disk is full),
    write it to :func:`fallback_folder` instead. Returns the file written and a note ("" when
    ``path`` was written, else one sentence saying why and where it went instead)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        return path, ""
    except OSError as exc:
        kept = fallback_folder() / path.name
        kept.write_text(text)
        return kept, (f"{name} {path}: cannot be written ({exc.strerror or exc}); the result is kept in {kept} "
                      "instead")


def write_result(folder: str | Path, name: str, text: str, arg: str = "--out") -> Path:
    """Save a command's result ``text`` as ``folder / name`` (the folder created) after its work,
    through :func:`write_text_or_keep`: if the machine fails it there (the disk full, the folder
    removed or made read-only since :func:`check_writable_folder` passed it), the result is kept in
    the fallback folder and the note saying where goes to stderr. Returns the file written."""
    path, note = write_text_or_keep(Path(folder) / name, text, arg)
    if note:
        print(f"shared-control: {note}", file=sys.stderr)
    return path
