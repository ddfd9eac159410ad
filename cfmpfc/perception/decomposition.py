"""From a safe mask to convex planar footholds (thesis 6.2).

Steps: connected components and their outlines (OpenCV contours through the centres of
the boundary cells, so every polygon stays on safe cells); holes are opened into the
outer boundary by a one-cell, 4-connected slit from the hole to the nearest outer
vertex, which only removes safe cells and leaves simple polygons; polygons under
``min_area`` are dropped; approximate convex decomposition with the concavity limit;
whittling to convex inner approximations; a check by rasterising each result against
the mask (shrinking it if more than ``1 - min_safe_fraction`` of its cells are unsafe);
and a least-squares plane through the vertices lifted onto the height layer.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cfmpfc.perception import grid
from cfmpfc.perception.polygons import (acd, ccw, clip, edge_normals, reduce_vertices,
                                        signed_area, whittle)
from cfmpfc.terrain import ConvexFoothold, FootholdSet


@dataclass(frozen=True)
class DecompositionSettings:
    """Convex decomposition parameters (table B.4 and section 6.2)."""

    concavity: float = 0.25        # m, ACD concavity limit d
    min_area: float = 0.05         # m^2
    simplify_px: float = 1.5       # Douglas-Peucker tolerance on the outlines, cells
    whittle_px: float = 1.0        # vertices this close to the hull need no cut, cells
    max_vertices: int = 6          # per foothold (fewer MPFC constraints)
    min_safe_fraction: float = 0.99
    max_footholds: int = 40

    def __post_init__(self):
        checks = {"concavity": np.isfinite(self.concavity) and self.concavity > 0,
                  "min_area": np.isfinite(self.min_area) and self.min_area >= 0,
                  "simplify_px": np.isfinite(self.simplify_px) and 0 <= self.simplify_px <= 5,
                  "whittle_px": np.isfinite(self.whittle_px) and 0 <= self.whittle_px <= 5,
                  "max_vertices": isinstance(self.max_vertices, int) and self.max_vertices >= 3,
                  "min_safe_fraction": 0 <= self.min_safe_fraction <= 1,
                  "max_footholds": isinstance(self.max_footholds, int) and self.max_footholds >= 1}
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"{name}: invalid value {getattr(self, name)!r}")


def open_holes(mask: np.ndarray) -> np.ndarray:
    """A copy of the uint8 mask with every hole slit open to its component's outline."""
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    if hierarchy is None or np.all(hierarchy[0][:, 3] < 0):
        return mask
    out = mask.copy()
    for k, h in enumerate(hierarchy[0]):
        parent = h[3]
        if parent < 0:
            continue
        hole = contours[k][::3, 0, :].astype(np.float32)  # every 3rd cell is close enough
        outer = contours[parent][:, 0, :].astype(np.float32)
        d2 = ((hole[:, None, 0] - outer[None, :, 0]) ** 2 + (hole[:, None, 1] - outer[None, :, 1]) ** 2)
        a, b = divmod(int(np.argmin(d2)), d2.shape[1])
        cv2.line(out, (int(hole[a, 0]), int(hole[a, 1])), (int(outer[b, 0]), int(outer[b, 1])), 0, 1,
                 lineType=4)
    return out


def outlines(mask: np.ndarray, origin, resolution: float, simplify_px: float,
             min_area: float) -> list[np.ndarray]:
    """Simple CCW polygons (world xy) of the safe regions, holes opened."""
    m = open_holes(mask)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    polys = []
    min_px = min_area / resolution ** 2
    for c in contours:
        if len(c) < 3 or cv2.contourArea(c) < min_px:
            continue
        if simplify_px > 0:
            c = cv2.approxPolyDP(c, simplify_px, True)
            if len(c) < 3:
                continue
        pts = c[:, 0, :].astype(np.float64)  # (col j, row i)
        xy = np.column_stack([(origin[0] + pts[:, 1]) * resolution,
                              (origin[1] + pts[:, 0]) * resolution])
        if abs(signed_area(xy)) >= min_area:
            polys.append(ccw(xy))
    return polys


def covered_cells(poly: np.ndarray, origin, shape, resolution: float):
    """Index arrays of the cells whose centres lie in a convex polygon (exact test)."""
    ij = poly / resolution - np.asarray(origin, float)
    lo = np.maximum(np.floor(ij.min(axis=0)).astype(int), 0)
    hi = np.minimum(np.ceil(ij.max(axis=0)).astype(int) + 1, np.asarray(shape))
    if np.any(hi <= lo):
        return np.zeros(0, int), np.zeros(0, int)
    N, c = edge_normals(ij)  # in index units: same normals, offsets in cells
    rows = np.arange(lo[0], hi[0], dtype=float)
    cols = np.arange(lo[1], hi[1], dtype=float)
    inside = np.ones((len(rows), len(cols)), bool)
    for (n0, n1), ck in zip(N, c):
        inside &= np.add.outer(n0 * rows, n1 * cols) <= ck + 1e-9
    I, J = np.nonzero(inside)
    return I + lo[0], J + lo[1]


