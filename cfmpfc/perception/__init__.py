"""Elevation mapping, S3 segmentation and convex decomposition."""
