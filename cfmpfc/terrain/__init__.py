"""Convex footholds, foothold sets and terrain builders."""
from cfmpfc.terrain.foothold import ConvexFoothold, FootholdSet
from cfmpfc.terrain.terrain import (BUILDERS, Box, Terrain, beam, blocks, curb, flat, stairs,
                                    stepping_stones)

__all__ = ["ConvexFoothold", "FootholdSet", "Box", "Terrain", "BUILDERS", "flat",
           "stepping_stones", "beam", "stairs", "blocks", "curb"]
