"""Convex-hull reduction of a planar point set, robust to degenerate input.

The farthest point of a set from any centre is always a vertex of its convex hull, so the
minimum enclosing circle and the paper's objective ``f(X, Y) = max_i ‖(X, Y) − u_i‖`` only need
the hull's vertices: tens of points instead of thousands.

Qhull (``scipy.spatial.ConvexHull``) refuses fewer than three points and (nearly) collinear
sets. For those the extreme points along x and along y are returned instead: on a line they
include both end points, which are the only points a farthest-distance query needs. Callers
that must be exact whatever happens (``planner.mec``) verify their answer against all points.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError

from planner.errors import SkylampError

__all__ = ["PointSetError", "as_points", "hull_indices"]


class PointSetError(SkylampError):
    """A point set that is empty, misshapen or holds NaN/inf coordinates."""


def as_points(points: ArrayLike, *, name: str = "points") -> NDArray[np.float64]:
    """``points`` as a float64 array of shape (n, 2), n ≥ 1, every coordinate finite (metres)."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1 and arr.size == 2:
        arr = arr.reshape(1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise PointSetError(f"{name}: expected shape (n, 2), got {arr.shape}")
    if arr.shape[0] == 0:
        raise PointSetError(f"{name}: no points")
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise PointSetError(f"{name}[{bad}]: coordinate is not finite: {arr[bad].tolist()}")
    return arr


def _extremes(pts: NDArray[np.float64]) -> NDArray[np.intp]:
    idx = [pts[:, 0].argmin(), pts[:, 0].argmax(), pts[:, 1].argmin(), pts[:, 1].argmax()]
    return np.unique(np.asarray(idx, dtype=np.intp))


def hull_indices(points: NDArray[np.float64]) -> NDArray[np.intp]:
    """Indices of the convex-hull vertices of ``points`` (shape (n, 2)), in no promised order.

    Degenerate sets (n ≤ 3, all collinear, all equal) fall back to the extreme points along x
    and y, which contain both ends of a segment.
    """
    if len(points) <= 3:
        return np.arange(len(points), dtype=np.intp)
    try:
        return np.asarray(ConvexHull(points).vertices, dtype=np.intp)
    except (QhullError, ValueError):
        return _extremes(points)
