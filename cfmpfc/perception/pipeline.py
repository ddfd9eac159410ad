"""Elevation map in, footholds out, never an exception (thesis fig. 6.1).

``Pipeline`` runs inpaint -> segmentation -> convex decomposition -> plane fit and
times each stage ("footholds" is the construction of the ``ConvexFoothold`` value
objects, which the terrain layer owns). The segmentation is S3 or a plane-segmentation baseline (anything
with ``segment(elevation, resolution, origin) -> result with .mask and .height``). Bad
input (no finite cell, tiny maps, wrong types) or an internal failure gives a status and
the previous foothold set (or an empty one), as the control loop expects.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cfmpfc.perception.decomposition import DecompositionSettings, convex_pieces, fit_planes, to_footholds
from cfmpfc.perception.inpaint import inpaint
from cfmpfc.perception.s3 import S3, S3Settings
from cfmpfc.terrain import FootholdSet

MIN_CELLS = 8  # smaller maps cannot hold the filters' windows


@dataclass
class PerceptionResult:
    status: str
    footholds: FootholdSet
    mask: np.ndarray | None = None
    height: np.ndarray | None = None
    origin: tuple[int, int] = (0, 0)
    timings: dict = field(default_factory=dict)
    pieces: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


class Pipeline:
    """One segmentation method wrapped with inpainting and the decomposition."""

    def __init__(self, segmenter=None, inpainting: str | None = None,
                 decomposition: DecompositionSettings | None = None, decompose: bool = True):
        self.segmenter = segmenter if segmenter is not None else S3(S3Settings())
        default = getattr(getattr(self.segmenter, "settings", None), "inpainting", "ns")
        self.inpainting = inpainting or default
        self.decomposition = decomposition or DecompositionSettings()
        self.decompose = decompose
        self._last = FootholdSet()

    def reset(self) -> None:
        self._last = FootholdSet()
        if hasattr(self.segmenter, "reset"):
            self.segmenter.reset()

    def _fail(self, status: str, timings: dict | None = None) -> PerceptionResult:
        return PerceptionResult(status, self._last, timings=timings or {})

    def process(self, elevation, resolution: float, origin=(0, 0)) -> PerceptionResult:
        try:
            return self._process(elevation, resolution, origin)
        except Exception as exc:  # the control loop must never see an exception
            return self._fail(f"error: {type(exc).__name__}: {exc}")

    def _process(self, elevation, resolution, origin) -> PerceptionResult:
        try:
            e = np.asarray(elevation, dtype=np.float64)
            resolution = float(resolution)
            origin = (int(origin[0]), int(origin[1]))
        except (TypeError, ValueError):
            return self._fail("bad_input")
        if e.ndim != 2 or not np.isfinite(resolution) or resolution <= 0:
            return self._fail("bad_input")
        if min(e.shape) < MIN_CELLS:
            return self._fail("map_too_small")
        timings = {}
        c0 = time.thread_time()
        t0 = time.perf_counter()
        filled = inpaint(e, self.inpainting)
        t1 = time.perf_counter()
        timings["inpaint"] = t1 - t0
        if filled is None:
            return self._fail("no_data", timings)
        c1 = time.thread_time()
        seg = self.segmenter.segment(filled, resolution, origin)
        t2 = time.perf_counter()
        timings["segment"] = t2 - t1
        timings["segment_cpu"] = time.thread_time() - c1
        pieces, footholds = [], FootholdSet()
        if self.decompose:
            pieces = convex_pieces(seg.mask, origin, resolution, self.decomposition)
            t3 = time.perf_counter()
            planes = fit_planes(pieces, seg.height, origin, resolution)
            t4 = time.perf_counter()
            footholds = to_footholds(planes)
            t5 = time.perf_counter()
            timings["decompose"], timings["plane_fit"], timings["footholds"] = t3 - t2, t4 - t3, t5 - t4
        timings["total"] = time.perf_counter() - t0
        timings["total_cpu"] = time.thread_time() - c0  # immune to other processes' load
        self._last = footholds
        return PerceptionResult("ok", footholds, seg.mask, seg.height, origin, timings, pieces)


class Perception:
    """Point cloud and pose in, footholds out: the map and the pipeline together.

    ``update`` moves the map with the robot, grows the variances, corrects the drift
    from the stance foot, fuses the cloud and segments. A cloud that is empty, of the
    wrong shape or unreadable leaves the map as it is and gives the previous footholds
    with the mapping status; nothing raises.
    """

    def __init__(self, mapping=None, pipeline: Pipeline | None = None, center_xy=(0.0, 0.0)):
        from cfmpfc.perception.mapping import ElevationMap, MappingSettings
        self.map = ElevationMap(mapping or MappingSettings(), center_xy)
        self.pipeline = pipeline or Pipeline()
        self._last_xy = None

    def update(self, points, rotation, translation, stance=None, dt: float = 1 / 30,
               crop_boxes=()) -> PerceptionResult:
        try:
            t = np.asarray(translation, float).reshape(3)
            R = np.asarray(rotation, float).reshape(3, 3)
            if not (np.all(np.isfinite(t)) and np.all(np.isfinite(R))):
                raise ValueError("pose is not finite")
        except (TypeError, ValueError):
            return self.pipeline._fail("bad_pose")
        try:
            moved = 0.0 if self._last_xy is None else float(np.linalg.norm(t[:2] - self._last_xy))
            self._last_xy = t[:2].copy()
            self.map.move_to(t[:2])
            self.map.predict(dt, moved)
            if stance is not None:
                self.map.correct_drift(stance)
            status = self.map.integrate(points, R, t, crop_boxes)
        except Exception as exc:  # noqa: BLE001 - a bad cloud must not stop the robot
            status = f"mapping_error: {type(exc).__name__}"
        if status not in ("ok", "subsampled"):
            result = self.pipeline._fail(status)
            return result
        result = self.pipeline.process(self.map.height, self.map.resolution, self.map.origin)
        if status == "subsampled" and result.ok:
            result.status = "ok_subsampled"
        return result
