"""Raster I/O: DEMs, release rasters and release polygons in; hazard maps out (rasterio).

Reading (`read_dem`) turns any GDAL raster into a `Terrain` in the canonical orientation of
`grid.py` (rows increase with Y, cell-centre registration). The steps, in this order:

1. open the file (ESRI ASCII grids are read in float64, not GDAL's default float32); band 1;
   the declared nodata value, an extra ``nodata`` value and NaN become NaN;
2. CRS: the file's, or the one assigned with ``crs`` (a CRS string, WKT, or the path of a
   ``.prj``) when the file has none; no CRS at all is accepted as local metres, with a warning;
3. ``crop`` = (xmin, ymin, xmax, ymax) in the file's CRS keeps the cells whose centres lie inside;
4. checks: |z| > 1e5 m is an error (usually an undeclared nodata value); all-nodata is an error;
   more than ``max_nodata_fraction`` of nodata is an error;
5. nodata fill (``fill="nearest"``): iterative dilation, each pass giving every missing cell
   that touches valid cells (8-neighbourhood) the mean of those valid neighbours, until no hole
   is left. The filled cells are kept in ``metadata["nodata_mask"]`` so that releases on them
   are refused and maps write nodata there. ``fill="error"`` refuses any nodata, ``"none"``
   keeps NaN (the terrain metrics then refuse the terrain);
6. geographic CRS (degrees) is reprojected (bilinear) to the UTM zone of the raster centre
   (WGS 84, EPSG:326zz/327zz, no Norway/Svalbard exceptions), or to ``target_crs``, with a
   warning; cells outside the source footprint are filled as in 5 and added to the nodata mask;
7. non-square cells are resampled (bilinear) to square cells of the smaller spacing, with a
   warning; ``resolution`` resamples to that square spacing. The new grid has as many whole
   cells as fit in the old extent, centred in it.

Writing (`write_map`) puts a map computed on the terrain grid back on exactly the input
file's grid: same CRS, transform, shape and row order (a north-up input gives a north-up map,
a south-up input a south-up one). After a crop the map is placed in its window (nodata
elsewhere); after resampling or reprojection it is resampled back (bilinear).

Every problem with a file is a `RasterError` (a ValueError) whose message is one paragraph
naming the file, what is wrong and what is allowed. Notices (reprojection, no CRS,
resampling) are `RasterWarning`s, also logged.
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import os
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .grid import MIN_CELLS, Grid, Terrain
from .metrics import terrain_metrics

log = logging.getLogger(__name__)

MAX_ABS_ELEVATION = 1.0e5  # m; larger values are undeclared nodata or wrong units
DEFAULT_MAX_NODATA_FRACTION = 0.5
REGISTRATION = "cell centres: x0, y0 are centres"
FILL_RULES = ("nearest", "error", "none")
THICKNESS_DIRECTIONS = ("vertical", "normal")
_RASTER_FORMATS = "GDAL raster formats such as GeoTIFF (.tif) and ESRI ASCII grid (.asc)"


class RasterError(ValueError):
    """A raster or vector file that cannot be used as given (message names file and remedy)."""


class RasterWarning(UserWarning):
    """A change made to the input that the user should know about (reprojection, resampling)."""


def _notice(message: str) -> None:
    log.info(message)
    warnings.warn(message, RasterWarning, stacklevel=3)


# --------------------------------------------------------------------------------------------
# Grids, transforms and CRSs


def grid_transform(grid: Grid, north_up: bool = True) -> tuple[float, ...]:
    """GDAL geotransform (x_left, dx, 0, y_top, 0, -dy) of ``grid``; south-up gives (.., y_bottom, 0, dy)."""
    left, bottom, _, top = grid.extent
    if north_up:
        return (left, grid.dx, 0.0, top, 0.0, -grid.dy)
    return (left, grid.dx, 0.0, bottom, 0.0, grid.dy)


def _affine(gdal: tuple[float, ...]):
    from rasterio.transform import Affine

    return Affine.from_gdal(*gdal)


def _to_crs(value, context: str):
    """A rasterio CRS from a CRS object, 'EPSG:xxxx', WKT/PROJ text or the path of a .prj file."""
    from rasterio.crs import CRS
    from rasterio.errors import CRSError

    if value is None:
        return None
    if isinstance(value, CRS):
        return value
    text = os.fspath(value) if isinstance(value, os.PathLike) else value
    if not isinstance(text, str):
        raise RasterError(f"{context}: CRS {value!r} is not understood; allowed: 'EPSG:xxxx', WKT text or the path of a .prj file")
    if text.lower().endswith(".prj") and os.path.isfile(text):
        text = Path(text).read_text(errors="replace")
    try:
        return CRS.from_user_input(text)
    except CRSError as exc:
        raise RasterError(
            f"{context}: CRS {str(value)[:200]!r} is not understood ({exc}); allowed: 'EPSG:xxxx', WKT text or the path of a .prj file"
        ) from None


def _crs_wkt(crs) -> str | None:
    return None if crs is None else crs.to_wkt()


def _crs_name(crs) -> str:
    if crs is None:
        return "no CRS"
    epsg = crs.to_epsg()
    return f"EPSG:{epsg}" if epsg else (crs.to_wkt()[:80] + "...")


def _is_metric(crs) -> bool:
    if crs.is_geographic:
        return False
    try:
        unit, factor = crs.linear_units_factor
    except Exception:  # CRS without a linear unit
        return False
    return abs(factor - 1.0) < 1e-12


def _utm_crs(crs, grid: Grid):
    """WGS 84 / UTM zone of the raster centre (standard 6-degree zones)."""
    from rasterio.crs import CRS
    from rasterio.warp import transform

    left, bottom, right, top = grid.extent
    lon, lat = transform(crs, CRS.from_epsg(4326), [0.5 * (left + right)], [0.5 * (bottom + top)])
    zone = min(max(int(math.floor((lon[0] + 180.0) / 6.0)) + 1, 1), 60)
    return CRS.from_epsg((32600 if lat[0] >= 0 else 32700) + zone)


def _location(grid: Grid, j: int, i: int) -> str:
    return f"cell (row {j}, column {i}) at X = {grid.x0 + i * grid.dx:.6g}, Y = {grid.y0 + j * grid.dy:.6g}"


# --------------------------------------------------------------------------------------------
# Reading any raster into canonical orientation


@dataclass
class _Raster:
    path: str
    values: np.ndarray  # canonical (row j increases with Y), float64, NaN = missing
    grid: Grid
    crs: object  # rasterio CRS or None
    transform: tuple[float, ...]  # GDAL geotransform of the file
    shape: tuple[int, int]  # file (height, width)
    north_up: bool
    nodata: float | None
    driver: str
    declared_nodata: np.ndarray  # canonical, True where the file's nodata value / mask says missing


def _read_raster(path, what: str, extra_nodata=None) -> _Raster:
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    path = os.fspath(path)
    if not os.path.exists(path):
        raise RasterError(f"{what} {path!r} does not exist; allowed: the path of an existing file in one of the {_RASTER_FORMATS}")
    if os.path.isdir(path):
        raise RasterError(f"{what} {path!r} is a directory; allowed: the path of a file in one of the {_RASTER_FORMATS}")
    try:
        with rasterio.Env(AAIGRID_DATATYPE="Float64"), warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(path) as src:
                if src.count < 1:
                    raise RasterError(f"{what} {path!r} has no raster band; allowed: a single-band raster")
                if src.count > 1:
                    _notice(f"{what} {path!r} has {src.count} bands; band 1 is used")
                band = src.read(1, masked=True)
                gdal = tuple(float(v) for v in src.transform.to_gdal())
                crs = src.crs if (src.crs is not None and src.crs.to_wkt()) else None
                nodata = src.nodata
                driver = src.driver
                shape = (src.height, src.width)
    except RasterioIOError as exc:
        raise RasterError(f"{what} {path!r} is not a raster GDAL can read ({exc}); allowed: {_RASTER_FORMATS}") from None

    declared = np.ma.getmaskarray(band)
    values = np.ma.filled(band.astype(np.float64), np.nan)
    values[~np.isfinite(values)] = np.nan
    if extra_nodata is not None:
        values[values == float(extra_nodata)] = np.nan

    left, dx, row_rot, top, col_rot, dy_signed = gdal
    if row_rot != 0.0 or col_rot != 0.0 or dx <= 0.0 or dy_signed == 0.0:
        raise RasterError(
            f"{what} {path!r} has the geotransform {gdal}, which is rotated, sheared or mirrored in X; "
            "allowed: axis-aligned rasters with a positive pixel width (warp it first, e.g. gdalwarp)"
        )
    height, width = shape
    if height < MIN_CELLS or width < MIN_CELLS:
        raise RasterError(
            f"{what} {path!r} has {width} x {height} cells (columns x rows); allowed: at least "
            f"{MIN_CELLS} x {MIN_CELLS} cells (the 3-point stencils need an interior node)"
        )
    north_up = dy_signed < 0.0
    dy = abs(dy_signed)
    if north_up:
        values, declared = values[::-1].copy(), declared[::-1].copy()
        y0 = top - height * dy + 0.5 * dy
    else:
        y0 = top + 0.5 * dy
    grid = Grid(nx=width, ny=height, dx=dx, dy=dy, x0=left + 0.5 * dx, y0=y0)
    return _Raster(path, values, grid, crs, gdal, shape, north_up, nodata, driver, declared)


# --------------------------------------------------------------------------------------------
# Crop, fill, resampling


def _parse_crop(crop, path) -> tuple[float, float, float, float]:
    try:
        xmin, ymin, xmax, ymax = (float(v) for v in crop)
    except (TypeError, ValueError):
        raise RasterError(f"DEM {path!r}: crop = {crop!r} is not understood; allowed: (xmin, ymin, xmax, ymax), four numbers in the raster's CRS units") from None
    if not all(math.isfinite(v) for v in (xmin, ymin, xmax, ymax)) or xmin >= xmax or ymin >= ymax:
        raise RasterError(f"DEM {path!r}: crop = {crop!r} is not a valid extent; allowed: finite (xmin, ymin, xmax, ymax) with xmin < xmax and ymin < ymax")
    return xmin, ymin, xmax, ymax


def _crop(values, grid: Grid, crop, path):
    xmin, ymin, xmax, ymax = crop
    i = np.nonzero((grid.x >= xmin) & (grid.x <= xmax))[0]
    j = np.nonzero((grid.y >= ymin) & (grid.y <= ymax))[0]
    if len(i) < MIN_CELLS or len(j) < MIN_CELLS:
        raise RasterError(
            f"DEM {path!r}: crop = {crop} keeps {len(i)} x {len(j)} cell centres of a raster whose "
            f"extent is {tuple(round(v, 6) for v in grid.extent)}; allowed: a crop inside the raster "
            f"extent holding at least {MIN_CELLS} x {MIN_CELLS} cell centres"
        )
    i0, i1, j0, j1 = int(i[0]), int(i[-1]) + 1, int(j[0]), int(j[-1]) + 1
    sub = Grid(nx=i1 - i0, ny=j1 - j0, dx=grid.dx, dy=grid.dy, x0=grid.x[i0], y0=grid.y[j0])
    return values[j0:j1, i0:i1].copy(), sub, (j0, i0, j1 - j0, i1 - i0)


def fill_nearest(values: np.ndarray) -> np.ndarray:
    """Fill NaN by iterative dilation: each pass gives every NaN cell with valid 8-neighbours
    the mean of those neighbours, until no NaN is left (all-NaN input is returned unchanged).

    The neighbour sum is grouped in mirror-symmetric pairs, so flipping the input flips the
    output exactly.
    """
    z = np.array(values, dtype=np.float64, copy=True)
    missing = ~np.isfinite(z)
    while missing.any():
        valid = ~missing
        zp = np.pad(np.where(valid, z, 0.0), 1)
        vp = np.pad(valid.astype(np.float64), 1)

        def pairs(a):
            n, s = a[2:, 1:-1], a[:-2, 1:-1]
            e, w = a[1:-1, 2:], a[1:-1, :-2]
            ne, sw, nw, se = a[2:, 2:], a[:-2, :-2], a[2:, :-2], a[:-2, 2:]
            return ((n + s) + (e + w)) + ((ne + sw) + (nw + se))

        total, count = pairs(zp), pairs(vp)
        grow = missing & (count > 0)
        if not grow.any():
            break
        z[grow] = total[grow] / count[grow]
        missing &= ~grow
    return z


def _sample(values: np.ndarray, grid: Grid, x, y, outside=np.nan, method: str = "bilinear") -> np.ndarray:
    """Interpolate cell-centre ``values`` on ``grid`` at the points (x, y) (arrays of one shape).

    "bilinear" or "nearest". Points within half a cell beyond the outermost centres take the
    edge value (clamped); points beyond the cell-edge extent get ``outside``.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    fi = (x - grid.x0) / grid.dx
    fj = (y - grid.y0) / grid.dy
    with np.errstate(invalid="ignore"):
        inside = (fi >= -0.5 - 1e-9) & (fi <= grid.nx - 0.5 + 1e-9) & (fj >= -0.5 - 1e-9) & (fj <= grid.ny - 0.5 + 1e-9)
    fi = np.clip(np.nan_to_num(fi), 0.0, grid.nx - 1.0)
    fj = np.clip(np.nan_to_num(fj), 0.0, grid.ny - 1.0)
    if method == "nearest":
        out = values[np.rint(fj).astype(np.int64), np.rint(fi).astype(np.int64)].astype(np.float64)
    else:
        i = np.minimum(np.floor(fi).astype(np.int64), grid.nx - 2)
        j = np.minimum(np.floor(fj).astype(np.int64), grid.ny - 2)
        wx, wy = fi - i, fj - j
        out = (1.0 - wy) * ((1.0 - wx) * values[j, i] + wx * values[j, i + 1]) + wy * (
            (1.0 - wx) * values[j + 1, i] + wx * values[j + 1, i + 1]
        )
    out[~inside] = outside
    return out


