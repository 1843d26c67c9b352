"""Hazard maps (warpflow/maps.py): running maxima, arrival times, written GeoTIFFs, footprints."""

import math
import subprocess
import sys

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine

from warpflow.dem import Grid, inclined_plane, terrain_metrics
from warpflow.dem.raster import read_dem
from warpflow.maps import HazardMaps, footprint_metrics

SHAPE = (4, 6)


def moving_front(t):
    """Depth 1 m on columns i <= t (a front moving one column per second), speed 2 t."""
    depth = np.zeros(SHAPE)
    depth[:, : int(t) + 1] = 1.0
    return depth, np.full(SHAPE, 2.0 * t)


def test_maxima_and_arrival_time_follow_the_definitions():
    maps = HazardMaps(SHAPE, threshold=0.5, density=2000.0)
    for t in (0.0, 1.0, 2.0, 3.0):
        depth, speed = moving_front(t)
        maps.update(t, depth, speed)
    depth, speed = moving_front(3.0)
    maps.update(4.0, 0.2 * depth, speed)  # thin layer: below threshold, raises nothing but depth
    expected_arrival = np.where(np.arange(6) <= 3, np.arange(6, dtype=float), np.nan)[None, :].repeat(4, 0)
    np.testing.assert_array_equal(maps.arrival_time, expected_arrival)
    np.testing.assert_array_equal(maps.max_depth, np.where(np.arange(6) <= 3, 1.0, 0.0)[None, :].repeat(4, 0))
    # the speed 6 at t = 3 counts everywhere that was wet then; t = 4 (thin) does not count
    np.testing.assert_array_equal(maps.max_speed, np.where(np.arange(6) <= 3, 6.0, 0.0)[None, :].repeat(4, 0))
    np.testing.assert_array_equal(maps.max_pressure, 2000.0 * maps.max_speed**2)


def test_explicit_pressure_and_decreasing_time_errors():
    maps = HazardMaps(SHAPE, threshold=0.0)
    depth, speed = moving_front(1.0)
    maps.update(1.0, depth, speed, pressure=np.full(SHAPE, 7.0))
    assert maps.max_pressure.max() == 7.0 and maps.max_pressure.min() == 0.0
    with pytest.raises(ValueError, match="must be >= the previous time"):
        maps.update(0.5, depth, speed)
    with pytest.raises(ValueError, match="shape"):
        maps.update(2.0, depth[:2], speed)


def test_written_maps_are_on_the_input_grid_with_depth_direction_tags(tmp_path):
    ny, nx = 6, 8
    transform = Affine(5.0, 0.0, 641500.0, 0.0, -5.0, 2159000.0)
    cols = np.arange(nx)[None, :].repeat(ny, 0)
    rows = 3000.0 - 5.0 * np.tan(np.radians(25.0)) * (cols + 0.5)
    dem_path = tmp_path / "dem.tif"
    with rasterio.open(dem_path, "w", driver="GTiff", width=nx, height=ny, count=1, dtype="float64",
                       transform=transform, crs=CRS.from_epsg(32613)) as dst:
        dst.write(rows, 1)
    terrain = read_dem(dem_path)
    c = terrain_metrics(terrain.z, terrain.grid.dx, terrain.grid.dy).c

    maps = HazardMaps(terrain.grid.shape, threshold=0.1, density=1800.0)
    depth = np.zeros(terrain.grid.shape)
    depth[1:3, 2:5] = 0.8
    maps.update(0.0, depth, np.full(terrain.grid.shape, 3.0))
    written = maps.write(tmp_path / "normal", terrain, depth,
                         maps=("deposit_depth", "max_depth", "max_speed", "max_pressure", "arrival_time"))
    assert sorted(p.name for p in written.values()) == sorted(
        ["deposit_depth.tif", "max_depth.tif", "max_speed.tif", "max_pressure.tif", "arrival_time.tif"])
    for path in written.values():
        with rasterio.open(path) as src:
            assert src.transform == transform and src.crs == CRS.from_epsg(32613) and src.shape == (ny, nx)
    with rasterio.open(written["deposit_depth"]) as src:
        assert src.tags()["depth_direction"] == "normal"
        np.testing.assert_array_equal(src.read(1), depth[::-1].astype(np.float32))
    with rasterio.open(written["arrival_time"]) as src:
        arrival = src.read(1)
        assert np.array_equal(arrival == src.nodata, depth[::-1] <= 0.1)
        assert src.tags()["units"] == "s"
    with rasterio.open(written["max_pressure"]) as src:
        assert src.read(1).max() == pytest.approx(1800.0 * 9.0)

    vertical = maps.write(tmp_path / "vertical", terrain, depth, c=c)
    with rasterio.open(vertical["deposit_depth"]) as src:
        assert src.tags()["depth_direction"] == "vertical"
        np.testing.assert_allclose(src.read(1), (depth / c)[::-1], rtol=1e-7)
        assert src.read(1).max() == pytest.approx(0.8 / math.cos(math.radians(25.0)), rel=1e-6)
    with pytest.raises(ValueError, match="allowed are"):
        maps.write(tmp_path / "bad", terrain, depth, maps=("max_velocity",))


