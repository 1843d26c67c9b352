"""Raster I/O (dem/raster.py): orientation, CRS handling, nodata, releases, written maps.

Every raster here is built in tmp_path with rasterio; only the last test reads ../shared/data.
"""

import json
import math
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine

from warpflow.dem import terrain_metrics
from warpflow.dem.raster import (
    RasterError,
    RasterWarning,
    fill_nearest,
    read_dem,
    read_release_polygon,
    read_release_raster,
    write_ascii_grid,
    write_map,
)

UTM33 = CRS.from_epsg(32633)


def from_origin(left, top, dx, dy):
    """North-up transform (rasterio's own from_origin warns about Affine's * operator)."""
    return Affine(dx, 0.0, left, 0.0, -dy, top)
LEFT, TOP, CELL = 500000.0, 5150000.0, 10.0


def write_tif(path, rows, transform, crs=UTM33, nodata=None, dtype="float64"):
    """Write ``rows`` exactly as given (file row order) to a GeoTIFF."""
    rows = np.asarray(rows)
    with rasterio.open(
        path, "w", driver="GTiff", width=rows.shape[1], height=rows.shape[0], count=1, dtype=dtype,
        transform=transform, crs=crs, nodata=nodata,
    ) as dst:
        dst.write(rows.astype(dtype), 1)
    return Path(path)


def sample_elevations(ny=5, nx=7, seed=1):
    """Float32-representable elevations, so GeoTIFF float32 maps hold them exactly."""
    rng = np.random.default_rng(seed)
    return np.round(1000.0 + 100.0 * rng.random((ny, nx)), 3).astype(np.float32).astype(np.float64)


def plane_rows(ny, nx, transform, slope=(0.1, -0.05), offset=1500.0):
    """z = offset + sx X + sy Y at the cell centres of a north-up raster, in file row order."""
    cols, rows = np.meshgrid(np.arange(nx), np.arange(ny))
    X, Y = transform @ (cols + 0.5, rows + 0.5)
    return offset + slope[0] * X + slope[1] * (Y - TOP)


def read_quiet(path, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RasterWarning)
        return read_dem(path, **kwargs)


def opened(path):
    with rasterio.open(path) as src:
        return src.read(1), src.transform, src.crs, src.shape, src.nodata, src.tags(), src.profile


# ------------------------------------------------------------------ orientation and exact grids


def test_north_up_geotiff_reads_canonical_and_maps_keep_the_input_grid(tmp_path):
    rows = sample_elevations()
    transform = from_origin(LEFT, TOP, CELL, CELL)
    src = write_tif(tmp_path / "dem.tif", rows, transform)
    terrain = read_dem(src)

    np.testing.assert_array_equal(terrain.z, rows[::-1])  # row j increases with Y
    assert terrain.grid.shape == rows.shape
    assert (terrain.grid.x0, terrain.grid.y0) == (LEFT + 5.0, TOP - 5 * CELL + 5.0)
    assert CRS.from_wkt(terrain.crs) == UTM33
    md = terrain.metadata
    assert md["north_up"] is True and md["input_transform"] == transform.to_gdal()
    assert md["input_shape"] == rows.shape and md["registration"].startswith("cell centres")

    out = write_map(tmp_path / "map.tif", terrain.z, terrain, description="bed", tags={"depth_direction": "normal"})
    values, t_out, crs_out, shape_out, nodata, tags, profile = opened(out)
    assert t_out == transform and crs_out == UTM33 and shape_out == rows.shape
    np.testing.assert_array_equal(values, rows.astype(np.float32))
    assert profile["dtype"] == "float32" and profile["compress"] == "deflate"
    assert tags["depth_direction"] == "normal" and tags["units"] == "m"
    with rasterio.open(out) as dst:
        assert dst.descriptions[0] == "bed"


def test_south_up_input_gives_the_same_terrain_and_writes_its_own_transform(tmp_path):
    rows = sample_elevations()
    north = write_tif(tmp_path / "north.tif", rows, from_origin(LEFT, TOP, CELL, CELL))
    bottom = TOP - rows.shape[0] * CELL
    south_transform = Affine(CELL, 0.0, LEFT, 0.0, CELL, bottom)
    south = write_tif(tmp_path / "south.tif", rows[::-1], south_transform)

    t_north, t_south = read_dem(north), read_dem(south)
    np.testing.assert_array_equal(t_north.z, t_south.z)
    assert t_north.grid == t_south.grid
    assert t_south.metadata["north_up"] is False

    out = write_map(tmp_path / "map.tif", t_south.z + 1.0, t_south)
    values, t_out, crs_out, shape_out, *_ = opened(out)
    assert t_out == south_transform and crs_out == UTM33 and shape_out == rows.shape
    np.testing.assert_array_equal(values, (rows[::-1] + 1.0).astype(np.float32))


