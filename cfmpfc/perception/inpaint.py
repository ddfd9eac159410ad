"""Filling unknown cells before segmentation (thesis 7.3, table 6.1).

Navier-Stokes (OpenCV, Bertalmio et al. 2001) continues value and gradient into the
hole: right where the camera simply did not look. Least-neighbouring-value repeatedly
gives an unknown cell the lowest known neighbour: conservative where holes are
occlusions behind edges, as in the stepping-stone scenes.
"""
from __future__ import annotations

import cv2
import numpy as np

METHODS = ("ns", "lnv")
_KERNEL3 = np.ones((3, 3), np.uint8)


def inpaint(height: np.ndarray, method: str = "ns", radius: float = 3.0) -> np.ndarray | None:
    """A finite float32 copy of ``height`` with NaN/inf cells filled.

    Returns ``None`` when there is nothing to extrapolate from (no finite cell).
    """
    h = np.asarray(height, dtype=np.float32)
    bad = ~np.isfinite(h)
    if not bad.any():
        return h.copy()
    if bad.all():
        return None
    if method == "ns":
        return _navier_stokes(h, bad, radius)
    if method == "lnv":
        return least_neighbouring_value(h, bad)
    raise ValueError(f"method: expected one of {METHODS}, got {method!r}")


def _navier_stokes(h: np.ndarray, bad: np.ndarray, radius: float) -> np.ndarray:
    # OpenCV needs finite input; shift to a zero mean so float32 keeps millimetres
    ref = float(np.median(h[~bad]))
    src = np.where(bad, 0.0, h - ref).astype(np.float32)
    out = cv2.inpaint(src, bad.astype(np.uint8), radius, cv2.INPAINT_NS)
    out += ref
    out[~bad] = h[~bad]
    return out


def least_neighbouring_value(h: np.ndarray, bad: np.ndarray | None = None) -> np.ndarray:
    """Grow known cells inwards, each unknown cell taking its lowest known neighbour."""
    if bad is None:
        bad = ~np.isfinite(h)
    out = np.where(bad, np.inf, h).astype(np.float32)
    for it in range(sum(h.shape)):
        low = cv2.erode(out, _KERNEL3, borderType=cv2.BORDER_REPLICATE)  # min filter
        np.copyto(out, low, where=np.isinf(out))  # known cells keep their value
        if it % 4 == 3 and not np.isinf(out).any():
            break
    left = np.isinf(out)
    if left.any():  # disconnected leftovers (cannot happen with one finite cell)
        out[left] = np.min(out[~left])
    return out
