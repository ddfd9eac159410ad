"""Signed distance to the terrain under an elevation map (the perceived ``TerrainQuery``).

The map is read as columns: cell ``(i, j)`` is solid from below up to its height. Heights
are rounded to ``level_step`` (the map resolution by default), so the solid is the union
of a few slabs ``T_k = {cells with h >= z_k} x (-inf, z_k]``, one per distinct level. The
signed distance of a point to one slab is exact given that slab's 2D signed distance in
the plane (computed per level with OpenCV's exact Euclidean distance transform, with the
boundary on the cell edges) and the height difference: ``sqrt(max(d2, 0)^2 + max(z - z_k,
0)^2)`` outside, ``max(d2, z - z_k)`` inside. The union takes the nearest slab, as the
box terrain's query takes the nearest box (:class:`cfmpfc.terrain.distance.TerrainDistance`),
so the two agree on a box scene to within the map's resolution (tested). This is the
layered construction of OCS2's perceptive MPC (2D distance fields per height layer),
evaluated at the query points instead of stored as a 3D volume: a planner asks for a few
dozen points per iteration, and a new map arrives 30 times a second.

Outside the map the border cells continue. ``footstep_height`` looks up the smoothed,
inpainted height layer (thesis 7.3, "Footstep Height Lookup") when one is given.
"""
from __future__ import annotations

import cv2
import numpy as np

from cfmpfc.perception import grid

_FAR = 1e3            # [m] distance where a level has no solid (or no free) cell at all


