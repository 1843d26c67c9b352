"""Named synthetic terrains, test surfaces and DEM smoothing.

Every generator returns a `Terrain` in the canonical orientation (`grid.py`): ``z[j, i]`` at
``X = x0 + i dx``, ``Y = y0 + j dy``. ``dy`` defaults to ``dx``. Angles are in degrees.
"""

from __future__ import annotations

import inspect
import math
import numbers

import numpy as np

from .grid import Grid, Terrain

# Curved chute of MODEL.md §6.1, in scaled units.
CHUTE_LENGTH = 80.0  # X extent
CHUTE_WIDTH = 36.0  # Y extent
CHUTE_CENTRE_LINE = 18.0  # eta_0
CHUTE_SLOPE_END = 24.0  # constant inclination up to here
CHUTE_TRANSITION_LENGTH = 10.0  # inclination falls linearly to 0 over 24 < X < 34


def _grid(nx, ny, dx, dy, x0, y0) -> Grid:
    return Grid(nx=nx, ny=ny, dx=dx, dy=dx if dy is None else dy, x0=x0, y0=y0)


def _require_angle(name: str, value_deg, low: float, high: float) -> float:
    if isinstance(value_deg, bool) or not isinstance(value_deg, numbers.Real) or not (low < value_deg < high):
        raise ValueError(f"{name} = {value_deg!r}: must be a number of degrees in ({low:g}, {high:g})")
    return math.radians(value_deg)


def _require_positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r}: must be a finite number > 0")
    return float(value)


def flat(nx, ny, dx, dy=None, x0=0.0, y0=0.0, elevation=0.0) -> Terrain:
    """Horizontal bed ``z = elevation`` (J = 1, A = I, n = e_Z, kappa = 0)."""
    grid = _grid(nx, ny, dx, dy, x0, y0)
    z = np.full(grid.shape, float(elevation))
    return Terrain(z=z, grid=grid, name="flat", metadata={"kind": "flat", "elevation": float(elevation)})


def inclined_plane(nx, ny, dx, dy=None, slope_deg=30.0, x0=0.0, y0=0.0) -> Terrain:
    """Plane ``z = -X tan(slope)`` falling towards +X (J = 1/cos, n = (sin, 0, cos))."""
    slope = _require_angle("inclined_plane slope_deg", slope_deg, -90.0, 90.0)
    grid = _grid(nx, ny, dx, dy, x0, y0)
    X, _ = grid.meshgrid()
    return Terrain(
        z=-X * math.tan(slope),
        grid=grid,
        name="inclined_plane",
        metadata={"kind": "inclined_plane", "slope_deg": float(slope_deg)},
    )


def parabolic_bowl(nx, ny, dx, dy=None, curvature=0.05, center=None, x0=0.0, y0=0.0) -> Terrain:
    """Bowl ``z = curvature ((X - Xc)^2 + (Y - Yc)^2)``; the centre defaults to the domain centre."""
    grid = _grid(nx, ny, dx, dy, x0, y0)
    if center is None:
        center = (grid.x0 + 0.5 * (grid.nx - 1) * grid.dx, grid.y0 + 0.5 * (grid.ny - 1) * grid.dy)
    xc, yc = (float(v) for v in center)
    X, Y = grid.meshgrid()
    return Terrain(
        z=curvature * ((X - xc) ** 2 + (Y - yc) ** 2),
        grid=grid,
        name="parabolic_bowl",
        metadata={"kind": "parabolic_bowl", "curvature": float(curvature), "center": (xc, yc)},
    )


def chute_inclination(X, slope_deg=40.0) -> np.ndarray:
    """Chute inclination phi(X) [rad], scaled X (MODEL §6.1).

    phi = phi_s for X <= 24, phi_s (1 - (X - 24)/10) for 24 < X < 34, 0 for X >= 34.
    """
    phi_s = math.radians(slope_deg)
    return phi_s * chute_lateral_weight(X)