def _mostly_safe(poly, mask, origin, resolution: float, fraction: float) -> bool:
    """Rasterised check (OpenCV, boundary cells included: stricter than cell centres)."""
    ij = poly / resolution - np.asarray(origin, float)
    lo = np.maximum(np.floor(ij.min(axis=0)).astype(int) - 1, 0)
    hi = np.minimum(np.ceil(ij.max(axis=0)).astype(int) + 2, np.asarray(mask.shape))
    if np.any(hi <= lo):
        return False
    canvas = np.zeros((hi[0] - lo[0], hi[1] - lo[1]), np.uint8)
    pts = np.round((ij - lo)[:, ::-1] * 256).astype(np.int32)  # (col, row), 8 fraction bits
    cv2.fillConvexPoly(canvas, pts, 1, lineType=cv2.LINE_8, shift=8)
    n = int(np.count_nonzero(canvas))
    if n == 0:
        return False
    safe = int(np.count_nonzero(canvas & mask[lo[0]:hi[0], lo[1]:hi[1]]))
    return safe >= fraction * n


def _shrink(poly: np.ndarray, by: float) -> np.ndarray:
    """Move every edge of a convex CCW polygon inwards by ``by`` (vectorised)."""
    N, c = edge_normals(poly)
    if len(N) != len(poly):
        return np.zeros((0, 2))
    c = c - by
    Np, cp = np.concatenate((N[-1:], N[:-1])), np.concatenate((c[-1:], c[:-1]))
    det = Np[:, 0] * N[:, 1] - Np[:, 1] * N[:, 0]
    if np.any(np.abs(det) < 1e-12):
        return np.zeros((0, 2))
    x = (cp * N[:, 1] - c * Np[:, 1]) / det
    y = (Np[:, 0] * c - N[:, 0] * cp) / det
    out = np.column_stack([x, y])
    e_old = np.concatenate((poly[1:], poly[:1])) - poly
    e_new = np.concatenate((out[1:], out[:1])) - out
    if np.any(np.einsum("ij,ij->i", e_old, e_new) <= 0):  # an edge vanished
        P = poly
        for n, ck in zip(N, c):
            P = clip(P, n, ck)
            if len(P) < 3:
                return np.zeros((0, 2))
        return P
    return out


def convex_pieces(mask: np.ndarray, origin, resolution: float,
                  settings: DecompositionSettings | None = None) -> list[np.ndarray]:
    """Convex inner approximations (world xy, CCW) of the safe regions of ``mask``."""
    s = settings or DecompositionSettings()
    mask = np.ascontiguousarray(mask, dtype=np.uint8)
    pieces = []
    for poly in outlines(mask, origin, resolution, s.simplify_px, s.min_area):
        for part in acd(poly, s.concavity):
            if abs(signed_area(part)) < s.min_area:
                continue
            P = whittle(part, tol=s.whittle_px * resolution)
            if len(P) < 3:
                continue
            P = reduce_vertices(P, s.max_vertices)
            for _ in range(6):  # check the inner approximation on the grid
                if _mostly_safe(P, mask, origin, resolution, s.min_safe_fraction):
                    break
                P = _shrink(P, 0.5 * resolution)
                if len(P) < 3:
                    break
            else:
                continue
            if len(P) >= 3:
                area = abs(signed_area(P))
                if area >= s.min_area:
                    pieces.append((area, P))
    pieces.sort(key=lambda ap: -ap[0])
    return [P for _, P in pieces[: s.max_footholds]]


def fit_planes(pieces: list[np.ndarray], height: np.ndarray, origin,
               resolution: float) -> list[tuple]:
    """Lift vertices onto the height layer and fit a plane through them (section 6.2).

    The plane is the least-squares ``z = g . (x, y) + z0`` through the lifted vertices;
    the halfspaces are the polygon's vertical edge planes. Returns H-form tuples
    ``(normal, offset, A, c)``.
    """
    if not pieces:
        return []
    V = np.vstack(pieces)
    z = grid.bilinear(height, origin, resolution, V)  # one lookup for all vertices
    good = np.isfinite(z)
    counts = np.array([len(P) for P in pieces])
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    x, y = np.where(good, V[:, 0], 0.0), np.where(good, V[:, 1], 0.0)
    zz, w = np.where(good, z, 0.0), good.astype(float)
    sums = np.add.reduceat(np.column_stack([x * x, x * y, x * w, y * y, y * w, w,
                                            x * zz, y * zz, zz]), starts, axis=0)
    out = []
    for k, P in enumerate(pieces):  # normal equations of z = g0 x + g1 y + z0
        sxx, sxy, sx, syy, sy, n, sxz, syz, sz = sums[k]
        if n < 3:
            continue
        M = np.array([[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]])
        try:
            g0, g1, z0 = np.linalg.solve(M, [sxz, syz, sz])
        except np.linalg.LinAlgError:
            continue
        N, c = edge_normals(P)
        out.append((np.array([-g0, -g1, 1.0]), float(z0), np.column_stack([N, np.zeros(len(N))]), c))
    return out


def to_footholds(planes: list[tuple]) -> FootholdSet:
    """The controller's value objects; degenerate or too steep planes are skipped."""
    out = []
    for normal, offset, A, c in planes:
        try:
            out.append(ConvexFoothold.from_hform(normal, offset, A, c))
        except ValueError:
            continue
    return FootholdSet(out)


def fit_footholds(pieces: list[np.ndarray], height: np.ndarray, origin,
                  resolution: float) -> FootholdSet:
    return to_footholds(fit_planes(pieces, height, origin, resolution))


def coverage(footholds, origin, shape, resolution: float) -> np.ndarray:
    """uint8 mask of the cells whose centres some foothold covers (figure 6.7 metric)."""
    out = np.zeros(shape, np.uint8)
    for f in footholds:
        poly = f.vertices[:, :2] if isinstance(f, ConvexFoothold) else np.asarray(f)
        I, J = covered_cells(poly, origin, shape, resolution)
        out[I, J] = 1
    return out
