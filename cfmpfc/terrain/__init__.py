"""Convex footholds, foothold sets and terrain builders."""