def test_ascii_grid_and_geotiff_of_the_same_data_give_identical_terrains_and_maps(tmp_path):
    rng = np.random.default_rng(7)
    rows = 1200.0 + 50.0 * rng.random((6, 9))  # full float64: the ASCII must be read losslessly
    tif = write_tif(tmp_path / "dem.tif", rows, from_origin(LEFT, TOP, CELL, CELL))
    t_tif = read_dem(tif)
    asc = write_ascii_grid(tmp_path / "dem.asc", t_tif.z, t_tif)
    assert asc.with_suffix(".prj").is_file()
    t_asc = read_dem(asc)

    np.testing.assert_array_equal(t_asc.z, t_tif.z)
    assert t_asc.grid == t_tif.grid
    assert CRS.from_wkt(t_asc.crs) == CRS.from_wkt(t_tif.crs)
    depth = np.linspace(0.0, 3.0, t_tif.z.size).reshape(t_tif.z.shape)
    a = opened(write_map(tmp_path / "a.tif", depth, t_tif))
    b = opened(write_map(tmp_path / "b.tif", depth, t_asc))
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1] and a[3] == b[3]


def test_ascii_grid_without_crs_is_local_metres_with_a_warning(tmp_path):
    path = tmp_path / "local.asc"
    path.write_text("ncols 4\nnrows 3\nxllcorner 20\nyllcorner 40\ncellsize 2\nNODATA_value -9999\n"
                    "1 2 3 4\n5 6 7 8\n9 10 11 12\n")
    with pytest.warns(RasterWarning, match="no CRS"):
        terrain = read_dem(path)
    assert terrain.crs is None
    assert (terrain.grid.x0, terrain.grid.y0, terrain.grid.dx) == (21.0, 41.0, 2.0)
    np.testing.assert_array_equal(terrain.z[0], [9, 10, 11, 12])  # southernmost row first
    assigned = read_dem(path, crs="EPSG:31287")
    assert CRS.from_wkt(assigned.crs).to_epsg() == 31287 and assigned.metadata["crs_assigned"]


# ------------------------------------------------------------------ CRS: degrees, units


def geographic_dem(tmp_path, lon0=17.3, lat0=46.6, step=0.0005, n=(40, 50)):
    """EPSG:4326 DEM whose elevation is linear in the UTM 33N coordinates of each cell centre."""
    from rasterio.warp import transform as warp_transform

    ny, nx = n
    transform = from_origin(lon0, lat0 + ny * step, step, step)
    cols, rows = np.meshgrid(np.arange(nx), np.arange(ny))
    lon, lat = transform @ (cols + 0.5, rows + 0.5)
    E, N = warp_transform(CRS.from_epsg(4326), UTM33, lon.ravel().tolist(), lat.ravel().tolist())
    z = 1000.0 + 0.2 * (np.reshape(E, lon.shape) - 700000.0) - 0.1 * (np.reshape(N, lon.shape) - 5160000.0)
    return write_tif(tmp_path / "geo.tif", z, transform, crs=CRS.from_epsg(4326)), transform


def test_geographic_dem_is_reprojected_to_the_local_utm_zone(tmp_path):
    path, transform = geographic_dem(tmp_path)
    with pytest.warns(RasterWarning, match=r"reprojected to EPSG:32633"):
        terrain = read_dem(path)
    assert CRS.from_wkt(terrain.crs) == UTM33
    assert terrain.grid.dx == terrain.grid.dy
    assert terrain.metadata["reprojected"]["resampling"] == "bilinear"
    # z is linear in UTM coordinates, so bilinear reprojection reproduces it at valid cells
    X, Y = terrain.grid.meshgrid()
    expected = 1000.0 + 0.2 * (X - 700000.0) - 0.1 * (Y - 5160000.0)
    assert terrain.metadata["reprojected"]["edge_filled"] > 0  # 1.7 degrees of grid convergence
    outside = terrain.metadata["nodata_mask"]
    assert outside.sum() == terrain.metadata["reprojected"]["edge_filled"]
    near_edge = np.pad(outside, 1, constant_values=True)  # the edge ring is clamped, not interpolated
    near_edge = near_edge[1:-1, 1:-1] | near_edge[2:, 1:-1] | near_edge[:-2, 1:-1] | near_edge[1:-1, 2:] | near_edge[1:-1, :-2]
    assert (~near_edge).sum() > 0.7 * near_edge.size
    np.testing.assert_allclose(terrain.z[~near_edge], expected[~near_edge], rtol=0, atol=1e-4)
    # maps go back onto the geographic input grid
    out = write_map(tmp_path / "map.tif", terrain.z, terrain)
    values, t_out, crs_out, shape_out, nodata, *_ = opened(out)
    assert t_out == transform and crs_out == CRS.from_epsg(4326) and shape_out == (40, 50)