def _bilinear(values: np.ndarray, grid: Grid, x: np.ndarray, y: np.ndarray, outside=np.nan, method="bilinear") -> np.ndarray:
    """`_sample` at the grid points of the 1-D coordinates x (columns) and y (rows)."""
    X, Y = np.meshgrid(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), indexing="xy")
    return _sample(values, grid, X, Y, outside=outside, method=method)


def _square_grid(grid: Grid, spacing: float) -> Grid:
    left, bottom, right, top = grid.extent
    nx = int(math.floor((right - left) / spacing + 1e-9))
    ny = int(math.floor((top - bottom) / spacing + 1e-9))
    x0 = left + 0.5 * ((right - left) - nx * spacing) + 0.5 * spacing
    y0 = bottom + 0.5 * ((top - bottom) - ny * spacing) + 0.5 * spacing
    return Grid(nx=nx, ny=ny, dx=spacing, dy=spacing, x0=x0, y0=y0) if min(nx, ny) >= MIN_CELLS else None


def _reproject_canonical(values, grid: Grid, src_crs, dst_crs, dst_grid=None, resolution=None, resampling="bilinear"):
    """Warp canonical ``values`` from (grid, src_crs) to dst_crs; NaN outside the source footprint.

    Every destination cell centre is transformed exactly (PROJ, no approximate transformer)
    into the source CRS and interpolated there (`_sample`). Without ``dst_grid`` the
    destination is GDAL's suggested square-cell grid covering the footprint (or of cell size
    ``resolution``). Returns (canonical values, destination Grid), or (None, None) if the
    destination would have fewer than 3 x 3 cells.
    """
    from rasterio.warp import calculate_default_transform, transform

    if dst_grid is None:
        left, bottom, right, top = grid.extent
        kwargs = {"resolution": resolution} if resolution else {}
        affine, width, height = calculate_default_transform(
            src_crs, dst_crs, grid.nx, grid.ny, left, bottom, right, top, **kwargs
        )
        if abs(abs(affine.a) - abs(affine.e)) > 1e-9 * abs(affine.a):
            affine, width, height = calculate_default_transform(
                src_crs, dst_crs, grid.nx, grid.ny, left, bottom, right, top, resolution=min(abs(affine.a), abs(affine.e))
            )
        if min(width, height) < MIN_CELLS:
            return None, None
        dy = abs(affine.e)
        dst_grid = Grid(nx=width, ny=height, dx=affine.a, dy=dy, x0=affine.c + 0.5 * affine.a,
                        y0=affine.f - height * dy + 0.5 * dy)
    X, Y = dst_grid.meshgrid()
    xs, ys = transform(dst_crs, src_crs, X.ravel(), Y.ravel())
    xs = np.asarray(xs, dtype=np.float64).reshape(X.shape)
    ys = np.asarray(ys, dtype=np.float64).reshape(X.shape)
    return _sample(values, grid, xs, ys, outside=np.nan, method=resampling), dst_grid


