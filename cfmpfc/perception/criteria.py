"""Pixel-wise safety criteria for S3 (thesis 6.1.1-6.1.2) and the filters behind them.

A criterion is any callable ``criterion(elevation, resolution) -> scores`` taking the
filtered, inpainted float32 map and returning scores in [0, 1] of the same shape (1 is
safe). S3 combines any number of them by their geometric mean, so a learned or semantic
score plugs in next to the geometric ones.

Local plane fits use the covariance of the cell positions in a window (Grandia et al.
2022). On a regular grid the x/y part of that covariance is a constant ``a I``, so the
smallest eigenpair has a closed form: with ``p = cov(x, z)``, ``q = cov(y, z)``,
``r = var(z)``, ``lambda = (a + r)/2 - sqrt(((a - r)/2)^2 + p^2 + q^2)`` and the normal
is proportional to ``(-p, -q, a - lambda)``. No per-cell eigen-solver is needed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

Criterion = Callable[[np.ndarray, float], np.ndarray]

# thesis eq. 6.1: mean of the 8 neighbours minus the centre
LAPLACIAN_6_1 = np.array([[1, 1, 1], [1, -8, 1], [1, 1, 1]], np.float32) / 8.0


def plane_moments(elevation: np.ndarray, window: int, resolution: float):
    """Per-cell ``(a, p, q, r)`` of the window covariance described in the module doc."""
    z = elevation.astype(np.float32)
    k = np.arange(window, dtype=np.float32) - (window - 1) / 2
    d = k * resolution
    n = float(window * window)
    a = float(np.mean(d ** 2))
    ones = np.ones(window, np.float32)
    border = cv2.BORDER_REFLECT
    mean = cv2.boxFilter(z, -1, (window, window), borderType=border)
    mean2 = cv2.boxFilter(z * z, -1, (window, window), borderType=border)
    # rows are x (i), columns y (j); sepFilter2D takes (kernelX = columns, kernelY = rows)
    p = cv2.sepFilter2D(z, -1, ones, d, borderType=border) / n
    q = cv2.sepFilter2D(z, -1, d, ones, borderType=border) / n
    r = np.maximum(mean2 - mean * mean, 0.0)
    return a, p, q, r


def normal_z_and_roughness(elevation: np.ndarray, window: int, resolution: float):
    """``n_z`` of the local plane and the rms distance of the window to it."""
    a, p, q, r = plane_moments(elevation, window, resolution)
    pq = p * p + q * q
    half = 0.5 * (a - r)
    lam = 0.5 * (a + r) - np.sqrt(half * half + pq)
    u = a - lam
    nz2 = np.divide(u * u, u * u + pq, out=np.ones_like(u), where=(u * u + pq) > 0)
    return np.sqrt(nz2), np.sqrt(np.maximum(lam, 0.0))


@dataclass(frozen=True)
class CurvatureCriterion:
    """``min(1, exp(-alpha_c LoG(E)))`` (eq. 6.2): unsafe below edges, not above them.

    The Laplacian (kernel 6.1 of the Gaussian-smoothed map, in metres) is divided by
    the cell size, so ``alpha_c`` weighs a dimensionless change of slope per cell. With
    sigma 2 px and alpha_c 5 this marks about 5 cm below a 10-15 cm edge (plus the
    safety margin), leaving some of a 40 cm stair tread, the thesis's traversable
    minimum (fig. 7.4); dividing by the cell area instead would also reject 40 cm
    treads and every noisy patch.
    """

    sigma_px: float = 2.0
    alpha: float = 5.0

    def __call__(self, elevation: np.ndarray, resolution: float) -> np.ndarray:
        smooth = cv2.GaussianBlur(elevation, (0, 0), self.sigma_px, borderType=cv2.BORDER_REFLECT)
        log = cv2.filter2D(smooth, -1, LAPLACIAN_6_1, borderType=cv2.BORDER_REFLECT)
        log *= -self.alpha / resolution
        np.minimum(log, 0.0, out=log)
        return np.exp(log)


@dataclass(frozen=True)
class InclinationCriterion:
    """``n_z^2`` of the covariance normal (eq. 6.3): 0.7 rejects slopes over ~33 deg."""

    window_px: int = 5

    def __call__(self, elevation: np.ndarray, resolution: float) -> np.ndarray:
        a, p, q, r = plane_moments(elevation, self.window_px, resolution)
        pq = p * p + q * q
        half = 0.5 * (a - r)
        u = a - (0.5 * (a + r) - np.sqrt(half * half + pq))
        uu = u * u
        return np.divide(uu, uu + pq, out=np.ones_like(uu), where=(uu + pq) > 0)


@dataclass(frozen=True)
class RoughnessCriterion:
    """``exp(-(rms / scale)^2)``: room for more criteria, e.g. grass or rubble."""

    window_px: int = 5
    scale: float = 0.02

    def __call__(self, elevation: np.ndarray, resolution: float) -> np.ndarray:
        _, rough = normal_z_and_roughness(elevation, self.window_px, resolution)
        return np.exp(-(rough / self.scale) ** 2)


class MaskCriterion:
    """A fixed score image (e.g. a semantic 'do not step here' mask) of the map's shape.

    S3 hands criteria its map padded by the same number of cells on every side; the
    scores are then padded alike (edge values). Other shapes are resized.
    """

    def __init__(self, scores: np.ndarray):
        self.scores = np.clip(np.asarray(scores, np.float32), 0.0, 1.0)

    def __call__(self, elevation: np.ndarray, resolution: float) -> np.ndarray:
        if self.scores.shape == elevation.shape:
            return self.scores
        d0 = elevation.shape[0] - self.scores.shape[0]
        d1 = elevation.shape[1] - self.scores.shape[1]
        if d0 == d1 and d0 > 0 and d0 % 2 == 0:
            return np.pad(self.scores, d0 // 2, mode="edge")
        return cv2.resize(self.scores, elevation.shape[::-1], interpolation=cv2.INTER_NEAREST)