def test_degrees_are_refused_when_reprojection_is_disabled(tmp_path):
    path, _ = geographic_dem(tmp_path, n=(8, 8))
    with pytest.raises(RasterError, match=r"degrees.*allowed") as error:
        read_dem(path, reproject=False)
    assert str(path) in str(error.value)


def test_non_metric_projected_crs_is_refused_unless_reprojected(tmp_path):
    path = write_tif(tmp_path / "feet.tif", sample_elevations(), from_origin(6.0e6, 2.0e6, 30.0, 30.0), crs=CRS.from_epsg(2229))
    with pytest.raises(RasterError, match=r"US survey foot.*allowed"):
        read_dem(path)
    terrain = read_quiet(path, target_crs="EPSG:32611")
    assert CRS.from_wkt(terrain.crs).to_epsg() == 32611


# ------------------------------------------------------------------ nodata, errors


def test_nodata_holes_are_filled_masked_and_written_back_as_nodata(tmp_path):
    transform = from_origin(LEFT, TOP, CELL, CELL)
    rows = plane_rows(9, 11, transform)
    rows[4, 5] = -9999.0  # single-cell hole: the 8-neighbour mean of a plane is exact
    rows[1:3, 1:4] = -9999.0  # a larger hole
    terrain = read_dem(write_tif(tmp_path / "holes.tif", rows, transform, nodata=-9999.0))
    canonical = plane_rows(9, 11, transform)[::-1]
    assert np.all(np.isfinite(terrain.z))
    assert terrain.z[9 - 1 - 4, 5] == pytest.approx(canonical[9 - 1 - 4, 5], abs=1e-9)
    big = terrain.z[9 - 3:9 - 1, 1:4]
    assert big.min() >= canonical.min() and big.max() <= canonical.max()
    assert terrain.metadata["nodata_count"] == 7 and terrain.metadata["nodata_filled"] == 7
    assert terrain.metadata["nodata_mask"].sum() == 7

    values, *_ , nodata, _, _ = opened(write_map(tmp_path / "map.tif", terrain.z, terrain))
    assert np.array_equal(values == nodata, rows == -9999.0)


def test_fill_nearest_is_mirror_symmetric():
    rng = np.random.default_rng(3)
    z = rng.random((12, 15))
    z[rng.random(z.shape) < 0.4] = np.nan
    filled = fill_nearest(z)
    assert np.all(np.isfinite(filled))
    np.testing.assert_array_equal(fill_nearest(z[::-1])[::-1], filled)
    np.testing.assert_array_equal(fill_nearest(z[:, ::-1])[:, ::-1], filled)


@pytest.mark.parametrize(
    "case, pattern",
    [
        ("all_nodata", r"holds only nodata.*allowed"),
        ("too_many_holes", r"nodata; allowed: at most 50%"),
        ("fill_error", r"nodata cells, the first at cell.*allowed"),
        ("absurd", r"\|z\| > 100000 m, e.g. -3.4\d*e\+38 at cell.*allowed"),
        ("too_small", r"2 x 5 cells.*allowed: at least 3 x 3"),
        ("missing", r"does not exist; allowed"),
        ("not_a_raster", r"is not a raster GDAL can read.*allowed"),
    ],
)
def test_dem_errors_name_the_file_and_what_is_allowed(tmp_path, case, pattern):
    transform = from_origin(LEFT, TOP, CELL, CELL)
    rows = sample_elevations()
    kwargs = {}
    if case == "all_nodata":
        rows[:] = -9999.0
    elif case == "too_many_holes":
        rows[:3] = -9999.0  # 3 of 5 rows
    elif case == "fill_error":
        rows[2, 3] = -9999.0
        kwargs["fill"] = "error"
    elif case == "absurd":
        rows[1, 1] = -3.4028234663852886e38  # float32 minimum, an undeclared nodata
    elif case == "too_small":
        rows = rows[:5, :2]
    path = tmp_path / f"{case}.tif"
    if case == "missing":
        pass
    elif case == "not_a_raster":
        path.write_text("this is not a raster\n")
    else:
        write_tif(path, rows, transform, nodata=-9999.0)
    with pytest.raises(RasterError, match=pattern) as error:
        read_dem(path, **kwargs)
    message = str(error.value)
    assert str(path) in message and "\n" not in message