# --------------------------------------------------------------------------------------------
# DEM


def read_dem(
    path,
    *,
    crs=None,
    target_crs=None,
    crop=None,
    resolution=None,
    fill: str = "nearest",
    max_nodata_fraction: float = DEFAULT_MAX_NODATA_FRACTION,
    reproject: bool = True,
    nodata=None,
    name: str | None = None,
) -> Terrain:
    """Read a DEM (any GDAL raster, elevations in metres) into a canonical `Terrain`.

    ``crs`` assigns a CRS to a file without one ('EPSG:xxxx', WKT or a .prj path);
    ``target_crs`` reprojects to that projected metric CRS (default for geographic input: the
    local UTM zone; ``reproject=False`` makes degrees an error instead). ``crop`` =
    (xmin, ymin, xmax, ymax) in the file's CRS; ``resolution`` = square cell size [m] to
    resample to (bilinear). ``fill`` is one of "nearest", "error", "none" (module docstring);
    more than ``max_nodata_fraction`` missing is an error. ``nodata`` is an extra value to
    treat as missing. ``metadata`` records the source, CRSs, the input transform and shape,
    registration, north_up, nodata counts and mask, and the crop/reprojection/resampling done:

    * ``source``, ``driver``, ``units`` ("m"), ``registration``, ``crs`` (terrain CRS, WKT or None);
    * ``input_transform`` (GDAL 6-tuple), ``input_shape`` (rows, cols), ``input_crs``,
      ``north_up``, ``crs_assigned``, ``input_nodata_value``: the file's grid, for `write_map`;
    * ``crop``, ``crop_window`` (row_off, col_off, height, width in the file), ``window``
      (j0, i0, ny, nx in canonical indices of the input);
    * ``nodata_count``, ``nodata_filled``, ``fill``, ``nodata_mask`` (bool (ny, nx) array on the
      terrain grid, True where the DEM had no data, or None);
    * ``reprojected`` / ``resampled``: None or a dict saying from what, to what and how;
    * ``transform``: GDAL transform of a north-up export of the terrain grid (for snapshots).
    """
    raster = _read_raster(path, "DEM", extra_nodata=nodata)
    path = raster.path
    if fill not in FILL_RULES:
        raise RasterError(f"DEM {path!r}: fill = {fill!r} is not a fill rule; allowed: one of {', '.join(map(repr, FILL_RULES))}")
    if not (isinstance(max_nodata_fraction, numbers.Real) and 0.0 <= max_nodata_fraction <= 1.0):
        raise RasterError(f"DEM {path!r}: max_nodata_fraction = {max_nodata_fraction!r}; allowed: a number in [0, 1]")
    if resolution is not None and not (
        isinstance(resolution, numbers.Real) and not isinstance(resolution, bool) and math.isfinite(resolution) and resolution > 0
    ):
        raise RasterError(f"DEM {path!r}: resolution = {resolution!r}; allowed: a cell size in metres > 0, or None to keep the file's")

    # CRS of the input
    assigned = _to_crs(crs, f"DEM {path!r}")
    source_crs = raster.crs
    if assigned is not None:
        if source_crs is not None and source_crs != assigned:
            raise RasterError(
                f"DEM {path!r} carries the CRS {_crs_name(source_crs)} but crs = {_crs_name(assigned)} was given; "
                "allowed: crs only for files without a CRS (use target_crs to reproject)"
            )
        source_crs = assigned
    target = _to_crs(target_crs, f"DEM {path!r} target_crs")
    if target is not None and not _is_metric(target):
        raise RasterError(f"DEM {path!r}: target_crs = {_crs_name(target)} is not in metres; allowed: a projected CRS in metres (e.g. a UTM zone)")
    if source_crs is None:
        if target is not None:
            raise RasterError(f"DEM {path!r} has no CRS, so it cannot be reprojected to target_crs = {_crs_name(target)}; allowed: assign the file's CRS with crs= (e.g. the .prj of a companion file)")
        _notice(
            f"DEM {path!r} has no CRS: its coordinates are taken as local metres (cell size "
            f"{raster.grid.dx:g} x {raster.grid.dy:g}); pass crs= to assign one"
        )
    elif source_crs.is_geographic:
        if not reproject and target is None:
            raise RasterError(
                f"DEM {path!r} is in geographic coordinates ({_crs_name(source_crs)}, degrees) and reprojection is disabled; "
                "allowed: a projected CRS in metres, or reproject=True / target_crs= to reproject it"
            )
    elif not _is_metric(source_crs) and target is None:
        unit = source_crs.linear_units
        raise RasterError(
            f"DEM {path!r} is in {_crs_name(source_crs)} with horizontal unit {unit!r}; allowed: a CRS in metres, "
            "or target_crs= a projected metric CRS to reproject it"
        )

    values, grid = raster.values, raster.grid
    window = (0, 0, grid.ny, grid.nx)
    crop_extent = None
    if crop is not None:
        crop_extent = _parse_crop(crop, path)
        values, grid, window = _crop(values, grid, crop_extent, path)
    j0, i0, wny, wnx = window
    file_row = (raster.shape[0] - j0 - wny) if raster.north_up else j0
    crop_window = (file_row, i0, wny, wnx)  # (row_off, col_off, height, width) in the file

    missing = ~np.isfinite(values)
    n_missing = int(missing.sum())
    if n_missing == values.size:
        raise RasterError(
            f"DEM {path!r} holds only nodata{' inside the crop' if crop is not None else ''} "
            f"(nodata value {raster.nodata!r}); allowed: a raster with valid elevations"
        )
    absurd = np.abs(np.where(missing, 0.0, values)) > MAX_ABS_ELEVATION
    if absurd.any():
        j, i = (int(k[0]) for k in np.nonzero(absurd))
        raise RasterError(
            f"DEM {path!r} has {int(absurd.sum())} elevations with |z| > {MAX_ABS_ELEVATION:g} m, e.g. {values[j, i]:.6g} at "
            f"{_location(grid, j, i)}; allowed: elevations in metres within +-{MAX_ABS_ELEVATION:g} m (declare an "
            f"undeclared nodata value with nodata=, or convert the units)"
        )
    fraction = n_missing / values.size
    if n_missing and fill == "error":
        j, i = (int(k[0]) for k in np.nonzero(missing))
        raise RasterError(
            f"DEM {path!r} has {n_missing} nodata cells, the first at {_location(grid, j, i)}, and fill = 'error'; "
            "allowed: a DEM without holes, or fill='nearest'"
        )
    if fraction > max_nodata_fraction:
        raise RasterError(
            f"DEM {path!r} has {n_missing} of {values.size} cells ({100 * fraction:.1f}%) nodata; allowed: at most "
            f"{100 * max_nodata_fraction:g}% (max_nodata_fraction) for the nearest-neighbour fill; crop to the valid part"
        )
    nodata_mask = missing.copy() if n_missing else None
    if n_missing and fill == "nearest":
        values = fill_nearest(values)
        log.info("DEM %r: %d nodata cells filled by nearest-neighbour dilation", path, n_missing)

    metadata = {
        "source": os.path.abspath(path),
        "driver": raster.driver,
        "units": "m",
        "registration": REGISTRATION,
        "north_up": raster.north_up,
        "input_transform": raster.transform,
        "input_shape": raster.shape,
        "input_crs": _crs_wkt(source_crs),
        "crs_assigned": assigned is not None and raster.crs is None,
        "input_nodata_value": raster.nodata,
        "crop": crop_extent,
        "crop_window": crop_window,
        "window": window,
        "nodata_count": n_missing,
        "nodata_filled": n_missing if fill == "nearest" else 0,
        "fill": fill,
        "reprojected": None,
        "resampled": None,
    }

    terrain_crs = source_crs
    if source_crs is not None and (source_crs.is_geographic or (target is not None and target != source_crs)):
        destination = target if target is not None else _utm_crs(source_crs, grid)
        dx_in, dy_in = grid.dx, grid.dy
        new_values, new_grid = _reproject_canonical(values, grid, source_crs, destination, resolution=resolution)
        if new_grid is None:
            raise RasterError(f"DEM {path!r} reprojected to {_crs_name(destination)} has fewer than {MIN_CELLS} x {MIN_CELLS} cells; allowed: a larger raster or a finer resolution")
        mask_source = np.zeros(grid.shape) if nodata_mask is None else nodata_mask.astype(np.float64)
        new_mask, _ = _reproject_canonical(mask_source, grid, source_crs, destination, dst_grid=new_grid, resampling="nearest")
        outside = ~np.isfinite(new_values)
        new_mask = outside | ~np.isfinite(new_mask) | (new_mask > 0.5)
        if fill != "none" and outside.any():
            new_values = fill_nearest(new_values)
        _notice(
            f"DEM {path!r} in {_crs_name(source_crs)} was reprojected to {_crs_name(destination)} "
            f"(bilinear; cell {new_grid.dx:.6g} m, {new_grid.nx} x {new_grid.ny} cells; {int(outside.sum())} cells "
            "outside the source footprint filled)"
        )
        metadata["reprojected"] = {
            "from": _crs_wkt(source_crs), "to": _crs_wkt(destination), "resampling": "bilinear",
            "source_cell": (dx_in, dy_in), "edge_filled": int(outside.sum()),
        }
        values, grid, terrain_crs = new_values, new_grid, destination
        nodata_mask = new_mask if new_mask.any() else None
    else:
        spacing = resolution if resolution is not None else (min(grid.dx, grid.dy) if grid.dx != grid.dy else None)
        if spacing is not None and not (grid.dx == grid.dy == spacing):
            new_grid = _square_grid(grid, float(spacing))
            if new_grid is None:
                raise RasterError(f"DEM {path!r} resampled to {spacing:g} m cells has fewer than {MIN_CELLS} x {MIN_CELLS} cells; allowed: a resolution that leaves at least {MIN_CELLS} cells per direction")
            message = (
                f"DEM {path!r}: cells {grid.dx:g} x {grid.dy:g} resampled (bilinear) to square {spacing:g} m cells "
                f"({new_grid.nx} x {new_grid.ny})"
            )
            if resolution is None:
                _notice(message + " because the solver needs square cells")
            else:
                log.info(message)
            metadata["resampled"] = {"from": (grid.dx, grid.dy), "to": float(spacing), "resampling": "bilinear"}
            if nodata_mask is not None:
                nodata_mask = _bilinear(nodata_mask.astype(np.float64), grid, new_grid.x, new_grid.y) > 0.0
            values = _bilinear(values, grid, new_grid.x, new_grid.y)
            grid = new_grid

    metadata["crs"] = _crs_wkt(terrain_crs)
    metadata["transform"] = grid_transform(grid, north_up=True)  # north-up export of the terrain grid
    metadata["nodata_mask"] = nodata_mask
    return Terrain(
        z=values,
        grid=grid,
        crs=_crs_wkt(terrain_crs),
        name=name if name is not None else Path(path).stem,
        metadata=metadata,
    )