class ElevationMapDistance:
    """The terrain query of a finite (inpainted) height map at ``origin``/``resolution``.

    ``smoothed``: the height layer footsteps are looked up on (default ``height``).
    Per-level distance fields are built on the first ``distance`` call.
    """

    def __init__(self, height, origin, resolution: float, smoothed=None,
                 level_step: float | None = None, max_levels: int = 64):
        h = np.asarray(height, np.float32)
        if h.ndim != 2 or min(h.shape) < 2:
            raise ValueError(f"height: expected a 2D map of at least 2 x 2 cells, got shape "
                             f"{h.shape}")
        if not np.all(np.isfinite(h)):
            raise ValueError("height: contains NaN or inf (inpaint the map first)")
        resolution = float(resolution)
        if not (np.isfinite(resolution) and resolution > 0):
            raise ValueError(f"resolution: expected a positive number, got {resolution!r}")
        self.height, self.resolution = h, resolution
        self.origin = (int(origin[0]), int(origin[1]))
        self.smoothed = h if smoothed is None else np.asarray(smoothed, np.float32)
        if self.smoothed.shape != h.shape:
            raise ValueError(f"smoothed: expected shape {h.shape}, got {self.smoothed.shape}")
        step = resolution if level_step is None else float(level_step)
        if not (np.isfinite(step) and step > 0):
            raise ValueError(f"level_step: expected a positive number, got {level_step!r}")
        span = float(h.max() - h.min())
        self.level_step = max(step, span / max(int(max_levels) - 1, 1))
        self._levels = None

    # --- construction -------------------------------------------------------------------
    def _build(self) -> None:
        step = self.level_step
        q = np.round(self.height / step) * step
        levels = np.unique(q)
        sd = np.empty((len(levels),) + q.shape, np.float32)
        for k, z in enumerate(levels):
            solid = (q >= z - 1e-6).astype(np.uint8)
            sd[k] = _signed_distance_2d(solid) * self.resolution
        self._levels, self._sd = levels.astype(np.float64), sd

    # --- queries ------------------------------------------------------------------------
    def _cells(self, p):
        """Clamped fractional indices and bilinear corner indices/weights."""
        n0, n1 = self.height.shape
        ij = grid.to_index(p[:, :2], self.origin, self.resolution)
        i = np.clip(ij[:, 0], 0.0, n0 - 1.0)
        j = np.clip(ij[:, 1], 0.0, n1 - 1.0)
        i0 = np.minimum(np.floor(i).astype(int), n0 - 2)
        j0 = np.minimum(np.floor(j).astype(int), n1 - 2)
        return i0, j0, i - i0, j - j0

    def distance(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(phi (P,), grad (P, 3)): signed distance to the solid under the map."""
        p = np.atleast_2d(np.asarray(points, float))
        if self._levels is None:
            self._build()
        i0, j0, fi, fj = self._cells(p)
        sd = self._sd
        v00, v10 = sd[:, i0, j0], sd[:, i0 + 1, j0]
        v01, v11 = sd[:, i0, j0 + 1], sd[:, i0 + 1, j0 + 1]
        d2 = ((1 - fi) * (1 - fj) * v00 + fi * (1 - fj) * v10 + (1 - fi) * fj * v01
              + fi * fj * v11)                                              # (L, P)
        gx = ((1 - fj) * (v10 - v00) + fj * (v11 - v01)) / self.resolution
        gy = ((1 - fi) * (v01 - v00) + fi * (v11 - v10)) / self.resolution
        dz = p[None, :, 2] - self._levels[:, None]                          # (L, P)
        a, b = np.maximum(d2, 0.0), np.maximum(dz, 0.0)
        outside = (d2 > 0) | (dz > 0)
        phi_k = np.where(outside, np.sqrt(a * a + b * b), np.maximum(d2, dz))
        k = phi_k.argmin(0)
        cols = np.arange(len(p))
        phi = phi_k[k, cols]
        ak, bk, d2k, dzk = a[k, cols], b[k, cols], d2[k, cols], dz[k, cols]
        gxk, gyk = gx[k, cols], gy[k, cols]
        out = outside[k, cols]
        norm = np.maximum(phi, 1e-12)
        grad = np.where(out[:, None],
                        np.stack([ak * gxk, ak * gyk, bk], -1) / norm[:, None],
                        np.where((d2k > dzk)[:, None], np.stack([gxk, gyk, 0 * gxk], -1),
                                 np.array([0.0, 0.0, 1.0])))
        return phi, grad

    def height_under(self, points) -> np.ndarray:
        """Height of the cell under each point (the column's top; border cells continue)."""
        p = np.atleast_2d(np.asarray(points, float))
        n0, n1 = self.height.shape
        ij = np.floor(grid.to_index(p[:, :2], self.origin, self.resolution) + 0.5).astype(int)
        return self.height[np.clip(ij[:, 0], 0, n0 - 1), np.clip(ij[:, 1], 0, n1 - 1)] \
            .astype(float)

    def footstep_height(self, xy) -> float:
        """Bilinear height of the smoothed layer at ``xy`` (NaN outside the map)."""
        p = np.asarray(xy, float).reshape(-1)[:2]
        return float(grid.bilinear(self.smoothed, self.origin, self.resolution, p))

    def grown(self, margin: float, behind: float = 0.0, behind_drop: float = 0.0,
              drop: float = 0.1) -> "ElevationMapDistance":
        """The map with every column widened by ``margin``, by ``behind`` more past its
        far side along +x, and by ``behind_drop`` more again over cells at least ``drop``
        lower than it (max filters; the rule the CF-MPFC walker asks of a box terrain for
        its swing clearance, :func:`cfmpfc.control.cfmpfc_walker.grown_clearance_query`)."""
        if margin <= 0 and behind <= 0 and behind_drop <= 0:
            return self
        h = self._dilated(margin, behind)
        if behind_drop > 0:
            far = self._dilated(margin, behind + behind_drop)
            h = np.where(far - self.height >= drop, far, h)
        return ElevationMapDistance(h, self.origin, self.resolution, self.smoothed,
                                    self.level_step)

    def _dilated(self, margin: float, behind: float) -> np.ndarray:
        r = self.resolution
        front, back = int(np.ceil(max(margin, 0.0) / r - 1e-9)), \
            int(np.ceil((max(margin, 0.0) + max(behind, 0.0)) / r - 1e-9))
        side = int(np.ceil(max(margin, 0.0) / r - 1e-9))
        kernel = np.ones((back + front + 1, 2 * side + 1), np.uint8)
        return cv2.dilate(self.height, kernel, anchor=(side, back),
                          borderType=cv2.BORDER_REPLICATE)


def _signed_distance_2d(solid: np.ndarray) -> np.ndarray:
    """Signed distance in cells (negative inside) of a 0/1 mask, boundary on cell edges."""
    if solid.all():
        return np.full(solid.shape, -_FAR, np.float32)
    if not solid.any():
        return np.full(solid.shape, _FAR, np.float32)
    out = cv2.distanceTransform(1 - solid, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    inside = cv2.distanceTransform(solid, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(solid > 0, 0.5 - inside, out - 0.5).astype(np.float32)


__all__ = ["ElevationMapDistance"]