def chute_lateral_weight(X) -> np.ndarray:
    """Channel-depth weight w(X) of MODEL §6.1: 1 (X <= 24), 1 - (X - 24)/10, 0 (X >= 34)."""
    X = np.asarray(X, dtype=np.float64)
    return np.clip(1.0 - (X - CHUTE_SLOPE_END) / CHUTE_TRANSITION_LENGTH, 0.0, 1.0)


def chute_base_elevation(X, slope_deg=40.0) -> np.ndarray:
    """Centre-line elevation Z0(X), the closed-form integral of dZ0/dX = -tan(phi(X)) (MODEL §6.1).

    Z0 = -X tan(phi_s) (X <= 24); -24 tan(phi_s) - (10/phi_s) ln(cos(phi)/cos(phi_s)) in the
    transition; -24 tan(phi_s) + (10/phi_s) ln(cos(phi_s)) (X >= 34), phi_s in radians.
    """
    X = np.asarray(X, dtype=np.float64)
    phi_s = math.radians(slope_deg)
    phi = chute_inclination(X, slope_deg)
    top = -CHUTE_SLOPE_END * math.tan(phi_s)
    transition = top - (CHUTE_TRANSITION_LENGTH / phi_s) * np.log(np.cos(phi) / math.cos(phi_s))
    return np.where(X <= CHUTE_SLOPE_END, -X * math.tan(phi_s), transition)


def curved_chute(nx=161, ny=73, dx=None, length_scale=1.0, slope_deg=40.0) -> Terrain:
    """The paper's curved chute (MODEL §6.1): slope, 10-unit transition, horizontal runout.

    z = Z0(X) + z_lat, z_lat = (Y_d^2 / cos(phi(X))) w(X), Y_d = |Y - 18|/36 (vertical offset, A29).

    In scaled units the default grid covers X in [0, 80], Y in [0, 36] with dx = 80/(nx-1),
    dy = 36/(ny-1) (161 x 73 nodes give 0.5). If ``dx`` is given (scaled units) then dy = dx,
    X starts at 0 and the Y range is centred on the centre line Y = 18. Finally every length,
    coordinates and z alike, is multiplied by ``length_scale`` (0.1 gives the lab chute in m).
    """
    phi_s = _require_angle("curved_chute slope_deg", slope_deg, 0.0, 90.0)
    length_scale = _require_positive("curved_chute length_scale", length_scale)
    Grid(nx=nx, ny=ny, dx=1.0, dy=1.0)  # reports a bad node count before it is divided by
    if dx is None:
        dx_s, dy_s = CHUTE_LENGTH / (nx - 1), CHUTE_WIDTH / (ny - 1)
        y0_s = 0.0
    else:
        dx_s = dy_s = _require_positive("curved_chute dx", dx)
        y0_s = CHUTE_CENTRE_LINE - 0.5 * (ny - 1) * dy_s
    scaled = Grid(nx=nx, ny=ny, dx=dx_s, dy=dy_s, x0=0.0, y0=y0_s)
    X, Y = scaled.meshgrid()

    phi = chute_inclination(X, slope_deg)
    y_d = np.abs(Y - CHUTE_CENTRE_LINE) / CHUTE_WIDTH
    z = chute_base_elevation(X, slope_deg) + (y_d**2 / np.cos(phi)) * chute_lateral_weight(X)

    grid = Grid(
        nx=nx, ny=ny, dx=dx_s * length_scale, dy=dy_s * length_scale, x0=0.0, y0=y0_s * length_scale
    )
    return Terrain(
        z=z * length_scale,
        grid=grid,
        name="curved_chute",
        metadata={"kind": "curved_chute", "slope_deg": math.degrees(phi_s), "length_scale": length_scale},
    )