# --------------------------------------------------------------------------------------------
# Releases


def _require_direction(direction, path) -> str:
    direction = str(getattr(direction, "value", direction))
    if direction not in THICKNESS_DIRECTIONS:
        raise RasterError(f"release {path!r}: thickness_direction = {direction!r}; allowed: one of {', '.join(map(repr, THICKNESS_DIRECTIONS))}")
    return direction


def _terrain_crs(terrain: Terrain):
    return _to_crs(terrain.crs, f"terrain {terrain.name!r}") if terrain.crs else None


def _check_on_data(h: np.ndarray, terrain: Terrain, path, what: str) -> None:
    mask = terrain.metadata.get("nodata_mask")
    if mask is None:
        return
    bad = (h > 0.0) & np.asarray(mask, dtype=bool)
    if bad.any():
        j, i = (int(k[0]) for k in np.nonzero(bad))
        raise RasterError(
            f"{what} {path!r} puts thickness on {int(bad.sum())} cells where the DEM has no data (filled), "
            f"the first at {_location(terrain.grid, j, i)}; allowed: a release on valid DEM cells only"
        )


def read_release_raster(path, terrain: Terrain, *, thickness_direction="vertical", crs=None, nodata_as_zero: bool = True) -> np.ndarray:
    """Release thickness from a raster, as NORMAL thickness h [m] on ``terrain``'s grid.

    Declared nodata cells mean "no release" (0) while ``nodata_as_zero``; NaN that is not the
    declared nodata, and negative thickness, are errors naming the count and a location. A
    raster on another grid is resampled bilinearly (zero outside its extent), one in another
    CRS is reprojected; ``crs`` assigns a CRS to a file without one (default: the terrain's).
    Non-zero thickness outside the terrain or on its filled nodata cells is an error.
    ``thickness_direction="vertical"`` converts d to h = d c (c = n_Z from `terrain_metrics`).
    """
    raster = _read_raster(path, "release raster")
    path = raster.path
    direction = _require_direction(thickness_direction, path)
    d, grid, declared = raster.values.copy(), raster.grid, raster.declared_nodata

    # The file's own values: NaN (undeclared) and negatives are errors; declared nodata is 0.
    undeclared_nan = ~np.isfinite(d) & ~declared
    if undeclared_nan.any() or (declared.any() and not nodata_as_zero):
        bad = undeclared_nan if nodata_as_zero else (undeclared_nan | declared)
        j, i = (int(k[0]) for k in np.nonzero(bad))
        raise RasterError(
            f"release raster {path!r} has {int(bad.sum())} NaN/nodata thickness cells, the first at {_location(grid, j, i)}; "
            "allowed: finite thickness >= 0 everywhere (declared nodata counts as 0 when nodata_as_zero=True)"
        )
    d[declared] = 0.0
    negative = d < 0.0
    if negative.any():
        j, i = (int(k[0]) for k in np.nonzero(negative))
        raise RasterError(
            f"release raster {path!r} has {int(negative.sum())} negative thickness cells (minimum {d.min():.6g} m), the first at "
            f"{_location(grid, j, i)}; allowed: thickness >= 0"
        )
    if not (d > 0.0).any():
        raise RasterError(f"release raster {path!r} has no cell with thickness > 0; allowed: a raster with a release in it")

    own_crs = raster.crs if raster.crs is not None else _to_crs(crs, f"release raster {path!r}")
    target_crs = _terrain_crs(terrain)
    tg = terrain.grid
    left, bottom, right, top = tg.extent
    tolerance = 1e-9 * max(tg.dx, tg.dy)
    jj, ii = np.nonzero(d > 0.0)
    X, Y = grid.x0 + ii * grid.dx, grid.y0 + jj * grid.dy
    reproject_needed = own_crs is not None and target_crs is not None and own_crs != target_crs
    if reproject_needed:
        from rasterio.warp import transform

        X, Y = (np.asarray(v) for v in transform(own_crs, target_crs, X.tolist(), Y.tolist()))
    outside = (X < left - tolerance) | (X > right + tolerance) | (Y < bottom - tolerance) | (Y > top + tolerance)
    if outside.any():
        k = int(np.nonzero(outside)[0][0])
        raise RasterError(
            f"release raster {path!r} has {int(outside.sum())} cells with thickness > 0 outside the DEM extent "
            f"{tuple(round(v, 6) for v in tg.extent)}, the first at X = {X[k]:.6g}, Y = {Y[k]:.6g} "
            f"(terrain CRS); allowed: a release inside the DEM (and inside its crop)"
        )

    same_grid = (
        grid.shape == tg.shape and not reproject_needed
        and all(abs(a - b) <= tolerance for a, b in ((grid.dx, tg.dx), (grid.dy, tg.dy), (grid.x0, tg.x0), (grid.y0, tg.y0)))
    )
    if same_grid:
        on_terrain = d
    elif reproject_needed:
        on_terrain, _ = _reproject_canonical(d, grid, own_crs, target_crs, dst_grid=tg)
        on_terrain = np.where(np.isfinite(on_terrain), on_terrain, 0.0)
        log.info("release raster %r reprojected from %s to the terrain grid", path, _crs_name(own_crs))
    else:
        on_terrain = _bilinear(d, grid, tg.x, tg.y, outside=0.0)
        log.info("release raster %r resampled (bilinear) onto the terrain grid", path)
    on_terrain = np.maximum(on_terrain, 0.0)
    _check_on_data(on_terrain, terrain, path, "release raster")

    if direction == "vertical":
        on_terrain = on_terrain * terrain_metrics(terrain.z, tg.dx, tg.dy).c
    return on_terrain


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _point_in_ring(px: float, py: float, ring: np.ndarray) -> bool:
    x, y = ring[:, 0], ring[:, 1]
    x2, y2 = np.roll(x, -1), np.roll(y, -1)
    crosses = (y > py) != (y2 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xcross = x + (py - y) * (x2 - x) / (y2 - y)
    return bool(np.count_nonzero(crosses & (px < xcross)) % 2)


def _rings_to_geometry(rings: list[np.ndarray]) -> dict:
    """Shapefile rings -> GeoJSON MultiPolygon: clockwise rings are outer, counter-clockwise holes."""
    rings = [r for r in rings if len(r) >= 3]
    outers = [r for r in rings if _signed_area(r) < 0.0]
    holes = [r for r in rings if _signed_area(r) >= 0.0]
    if not outers:  # writer ignored the orientation rule: every ring is a polygon
        outers, holes = holes, []
    polygons = [[outer] for outer in outers]
    for hole in holes:
        for polygon in polygons:
            if _point_in_ring(float(hole[0, 0]), float(hole[0, 1]), polygon[0]):
                polygon.append(hole)
                break
        else:
            polygons.append([hole])
    return {"type": "MultiPolygon", "coordinates": [[r.tolist() for r in p] for p in polygons]}


def _read_shapefile(path: str) -> tuple[list[dict], object]:
    """Polygons of an ESRI shapefile (types 5, 15, 25) and the CRS of its .prj (or None)."""
    prj = Path(path).with_suffix(".prj")
    crs = _to_crs(str(prj), f"shapefile {path!r}") if prj.is_file() else None
    try:
        import fiona
    except ImportError:
        fiona = None
    if fiona is not None:
        with fiona.open(path) as source:
            geometries = [dict(getattr(f["geometry"], "__geo_interface__", f["geometry"])) for f in source if f["geometry"]]
            if crs is None and source.crs_wkt:
                crs = _to_crs(source.crs_wkt, f"shapefile {path!r}")
        return geometries, crs

    data = Path(path).read_bytes()
    if len(data) < 100 or struct.unpack(">i", data[:4])[0] != 9994:
        raise RasterError(f"release polygon {path!r} is not an ESRI shapefile (bad file header); allowed: a polygon .shp file or GeoJSON")
    shape_type = struct.unpack("<i", data[32:36])[0]
    if shape_type not in (5, 15, 25):
        raise RasterError(
            f"release polygon {path!r} holds shapefile shape type {shape_type}; allowed: Polygon (5), PolygonZ (15) or PolygonM (25)"
        )
    end = min(len(data), 2 * struct.unpack(">i", data[24:28])[0])
    offset, geometries = 100, []
    while offset + 8 <= end:
        _, content_words = struct.unpack(">2i", data[offset:offset + 8])
        content = data[offset + 8:offset + 8 + 2 * content_words]
        offset += 8 + 2 * content_words
        if len(content) < 4 or struct.unpack("<i", content[:4])[0] == 0:  # null shape
            continue
        num_parts, num_points = struct.unpack("<2i", content[36:44])
        parts = list(struct.unpack(f"<{num_parts}i", content[44:44 + 4 * num_parts])) + [num_points]
        xy = np.frombuffer(content, dtype="<f8", count=2 * num_points, offset=44 + 4 * num_parts).reshape(-1, 2)
        geometries.append(_rings_to_geometry([xy[a:b] for a, b in zip(parts[:-1], parts[1:])]))
    return geometries, crs


def _read_geojson(path: str) -> tuple[list[dict], object]:
    try:
        document = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RasterError(f"release polygon {path!r} is not valid JSON ({exc}); allowed: a GeoJSON file with Polygon/MultiPolygon geometries") from None
    crs = None
    if isinstance(document, dict) and isinstance(document.get("crs"), dict):
        name = document["crs"].get("properties", {}).get("name")
        crs = _to_crs(name, f"release polygon {path!r}") if name else None

    geometries = []

    def collect(obj):
        kind = obj.get("type") if isinstance(obj, dict) else None
        if kind == "FeatureCollection":
            for feature in obj.get("features", []):
                collect(feature)
        elif kind == "Feature":
            if obj.get("geometry"):
                collect(obj["geometry"])
        elif kind == "GeometryCollection":
            for geometry in obj.get("geometries", []):
                collect(geometry)
        elif kind in ("Polygon", "MultiPolygon"):
            geometries.append({"type": kind, "coordinates": obj["coordinates"]})
        else:
            raise RasterError(f"release polygon {path!r} contains a GeoJSON object of type {kind!r}; allowed: Polygon and MultiPolygon geometries (in Features or a FeatureCollection)")

    collect(document)
    return geometries, crs


def _geometry_bounds(geometries: list[dict]) -> tuple[float, float, float, float]:
    points = []

    def walk(c):
        if c and isinstance(c[0], (int, float)):
            points.append(c[:2])
        else:
            for item in c:
                walk(item)

    for g in geometries:
        walk(g["coordinates"])
    p = np.asarray(points, dtype=np.float64)
    return float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max())


