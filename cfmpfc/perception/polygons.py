"""Planar polygon geometry for the convex decomposition (thesis 6.2, algorithms 1-2).

Polygons are ``(n, 2)`` float arrays of vertices in counter-clockwise order, no repeated
closing vertex. ``acd`` is approximate convex decomposition after Lien and Amato (2006)
for simple polygons (holes are opened into the boundary before, see decomposition.py):
split at the deepest pocket vertex until every piece is within the concavity limit.
``whittle`` cuts the convex hull of a nearly convex piece until no vertex of the piece
lies inside it (algorithm 1), each cut from the max-margin problem of eq. 6.4 solved by
rotating on the unit circle (algorithm 2).

Cut sign: the thesis writes the hinge as ``max(a'(v_i - v_j), 0)``; with its halfspace
``a'(x - v_i) <= 0`` that would penalise the vertices it keeps, so the penalty here is
on the vertices the cut removes, ``max(a'(v_j - v_i), 0)``, which is the stated intent
("contains as much of V as possible").
"""
from __future__ import annotations

import math

import cv2
import numpy as np

_EPS = 1e-12


def _next(a: np.ndarray) -> np.ndarray:
    """``np.roll(a, -1, axis=0)``, several times faster for small arrays."""
    return np.concatenate((a[1:], a[:1]))


def _prev(a: np.ndarray) -> np.ndarray:
    return np.concatenate((a[-1:], a[:-1]))


def signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(x[:-1] @ y[1:] - x[1:] @ y[:-1] + x[-1] * y[0] - x[0] * y[-1])


def ccw(poly: np.ndarray) -> np.ndarray:
    return poly if signed_area(poly) >= 0 else poly[::-1].copy()


def convex_hull_indices(points: np.ndarray) -> np.ndarray:
    """Indices of the counter-clockwise convex hull (OpenCV's Sklansky, collinear dropped)."""
    if len(points) < 3:
        return np.arange(len(points))
    idx = cv2.convexHull(points.astype(np.float32), clockwise=False, returnPoints=False)
    idx = idx[:, 0].astype(int)
    if len(idx) >= 3 and signed_area(points[idx]) < 0:
        idx = idx[::-1]
    return idx


