"""Robot-centric elevation mapping (Fankhauser et al. 2018; thesis 4.5 and 7.1.2).

The map is a grid of heights with variances, centred on the robot and moved in whole
cells as the robot walks, so nothing is ever resampled. Each point cloud updates every
cell it hits with the one-dimensional Kalman filter of eq. 4.31. Several points in one
cell are fused at once with their information-weighted mean, which equals fusing them
one after another. Following Fankhauser et al., a point far from the estimate
(Mahalanobis distance over a threshold; here with the innovation variance, estimate
plus measurement, so noisy far-range points are not all outliers of a confident cell)
is not fused but inflates the cell's variance,
so a new obstacle, or ground that was hidden, takes over a cell after a few frames,
while things that only pass through (a box in mid-air) leave little trace. The stance
foot corrects state-estimate z drift before each cloud (section 7.1.2).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from cfmpfc.perception import grid


def _check(obj, rules: dict) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.name in rules and not rules[f.name](value):
            raise ValueError(f"{f.name}: invalid value {value!r}")


@dataclass(frozen=True)
class MappingSettings:
    """Elevation map settings; defaults are the thesis's simulation column (table B.4)."""

    length: float = 2.5            # m, side of the square map
    resolution: float = 0.025      # m per cell
    noise_base: float = 0.002      # m, range noise model sigma = base + quad * range^2
    noise_quadratic: float = 0.005   # 1/m (D455: about 2 % of range at 4 m)
    min_variance: float = 1e-6     # m^2, floor of a cell's variance
    max_variance: float = 0.05     # m^2, cells beyond this are unknown again
    motion_variance: float = 4e-5  # m^2 of variance growth per metre walked
    time_variance: float = 1e-6    # m^2 of variance growth per second
    mahalanobis_threshold: float = 3.0
    multi_height_variance: float = 2e-4  # m^2 added per point far from the estimate
    max_drift_step: float = 0.05   # m, larger corrections are refused (foot not on the map)
    drift_window_px: int = 4       # median window around the stance contact (7.1.2)
    max_points: int = 200_000      # larger clouds are subsampled (deterministically)
    max_range: float = 6.0         # m

    def __post_init__(self):
        pos = lambda v: np.isfinite(v) and v > 0  # noqa: E731
        nonneg = lambda v: np.isfinite(v) and v >= 0  # noqa: E731
        _check(self, {
            "length": pos, "resolution": lambda v: pos(v) and v < self.length,
            "noise_base": nonneg, "noise_quadratic": nonneg, "min_variance": pos,
            "max_variance": lambda v: pos(v) and v > self.min_variance,
            "motion_variance": nonneg, "time_variance": nonneg,
            "mahalanobis_threshold": pos, "multi_height_variance": nonneg, "max_drift_step": pos,
            "drift_window_px": lambda v: isinstance(v, int) and v >= 1,
            "max_points": lambda v: isinstance(v, int) and v >= 1, "max_range": pos})
        if self.noise_base == 0 and self.noise_quadratic == 0:
            raise ValueError("noise_base: the noise model needs a positive term")

    @property
    def shape(self) -> tuple[int, int]:
        n = int(round(self.length / self.resolution))
        return n, n

    @classmethod
    def simulation(cls, **kw) -> "MappingSettings":
        return cls(**kw)

    @classmethod
    def hardware(cls, **kw) -> "MappingSettings":
        """3 m at 3 cm (table B.4), with a noisier sensor."""
        base = dict(length=3.0, resolution=0.03, noise_base=0.004, noise_quadratic=0.008)
        base.update(kw)
        return cls(**base)


def outside_boxes(points: np.ndarray, boxes) -> np.ndarray:
    """Which points lie outside all oriented boxes ``(center, half_extents, R_world_box)``.

    Used to crop the robot's own legs out of the cloud (section 7.1.2).
    """
    keep = np.ones(len(points), bool)
    for center, half, R in boxes:
        local = (points - np.asarray(center, float)) @ np.asarray(R, float)
        keep &= ~np.all(np.abs(local) <= np.asarray(half, float), axis=1)
    return keep