def read_release_polygon(path, terrain: Terrain, *, thickness=None, volume=None, crs=None, thickness_direction="normal") -> np.ndarray:
    """Release from polygons (GeoJSON or ESRI shapefile) as NORMAL thickness h [m] on the terrain grid.

    Cells whose centres lie inside a polygon (holes excluded) get a uniform ``thickness``
    (normal, or vertical converted with h = d c), or the uniform normal thickness that makes
    the volume sum(h J dx dy) equal ``volume`` [m^3]; give exactly one of the two. The polygon
    CRS is the shapefile's .prj or the GeoJSON "crs" member, else ``crs``, else the terrain's
    (RFC 7946 lon/lat GeoJSON needs crs="EPSG:4326"). A polygon reaching outside the DEM, one
    covering no cell centre, or one on filled DEM nodata is an error.
    """
    from rasterio.features import rasterize
    from rasterio.warp import transform_geom

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise RasterError(f"release polygon {path!r} does not exist; allowed: an existing GeoJSON (.geojson, .json) or ESRI shapefile (.shp)")
    if (thickness is None) == (volume is None):
        raise RasterError(f"release polygon {path!r}: thickness = {thickness!r}, volume = {volume!r}; allowed: exactly one of them, a number > 0")
    amount = thickness if thickness is not None else volume
    if not (isinstance(amount, numbers.Real) and not isinstance(amount, bool) and math.isfinite(amount) and amount > 0):
        raise RasterError(f"release polygon {path!r}: {'thickness' if thickness is not None else 'volume'} = {amount!r}; allowed: a finite number > 0")
    direction = _require_direction(thickness_direction, path)

    suffix = Path(path).suffix.lower()
    if suffix == ".shp":
        geometries, own_crs = _read_shapefile(path)
    elif suffix in (".geojson", ".json"):
        geometries, own_crs = _read_geojson(path)
    else:
        raise RasterError(f"release polygon {path!r} has the extension {suffix!r}; allowed: .shp (ESRI shapefile), .geojson or .json")
    if not geometries:
        raise RasterError(f"release polygon {path!r} holds no polygon; allowed: a file with at least one Polygon or MultiPolygon")
    if own_crs is None:
        own_crs = _to_crs(crs, f"release polygon {path!r}")
    target_crs = _terrain_crs(terrain)
    if own_crs is not None and target_crs is not None and own_crs != target_crs:
        geometries = [transform_geom(own_crs, target_crs, g) for g in geometries]

    tg = terrain.grid
    left, bottom, right, top = tg.extent
    xmin, ymin, xmax, ymax = _geometry_bounds(geometries)
    if xmin < left or ymin < bottom or xmax > right or ymax > top:
        raise RasterError(
            f"release polygon {path!r} spans ({xmin:.6g}, {ymin:.6g}, {xmax:.6g}, {ymax:.6g}) (terrain CRS), which reaches "
            f"outside the DEM extent {tuple(round(v, 6) for v in tg.extent)}; allowed: polygons inside the DEM "
            "(lon/lat GeoJSON needs crs='EPSG:4326')"
        )
    burned = rasterize(
        [(g, 1) for g in geometries],
        out_shape=tg.shape,
        transform=_affine(grid_transform(tg, north_up=True)),
        fill=0,
        all_touched=False,
        dtype="uint8",
    )
    inside = burned[::-1] == 1  # north-up raster -> canonical rows
    if not inside.any():
        raise RasterError(
            f"release polygon {path!r} ({xmin:.6g}, {ymin:.6g}, {xmax:.6g}, {ymax:.6g}) covers no cell centre of the "
            f"{tg.dx:g} m grid; allowed: polygons containing at least one cell centre"
        )
    metrics = terrain_metrics(terrain.z, tg.dx, tg.dy)
    if thickness is not None:
        h = np.where(inside, float(thickness), 0.0)
        if direction == "vertical":
            h = h * metrics.c
    else:
        surface = float(np.sum(metrics.cell_area_surface[inside]))
        h = np.where(inside, float(volume) / surface, 0.0)
    _check_on_data(h, terrain, path, "release polygon")
    log.info("release polygon %r: %d cells, volume %.6g m^3", path, int(inside.sum()), float(np.sum(h * metrics.cell_area_surface)))
    return h


