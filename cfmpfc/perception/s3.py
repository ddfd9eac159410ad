"""Stable Steppability Segmentation (thesis 6.1, parameters of table B.4).

    S_k = clean([ (prod_i c_i(E_k))^(1/M) + k_hyst S_{k-1} ] > k_safe),
    clean(S) = open(close(erode(S)))

The map is median-filtered first (outliers), every criterion sees the same filtered
map, and the previous mask is shifted with the map's motion before it adds hysteresis.
The erosion kernel is an ellipse of radius ``margin_px`` (4 px: 10 cm at 2.5 cm), the
foot's length plus swing tracking error. S3 also keeps the smoothed, inpainted height
layer that the controller uses to look up footstep heights (section 7.3).

With the geometric mean of M = 2 criteria, a slope on otherwise flat ground is unsafe
when ``cos^2(slope) < k_safe^2``, i.e. beyond about 46 deg; the thesis's "about 33 deg"
(``cos^2 = 0.7``) reads the threshold on c_inc alone. The equation is implemented as
written; ``inclination_limit_deg`` gives the effective limit.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from cfmpfc.perception import grid
from cfmpfc.perception.criteria import Criterion, CurvatureCriterion, InclinationCriterion
from cfmpfc.perception.inpaint import METHODS


@dataclass(frozen=True)
class S3Settings:
    """S3 parameters; defaults are table B.4's simulation column."""

    hysteresis: float = 0.4        # k_hyst
    threshold: float = 0.7         # k_safe
    margin_px: int = 4             # safety-margin (erosion) radius
    log_sigma_px: float = 2.0      # sigma_LoG of c_curve
    curvature_scale: float = 5.0   # alpha_c
    inclination_window_px: int = 5
    median_px: int = 5             # outlier filter before the criteria (3 or 5)
    clean_px: int = 3              # close/open kernel
    inpainting: str = "lnv"        # "ns" on hardware
    height_sigma_px: float = 1.0   # smoothing of the footstep-height layer

    def __post_init__(self):
        checks = {
            "hysteresis": 0 <= self.hysteresis <= 1,
            "threshold": 0 < self.threshold < 1,
            "margin_px": isinstance(self.margin_px, int) and 0 <= self.margin_px <= 50,
            "log_sigma_px": np.isfinite(self.log_sigma_px) and self.log_sigma_px > 0,
            "curvature_scale": np.isfinite(self.curvature_scale) and self.curvature_scale >= 0,
            "inclination_window_px": isinstance(self.inclination_window_px, int)
            and self.inclination_window_px >= 3 and self.inclination_window_px % 2 == 1,
            "median_px": self.median_px in (0, 1, 3, 5),
            "clean_px": isinstance(self.clean_px, int) and 0 <= self.clean_px <= 15,
            "inpainting": self.inpainting in METHODS,
            "height_sigma_px": np.isfinite(self.height_sigma_px) and self.height_sigma_px >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"{name}: invalid value {getattr(self, name)!r}")

    @classmethod
    def simulation(cls, **kw) -> "S3Settings":
        return cls(**kw)

    @classmethod
    def hardware(cls, **kw) -> "S3Settings":
        base = dict(hysteresis=0.6, inpainting="ns")
        base.update(kw)
        return cls(**base)

    @property
    def inclination_limit_deg(self) -> float:
        """Steepest safe plane when the curvature score is 1 (two criteria)."""
        return float(np.degrees(np.arccos(self.threshold)))

    def criteria(self) -> list[Criterion]:
        return [CurvatureCriterion(self.log_sigma_px, self.curvature_scale),
                InclinationCriterion(self.inclination_window_px)]


def _ellipse(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def clean(mask: np.ndarray, margin_px: int, clean_px: int) -> np.ndarray:
    """open(close(erode(S))) on a uint8 mask; outside the map counts as safe."""
    out = mask
    if margin_px > 0:
        out = cv2.erode(out, _ellipse(margin_px), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    if clean_px > 1:
        k = np.ones((clean_px, clean_px), np.uint8)
        out = cv2.morphologyEx(out, cv2.MORPH_CLOSE, k, borderType=cv2.BORDER_REPLICATE)
        out = cv2.morphologyEx(out, cv2.MORPH_OPEN, k, borderType=cv2.BORDER_REPLICATE)
    return out


@dataclass
class S3Result:
    """Safe mask (uint8 0/1), fused score, smoothed height layer, all at ``origin``."""

    mask: np.ndarray
    score: np.ndarray
    height: np.ndarray
    origin: tuple[int, int]
    resolution: float

    def height_at(self, xy) -> np.ndarray:
        """Footstep height lookup on the smoothed, inpainted map (section 7.3)."""
        return grid.bilinear(self.height, self.origin, self.resolution, xy)


@dataclass
class S3:
    """Stateful S3: keeps the previous mask (and where it was) for the hysteresis."""

    settings: S3Settings = field(default_factory=S3Settings)
    criteria: Sequence[Criterion] | None = None
    _prev: np.ndarray | None = field(default=None, init=False, repr=False)
    _prev_origin: tuple[int, int] | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        if self.criteria is None:
            self.criteria = self.settings.criteria()
        if len(self.criteria) == 0:
            raise ValueError("criteria: S3 needs at least one safety criterion")

    def reset(self) -> None:
        self._prev, self._prev_origin = None, None

    def previous(self, origin, shape) -> np.ndarray | None:
        """The last mask moved to ``origin`` (cells new to the map were not safe)."""
        if self._prev is None or self._prev.shape != tuple(shape):
            return None
        return grid.shift(self._prev, self._prev_origin, origin, 0)

    def segment(self, elevation: np.ndarray, resolution: float, origin=(0, 0)) -> S3Result:
        """Segment a finite (inpainted) map; call once per frame, in order."""
        s = self.settings
        origin = (int(origin[0]), int(origin[1]))
        e = np.ascontiguousarray(elevation, dtype=np.float32)
        ref = float(np.median(e))
        e = e - ref  # filters in float32 keep sub-millimetre detail near zero
        if s.median_px > 1 and min(e.shape) >= s.median_px:
            e = cv2.medianBlur(e, s.median_px)
        # continue the map linearly past its border (point reflection), so that the
        # filters see no fake crease or ridge there as the map moves
        pad = min(int(np.ceil(3 * s.log_sigma_px)) + s.inclination_window_px // 2 + 1, min(e.shape) - 1)
        ep = np.pad(e, pad, mode="reflect", reflect_type="odd") if pad > 0 else e
        inner = (slice(pad, pad + e.shape[0]), slice(pad, pad + e.shape[1]))
        score = None
        for criterion in self.criteria:
            c = np.asarray(criterion(ep, resolution), np.float32)
            c = c[inner] if c.shape == ep.shape else c
            score = c.copy() if score is None else score * c
        m = len(self.criteria)
        if m == 2:
            np.sqrt(score, out=score)
        elif m > 2:
            np.power(score, 1.0 / m, out=score)
        total = score
        prev = self.previous(origin, e.shape)
        if prev is not None and s.hysteresis > 0:
            total = score + s.hysteresis * prev
        mask = clean((total > s.threshold).astype(np.uint8), s.margin_px, s.clean_px)
        self._prev, self._prev_origin = mask, origin
        height = e if s.height_sigma_px == 0 else cv2.GaussianBlur(e, (0, 0), s.height_sigma_px)
        return S3Result(mask, score, height + ref, origin, float(resolution))