# ------------------------------------------------------------------ crop and resampling


def test_crop_keeps_cell_centres_inside_and_maps_go_back_into_their_window(tmp_path):
    transform = from_origin(LEFT, TOP, CELL, CELL)
    rows = sample_elevations(8, 10)
    path = write_tif(tmp_path / "dem.tif", rows, transform)
    crop = (LEFT + 20.0, TOP - 60.0, LEFT + 70.0, TOP - 10.0)  # centres x 25..65, y TOP-55..TOP-15
    terrain = read_dem(path, crop=crop)
    assert terrain.grid.shape == (5, 5)
    assert (terrain.grid.x0, terrain.grid.y0) == (LEFT + 25.0, TOP - 55.0)
    np.testing.assert_array_equal(terrain.z, rows[1:6, 2:7][::-1])
    values, t_out, _, shape_out, nodata, *_ = opened(write_map(tmp_path / "map.tif", terrain.z, terrain))
    assert t_out == transform and shape_out == rows.shape
    np.testing.assert_array_equal(values[1:6, 2:7], rows[1:6, 2:7].astype(np.float32))
    outside = np.ones(rows.shape, bool)
    outside[1:6, 2:7] = False
    assert np.all(values[outside] == nodata)


def test_non_square_cells_are_resampled_to_the_smaller_spacing(tmp_path):
    transform = Affine(10.0, 0.0, LEFT, 0.0, -5.0, TOP)
    rows = plane_rows(20, 12, transform)
    with pytest.warns(RasterWarning, match="square 5 m cells"):
        terrain = read_dem(write_tif(tmp_path / "rect.tif", rows, transform))
    assert terrain.grid.dx == terrain.grid.dy == 5.0
    assert terrain.grid.shape == (20, 24)
    X, Y = terrain.grid.meshgrid()
    expected = 1500.0 + 0.1 * X - 0.05 * (Y - TOP)
    inner = (slice(None), slice(1, -1))  # beyond the outermost source centres the edge value is held
    np.testing.assert_allclose(terrain.z[inner], expected[inner], rtol=0, atol=1e-9)
    out = write_map(tmp_path / "map.tif", terrain.z, terrain)
    values, t_out, _, shape_out, *_ = opened(out)
    assert t_out == transform and shape_out == rows.shape
    np.testing.assert_allclose(values[:, 1:-1], rows[:, 1:-1], atol=1e-3)


def test_requested_resolution_is_bilinear_and_exact_on_a_plane(tmp_path):
    transform = from_origin(LEFT, TOP, CELL, CELL)
    rows = plane_rows(16, 16, transform)
    terrain = read_dem(write_tif(tmp_path / "dem.tif", rows, transform), resolution=25.0)
    assert terrain.grid.dx == 25.0 and terrain.grid.shape == (6, 6)
    assert terrain.grid.extent[0] == pytest.approx(LEFT + 5.0)  # 150 m of 160 m, centred
    X, Y = terrain.grid.meshgrid()
    np.testing.assert_allclose(terrain.z, 1500.0 + 0.1 * X - 0.05 * (Y - TOP), rtol=0, atol=1e-9)
    assert terrain.metadata["resampled"]["to"] == 25.0


# ------------------------------------------------------------------ release rasters


def inclined_dem(tmp_path, slope_deg=30.0, ny=8, nx=10):
    transform = from_origin(LEFT, TOP, CELL, CELL)
    cols, _ = np.meshgrid(np.arange(nx), np.arange(ny))
    rows = 2000.0 - (cols + 0.5) * CELL * math.tan(math.radians(slope_deg))
    return read_dem(write_tif(tmp_path / "plane.tif", rows, transform)), transform