# --------------------------------------------------------------------------------------------
# Writers


def _output_grid(terrain: Terrain, on: str):
    """(gdal transform, shape, crs wkt, north_up) of the file to write, and how to get there."""
    md = terrain.metadata
    if on == "input" and md.get("input_transform") is not None:
        return md["input_transform"], tuple(md["input_shape"]), md.get("input_crs"), bool(md.get("north_up", True))
    return grid_transform(terrain.grid, north_up=True), terrain.grid.shape, terrain.crs, True


def _input_canonical_grid(transform, shape, north_up) -> Grid:
    left, dx, _, top, _, dy_signed = transform
    dy = abs(dy_signed)
    y0 = (top - shape[0] * dy + 0.5 * dy) if north_up else (top + 0.5 * dy)
    return Grid(nx=shape[1], ny=shape[0], dx=dx, dy=dy, x0=left + 0.5 * dx, y0=y0)


def _on_output_grid(values: np.ndarray, terrain: Terrain, on: str, resampling: str):
    transform, shape, crs_wkt, north_up = _output_grid(terrain, on)
    md = terrain.metadata
    if on != "input" or md.get("input_transform") is None:
        return values[::-1], transform, crs_wkt
    out_grid = _input_canonical_grid(transform, shape, north_up)
    if md.get("reprojected"):
        out, _ = _reproject_canonical(values, terrain.grid, _to_crs(terrain.crs, "terrain"), _to_crs(crs_wkt, "input"),
                                      dst_grid=out_grid, resampling=resampling)
    elif md.get("resampled"):
        out = _bilinear(values, terrain.grid, out_grid.x, out_grid.y, method=resampling)
    else:  # identical grid or a crop of it: place the window exactly
        j0, i0, ny, nx = md.get("window", (0, 0) + terrain.grid.shape)
        out = np.full(out_grid.shape, np.nan)
        out[j0:j0 + ny, i0:i0 + nx] = values
    return (out[::-1] if north_up else out), transform, crs_wkt


