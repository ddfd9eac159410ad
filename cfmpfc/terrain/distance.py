"""The terrain query every consumer shares: signed distance with gradient, height under.

One small interface (:class:`TerrainQuery`) stands between the terrain and whoever asks
about it: the swing-clearance cost of the whole-body transcriptions (8.16), the touchdown
height bounds, the runner's pelvis-height check and the footstep height lookup. Two
implementations answer it, so that a controller runs on known or on perceived terrain
without a change (OCS2's perceptive MPC does the same with its signed-distance field):

- :class:`TerrainDistance` here: the exact signed distance to a union of (yawed) boxes,
  the terrain builders' description;
- ``cfmpfc.perception.sdf.ElevationMapDistance``: the signed distance to the solid under
  an elevation map (perception's description).

Both may also offer ``grown(margin, behind, behind_drop, drop)``: the same terrain
inflated sideways by ``margin``, by ``behind`` more past each edge along +x and by
``behind_drop`` more again past one with a drop of ``drop`` beyond it (the CF-MPFC
walker's clearance margins), and ``footstep_height(xy)``: the height a footstep at ``xy`` lands at.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class TerrainQuery(Protocol):
    """Signed distance (positive above / outside the terrain) and surface heights."""

    def distance(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(phi (P,), grad (P, 3)) for points (P, 3)."""
        ...

    def height_under(self, points) -> np.ndarray:
        """(P,) height of the terrain surface under each point's xy."""
        ...


class TerrainDistance:
    """Signed distance to a union of (yawed) boxes, its gradient, and surface heights.

    Built from anything with ``.boxes`` (``center``, ``size``, ``yaw``). The distance of
    a box is exact (Euclidean outside, minus the depth inside); the union takes the
    nearest box, so the gradient is that box's (piecewise smooth, exact where defined).
    """

    def __init__(self, terrain):
        boxes = list(terrain.boxes)
        if not boxes:
            raise ValueError("terrain: needs at least one box")
        self.center = np.array([b.center for b in boxes], float)       # (B, 3)
        self.half = np.array([b.size for b in boxes], float) / 2
        yaw = np.array([b.yaw for b in boxes], float)
        self.cos, self.sin = np.cos(yaw), np.sin(yaw)
        self.top = self.center[:, 2] + self.half[:, 2]

    def _local(self, p):
        d = p[:, None, :] - self.center[None]                           # (P, B, 3)
        x = self.cos * d[..., 0] + self.sin * d[..., 1]
        y = -self.sin * d[..., 0] + self.cos * d[..., 1]
        return np.stack([x, y, d[..., 2]], -1)

    def distance(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(phi (P,), grad (P, 3)) for points (P, 3)."""
        p = np.atleast_2d(np.asarray(points, float))
        loc = self._local(p)
        d = np.abs(loc) - self.half                                     # (P, B, 3)
        pos = np.maximum(d, 0.0)
        out = np.sqrt((pos ** 2).sum(-1))
        inside = np.minimum(d.max(-1), 0.0)
        phi = out + inside
        j = phi.argmin(1)
        rows = np.arange(len(p))
        dj, locj, outj = d[rows, j], loc[rows, j], out[rows, j]
        g = np.where(outj[:, None] > 0, np.maximum(dj, 0) / np.maximum(outj, 1e-12)[:, None],
                     np.eye(3)[dj.argmax(1)])
        g = g * np.where(locj >= 0, 1.0, -1.0)
        c, s = self.cos[j], self.sin[j]
        grad = np.stack([c * g[:, 0] - s * g[:, 1], s * g[:, 0] + c * g[:, 1], g[:, 2]], -1)
        return phi[rows, j], grad

    def height_under(self, points) -> np.ndarray:
        """Top height of the highest box whose footprint holds each point's xy (the
        nearest box in xy when none does)."""
        p = np.atleast_2d(np.asarray(points, float))
        loc = self._local(p)
        d = np.abs(loc[..., :2]) - self.half[None, :, :2]
        over = (d <= 1e-9).all(-1)
        tops = np.where(over, self.top[None], -np.inf).max(1)
        gap = np.sqrt((np.maximum(d, 0) ** 2).sum(-1)).argmin(1)
        return np.where(np.isfinite(tops), tops, self.top[gap])

    def footstep_height(self, xy) -> float:
        """Height a footstep at ``xy`` lands at (the surface under it)."""
        p = np.asarray(xy, float).reshape(-1)
        return float(self.height_under(np.array([[p[0], p[1], 0.0]]))[0])


__all__ = ["TerrainDistance", "TerrainQuery"]