def test_release_raster_vertical_thickness_becomes_normal(tmp_path):
    terrain, transform = inclined_dem(tmp_path)
    d = np.zeros((8, 10))
    d[2:5, 3:6] = 2.0
    path = write_tif(tmp_path / "release.tif", d, transform, nodata=-9999.0)
    h_vertical = read_release_raster(path, terrain, thickness_direction="vertical")
    h_normal = read_release_raster(path, terrain, thickness_direction="normal")
    np.testing.assert_array_equal(h_normal, d[::-1])
    np.testing.assert_allclose(h_vertical, d[::-1] * math.cos(math.radians(30.0)), rtol=1e-12, atol=0)
    c = terrain_metrics(terrain.z, terrain.grid.dx, terrain.grid.dy).c
    np.testing.assert_allclose(h_vertical, d[::-1] * c, rtol=1e-15, atol=0)


def test_release_raster_on_a_coarser_grid_is_resampled_bilinearly(tmp_path):
    terrain, _ = inclined_dem(tmp_path, ny=12, nx=12)
    coarse = from_origin(LEFT, TOP, 2 * CELL, 2 * CELL)
    cols, _ = np.meshgrid(np.arange(6), np.arange(6))
    d = 1.0 + 0.01 * (cols + 0.5) * 2 * CELL  # linear in X
    h = read_release_raster(write_tif(tmp_path / "coarse.tif", d, coarse), terrain, thickness_direction="normal")
    X, _ = terrain.grid.meshgrid()
    inner = (slice(1, -1), slice(1, -1))
    np.testing.assert_allclose(h[inner], (1.0 + 0.01 * (X - LEFT))[inner], rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "case, pattern",
    [
        ("negative", r"2 negative thickness cells \(minimum -1.*allowed: thickness >= 0"),
        ("nan", r"1 NaN/nodata thickness cells, the first at cell.*allowed"),
        ("outside", r"4 cells with thickness > 0 outside the DEM extent.*allowed"),
        ("on_nodata", r"where the DEM has no data.*cell \(row 5, column 2\).*allowed"),
    ],
)
def test_release_raster_errors_name_the_file_count_and_location(tmp_path, case, pattern):
    transform = from_origin(LEFT, TOP, CELL, CELL)
    dem_rows = plane_rows(8, 10, transform)
    d = np.zeros((8, 10))
    d[2:4, 2:4] = 1.0
    crop = None
    if case == "negative":
        d[0, :2] = -1.0
    elif case == "nan":
        d[6, 6] = np.nan
    elif case == "outside":
        crop = (LEFT + 40.0, TOP - 80.0, LEFT + 100.0, TOP)  # the release sits in columns 2-3
    elif case == "on_nodata":
        dem_rows[2, 2] = -9999.0
    terrain = read_dem(write_tif(tmp_path / "dem.tif", dem_rows, transform, nodata=-9999.0), crop=crop)
    path = write_tif(tmp_path / "release.tif", d, transform)
    with pytest.raises(RasterError, match=pattern) as error:
        read_release_raster(path, terrain)
    assert str(path) in str(error.value)


# ------------------------------------------------------------------ release polygons

# An L-shaped outer ring (clockwise, as shapefiles want) with a square hole (counter-clockwise).
OUTER = [(LEFT + 12, TOP - 12), (LEFT + 73, TOP - 12), (LEFT + 73, TOP - 38), (LEFT + 41, TOP - 38),
         (LEFT + 41, TOP - 68), (LEFT + 12, TOP - 68), (LEFT + 12, TOP - 12)]
HOLE = [(LEFT + 22, TOP - 22), (LEFT + 22, TOP - 29), (LEFT + 29, TOP - 29), (LEFT + 29, TOP - 22), (LEFT + 22, TOP - 22)]


def inside_polygon(X, Y):
    """Reference: cell centres inside OUTER and not inside HOLE (the L is two rectangles)."""
    in_l = ((X > LEFT + 12) & (X < LEFT + 73) & (Y < TOP - 12) & (Y > TOP - 38)) | (
        (X > LEFT + 12) & (X < LEFT + 41) & (Y < TOP - 12) & (Y > TOP - 68))
    in_hole = (X > LEFT + 22) & (X < LEFT + 29) & (Y < TOP - 22) & (Y > TOP - 29)
    return in_l & ~in_hole