def write_map(
    path,
    array,
    terrain: Terrain,
    *,
    nodata: float = -9999.0,
    description: str = "",
    units: str = "m",
    tags: dict | None = None,
    mask=None,
    on: str = "input",
    resampling: str = "bilinear",
) -> Path:
    """Write ``array`` (canonical, on ``terrain.grid``) as a float32 DEFLATE GeoTIFF.

    ``on="input"`` (default) writes on exactly the grid of the file the terrain was read from
    (same CRS, transform, shape, row order), resampling back (``resampling`` = "bilinear" or
    "nearest") after a reprojection or resampling; ``on="terrain"`` writes the computational
    grid north-up in the terrain CRS (also what synthetic terrains get). NaN, cells where
    ``mask`` (True = inside the domain) is False, the DEM's filled nodata cells and cells
    outside the terrain become ``nodata``. ``tags`` become GeoTIFF metadata (e.g.
    depth_direction=normal); ``units`` is the band unit and a ``units`` tag.
    """
    import rasterio

    path = Path(path)
    values = np.array(array, dtype=np.float64, copy=True)
    if values.shape != terrain.grid.shape:
        raise RasterError(f"map {str(path)!r}: array shape {values.shape}; allowed: the terrain grid shape (ny, nx) = {terrain.grid.shape}")
    if on not in ("input", "terrain"):
        raise RasterError(f"map {str(path)!r}: on = {on!r}; allowed: 'input' or 'terrain'")
    if resampling not in ("bilinear", "nearest"):
        raise RasterError(f"map {str(path)!r}: resampling = {resampling!r}; allowed: 'bilinear' or 'nearest'")
    values[~np.isfinite(values)] = np.nan
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != values.shape:
            raise RasterError(f"map {str(path)!r}: mask shape {mask.shape}; allowed: the terrain grid shape {terrain.grid.shape}")
        values[~mask] = np.nan
    dem_nodata = terrain.metadata.get("nodata_mask")
    if dem_nodata is not None:
        values[np.asarray(dem_nodata, dtype=bool)] = np.nan

    out, transform, crs_wkt = _on_output_grid(values, terrain, on, resampling)
    out = np.where(np.isfinite(out), out, nodata).astype(np.float32)
    height, width = out.shape
    profile = {
        "driver": "GTiff",
        "dtype": "float32",
        "count": 1,
        "width": width,
        "height": height,
        "transform": _affine(transform),
        "crs": _to_crs(crs_wkt, f"map {str(path)!r}") if crs_wkt else None,
        "nodata": float(nodata),
        "compress": "deflate",
        "predictor": 3,
    }
    if width >= 256 and height >= 256:
        profile.update(tiled=True, blockxsize=256, blockysize=256)
    path.parent.mkdir(parents=True, exist_ok=True)
    all_tags = {"units": units, **({} if tags is None else {str(k): str(v) for k, v in tags.items()})}
    if description:
        all_tags.setdefault("description", description)
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(np.ascontiguousarray(out), 1)
        if description:
            dst.set_band_description(1, description)
        dst.set_band_unit(1, units)
        dst.update_tags(**all_tags)
    return path


