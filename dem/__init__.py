"""Terrain in: raster I/O, CRS/units checks, resampling, synthetic terrains, terrain metrics.

Imports no Warp and nothing from `warpflow`. Installed as `warpflow.dem`.

Both `synthetic` and `release` define a ``cylinder``; here they are exported as
``cylinder_surface`` (the test surface z = sqrt(R^2 - Y^2)) and ``cylinder_release`` (the
flat-topped release disc). The modules themselves keep the short names.
"""

from . import grid, metrics, release, synthetic
from .grid import Grid, Terrain
from .metrics import TerrainMetrics, curvature, pad_bed, surface_speed, terrain_metrics
from .release import arc_length, arc_length_cap, chute_cap, paraboloid_cap, vertical_to_normal
from .release import cylinder as cylinder_release
from .synthetic import (
    TERRAIN_KINDS,
    chute_base_elevation,
    chute_inclination,
    chute_lateral_weight,
    curved_chute,
    flat,
    inclined_plane,
    make_terrain,
    parabolic_bowl,
    rugged,
    smooth_binomial,
    smooth_terrain,
    sphere_cap,
)
from .synthetic import cylinder as cylinder_surface

__all__ = [
    "Grid",
    "Terrain",
    "TerrainMetrics",
    "terrain_metrics",
    "pad_bed",
    "curvature",
    "surface_speed",
    "paraboloid_cap",
    "cylinder_release",
    "arc_length",
    "arc_length_cap",
    "chute_cap",
    "vertical_to_normal",
    "TERRAIN_KINDS",
    "make_terrain",
    "flat",
    "inclined_plane",
    "parabolic_bowl",
    "curved_chute",
    "chute_inclination",
    "chute_base_elevation",
    "chute_lateral_weight",
    "rugged",
    "cylinder_surface",
    "sphere_cap",
    "smooth_binomial",
    "smooth_terrain",
    "grid",
    "metrics",
    "release",
    "synthetic",
]