def edge_normals(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals ``N`` and offsets ``c`` of a CCW convex polygon: ``N x <= c``."""
    e = _next(poly) - poly
    n = np.empty_like(e)
    n[:, 0], n[:, 1] = e[:, 1], -e[:, 0]
    length = np.hypot(n[:, 0], n[:, 1])
    keep = length > _EPS
    if not keep.all():
        n, length, poly = n[keep], length[keep], poly[keep]
    n /= length[:, None]
    return n, np.einsum("ij,ij->i", n, poly)


def is_convex(poly: np.ndarray) -> bool:
    """Whether a CCW polygon turns left (or goes straight) at every vertex."""
    e = _next(poly) - poly
    en = _next(e)
    return bool(np.all(e[:, 0] * en[:, 1] - e[:, 1] * en[:, 0] >= -1e-12))


def clip(poly: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """The convex polygon intersected with the halfplane ``a . x <= b`` (vectorised)."""
    s = poly @ a - b
    keep = s <= 0
    if keep.all():
        return poly
    nxt, s_next = _next(poly), _next(s)
    cross = ((s < 0) & (s_next > 0)) | ((s > 0) & (s_next < 0))
    t = np.where(cross, s, 0.0) / np.where(cross, s - s_next, 1.0)
    X = poly + (nxt - poly) * t[:, None]
    pts = np.stack((poly, X), axis=1)             # (n, 2, 2): vertex k, then its edge's cut
    out = pts[np.column_stack((keep, cross))]
    return out if len(out) >= 3 else np.zeros((0, 2))


# -- whittling (algorithms 1 and 2) -------------------------------------------------------
def make_cut(vertices: np.ndarray, i: int, a0: np.ndarray, tol: float = 5e-3,
             step: float = 0.3, beta: float = 0.5, max_iter: int = 100) -> np.ndarray:
    """Unit ``a`` minimising ``sum_j max(a'(v_j - v_i), 0)^2`` (eq. 6.4, algorithm 2).

    Rotates ``a`` on the unit circle against the tangential gradient with a
    backtracking line search. The trial rotation is the Newton step along the circle
    when the curvature there is positive (the cost is piecewise quadratic, so this
    lands on the optimum in a few steps), else ``step`` as in algorithm 2. Stops when
    the tangential part of the gradient is below ``tol`` times its norm.
    """
    d = np.delete(vertices, i, axis=0) - vertices[i]
    dx, dy = d[:, 0].copy(), d[:, 1].copy()

    def f(c, s):
        h = dx * c + dy * s
        np.maximum(h, 0.0, out=h)
        return float(h @ h), h

    # initial guess: the closest face's normal, improved by one vectorised sweep of
    # angles around it (cheap, and it leaves the solver only the last digits)
    base = math.atan2(a0[1], a0[0])
    ang = base + np.linspace(-0.5 * np.pi, 0.5 * np.pi, 33)
    H = np.maximum(np.outer(np.cos(ang), dx) + np.outer(np.sin(ang), dy), 0.0)
    best = float(ang[int(np.argmin(np.einsum("ij,ij->i", H, H)))])
    xc, xs = math.cos(best), math.sin(best)
    fx, h = f(xc, xs)
    for _ in range(max_iter):
        gx, gy = 2.0 * float(h @ dx), 2.0 * float(h @ dy)
        theta = gx * xs - gy * xc  # (grad f - x <grad f, x>) x x, as a scalar
        if abs(theta) <= tol * max(math.hypot(gx, gy), 1e-300):
            break
        tang = dy * xc - dx * xs  # d . x_perp
        curv = 2.0 * (float(tang[h > 0] @ tang[h > 0]) - fx)
        angle = math.copysign(step, theta) if curv <= 0 else max(-step, min(step, theta / curv))
        while True:
            ca, sa = math.cos(angle), math.sin(angle)
            yc, ys = ca * xc - sa * xs, sa * xc + ca * xs
            r = math.hypot(yc, ys)  # re-normalise against drift
            yc, ys = yc / r, ys / r
            fy, hy = f(yc, ys)
            if fy <= fx or abs(angle) < 1e-12:
                break
            angle *= beta
        if fy > fx:
            break
        xc, xs, fx, h = yc, ys, fy, hy
    return np.array([xc, xs])


def whittle(vertices: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Convex polygon inside ``vertices`` (a simple CCW polygon), after algorithm 1.

    Algorithm 1 stops once no vertex lies in the interior of the result; a vertex less
    than ``tol`` inside counts as on the boundary (with outlines simplified to about a
    cell, cutting for shallower notches only costs time). For pieces that are far from
    convex an edge can still cross the result with both ends outside it, so a last
    pass cuts along any such edge: the result is then inside the polygon.
    """
    V = np.asarray(vertices, float)
    if len(V) >= 3 and is_convex(V):
        return V
    P = V[convex_hull_indices(V)]
    if len(P) < 3:
        return np.zeros((0, 2))
    N, c = edge_normals(P)
    slack = c[None, :] - V @ N.T  # distance of every vertex to every face of P
    depth = slack.min(axis=1)
    inside = depth > tol
    for i in np.argsort(-depth, kind="stable"):
        if not inside[i]:
            continue  # on or outside the boundary of P
        a = make_cut(V, int(i), N[int(np.argmin(slack[i]))])
        P = clip(P, a, float(a @ V[i]))
        if len(P) < 3:
            return np.zeros((0, 2))
        N, c = edge_normals(P)
        slack = c[None, :] - V @ N.T
        inside = slack.min(axis=1) > tol
    for _ in range(len(V)):
        k = _crossing_edge(P, V, max(tol, 1e-9))
        if k < 0:
            break
        a, b = V[k], V[(k + 1) % len(V)]
        n = np.array([b[1] - a[1], a[0] - b[0]])  # outward normal of a CCW edge
        n /= np.linalg.norm(n)
        P = clip(P, n, float(n @ a))
        if len(P) < 3:
            return np.zeros((0, 2))
    return P


def _crossing_edge(P: np.ndarray, V: np.ndarray, tol: float) -> int:
    """An edge of the polygon V that passes through the interior of the convex P, or -1.

    Separating-axis test: an edge misses the interior if both its ends are beyond one
    face of P, or if P lies on one side of the edge's line. Of the edges that cross,
    the one reaching deepest into P is returned.
    """
    N, c = edge_normals(P)
    slack = c[None, :] - V @ N.T            # > 0: inside that face
    beyond = slack <= tol
    sep_face = np.any(beyond & np.concatenate((beyond[1:], beyond[:1])), axis=1)
    if sep_face.all():
        return -1
    D = _next(V) - V
    rel_x = P[None, :, 0] - V[:, None, 0]
    rel_y = P[None, :, 1] - V[:, None, 1]
    side = D[:, None, 0] * rel_y - D[:, None, 1] * rel_x  # > 0: P vertex left of the edge
    scale = tol * np.hypot(D[:, 0], D[:, 1])[:, None]
    sep_line = np.all(side >= -scale, axis=1) | np.all(side <= scale, axis=1)
    crossing = ~(sep_face | sep_line)
    if not crossing.any():
        return -1
    mid = V + 0.5 * D
    depth = (c[None, :] - mid @ N.T).min(axis=1)
    return int(np.flatnonzero(crossing)[np.argmax(depth[crossing])])


def reduce_vertices(poly: np.ndarray, max_vertices: int, min_turn: float = 1e-4) -> np.ndarray:
    """Drop vertices of a convex polygon, least area lost first; the result is inside it."""
    P = poly
    tiny = min_turn * max(abs(signed_area(P)), _EPS)  # near-collinear vertices go too
    while len(P) > 3:
        prev, nxt = _prev(P), _next(P)
        tri = 0.5 * np.abs((P[:, 0] - prev[:, 0]) * (nxt[:, 1] - prev[:, 1])
                           - (P[:, 1] - prev[:, 1]) * (nxt[:, 0] - prev[:, 0]))
        k = int(np.argmin(tri))
        if len(P) <= max_vertices and tri[k] > tiny:
            break
        P = np.delete(P, k, axis=0)
    return P


# -- approximate convex decomposition ----------------------------------------------------
def pocket_concavity(poly: np.ndarray, hull_idx: np.ndarray) -> np.ndarray:
    """Each vertex's distance to the hull edge (bridge) that closes its pocket."""
    n = len(poly)
    hs = np.sort(hull_idx)
    k = np.searchsorted(hs, np.arange(n), side="right") - 1  # -1: before the first
    a = hs[k]                                             # wraps to the last one
    b = hs[(k + 1) % len(hs)]
    e = poly[b] - poly[a]
    rel = poly - poly[a]
    length = np.hypot(e[:, 0], e[:, 1])
    conc = np.abs(rel[:, 0] * e[:, 1] - rel[:, 1] * e[:, 0]) / np.maximum(length, _EPS)
    conc[hs] = 0.0
    return conc


def _orient(a, b, c):
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])