def write_ascii_grid(path, array, terrain: Terrain, *, nodata: float = -9999.0) -> Path:
    """Write ``array`` on the terrain grid as an ESRI ASCII grid (north-up rows, %.17g, lossless).

    Cells with NaN get ``nodata``. Non-square cells use GDAL's dx/dy header lines. A ``.prj``
    (ESRI WKT) is written beside it when the terrain has a CRS.
    """
    path = Path(path)
    values = np.asarray(array, dtype=np.float64)
    grid = terrain.grid
    if values.shape != grid.shape:
        raise RasterError(f"ASCII grid {str(path)!r}: array shape {values.shape}; allowed: the terrain grid shape (ny, nx) = {grid.shape}")
    left, bottom, _, _ = grid.extent
    cell = f"cellsize     {grid.dx!r}\n" if grid.dx == grid.dy else f"dx           {grid.dx!r}\ndy           {grid.dy!r}\n"
    header = (
        f"ncols        {grid.nx}\nnrows        {grid.ny}\nxllcorner    {left!r}\nyllcorner    {bottom!r}\n"
        f"{cell}NODATA_value {nodata!r}\n"
    )
    rows = np.where(np.isfinite(values), values, nodata)[::-1]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        f.write(header)
        np.savetxt(f, rows, fmt="%.17g")
    if terrain.crs:
        crs = _to_crs(terrain.crs, f"ASCII grid {str(path)!r}")
        path.with_suffix(".prj").write_text(crs.to_wkt(version="WKT1_ESRI"))
    return path