def rugged(
    nx,
    ny,
    dx,
    dy=None,
    amplitude=5.0,
    base_slope_deg=20.0,
    seed=0,
    x0=0.0,
    y0=0.0,
    wavelengths=None,
    modes_per_wavelength=3,
    noise_amplitude=None,
) -> Terrain:
    """Deterministic rough DEM for robustness tests.

    z = -X tan(base_slope) + roughness + noise. The roughness is a sum of
    ``modes_per_wavelength`` plane waves per wavelength, each with a random direction and
    phase; mode weights are proportional to the wavelength (so every mode has about the same
    slope) and sum to 1, so |roughness| <= amplitude. Wavelengths default to 1/2, 1/4 and 1/8
    of the shorter domain side (at least 4 cells). ``noise_amplitude`` (default 1% of
    ``amplitude``) is uniform grid-scale noise, the kind field DEMs carry (MODEL §9.16).
    The same ``seed`` always gives the same terrain.
    """
    slope = _require_angle("rugged base_slope_deg", base_slope_deg, -90.0, 90.0)
    grid = _grid(nx, ny, dx, dy, x0, y0)
    if isinstance(modes_per_wavelength, bool) or not isinstance(modes_per_wavelength, numbers.Integral) or modes_per_wavelength < 1:
        raise ValueError(f"rugged modes_per_wavelength = {modes_per_wavelength!r}: must be an integer >= 1")
    side = min((grid.nx - 1) * grid.dx, (grid.ny - 1) * grid.dy)
    shortest = 4.0 * max(grid.dx, grid.dy)
    if wavelengths is None:
        wavelengths = [max(side / 2**k, shortest) for k in (1, 2, 3)]
    wavelengths = [_require_positive("rugged wavelength", w) for w in wavelengths]
    if noise_amplitude is None:
        noise_amplitude = 0.01 * abs(amplitude)

    rng = np.random.default_rng(seed)
    X, Y = grid.meshgrid()
    total_weight = modes_per_wavelength * sum(wavelengths)
    roughness = np.zeros(grid.shape)
    for wavelength in wavelengths:
        for _ in range(modes_per_wavelength):
            direction = rng.uniform(0.0, math.pi)
            phase = rng.uniform(0.0, 2.0 * math.pi)
            along = X * math.cos(direction) + Y * math.sin(direction)
            roughness += (wavelength / total_weight) * np.cos(2.0 * math.pi * along / wavelength + phase)
    noise = rng.uniform(-1.0, 1.0, size=grid.shape)
    z = -X * math.tan(slope) + amplitude * roughness + noise_amplitude * noise
    return Terrain(
        z=z,
        grid=grid,
        name="rugged",
        metadata={
            "kind": "rugged",
            "amplitude": float(amplitude),
            "base_slope_deg": float(base_slope_deg),
            "seed": seed,
            "wavelengths": tuple(wavelengths),
            "modes_per_wavelength": int(modes_per_wavelength),
            "noise_amplitude": float(noise_amplitude),
        },
    )


def _centred_grid(nx, ny, dx) -> Grid:
    return Grid(nx=nx, ny=ny, dx=dx, dy=dx, x0=-0.5 * (nx - 1) * dx, y0=-0.5 * (ny - 1) * dx)


def cylinder(nx, ny, dx, radius, axis="x") -> Terrain:
    """Half cylinder of radius R with its axis along X (``z = sqrt(R^2 - Y^2)``) or Y.

    The grid is centred on the axis and must lie well inside the radius (edges < R/√2, so the
    slope stays below 45°). Used by the metrics tests.
    """
    radius = _require_positive("cylinder radius", radius)
    grid = _centred_grid(nx, ny, dx)
    X, Y = grid.meshgrid()
    if axis == "x":
        across, half_width = Y, -grid.extent[1]
    elif axis == "y":
        across, half_width = X, -grid.extent[0]
    else:
        raise ValueError(f"cylinder axis = {axis!r}: must be 'x' or 'y'")
    if half_width >= radius / math.sqrt(2.0):
        raise ValueError(
            f"cylinder radius = {radius!r}: the domain half-width {half_width:g} across the axis "
            f"must be < radius/sqrt(2)"
        )
    return Terrain(
        z=np.sqrt(radius**2 - across**2),
        grid=grid,
        name="cylinder",
        metadata={"kind": "cylinder", "radius": radius, "axis": axis},
    )