class ElevationMap:
    """Heights (NaN = unknown) and variances on a robot-centred grid."""

    def __init__(self, settings: MappingSettings | None = None, center_xy=(0.0, 0.0)):
        self.settings = settings or MappingSettings()
        self.shape = self.settings.shape
        self.resolution = self.settings.resolution
        self.origin = grid.origin_for(center_xy, self.shape, self.resolution)
        self.height = np.full(self.shape, np.nan)
        self.variance = np.full(self.shape, np.inf)
        self._rng = np.random.default_rng(0)

    # -- motion -------------------------------------------------------------------
    def move_to(self, center_xy) -> None:
        """Re-centre the map on the robot (whole-cell shifts, new cells unknown)."""
        new = grid.origin_for(center_xy, self.shape, self.resolution)
        if new != self.origin:
            self.height = grid.shift(self.height, self.origin, new, np.nan)
            self.variance = grid.shift(self.variance, self.origin, new, np.inf)
            self.origin = new

    def predict(self, dt: float, distance: float) -> None:
        """Variance growth with time and with the distance the robot moved."""
        s = self.settings
        grow = s.time_variance * max(dt, 0.0) + s.motion_variance * max(distance, 0.0)
        self.variance += grow
        self._forget()

    def _forget(self) -> None:
        lost = ~(self.variance <= self.settings.max_variance)
        self.height[lost] = np.nan
        self.variance[lost] = np.inf

    # -- drift correction ---------------------------------------------------------
    def correct_drift(self, stance_xyz) -> float | None:
        """Shift all heights by (stance height - median map height at the contact).

        Returns the shift applied, or ``None`` when the contact has no map data or the
        shift exceeds ``max_drift_step`` (the foot is on something the map does not
        show as ground under it, e.g. an obstacle seen in mid-air).
        """
        p = np.asarray(stance_xyz, float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            return None
        w = self.settings.drift_window_px
        ij = grid.to_index(p, self.origin, self.resolution)
        i0 = int(np.floor(ij[0] + 0.5)) - w // 2
        j0 = int(np.floor(ij[1] + 0.5)) - w // 2
        if i0 < 0 or j0 < 0 or i0 + w > self.shape[0] or j0 + w > self.shape[1]:
            return None
        patch = self.height[i0:i0 + w, j0:j0 + w]
        if not np.any(np.isfinite(patch)):
            return None
        dz = float(p[2] - np.nanmedian(patch))
        if abs(dz) > self.settings.max_drift_step:
            return None
        self.height += dz
        return dz

    # -- measurement update -------------------------------------------------------
    def integrate(self, points_sensor, rotation, translation, crop_boxes=()) -> str:
        """Fuse a cloud given in the sensor frame at pose ``(rotation, translation)``.

        Returns a status: ``ok``, ``empty_cloud``, ``bad_cloud`` (not an (n, 3) array),
        ``no_points_in_map``, ``subsampled``.
        """
        s = self.settings
        if points_sensor is None:
            return "empty_cloud"
        try:
            pts = np.asarray(points_sensor, float)
            pts = pts.reshape(-1, 3) if pts.size else np.zeros((0, 3))
        except (TypeError, ValueError):
            return "bad_cloud"
        status = "ok"
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) > s.max_points:
            pts = pts[self._rng.choice(len(pts), s.max_points, replace=False)]
            status = "subsampled"
        rng_ = np.linalg.norm(pts, axis=1)
        pts, rng_ = pts[rng_ <= s.max_range], rng_[rng_ <= s.max_range]
        if len(pts) == 0:
            return "empty_cloud"
        world = pts @ np.asarray(rotation, float).T + np.asarray(translation, float)
        if crop_boxes:
            keep = outside_boxes(world, crop_boxes)
            world, rng_ = world[keep], rng_[keep]
        ij = np.floor(world[:, :2] / self.resolution + 0.5).astype(np.int64) - np.asarray(self.origin)
        inside = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] < self.shape[1])
        if not np.any(inside):
            return "no_points_in_map"
        ij, z, rng_ = ij[inside], world[inside, 2], rng_[inside]
        sigma = s.noise_base + s.noise_quadratic * rng_ ** 2
        var_p = np.maximum(sigma ** 2, s.min_variance)
        self._fuse(ij[:, 0] * self.shape[1] + ij[:, 1], z, var_p)
        return status

    def _fuse(self, flat: np.ndarray, z: np.ndarray, var_p: np.ndarray) -> None:
        s = self.settings
        n = self.height.size
        h = self.height.reshape(-1)
        v = self.variance.reshape(-1)
        hp = h[flat]
        known = np.isfinite(hp)
        # Mahalanobis distance with the innovation variance (estimate plus measurement)
        maha = np.abs(z - np.where(known, hp, z)) / np.sqrt(np.where(known, v[flat], 1.0) + var_p)
        outlier = known & (maha > s.mahalanobis_threshold)
        inlier = ~outlier
        w = np.bincount(flat[inlier], 1.0 / var_p[inlier], minlength=n)
        wz = np.bincount(flat[inlier], z[inlier] / var_p[inlier], minlength=n)
        hit = w > 0
        zm = np.divide(wz, w, out=np.zeros(n), where=hit)
        vm = np.divide(1.0, w, out=np.full(n, np.inf), where=hit)
        # unknown cells take the measurement; known ones follow eq. 4.31
        new = hit & ~np.isfinite(h)
        h[new], v[new] = zm[new], vm[new]
        fuse = hit & ~new
        hf, vf, zf, vmf = h[fuse], v[fuse], zm[fuse], vm[fuse]
        h[fuse] = (vmf * hf + vf * zf) / (vmf + vf)
        v[fuse] = np.maximum(vmf * vf / (vmf + vf), s.min_variance)
        # points at another height than the estimate: doubt it, each point a little
        v += s.multi_height_variance * np.bincount(flat[outlier], minlength=n)
        self._forget()

    def snapshot(self) -> tuple[np.ndarray, tuple[int, int]]:
        return self.height.copy(), self.origin


def kalman_update(h, var_h, p, var_p):
    """Eq. 4.31 for one cell (kept for reference and tests)."""
    return (var_p * h + var_h * p) / (var_p + var_h), var_p * var_h / (var_p + var_h)