def test_footprint_on_a_grid_area_box_volume_and_runout():
    grid = Grid(nx=20, ny=10, dx=2.0, dy=3.0, x0=100.0, y0=50.0)
    depth = np.zeros(grid.shape)
    depth[2:5, 3:11] = 0.5  # 3 rows x 8 columns
    depth[3, 12] = 0.05  # below the threshold: not affected, but in the volume
    release = np.zeros(grid.shape)
    release[3, 3:6] = 2.0  # centroid at column 4, row 3
    m = footprint_metrics(depth, grid, threshold=0.1, release_depth=release)
    assert m["affected_cells"] == 24 and m["affected_area"] == pytest.approx(24 * 6.0)
    assert m["volume"] == pytest.approx((24 * 0.5 + 0.05) * 6.0)
    assert m["affected_volume"] == pytest.approx(24 * 0.5 * 6.0)
    assert m["bounding_box"] == pytest.approx((100.0 + 2 * 3 - 1.0, 50.0 + 3 * 2 - 1.5, 100.0 + 2 * 10 + 1.0, 50.0 + 3 * 4 + 1.5))
    assert m["release_centroid"] == pytest.approx((108.0, 59.0))
    # farthest affected centre: column 10, row 2 or 4 (3 m off the centroid row)
    assert m["runout_length"] == pytest.approx(math.hypot(12.0, 3.0))
    assert m["travel_angle_deg"] is None  # a bare grid has no elevations
    empty = footprint_metrics(np.zeros(grid.shape), grid, threshold=0.1, release_depth=release)
    assert empty["affected_area"] == 0.0 and empty["bounding_box"] is None and empty["runout_length"] is None


def test_travel_angle_of_a_straight_downhill_path_equals_the_slope():
    terrain = inclined_plane(30, 9, 2.0, slope_deg=20.0)
    release = np.zeros(terrain.grid.shape)
    release[4, 2:5] = 1.0
    depth = np.zeros(terrain.grid.shape)
    depth[4, 2:26] = 0.3
    m = footprint_metrics(depth, terrain, threshold=0.1, release_depth=release)
    assert m["runout_point"] == pytest.approx((50.0, 8.0))
    assert m["travel_length"] == pytest.approx(2.0 * (25 - 2))
    assert m["travel_angle_deg"] == pytest.approx(20.0, abs=1e-9)
    # surface area of affected cells is J dx dy with J = 1/cos(20 deg)
    assert m["affected_area"] == pytest.approx(24 * 4.0 / math.cos(math.radians(20.0)), rel=1e-12)


def test_importing_warpflow_and_maps_loads_no_heavy_io_library():
    code = ("import sys, warpflow, warpflow.maps, warpflow.render; "
            "print(sorted(m for m in ('rasterio', 'h5py', 'pyvista', 'vtk') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
