"""Terrain metrics of the graph parameterisation xi = X, eta = Y (MODEL.md §3.3, §3.4).

Computed once per run in numpy, then copied to the device. All arrays are ``(ny, nx)``
float64, indexed ``[j, i]`` (row j along Y, column i along X).

Symbols (§3.3): ``zx = dz_b/dX``, ``zy = dz_b/dY``, ``J = sqrt(1 + zx^2 + zy^2)``,
``c = n_Z = 1/J``, ``n = (-zx, -zy, 1)/J``, metric ``g = [[1+zx^2, zx zy], [zx zy, 1+zy^2]]``
and ``A = g^-1 = c^2 [[1+zy^2, -zx zy], [-zx zy, 1+zx^2]]``.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np


def pad_bed(z: np.ndarray, width: int = 2) -> np.ndarray:
    """Add ``width`` ghost layers on every side by linear extrapolation (§3.4 "Ghost cells").

    The edge slope is continued: ``z[-k] = (1+k) z[0] - k z[1]`` for k = 1..width, and the
    same at the other edges. A corner ghost at distances (k, l) from the corner node is the
    bilinear extrapolation of the corner's 2 x 2 nodes,
    ``((1+k)(1+l) z00 + k l z11) - ((1+l) k z01 + (1+k) l z10)`` (what padding columns and then
    rows gives), evaluated in that symmetric grouping so that a transposed or mirrored DEM gets
    bitwise the transposed or mirrored ghosts; a plane is reproduced (to round-off).
    Returns a new ``(ny + 2w, nx + 2w)`` array.
    """
    if isinstance(width, bool) or not isinstance(width, numbers.Integral) or width < 0:
        raise ValueError(f"pad_bed width = {width!r}: must be an integer >= 0")
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 2:
        raise ValueError(f"pad_bed z has shape {z.shape}: must be 2-D with at least 2 nodes per direction")
    w = width
    ny, nx = z.shape
    zp = np.empty((ny + 2 * w, nx + 2 * w), dtype=np.float64)
    zp[w:w + ny, w:w + nx] = z
    k = np.arange(w, 0, -1, dtype=np.float64)  # distances of the ghost layers, outermost first
    kr = k[::-1]  # innermost first (the east and north sides)
    # edges: X direction (axis 1) on the interior rows, Y direction (axis 0) on the interior columns
    zp[w:w + ny, :w] = (1.0 + k)[None, :] * z[:, :1] - k[None, :] * z[:, 1:2]
    zp[w:w + ny, w + nx:] = (1.0 + kr)[None, :] * z[:, -1:] - kr[None, :] * z[:, -2:-1]
    zp[:w, w:w + nx] = (1.0 + k)[:, None] * z[:1, :] - k[:, None] * z[1:2, :]
    zp[w + ny:, w:w + nx] = (1.0 + kr)[:, None] * z[-1:, :] - kr[:, None] * z[-2:-1, :]
    # corners: kx along X, ly along Y; (a, bx, by, d) = corner node, its X and Y neighbours and
    # the diagonal one
    for rows, ly, r0, r1 in ((slice(0, w), k, 0, 1), (slice(w + ny, None), kr, -1, -2)):
        for cols, kx, c0, c1 in ((slice(0, w), k, 0, 1), (slice(w + nx, None), kr, -1, -2)):
            KX, LY = kx[None, :], ly[:, None]
            a, bx, by, d = z[r0, c0], z[r0, c1], z[r1, c0], z[r1, c1]
            zp[rows, cols] = (((1.0 + KX) * (1.0 + LY)) * a + (KX * LY) * d) \
                - (((1.0 + LY) * KX) * bx + ((1.0 + KX) * LY) * by)
    return zp


@dataclass(frozen=True, eq=False)
class TerrainMetrics:
    """Bed derivatives and the geometric coefficients derived from them (§3.3), per cell centre.

    Fields (all read-only ``(ny, nx)`` float64 arrays):

    * ``zx, zy``: first derivatives (cell means of the bilinear bed's gradient, see `terrain_metrics`);
    * ``zxx, zxy, zyy``: second derivatives (3-point and 4-point cross formulas, §3.4);
    * ``jacobian``: J = sqrt(1 + zx^2 + zy^2), surface area per unit map area;
    * ``c``: n_Z = 1/J, so J c = 1;
    * ``normal_x, normal_y``: n_X = -zx/J, n_Y = -zy/J;
    * ``a11, a12, a22``: A = g^-1 (symmetric, so a21 = a12);
    * ``cell_area_surface``: J dx dy, the surface area of each cell.
    """

    zx: np.ndarray
    zy: np.ndarray
    zxx: np.ndarray
    zxy: np.ndarray
    zyy: np.ndarray
    jacobian: np.ndarray
    c: np.ndarray
    normal_x: np.ndarray
    normal_y: np.ndarray
    a11: np.ndarray
    a12: np.ndarray
    a22: np.ndarray
    cell_area_surface: np.ndarray

    def __post_init__(self):
        for name in self.__dataclass_fields__:
            array = np.array(getattr(self, name), dtype=np.float64, copy=True)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def shape(self) -> tuple[int, int]:
        return self.zx.shape


def terrain_metrics(z: np.ndarray, dx: float, dy: float) -> TerrainMetrics:
    """Metrics of the bed ``z`` [(ny, nx), canonical orientation] with spacings ``dx``, ``dy``.

    Derivatives are computed on the bed padded by one linearly extrapolated ghost layer
    (`pad_bed`), so first derivatives at the edges are one-sided and second derivatives across an
    edge are zero. Second derivatives are the centred formulas of MODEL.md §3.4; first
    derivatives are the cell mean of the gradient of the bilinear bed through the corner means
    (the bed of the numerical scheme, ``solver.bed_geometry``): face bed minus face bed, i.e. the
    centred difference averaged over the three rows (columns) with weights 1/4, 1/2, 1/4. Both
    are second order, and on planes and quadratic beds they equal the plain centred difference
    (EXT-4, docs/EXTREMES.md). Raises ValueError if ``z`` holds NaN or inf (fill or mask missing
    data first).
    """
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2:
        raise ValueError(f"terrain_metrics z has shape {z.shape}: must be a 2-D (ny, nx) array")
    if not np.all(np.isfinite(z)):
        raise ValueError(
            f"terrain_metrics z has {np.count_nonzero(~np.isfinite(z))} non-finite values: "
            "fill or mask missing data before computing terrain metrics"
        )
    for name, value in (("dx", dx), ("dy", dy)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"terrain_metrics {name} = {value!r}: must be a finite number > 0")

    zp = pad_bed(z, width=1)
    centre = zp[1:-1, 1:-1]
    east, west = zp[1:-1, 2:], zp[1:-1, :-2]
    north, south = zp[2:, 1:-1], zp[:-2, 1:-1]

    # first derivatives: the cell mean of the gradient of the bed the scheme uses, the bilinear
    # interpolant through the corner beds (mean of four nodes, solver.bed_geometry), i.e. the
    # difference of the two face beds (means of two corners), which is the centred difference
    # averaged over the rows j-1, j, j+1 (columns for zy) with weights 1/4, 1/2, 1/4. Exact on
    # planes and quadratics, second order like the plain centred difference, but it sees every
    # node the cell's bed offsets see: with the plain centred difference a cell whose corner
    # touches a one-node spike had a 58 deg bilinear bed and a 20 deg metric (J, c, the direction
    # of its velocity), and its thin layer ran at 3x the energy bound (EXT-4)
    # (sorted sums: a mirrored or transposed DEM gives bitwise the mirrored or transposed slope)
    corner = 0.25 * np.sort(np.stack([zp[:-1, :-1], zp[1:, :-1], zp[:-1, 1:], zp[1:, 1:]]), axis=0).sum(axis=0)
    face_e = 0.5 * (corner[:-1, 1:] + corner[1:, 1:])
    face_w = 0.5 * (corner[:-1, :-1] + corner[1:, :-1])
    face_n = 0.5 * (corner[1:, :-1] + corner[1:, 1:])
    face_s = 0.5 * (corner[:-1, :-1] + corner[:-1, 1:])
    zx = (face_e - face_w) / dx
    zy = (face_n - face_s) / dy
    zxx = ((east + west) - 2.0 * centre) / dx**2  # (E + W) first: bitwise even under a mirror
    zyy = ((north + south) - 2.0 * centre) / dy**2
    # (NE + SW) - (NW + SE): bitwise odd under a mirror and even under transposition
    zxy = ((zp[2:, 2:] + zp[:-2, :-2]) - (zp[2:, :-2] + zp[:-2, 2:])) / (4.0 * dx * dy)

    jacobian = np.sqrt(1.0 + (zx**2 + zy**2))
    c = 1.0 / jacobian
    c2 = c * c
    return TerrainMetrics(
        zx=zx,
        zy=zy,
        zxx=zxx,
        zxy=zxy,
        zyy=zyy,
        jacobian=jacobian,
        c=c,
        normal_x=-zx * c,
        normal_y=-zy * c,
        a11=c2 * (1.0 + zy**2),
        a12=-c2 * zx * zy,
        a22=c2 * (1.0 + zx**2),
        cell_area_surface=jacobian * (dx * dy),
    )


def curvature(m: TerrainMetrics, vx, vy) -> np.ndarray:
    """Bed curvature along a tangent velocity, kappa(v) of MODEL.md §3.3.

    ``vx, vy`` are the horizontal (X, Y) components of a bed-tangent vector; its vertical
    component is implied, ``v_Z = zx vx + zy vy``. Then

        kappa(v) = v_i v_j d_j n_i = -c (zxx vx^2 + 2 zxy vx vy + zyy vy^2),

    where the sum over i runs over X, Y **and Z** (with n_Z = c and v_Z as above); a sum over
    X and Y alone is a different, wrong quantity (MODEL §9 finding 16). kappa > 0 on crests
    (convex bed) and < 0 in hollows; the normal force per unit area is proportional to
    (c - kappa). Accepts scalars or arrays broadcastable to ``m.shape``.
    """
    vx = np.asarray(vx, dtype=np.float64)
    vy = np.asarray(vy, dtype=np.float64)
    return -m.c * (m.zxx * vx * vx + 2.0 * m.zxy * vx * vy + m.zyy * vy * vy)


def surface_speed(m: TerrainMetrics, vx, vy) -> np.ndarray:
    """3-D speed of a bed-tangent velocity, |v| = sqrt(vx^2 + vy^2 + (zx vx + zy vy)^2) (§3.3)."""
    vx = np.asarray(vx, dtype=np.float64)
    vy = np.asarray(vy, dtype=np.float64)
    vz = m.zx * vx + m.zy * vy
    return np.sqrt(vx * vx + vy * vy + vz * vz)