def _crossings(p: np.ndarray, Q: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(K, n)``: does segment p-Q[k] properly cross edge A[e]-B[e] (touching excluded)."""
    P = p[None, None, :]
    Qk = Q[:, None, :]
    Ae, Be = A[None, :, :], B[None, :, :]
    d1, d2 = _orient(Ae, Be, P), _orient(Ae, Be, Qk)
    d3, d4 = _orient(P, Qk, Ae), _orient(P, Qk, Be)
    return (d1 * d2 < -_EPS) & (d3 * d4 < -_EPS)


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Crossing-number point-in-polygon for many points."""
    x, y = points[:, 0:1], points[:, 1:2]
    a, b = poly, _next(poly)
    ay, by = a[None, :, 1], b[None, :, 1]
    straddle = (ay > y) != (by > y)
    xint = a[None, :, 0] + (y - ay) * (b[None, :, 0] - a[None, :, 0]) / np.where(by != ay, by - ay, 1.0)
    return (np.count_nonzero(straddle & (x < xint), axis=1) % 2) == 1


def _best_diagonal(poly: np.ndarray, r: int, conc: np.ndarray, limit: float,
                   batch: int = 8) -> int | None:
    """The cheapest valid cut from notch ``r``: short, and ending at another notch.

    Candidates are tried cheapest first, a few at a time, so the (candidates x edges)
    visibility test rarely runs on more than a handful.
    """
    n = len(poly)
    idx = np.arange(n)
    gap = (idx - r) % n
    cand = idx[(gap != 0) & (gap != 1) & (gap != n - 1)]
    if len(cand) == 0:
        return None
    p = poly[r]
    dist = np.hypot(poly[cand, 0] - p[0], poly[cand, 1] - p[1])
    cand = cand[np.argsort(dist / (1.0 + conc[cand] / max(limit, _EPS)), kind="stable")]
    A, B = poly, _next(poly)
    for k in range(0, len(cand), batch):
        chunk = cand[k:k + batch]
        ok = ~np.any(_crossings(p, poly[chunk], A, B), axis=1)
        ok &= _inside(0.5 * (p + poly[chunk]), poly)
        if ok.any():
            return int(chunk[np.argmax(ok)])
    return None


def acd(poly: np.ndarray, concavity: float, max_pieces: int = 64) -> list[np.ndarray]:
    """Split a simple CCW polygon until every piece's pocket depth is <= ``concavity``."""
    out: list[np.ndarray] = []
    stack = [ccw(np.asarray(poly, float))]
    while stack:
        P = stack.pop()
        if len(P) < 3:
            continue
        if len(out) + len(stack) >= max_pieces or is_convex(P):
            out.append(P)
            continue
        conc = pocket_concavity(P, convex_hull_indices(P))
        r = int(np.argmax(conc))
        if conc[r] <= concavity:
            out.append(P)
            continue
        s = _best_diagonal(P, r, conc, concavity)
        if s is None:
            out.append(P)
            continue
        i, j = sorted((r, s))
        first = P[i:j + 1]
        second = np.vstack([P[j:], P[:i + 1]])
        stack.extend([first, second])
    return out
