"""The DEM grid and the terrain it carries (MODEL.md §3.4).

Canonical orientation, which the solver relies on: arrays are indexed ``[j, i]`` with shape
``(ny, nx)``; row ``j`` increases with Y ("south-up") and column ``i`` with X. Cell centres
sit at ``X = x0 + i*dx`` and ``Y = y0 + j*dy`` (cell-centre registration, so the DEM nodes
are the cell centres of the finite-volume grid). Raster readers flip north-up files into
this orientation before building a `Terrain`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np

MIN_CELLS = 3  # the 3-point stencils of §3.4 need at least one interior node per direction


def _require_count(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"Grid.{name} = {value!r}: must be an integer >= {MIN_CELLS}")
    if value < MIN_CELLS:
        raise ValueError(f"Grid.{name} = {value!r}: must be an integer >= {MIN_CELLS}")
    return int(value)


def _require_real(name: str, value, positive: bool) -> float:
    allowed = "a finite number > 0" if positive else "a finite number"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"Grid.{name} = {value!r}: must be {allowed}")
    value = float(value)
    if not math.isfinite(value) or (positive and value <= 0.0):
        raise ValueError(f"Grid.{name} = {value!r}: must be {allowed}")
    return value


@dataclass(frozen=True)
class Grid:
    """A uniform cell-centred grid of ``nx`` by ``ny`` nodes spaced ``dx``, ``dy``.

    ``x0``, ``y0`` are the coordinates of the centre of cell ``[0, 0]``.
    """

    nx: int
    ny: int
    dx: float
    dy: float
    x0: float = 0.0
    y0: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "nx", _require_count("nx", self.nx))
        object.__setattr__(self, "ny", _require_count("ny", self.ny))
        object.__setattr__(self, "dx", _require_real("dx", self.dx, positive=True))
        object.__setattr__(self, "dy", _require_real("dy", self.dy, positive=True))
        object.__setattr__(self, "x0", _require_real("x0", self.x0, positive=False))
        object.__setattr__(self, "y0", _require_real("y0", self.y0, positive=False))

    @property
    def x(self) -> np.ndarray:
        """Cell-centre X coordinates, length ``nx``."""
        return self.x0 + self.dx * np.arange(self.nx, dtype=np.float64)

    @property
    def y(self) -> np.ndarray:
        """Cell-centre Y coordinates, length ``ny``."""
        return self.y0 + self.dy * np.arange(self.ny, dtype=np.float64)

    @property
    def shape(self) -> tuple[int, int]:
        """Array shape ``(ny, nx)``."""
        return (self.ny, self.nx)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the cell edges (half a cell beyond the centres)."""
        return (
            self.x0 - 0.5 * self.dx,
            self.y0 - 0.5 * self.dy,
            self.x0 + (self.nx - 0.5) * self.dx,
            self.y0 + (self.ny - 0.5) * self.dy,
        )

    @property
    def cell_area(self) -> float:
        """Horizontal (map) area of one cell, ``dx*dy``."""
        return self.dx * self.dy

    def meshgrid(self) -> tuple[np.ndarray, np.ndarray]:
        """2-D cell-centre coordinates ``(X, Y)``, each of shape ``(ny, nx)``."""
        return np.meshgrid(self.x, self.y, indexing="xy")


@dataclass(frozen=True, eq=False)
class Terrain:
    """Bed elevation ``z`` [m, or scaled length units] on ``grid``.

    ``z`` is stored as a read-only float64 copy of shape ``grid.shape``. Missing data may be
    NaN here (readers map nodata to NaN); it must be filled or masked before the terrain
    metrics are computed, which refuse NaN. ``crs`` is WKT or ``'EPSG:xxxx'`` (None for
    synthetic or scaled terrains); ``metadata`` records provenance such as the source path
    or the number of smoothing passes.
    """

    z: np.ndarray
    grid: Grid
    crs: str | None = None
    name: str = ""
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.grid, Grid):
            raise ValueError(f"Terrain.grid = {self.grid!r}: must be a Grid")
        z = np.array(self.z, dtype=np.float64, copy=True)
        if z.shape != self.grid.shape:
            raise ValueError(
                f"Terrain.z has shape {z.shape}: must equal grid.shape (ny, nx) = {self.grid.shape}"
            )
        z.setflags(write=False)
        object.__setattr__(self, "z", z)
        if self.crs is not None and not isinstance(self.crs, str):
            raise ValueError(f"Terrain.crs = {self.crs!r}: must be a WKT or 'EPSG:xxxx' string, or None")
        object.__setattr__(self, "metadata", dict(self.metadata))
