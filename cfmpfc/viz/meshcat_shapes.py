"""Plain-numpy geometry for meshcat scenes: poses, foothold prisms, checked point arrays.

Kept apart from the viewer so the shapes can be tested without a meshcat server, and so
the viewer module stays about the scene graph rather than triangle bookkeeping.
"""
from __future__ import annotations

import numpy as np


def points3(name: str, value, min_count: int = 1) -> np.ndarray:
    """``value`` as a finite (k, 3) float array, k >= min_count; ValueError naming ``name``."""
    pts = np.asarray(value, float)
    if pts.ndim == 1 and pts.shape == (3,):
        pts = pts[None]
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < min_count:
        raise ValueError(f"{name}: expected an array of shape (k, 3) with k >= {min_count}, "
                         f"got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{name}: contains NaN or inf")
    return pts


def pose(translation, yaw: float = 0.0) -> np.ndarray:
    """4x4 homogeneous transform: rotation ``yaw`` about z, then ``translation``."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = translation
    return T


def polygon_normal(vertices: np.ndarray) -> np.ndarray:
    """Unit normal of a planar polygon by Newell's method (follows the vertex winding)."""
    v, w = vertices, np.roll(vertices, -1, axis=0)
    n = np.array([np.sum((v[:, 1] - w[:, 1]) * (v[:, 2] + w[:, 2])),
                  np.sum((v[:, 2] - w[:, 2]) * (v[:, 0] + w[:, 0])),
                  np.sum((v[:, 0] - w[:, 0]) * (v[:, 1] + w[:, 1]))])
    norm = np.linalg.norm(n)
    if norm < 1e-12:
        raise ValueError("polygon: vertices are collinear or repeated (no area)")
    return n / norm


def prism(vertices, thickness: float, lift: float = 0.0, normal=None):
    """(points, faces) of a convex polygon extruded by ``thickness`` along its normal.

    The bottom face sits ``lift`` above the polygon, so a foothold drawn on top of its
    box does not z-fight with the box face. ``normal`` defaults to the winding normal,
    flipped to point up (z >= 0) so a clockwise polygon still extrudes upwards.
    """
    v = points3("vertices", vertices, min_count=3)
    if not (np.isfinite(thickness) and thickness > 0):
        raise ValueError(f"thickness: expected a positive value, got {thickness!r}")
    n = polygon_normal(v) if normal is None else np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    if normal is None and n[2] < 0:
        n = -n
    k = len(v)
    bottom = v + lift * n
    top = bottom + thickness * n
    fan = [[0, i, i + 1] for i in range(1, k - 1)]
    faces = ([[k + a, k + b, k + c] for a, b, c in fan]                 # top
             + [[a, c, b] for a, b, c in fan]                           # bottom
             + [f for i in range(k) for f in ([i, (i + 1) % k, k + (i + 1) % k],
                                              [i, k + (i + 1) % k, k + i])])  # sides
    return np.vstack([bottom, top]), np.array(faces, dtype=np.uint32)


def rgb(color) -> int:
    """An ``0xRRGGBB`` int from an int or an (r, g, b[, a]) tuple of floats in [0, 1]."""
    if isinstance(color, (int, np.integer)):
        if not 0 <= int(color) <= 0xFFFFFF:
            raise ValueError(f"color: expected 0x000000..0xFFFFFF, got {color!r}")
        return int(color)
    c = np.asarray(color, float)
    if c.shape not in ((3,), (4,)) or not np.all((c >= 0) & (c <= 1)):
        raise ValueError(f"color: expected an int or 3-4 floats in [0, 1], got {color!r}")
    r, g, b = (np.round(c[:3] * 255)).astype(int)
    return int(r) << 16 | int(g) << 8 | int(b)