def sphere_cap(nx, ny, dx, radius) -> Terrain:
    """Spherical cap ``z = sqrt(R^2 - X^2 - Y^2)`` on a grid centred on the pole.

    The domain corners must lie well inside the radius (corner distance < R/√2).
    """
    radius = _require_positive("sphere_cap radius", radius)
    grid = _centred_grid(nx, ny, dx)
    corner = math.hypot(grid.extent[0], grid.extent[1])
    if corner >= radius / math.sqrt(2.0):
        raise ValueError(
            f"sphere_cap radius = {radius!r}: the domain corner distance {corner:g} must be < radius/sqrt(2)"
        )
    X, Y = grid.meshgrid()
    return Terrain(
        z=np.sqrt(radius**2 - X**2 - Y**2),
        grid=grid,
        name="sphere_cap",
        metadata={"kind": "sphere_cap", "radius": radius},
    )


TERRAIN_KINDS = {
    "flat": flat,
    "inclined_plane": inclined_plane,
    "curved_chute": curved_chute,
    "parabolic_bowl": parabolic_bowl,
    "rugged": rugged,
}


def make_terrain(kind: str, **params) -> Terrain:
    """Build the named synthetic terrain; ``params`` are the generator's keyword arguments.

    Unknown kinds and unknown parameters are ValueErrors listing what is allowed.
    """
    if kind not in TERRAIN_KINDS:
        raise ValueError(f"terrain kind = {kind!r}: must be one of {', '.join(sorted(TERRAIN_KINDS))}")
    generator = TERRAIN_KINDS[kind]
    allowed = list(inspect.signature(generator).parameters)
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(
            f"terrain kind {kind!r} got unknown parameter(s) {', '.join(unknown)}: allowed are {', '.join(allowed)}"
        )
    return generator(**params)


def smooth_binomial(z: np.ndarray, passes: int) -> np.ndarray:
    """Apply ``passes`` 3x3 binomial filters ([1 2 1]^T [1 2 1] / 16), edges replicated.

    For noisy field DEMs before the second derivatives are taken (MODEL §3.4, §9.16). Each pass
    removes the grid-scale checkerboard exactly and keeps linear slopes away from the edges;
    at the edges, replication flattens the slope by a quarter of a cell's rise per pass.
    Returns a new array; ``passes = 0`` returns a copy.
    """
    if isinstance(passes, bool) or not isinstance(passes, numbers.Integral) or passes < 0:
        raise ValueError(f"smooth_binomial passes = {passes!r}: must be an integer >= 0")
    z = np.array(z, dtype=np.float64, copy=True)
    if z.ndim != 2:
        raise ValueError(f"smooth_binomial z has shape {z.shape}: must be a 2-D (ny, nx) array")
    for _ in range(passes):
        zp = np.pad(z, 1, mode="edge")
        rows = 0.25 * (zp[:, :-2] + 2.0 * zp[:, 1:-1] + zp[:, 2:])
        z = 0.25 * (rows[:-2, :] + 2.0 * rows[1:-1, :] + rows[2:, :])
    return z


def smooth_terrain(terrain: Terrain, passes: int) -> Terrain:
    """`smooth_binomial` on a Terrain, recording the passes in ``metadata['smoothing_passes']``."""
    metadata = dict(terrain.metadata)
    metadata["smoothing_passes"] = metadata.get("smoothing_passes", 0) + int(passes)
    return Terrain(
        z=smooth_binomial(terrain.z, passes),
        grid=terrain.grid,
        crs=terrain.crs,
        name=terrain.name,
        metadata=metadata,
    )