def write_geojson(path, crs_member=True):
    document = {
        "type": "FeatureCollection",
        "features": [{"type": "Feature", "properties": {},
                      "geometry": {"type": "Polygon", "coordinates": [OUTER[::-1], HOLE[::-1]]}}],
    }
    if crs_member:
        document["crs"] = {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::32633"}}
    path.write_text(json.dumps(document))
    return path


def write_shapefile(path, rings, prj=UTM33):
    """Minimal ESRI shapefile (.shp + .prj) with one Polygon record holding ``rings``."""
    points = [p for ring in rings for p in ring]
    parts, start = [], 0
    for ring in rings:
        parts.append(start)
        start += len(ring)
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    bbox = (min(xs), min(ys), max(xs), max(ys))
    content = struct.pack("<i4d2i", 5, *bbox, len(rings), len(points))
    content += struct.pack(f"<{len(parts)}i", *parts) + b"".join(struct.pack("<2d", *p) for p in points)
    record = struct.pack(">2i", 1, len(content) // 2) + content
    header = struct.pack(">7i", 9994, 0, 0, 0, 0, 0, (100 + len(record)) // 2)
    header += struct.pack("<2i4d4d", 1000, 5, *bbox, 0.0, 0.0, 0.0, 0.0)
    path.write_bytes(header + record)
    path.with_suffix(".prj").write_text(prj.to_wkt(version="WKT1_ESRI"))
    return path


def test_polygon_rasterisation_hits_the_cell_centres_inside(tmp_path):
    terrain, _ = inclined_dem(tmp_path)
    X, Y = terrain.grid.meshgrid()
    expected = inside_polygon(X, Y)
    assert 0 < expected.sum() < expected.size
    from_json = read_release_polygon(write_geojson(tmp_path / "rel.geojson"), terrain, thickness=1.5)
    from_shp = read_release_polygon(write_shapefile(tmp_path / "rel.shp", [OUTER, HOLE]), terrain, thickness=1.5)
    np.testing.assert_array_equal(from_json > 0, expected)
    np.testing.assert_array_equal(from_shp, from_json)
    assert set(np.unique(from_json)) == {0.0, 1.5}


def test_polygon_volume_scaling_integrates_to_the_requested_volume(tmp_path):
    terrain, _ = inclined_dem(tmp_path, slope_deg=35.0)
    h = read_release_polygon(write_geojson(tmp_path / "rel.geojson", crs_member=False), terrain, volume=12345.0)
    m = terrain_metrics(terrain.z, terrain.grid.dx, terrain.grid.dy)
    volume = float(np.sum(h * m.jacobian) * terrain.grid.dx * terrain.grid.dy)
    assert volume == pytest.approx(12345.0, rel=1e-9)
    vertical = read_release_polygon(write_geojson(tmp_path / "v.geojson"), terrain, thickness=2.0, thickness_direction="vertical")
    np.testing.assert_allclose(vertical[h > 0], 2.0 * math.cos(math.radians(35.0)), rtol=1e-12)


def test_polygon_errors(tmp_path):
    terrain, _ = inclined_dem(tmp_path)
    path = write_geojson(tmp_path / "rel.geojson")
    with pytest.raises(RasterError, match=r"exactly one of them") as error:
        read_release_polygon(path, terrain, thickness=1.0, volume=10.0)
    assert str(path) in str(error.value)
    far = [(x + 1000.0, y) for x, y in OUTER]
    shp = write_shapefile(tmp_path / "far.shp", [far])
    with pytest.raises(RasterError, match=r"outside the DEM extent.*allowed") as error:
        read_release_polygon(shp, terrain, thickness=1.0)
    assert str(shp) in str(error.value)


# ------------------------------------------------------------------ real data (optional)


@pytest.mark.shared_data
def test_real_dems_and_releases(shared_data):
    frank = shared_data / "frankslide"
    with pytest.warns(RasterWarning, match="no CRS"):
        terrain = read_dem(frank / "Frankslide_topography.asc")
    assert terrain.grid.shape == (201, 201) and terrain.grid.dx == 20.0
    h = read_release_raster(frank / "Frankslide_pile.asc", terrain, thickness_direction="vertical")
    m = terrain_metrics(terrain.z, 20.0, 20.0)
    assert float(np.sum(h * m.cell_area_surface)) == pytest.approx(3.6e7, rel=0.01)  # README: about 3.6e7 m3

    alr = shared_data / "avaframe_alr"
    terrain = read_dem(alr / "avaAlr.tif")
    assert CRS.from_wkt(terrain.crs).to_epsg() == 31287
    assert 0 < terrain.metadata["nodata_count"] < 0.5 * terrain.z.size
    h = read_release_polygon(alr / "REL" / "relAlr.shp", terrain, volume=1.0e5)
    assert float(np.sum(h * terrain_metrics(terrain.z, 5.0, 5.0).cell_area_surface)) == pytest.approx(1.0e5, rel=1e-9)
    X, Y = terrain.grid.meshgrid()
    assert Y[h > 0].min() > np.median(Y)  # the release area sits at the top (north) of the path
