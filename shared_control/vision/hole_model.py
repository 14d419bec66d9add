"""The hole's surface model: points and outward normals on the faces a matcher would match.

The taskboard (:mod:`shared_control.sim.mjcf`) is a square hole of side ``2 w`` (``w`` = half the
hole side) in walls of thickness ``t`` and depth ``H``, with an optional 45-degree chamfer ``c``. Its
model, in the ``hole`` frame (origin at the entry centre, z *into* the hole):

- the top face of the walls, ``z = 0``, the square annulus ``w + c <= max(|x|, |y|) <= w + t``,
  outward normal ``-z`` (out of the board);
- the four inner walls, ``|x| = w`` or ``|y| = w`` for ``c <= z <= H``, normals towards the axis.

(The chamfer bevels and the floor are left out: the matcher's model is the hole's rim and walls.)
Points sit at the centres of a square grid of the given spacing on each face, so they sample every
face uniformly by area. :meth:`HoleSurface.surface_grid` has the signature
:class:`~shared_control.models.object_pose.ObjectPoseModel` expects of its shape, so the fit
covariance (thesis future work 1; ``object_pose``'s docstring) is that of this hole.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shared_control import checks
from shared_control.errors import InputError
from shared_control.sim.params import Taskboard

Array = NDArray[np.float64]


def _centres(lo: float, hi: float, spacing: float) -> Array:
    n = max(1, int(round((hi - lo) / spacing)))
    return lo + (np.arange(n) + 0.5) * (hi - lo) / n


@dataclass(frozen=True)
class HoleSurface:
    """The hole's rim and walls (see the module docstring); lengths in metres."""

    half_side: float  # w
    wall: float  # t
    depth: float  # H
    chamfer: float = 0.0  # c

    def __post_init__(self) -> None:
        for name in ("half_side", "wall", "depth"):
            checks.as_positive(f"HoleSurface.{name}", getattr(self, name))
        checks.as_positive("HoleSurface.chamfer", self.chamfer, allow_zero=True)
        if self.chamfer >= min(self.wall, self.depth):
            raise InputError(f"HoleSurface.chamfer: {self.chamfer:g} m must be below the wall and the depth")

    @classmethod
    def from_taskboard(cls, tb: Taskboard) -> HoleSurface:
        return cls(0.5 * tb.hole_side_m, tb.wall_m, tb.depth_m, tb.chamfer_m)

    @property
    def top_area(self) -> float:
        """Area of the top annulus [m^2]."""
        return (2.0 * (self.half_side + self.wall)) ** 2 - (2.0 * (self.half_side + self.chamfer)) ** 2

    @property
    def wall_area(self) -> float:
        """Area of the four inner walls [m^2]."""
        return 4.0 * 2.0 * self.half_side * (self.depth - self.chamfer)

    def surface_grid(self, spacing: float) -> tuple[Array, Array]:
        """Points (N, 3) and outward unit normals (N, 3), hole frame, about ``spacing`` [m] apart."""
        s = checks.as_positive("spacing", spacing)
        w, t, H, c = self.half_side, self.wall, self.depth, self.chamfer
        g = _centres(-(w + t), w + t, s)
        X, Y = np.meshgrid(g, g, indexing="ij")
        keep = np.maximum(np.abs(X), np.abs(Y)) >= w + c
        top = np.stack([X[keep], Y[keep], np.zeros(int(keep.sum()))], axis=1)
        top_n = np.tile([0.0, 0.0, -1.0], (top.shape[0], 1))
        u = _centres(-w, w, s)
        z = _centres(c, H, s)
        U, Z = (a.ravel() for a in np.meshgrid(u, z, indexing="ij"))
        walls, normals = [top], [top_n]
        for axis, sign in ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
            p = np.empty((U.size, 3))
            p[:, axis] = sign * w
            p[:, 1 - axis] = U
            p[:, 2] = Z
            n = np.zeros((U.size, 3))
            n[:, axis] = -sign
            walls.append(p)
            normals.append(n)
        return np.concatenate(walls), np.concatenate(normals)

    def score_points(self, count: int) -> tuple[Array, Array]:
        """About ``count`` points (uniform by area) and normals for the visibility score."""
        spacing = math.sqrt((self.top_area + self.wall_area) / count)
        return self.surface_grid(spacing)
