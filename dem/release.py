"""Analytic release shapes: initial thickness fields h[j, i] on a `Grid`.

Thicknesses are measured NORMAL to the bed (the model's h, MODEL.md §3.3) unless a
function says otherwise; `vertical_to_normal` converts a vertical column height.
Shapes are evaluated at the cell centres.
"""

from __future__ import annotations

import math

import numpy as np

from .grid import Grid
from .metrics import TerrainMetrics, terrain_metrics

# Initial cap of the curved chute (MODEL §6.1), scaled units.
CHUTE_CAP_XI0 = 8.0  # centre, surface arc length along the row from X = 0
CHUTE_CAP_ETA0 = 18.0  # centre line
CHUTE_CAP_RADIUS_SQ = 16.0  # (xi - xi0)^2/16 + (eta - eta0)^2/16
CHUTE_CAP_DEPTH = 2.0  # h0 = 2/cos(phi_s)


def paraboloid_cap(grid: Grid, x, y, radius_x, radius_y, height) -> np.ndarray:
    """h = height max(0, 1 - ((X-x)/radius_x)^2 - ((Y-y)/radius_y)^2); volume pi rx ry height/2."""
    if not (radius_x > 0 and radius_y > 0):
        raise ValueError(f"paraboloid_cap radii = ({radius_x!r}, {radius_y!r}): must be > 0")
    X, Y = grid.meshgrid()
    return height * np.maximum(0.0, 1.0 - ((X - x) / radius_x) ** 2 - ((Y - y) / radius_y) ** 2)


def cylinder(grid: Grid, x, y, radius, height) -> np.ndarray:
    """h = height where the cell centre lies inside the disc of ``radius`` about (x, y), else 0."""
    if not radius > 0:
        raise ValueError(f"cylinder radius = {radius!r}: must be > 0")
    X, Y = grid.meshgrid()
    return np.where((X - x) ** 2 + (Y - y) ** 2 <= radius**2, float(height), 0.0)


def arc_length(terrain_grid: Grid, z: np.ndarray) -> np.ndarray:
    """Surface arc length along each row, xi = x0 + int_{x0}^{X} sqrt(1 + zx^2) dX'.

    A cumulative trapezoid of the DEM's own slope zx (`terrain_metrics`, the slope the
    solver uses).
    """
    z = np.asarray(z, dtype=np.float64)
    if z.shape != terrain_grid.shape:
        raise ValueError(f"arc_length z has shape {z.shape}: must equal grid.shape {terrain_grid.shape}")
    zx = terrain_metrics(z, terrain_grid.dx, terrain_grid.dy).zx
    stretch = np.sqrt(1.0 + zx**2)
    segments = 0.5 * (stretch[:, 1:] + stretch[:, :-1]) * terrain_grid.dx
    return terrain_grid.x0 + np.concatenate([np.zeros((z.shape[0], 1)), np.cumsum(segments, axis=1)], axis=1)


def arc_length_cap(terrain_grid: Grid, z: np.ndarray, xi0, eta0, radius_xi, radius_eta, height) -> np.ndarray:
    """Paraboloid cap in surface coordinates: h = height max{0, 1 - ((xi-xi0)/r_xi)^2 - ((eta-eta0)/r_eta)^2}.

    xi is the surface arc length along each row (`arc_length`), eta = Y (MODEL §6.1, A30).
    """
    if not (radius_xi > 0 and radius_eta > 0):
        raise ValueError(f"arc_length_cap radii = ({radius_xi!r}, {radius_eta!r}): must be > 0")
    xi = arc_length(terrain_grid, z)
    eta = terrain_grid.meshgrid()[1]
    return height * np.maximum(0.0, 1.0 - ((xi - xi0) / radius_xi) ** 2 - ((eta - eta0) / radius_eta) ** 2)


def chute_cap(terrain_grid: Grid, z: np.ndarray, length_scale=1.0, slope_deg=40.0) -> np.ndarray:
    """The curved chute's initial cap (MODEL §6.1, A30), normal thickness.

    h = h0 max{0, 1 - (xi - xi0)^2/16 - (eta - eta0)^2/16}, h0 = 2/cos(phi_s), xi0 = 8,
    eta0 = 18, all in scaled units times ``length_scale`` (radii^2 times length_scale^2).
    xi is the surface arc length along each row (`arc_length`); x0 = 0 for the chute. eta = Y.
    On the 40° slope xi = X/cos(phi_s), so the cap is centred at X = 8 cos(40°) = 6.128 with
    semi-axes 3.064 (X) and 4 (Y).
    """
    if not length_scale > 0:
        raise ValueError(f"chute_cap length_scale = {length_scale!r}: must be > 0")
    h0 = CHUTE_CAP_DEPTH * length_scale / math.cos(math.radians(slope_deg))
    radius = math.sqrt(CHUTE_CAP_RADIUS_SQ) * length_scale
    return arc_length_cap(terrain_grid, z, CHUTE_CAP_XI0 * length_scale, CHUTE_CAP_ETA0 * length_scale,
                          radius, radius, h0)


def vertical_to_normal(thickness_vertical, metrics: TerrainMetrics) -> np.ndarray:
    """Bed-normal thickness of a vertical column: d_normal = d_vertical c, with c = n_Z = 1/J."""
    return np.asarray(thickness_vertical, dtype=np.float64) * metrics.c
