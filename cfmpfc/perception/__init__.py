"""Elevation mapping, S3 segmentation and convex decomposition (thesis chapter 6, 4.5, 7.1-7.3).

Layer 1: uses only ``cfmpfc.terrain``. The path of the data:

    sensor.DepthSensor (MuJoCo rays) -> mapping.ElevationMap (eq. 4.31, drift correction)
    -> inpaint -> s3.S3 (or baseline.PlaneSegmentation) -> decomposition -> FootholdSet

``pipeline.Pipeline`` runs map -> footholds with statuses instead of exceptions and
``pipeline.Perception`` adds the map in front of it; ``recorder`` makes the recorded
sequences and ``evaluate``/``metrics`` what the benchmark reports.
"""
