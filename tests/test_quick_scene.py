"""`warpflow run --dem DEM --release RELEASE` (warpflow/quick_scene.py), the footprint numbers in
summary.json, polygon releases, and smoke runs of scripts/frank_slide.py and scripts/colima.py.

The DEM and release files are built here with rasterio (a small tilted, wavy plane in UTM 33N);
the script smoke tests use the Frank Slide and Colima data of ../shared/data and skip without it.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

rasterio = pytest.importorskip("rasterio")
from rasterio.transform import Affine  # noqa: E402

from warpflow.cli import main  # noqa: E402
from warpflow.quick_scene import END_TIME, scene_from_dem  # noqa: E402
from warpflow.scene import SceneError, load_scene, parse_scene  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"

NX, NY, DX = 40, 30, 10.0
LEFT, TOP = 500000.0, 5000300.0
CRS = "EPSG:32633"
MAPS = ("deposit_depth", "max_depth", "max_speed", "arrival_time")
FOOTPRINT_KEYS = ("runout_length", "affected_area", "deposit_volume", "bounding_box")
WALLS = [f"--set=numerics.boundary_{side}=wall" for side in ("west", "east", "south", "north")]


def _profile():
    return dict(driver="GTiff", width=NX, height=NY, count=1, dtype="float64", crs=CRS,
                transform=Affine(DX, 0.0, LEFT, 0.0, -DX, TOP))


@pytest.fixture
def inputs(tmp_path):
    """(dem.tif, release.tif, vertical release thickness as written, north-up rows)."""
    x = np.arange(NX) * DX
    rows = np.arange(NY)[:, None]
    z = 600.0 - 0.7 * x[None, :] + 4.0 * np.sin(rows / 4.0)  # 35 deg down to the east
    dem, release = tmp_path / "dem.tif", tmp_path / "release.tif"
    with rasterio.open(dem, "w", **_profile()) as dst:
        dst.write(z, 1)
    d = np.zeros((NY, NX))
    d[12:18, 4:10] = 3.0
    d[13:17, 5:9] = 5.0
    with rasterio.open(release, "w", **_profile()) as dst:
        dst.write(d, 1)
    return dem, release, d


def run_cli(capsys, *args) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def assert_user_error(rc, err, *needles):
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.count("warpflow: error:") == 1, err
    flat = " ".join(err.split())
    for needle in needles:
        assert needle in flat, f"{needle!r} not in {flat!r}"


# ---------------------------------------------------------------------- the scene


def test_scene_from_dem_defaults_and_overrides(tmp_path):
    s = scene_from_dem(tmp_path / "dem.tif", tmp_path / "rel.tif")
    assert str(s.terrain.kind) == "dem" and s.terrain.path == str(tmp_path / "dem.tif")
    assert str(s.release.kind) == "raster" and s.release.path == str(tmp_path / "rel.tif")
    assert str(s.release.thickness_direction) == "vertical"
    assert str(s.physics.model) == "granular"
    assert s.run.end_time == END_TIME and s.output.interval == END_TIME / 10
    assert {str(m) for m in s.output.maps} >= {*MAPS, "deposit_png"}
    fluid = scene_from_dem("dem.tif", "rel.geojson", "fluid", ["run.end_time=20", "output.interval=3"])
    assert str(fluid.physics.model) == "fluid" and str(fluid.release.kind) == "polygon"
    assert fluid.run.end_time == 20 and fluid.output.interval == 3  # an explicit interval is kept
    assert scene_from_dem("dem.tif", "rel.tif", overrides=["run.end_time=20"]).output.interval == 2
    with pytest.raises(SceneError, match="granular or fluid"):
        scene_from_dem("dem.tif", "rel.tif", "lava")
    with pytest.raises(SceneError, match="physics.basal_friction_angel"):
        scene_from_dem("dem.tif", "rel.tif", overrides=["physics.basal_friction_angel=20"])


def test_polygon_release_needs_a_path():
    with pytest.raises(SceneError, match='release.kind = "polygon" needs a polygon file'):
        parse_scene({"release": {"kind": "polygon"}})


# ---------------------------------------------------------------------- warpflow run --dem


def test_run_dem_release_writes_maps_on_the_dem_grid_and_the_footprint(tmp_path, capsys, inputs):
    dem, release, _ = inputs
    out = tmp_path / "out"
    rc, stdout, err = run_cli(capsys, "run", "--dem", dem, "--release", release, "-o", out,
                              "--set", "run.end_time=2", "--set", "output.snapshots=false", "--progress", "never")
    assert rc == 0, err
    assert "Traceback" not in err
    # the scene it built is printed and kept with the outputs, and reads back as the same scene
    assert "[terrain]" in stdout and 'kind = "dem"' in stdout and f'path = "{dem}"' in stdout
    assert "runout" in stdout and "affected area" in stdout
    kept = load_scene(out / "scene.toml")
    assert kept.terrain.path == str(dem) and kept.release.path == str(release) and kept.run.end_time == 2.0
    with rasterio.open(dem) as src:
        crs, transform, shape = src.crs, src.transform, (src.height, src.width)
    for name in MAPS:
        with rasterio.open(out / f"{name}.tif") as src:
            assert src.crs == crs and src.transform == transform and (src.height, src.width) == shape, name
    summary = json.loads((out / "summary.json").read_text())
    fp = summary["extra"]["footprint"]
    for key in FOOTPRINT_KEYS:
        assert fp[key] is not None, key
    xmin, ymin, xmax, ymax = fp["bounding_box"]
    assert LEFT <= xmin < xmax <= LEFT + NX * DX and TOP - NY * DX <= ymin < ymax <= TOP
    assert fp["runout_length"] > 30.0  # moved beyond the release (half-width 30 m) in 2 s on 35 deg
    assert fp["affected_area"] > 36 * DX * DX
    assert fp["deposit_volume"] == pytest.approx(summary["final_volume"], rel=1e-5)
    assert "scene.toml" in summary["extra"]["outputs"]
    assert not (out / "solid_fraction.tif").exists()  # single-phase run


def test_deposit_map_integrates_to_the_released_volume_with_walls(tmp_path, capsys, inputs):
    from warpflow.dem import terrain_metrics
    from warpflow.dem.raster import read_dem

    dem, release, d = inputs
    out = tmp_path / "out"
    rc, _, err = run_cli(capsys, "run", "--dem", dem, "--release", release, "-o", out, *WALLS,
                         "--set", "run.end_time=3", "--set", "output.snapshots=false",
                         "--set", "output.maps=[deposit_depth]", "--precision", "float64", "--progress", "never")
    assert rc == 0, err
    released = float(d.sum()) * DX * DX  # vertical thickness x map area = normal depth x surface area
    summary = json.loads((out / "summary.json").read_text())
    assert summary["released_volume"] == pytest.approx(released, rel=1e-9)
    with rasterio.open(out / "deposit_depth.tif") as src:
        assert src.tags()["depth_direction"] == "normal"
        h = src.read(1, masked=True).filled(0.0).astype(np.float64)[::-1]  # north-up -> rows with y
    terrain = read_dem(dem)
    m = terrain_metrics(terrain.z, terrain.grid.dx, terrain.grid.dy)
    volume = float(np.sum(h * m.jacobian) * DX * DX)
    assert abs(volume - released) / released < 1e-6
    h0 = d[::-1] * m.c
    assert np.abs(h - h0).max() > 0.1  # the mass moved


def test_polygon_release_by_volume(tmp_path, capsys, inputs):
    dem, _, _ = inputs
    polygon = tmp_path / "release.geojson"
    x0, y0 = LEFT + 50.0, TOP - 180.0
    ring = [[x0, y0], [x0 + 60.0, y0], [x0 + 60.0, y0 + 60.0], [x0, y0 + 60.0], [x0, y0]]
    polygon.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    out = tmp_path / "out"
    rc, stdout, err = run_cli(capsys, "run", "--dem", dem, "--release", polygon, "-o", out,
                              "--set", "release.volume=5000", "--set", "run.end_time=0.5",
                              "--set", "output.snapshots=false", "--set", "output.maps=[]",
                              "--precision", "float64", "--progress", "never")
    assert rc == 0, err
    assert 'kind = "polygon"' in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["released_volume"] == pytest.approx(5000.0, rel=1e-9)


@pytest.mark.parametrize("args, needles", [
    (["scene.toml", "--dem", "dem.tif", "--release", "r.tif"], ["both a scene file", "exactly one of them"]),
    ([], ["neither a scene file nor --dem was given", "exactly one of them"]),
    (["--dem", "dem.tif"], ["without --release"]),
    (["scene.toml", "--release", "r.tif"], ["--release goes with --dem"]),
    (["scene.toml", "--model", "fluid"], ["--model goes with --dem"]),
])
def test_scene_or_dem_exactly_one(tmp_path, capsys, args, needles):
    rc, _, err = run_cli(capsys, "run", *args, "-o", tmp_path / "out")
    assert_user_error(rc, err, *needles)
    assert not (tmp_path / "out").exists()


def test_bad_dem_is_a_user_error(tmp_path, capsys, inputs):
    _, release, _ = inputs
    rc, _, err = run_cli(capsys, "run", "--dem", tmp_path / "nope.tif", "--release", release, "-o", tmp_path / "out")
    assert_user_error(rc, err, "nope.tif", "does not exist")


def test_two_phase_run_writes_the_solid_fraction_map(tmp_path, capsys, inputs):
    dem, release, _ = inputs
    out = tmp_path / "out"
    rc, _, err = run_cli(capsys, "run", "--dem", dem, "--release", release, "-o", out,
                         "--set", "physics.model=full", "--set", "physics.length_scale=5",
                         "--set", "run.end_time=0.5", "--set", "output.snapshots=false",
                         "--set", "output.maps=[deposit_depth]", "--progress", "never")
    assert rc == 0, err
    with rasterio.open(out / "solid_fraction.tif") as src:
        nu = src.read(1, masked=True)
        assert src.crs.to_string() == CRS and (src.height, src.width) == (NY, NX)
    assert 0.0 < float(nu.min()) <= float(nu.max()) <= 0.75
    assert "solid_fraction.tif" in json.loads((out / "summary.json").read_text())["extra"]["outputs"]


# ---------------------------------------------------------------------- scripts (shared data)


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"warpflow_script_{name}", REPO / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not (SHARED_DATA / "frankslide").is_dir(),
                    reason=f"Frank Slide data not found in {SHARED_DATA / 'frankslide'} (../shared/data is not part "
                           "of a clone of the repository)")
def test_frank_slide_script_quick(tmp_path):
    rows = _script("frank_slide").main(["--quick", "--angles", "12", "-o", str(tmp_path), "--data", str(SHARED_DATA)])
    (row,) = rows
    out = tmp_path / "delta_12"
    assert row["simulated_s"] == pytest.approx(2.0)
    assert row["released_volume_m3"] == pytest.approx(3.6e7, rel=0.01)  # README of the data: about 3.6e7 m3
    assert row["deposit_volume_m3"] == pytest.approx(row["released_volume_m3"], rel=1e-4)
    assert row["runout_length_m"] > 0 and row["affected_area_m2"] > 0 and row["cell_updates_per_s"] > 0
    for name in (*(f"{m}.tif" for m in MAPS), "scene.toml", "summary.json"):
        assert (out / name).exists(), name
    assert (tmp_path / "frank_slide.json").exists()


@pytest.mark.skipif(not (SHARED_DATA / "colima").is_dir(),
                    reason=f"Colima data not found in {SHARED_DATA / 'colima'} (../shared/data is not part of a "
                           "clone of the repository)")
def test_colima_script_quick(tmp_path):
    row = _script("colima").main(["--quick", "-o", str(tmp_path), "--data", str(SHARED_DATA)])
    assert row["model"] in ("full", "granular")
    assert row["cells"] == 900 * 900 and row["simulated_s"] == pytest.approx(2.0)
    # paraboloid of 30 m and radius 55 m: pi r^2 h / 2 = 1.43e5 m3 (vertical heights on a map disc)
    assert row["released_volume_m3"] == pytest.approx(np.pi * 55.0**2 * 30.0 / 2, rel=0.03)
    for name in (*(f"{m}.tif" for m in MAPS), "scene.toml", "summary.json", "colima.json"):
        assert (tmp_path / name).exists(), name
    assert (tmp_path / "solid_fraction.tif").exists() == (row["model"] == "full")
