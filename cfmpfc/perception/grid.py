"""Grid geometry shared by the map, S3, the decomposition and the metrics.

One convention everywhere: an array ``a[i, j]`` covers world cell ``(origin[0] + i,
origin[1] + j)``, whose centre is at ``((origin[0] + i) * res, (origin[1] + j) * res)``;
``i`` runs along world x, ``j`` along world y. The map moves in whole cells, so two
frames compare cell by cell through their integer origins, without resampling.
"""
from __future__ import annotations

import numpy as np


def origin_for(center_xy, shape: tuple[int, int], resolution: float) -> tuple[int, int]:
    """Origin that puts the world point ``center_xy`` in the middle cell of the grid."""
    c = np.floor(np.asarray(center_xy, float)[:2] / resolution + 0.5).astype(int)
    return int(c[0] - shape[0] // 2), int(c[1] - shape[1] // 2)


def shift(arr: np.ndarray, old_origin, new_origin, fill) -> np.ndarray:
    """The array re-expressed at ``new_origin`` (cells that come into view get ``fill``)."""
    di, dj = int(new_origin[0]) - int(old_origin[0]), int(new_origin[1]) - int(old_origin[1])
    if di == 0 and dj == 0:
        return arr
    out = np.full_like(arr, fill)
    sa, sb = overlap(old_origin, arr.shape[:2], new_origin, arr.shape[:2])
    if sa is not None:
        out[sb] = arr[sa]
    return out


def overlap(origin_a, shape_a, origin_b, shape_b):
    """Slices of ``a`` and of ``b`` that cover the world cells the two grids share.

    Returns ``(None, None)`` when they share none.
    """
    lo = [max(origin_a[k], origin_b[k]) for k in range(2)]
    hi = [min(origin_a[k] + shape_a[k], origin_b[k] + shape_b[k]) for k in range(2)]
    if hi[0] <= lo[0] or hi[1] <= lo[1]:
        return None, None
    sa = tuple(slice(lo[k] - origin_a[k], hi[k] - origin_a[k]) for k in range(2))
    sb = tuple(slice(lo[k] - origin_b[k], hi[k] - origin_b[k]) for k in range(2))
    return sa, sb


def cell_centers(origin, shape, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """World x and y of every cell centre, each of the grid's shape."""
    x = (origin[0] + np.arange(shape[0])) * resolution
    y = (origin[1] + np.arange(shape[1])) * resolution
    return np.meshgrid(x, y, indexing="ij")


def to_index(xy, origin, resolution: float) -> np.ndarray:
    """Fractional (i, j) index of world points (cell centres at whole numbers)."""
    xy = np.asarray(xy, float)
    return xy[..., :2] / resolution - np.asarray(origin, float)


def bilinear(arr: np.ndarray, origin, resolution: float, xy) -> np.ndarray:
    """Bilinear lookup of ``arr`` at world points; NaN outside the grid."""
    ij = np.atleast_2d(to_index(xy, origin, resolution))
    n0, n1 = arr.shape
    i0 = np.floor(ij[:, 0]).astype(int)
    j0 = np.floor(ij[:, 1]).astype(int)
    fi, fj = ij[:, 0] - i0, ij[:, 1] - j0
    i0c, j0c = np.clip(i0, 0, n0 - 1), np.clip(j0, 0, n1 - 1)
    i1c, j1c = np.clip(i0 + 1, 0, n0 - 1), np.clip(j0 + 1, 0, n1 - 1)
    v = ((1 - fi) * (1 - fj) * arr[i0c, j0c] + fi * (1 - fj) * arr[i1c, j0c]
         + (1 - fi) * fj * arr[i0c, j1c] + fi * fj * arr[i1c, j1c])
    outside = (ij[:, 0] < -0.5) | (ij[:, 1] < -0.5) | (ij[:, 0] > n0 - 0.5) | (ij[:, 1] > n1 - 0.5)
    v = np.where(outside, np.nan, v)
    return v.reshape(np.shape(xy)[:-1]) if np.ndim(xy) > 1 else v[0]
