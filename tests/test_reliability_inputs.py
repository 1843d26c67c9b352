"""Bad input gets a clear error (issue 8): the catalogue of user mistakes.

Each case runs the command line (`warpflow.cli.main` in-process, or a subprocess for a couple)
and checks: exit status 2, a one-paragraph message naming the offending file / key / value and
what is allowed, no traceback, and no summary.json (an output directory without it holds no
complete run). A few inputs are accepted with a warning instead; those are checked too.

Rasters are written into tmp_path with rasterio: a 21 x 21 DEM of 10 m cells in UTM 33N (a
tilted plane), and a paraboloid release in its middle. Runs that get past the checks last
0.5 s of simulated time (a handful of steps).
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine

from warpflow.cli import main

UTM33 = CRS.from_epsg(32633)
LEFT, TOP, CELL, N = 500000.0, 5150000.0, 10.0, 21
CENTRE = (LEFT + N * CELL / 2, TOP - N * CELL / 2)
REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------- helpers


def write_tif(path, rows, transform, crs=UTM33, nodata=None, dtype="float64") -> Path:
    rows = np.asarray(rows)
    with rasterio.open(path, "w", driver="GTiff", width=rows.shape[1], height=rows.shape[0], count=1,
                       dtype=dtype, transform=transform, crs=crs, nodata=nodata) as dst:
        dst.write(rows.astype(dtype), 1)
    return Path(path)


def north_up(left=LEFT, top=TOP, dx=CELL, dy=CELL) -> Affine:
    return Affine(dx, 0.0, left, 0.0, -dy, top)


def plane(ny=N, nx=N) -> np.ndarray:
    """A plane rising 0.3 m per m to the east (17 degrees), in file row order."""
    cols = np.arange(nx)[None, :].repeat(ny, axis=0)
    return 1000.0 + 0.3 * CELL * (cols + 0.5)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    return json.dumps(v)  # strings and lists of strings / numbers


def write_scene(tmp_path: Path, dem: Path | str | None, **sections) -> Path:
    """A DEM scene with a paraboloid release at the DEM's centre; ``sections`` override or add
    keys, e.g. ``physics={"basal_friction_angle": 95}``."""
    data = {
        "terrain": {"kind": "dem", "path": str(dem)},
        "release": {"kind": "paraboloid", "x": CENTRE[0], "y": CENTRE[1], "radius_x": 30.0, "height": 2.0},
        "physics": {"basal_friction_angle": 20.0},
        "numerics": {"precision": "float64"},
        "run": {"end_time": 0.5, "progress": "never", "checkpoint_wall_interval": 0.0},
        "output": {"maps": ["deposit_depth", "max_depth"]},
    }
    for name, table in sections.items():
        data.setdefault(name, {}).update(table)
    lines = []
    for name, table in data.items():
        lines.append(f"[{name}]")
        lines.extend(f"{k} = {toml_value(v)}" for k, v in table.items())
    path = tmp_path / "scene.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def dem(tmp_path) -> Path:
    return write_tif(tmp_path / "dem.tif", plane(), north_up())


def run_cli(capsys, *args) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def flat(text: str) -> str:
    return " ".join(text.split())


def assert_user_error(rc: int, err: str, out_dir: Path, *needles: str) -> str:
    """Status 2, one 'warpflow: error:' paragraph containing every needle, no traceback, and no
    summary.json. Returns the message (whitespace normalised) for further checks."""
    message = flat(err)
    assert rc == 2, f"exit status {rc}, stderr: {err}"
    assert "Traceback" not in err, err
    assert message.count("warpflow: error:") == 1, err
    for needle in needles:
        assert needle in message, f"{needle!r} not in: {message}"
    assert not (Path(out_dir) / "summary.json").exists(), "a failed run left a summary.json"
    return message


def assert_complete(rc: int, err: str, out_dir: Path) -> dict:
    assert rc == 0, err
    assert "Traceback" not in err
    return json.loads((Path(out_dir) / "summary.json").read_text())


# ---------------------------------------------------------------------- files


def test_missing_scene_file(tmp_path, capsys):
    rc, _, err = run_cli(capsys, "run", tmp_path / "nope.toml", "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"scene file '{tmp_path / 'nope.toml'}' not found",
                      "allowed: the path of an existing .toml scene file")


def test_missing_dem_file(tmp_path, capsys):
    scene = write_scene(tmp_path, tmp_path / "missing.tif")
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"DEM '{tmp_path / 'missing.tif'}' does not exist",
                      "allowed: the path of an existing file", "GeoTIFF")


def test_dem_that_is_not_a_raster(tmp_path, capsys):
    bogus = tmp_path / "dem.tif"
    bogus.write_text("elevation,x,y\n1,2,3\n")
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, bogus), "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"DEM '{bogus}' is not a raster GDAL can read",
                      "allowed: GDAL raster formats")


def test_dem_of_only_nodata(tmp_path, capsys):
    dem = write_tif(tmp_path / "dem.tif", np.full((N, N), -9999.0), north_up(), nodata=-9999.0)
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"DEM '{dem}' holds only nodata", "nodata value -9999.0",
                      "allowed: a raster with valid elevations")


def test_dem_with_too_many_holes(tmp_path, capsys):
    rows = plane()
    rows[:, : int(0.6 * N)] = np.nan  # 60 % missing
    dem = write_tif(tmp_path / "dem.tif", rows, north_up())
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"DEM '{dem}' has 252 of 441 cells (57.1%) nodata",
                      "allowed: at most 50% (max_nodata_fraction)")


def test_dem_in_degrees_is_reprojected_with_a_message(tmp_path, capsys):
    """read_dem reprojects geographic DEMs (the scene has no key to refuse it): accepted, and
    the reprojection is announced as a warning on stderr."""
    from rasterio.warp import transform

    lon0, lat0, step = 15.0, 45.0, 1e-4  # ~7.9 m x 11.1 m cells, UTM zone 33
    dem = write_tif(tmp_path / "dem.tif", plane(41, 41), north_up(lon0, lat0, step, step), crs="EPSG:4326")
    (x,), (y,) = transform("EPSG:4326", "EPSG:32633", [lon0 + 20.5 * step], [lat0 - 20.5 * step])
    scene = write_scene(tmp_path, dem, release={"x": x, "y": y})
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    summary = assert_complete(rc, err, tmp_path / "out")
    assert "warpflow: warning:" in err and "in EPSG:4326 was reprojected to EPSG:32633" in flat(err), err
    assert summary["released_volume"] > 0


def test_dem_without_crs_is_accepted_with_a_warning(tmp_path, capsys):
    dem = write_tif(tmp_path / "dem.tif", plane(), north_up(), crs=None)
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", tmp_path / "out")
    summary = assert_complete(rc, err, tmp_path / "out")
    assert f"warpflow: warning: DEM '{dem}' has no CRS: its coordinates are taken as local metres" in flat(err)
    assert "error" not in err
    assert summary["steps"] > 0


def test_absurd_elevations(tmp_path, capsys):
    rows = plane()
    rows[3, 4] = 1e30
    dem = write_tif(tmp_path / "dem.tif", rows, north_up(), dtype="float32")
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"DEM '{dem}' has 1 elevations with |z| > 100000 m",
                      "e.g. 1e+30", "allowed: elevations in metres within +-100000 m")


@pytest.mark.parametrize("size", [1, 2])
def test_dem_too_small(tmp_path, capsys, size):
    dem = write_tif(tmp_path / "dem.tif", np.full((size, size), 1000.0), north_up())
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"DEM '{dem}' has {size} x {size} cells",
                      "allowed: at least 3 x 3 cells")


# ---------------------------------------------------------------------- releases


def test_release_outside_the_dem(tmp_path, dem, capsys):
    scene = write_scene(tmp_path, dem, release={"x": 0.0, "y": 0.0})
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"scene '{scene}': [release] released volume is zero",
                      'release.kind = "paraboloid" with centre (x, y) = (0, 0) m',
                      "the terrain covers x in [500000, 500210] m, y in [5.14979e+06, 5.15e+06] m",
                      "allowed: a release with thickness > 0 on the terrain")


def test_release_of_zero_volume(tmp_path, dem, capsys):
    scene = write_scene(tmp_path, dem, release={"kind": "none"})
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", "[release] released volume is zero",
                      'release.kind = "none" releases nothing')


def test_release_on_nodata(tmp_path, capsys):
    rows = plane()
    rows[9:12, 9:12] = np.nan  # a filled hole under the release (2 % of the cells)
    dem = write_tif(tmp_path / "dem.tif", rows, north_up())
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", "[release] puts material on 9 cells where the DEM",
                      "has no data (filled)", "allowed: a release on valid DEM cells only")


def raster_release_scene(tmp_path, dem, values, transform=None, crs=UTM33, nodata=None) -> tuple[Path, Path]:
    path = write_tif(tmp_path / "release.tif", values, transform or north_up(), crs=crs, nodata=nodata)
    return write_scene(tmp_path, dem, release={"kind": "raster", "path": str(path)}), path


def test_release_raster_outside_the_dem(tmp_path, dem, capsys):
    values = np.zeros((N, N))
    values[5, 5] = 1.0
    scene, path = raster_release_scene(tmp_path, dem, values, north_up(LEFT + 5000.0))
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"release raster '{path}' has 1 cells with thickness > 0 "
                      "outside the DEM extent", "allowed: a release inside the DEM")


@pytest.mark.parametrize("bad, needle", [(-0.5, "has 1 negative thickness cells (minimum -0.5 m)"),
                                         (np.nan, "has 1 NaN/nodata thickness cells")])
def test_release_raster_with_bad_thickness(tmp_path, dem, capsys, bad, needle):
    values = np.zeros((N, N))
    values[8:13, 8:13] = 1.0
    values[10, 10] = bad
    scene, path = raster_release_scene(tmp_path, dem, values)
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"release raster '{path}' {needle}", "allowed:")


def test_release_raster_in_another_crs_is_reprojected(tmp_path, dem, capsys):
    """A release drawn in WGS 84 on a UTM DEM: reprojected onto the terrain grid, same volume."""
    from rasterio.warp import transform

    (lon,), (lat,) = transform(UTM33, "EPSG:4326", [CENTRE[0]], [CENTRE[1]])
    step, n = 1e-4, 21
    lons = lon + (np.arange(n) - n // 2) * step
    lats = lat - (np.arange(n) - n // 2) * step  # file rows run north to south
    metres_x = step * 111320.0 * np.cos(np.radians(lat))
    metres_y = step * 110574.0
    r = np.hypot((lons[None, :] - lon) * 111320.0 * np.cos(np.radians(lat)), (lats[:, None] - lat) * 110574.0)
    values = np.where(r < 40.0, 2.0, 0.0)
    scene, _ = raster_release_scene(tmp_path, dem, values, north_up(lons[0] - step / 2, lats[0] + step / 2, step, step),
                                    crs="EPSG:4326")
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    summary = assert_complete(rc, err, tmp_path / "out")
    drawn = values.sum() * metres_x * metres_y  # m^3, normal thickness on a 17 degree plane
    assert summary["released_volume"] == pytest.approx(drawn, rel=0.15)


# ---------------------------------------------------------------------- scene keys and values


def test_unknown_scene_key(tmp_path, dem, capsys):
    scene = write_scene(tmp_path, dem, physics={"basal_fricton_angle": 20.0})
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"scene '{scene}': physics.basal_fricton_angle = 20.0 is an "
                      "unknown key (did you mean physics.basal_friction_angle?)")


def test_unknown_section(tmp_path, dem, capsys):
    scene = write_scene(tmp_path, dem, phsyics={"gravity": 9.81})
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", "[phsyics] is an unknown section (did you mean [physics]?)",
                      "allowed: sections [terrain], [release]")


@pytest.mark.parametrize("section, key, value, needle", [
    ("run", "end_time", "long", 'run.end_time = "long" has the wrong type (string); expected a number'),
    ("numerics", "precision", 64, "numerics.precision = 64 has the wrong type (integer); expected a string"),
    ("physics", "curvature", "yes", 'physics.curvature = "yes" has the wrong type (string); expected true or false'),
])
def test_wrong_types(tmp_path, dem, capsys, section, key, value, needle):
    scene = write_scene(tmp_path, dem, **{section: {key: value}})
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", needle, "allowed:")


@pytest.mark.parametrize("override, needle", [
    ("physics.basal_friction_angle=95",
     "physics.basal_friction_angle = 95.0 (set by override 'physics.basal_friction_angle=95') is out of range; "
     "allowed: 0 < value < 90 (degrees)"),
    ("release.solid_fraction=2", "release.solid_fraction = 2.0 (set by override 'release.solid_fraction=2') is out "
     "of range; allowed: 0 <= value <= 1"),
    ("physics.fluid_viscosity_diffusion=-0.5", "physics.fluid_viscosity_diffusion = -0.5 (set by override "
     "'physics.fluid_viscosity_diffusion=-0.5') is out of range; allowed: value > 0 (Pa s)"),
    ("numerics.cfl=0.5", "numerics.cfl = 0.5 (set by override 'numerics.cfl=0.5') is out of range; allowed: "
     "0 < value <= 0.25 (0.25 is the positivity limit"),
    ("run.end_time=0", "run.end_time = 0.0 (set by override 'run.end_time=0') is out of range; allowed: value > 0 (s)"),
    ("run.end_time=-3", "run.end_time = -3.0 (set by override 'run.end_time=-3') is out of range"),
    ("run.keep_checkpoints=0", "run.keep_checkpoints = 0 (set by override 'run.keep_checkpoints=0') is out of range; "
     "allowed: value >= 1, an integer"),
])
def test_out_of_range_parameters(tmp_path, dem, capsys, override, needle):
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", tmp_path / "out", "--set", override)
    assert_user_error(rc, err, tmp_path / "out", needle)


def test_out_of_range_in_the_file(tmp_path, dem, capsys):
    scene = write_scene(tmp_path, dem, physics={"basal_friction_angle": 95.0})
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"scene '{scene}': physics.basal_friction_angle = 95.0 is out "
                      "of range; allowed: 0 < value < 90 (degrees)")


# ---------------------------------------------------------------------- outputs and devices


def test_output_directory_under_a_file(tmp_path, dem, capsys):
    """chmod does not stop root from writing, so the directory is made impossible instead."""
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a directory")
    out = blocker / "out"
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", out)
    assert_user_error(rc, err, tmp_path, f"output directory '{out}' is not writable (Not a directory)",
                      "choose another directory with -o")


def test_output_directory_without_permission(tmp_path, dem, capsys, monkeypatch):
    def refuse(self, *args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))

    scene = write_scene(tmp_path, dem)
    monkeypatch.setattr(Path, "write_text", refuse)  # the probe file of prepare_output_dir
    rc, _, err = run_cli(capsys, "run", scene, "-o", tmp_path / "out")
    assert_user_error(rc, err, tmp_path / "out", f"output directory '{tmp_path / 'out'}' is not writable "
                      "(Permission denied)")


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("target, where", [
    ("warpflow.snapshots.SnapshotWriter.write", "while writing the snapshot at t = 0 s to '{out}/snapshots.h5'"),
    ("warpflow.snapshots.SnapshotWriter.write_static", "while opening the snapshot file '{out}/snapshots.h5'"),
    ("warpflow.summary.write_json_atomic", "while writing '{out}/summary.json'"),
    ("warpflow.checkpoint.write_checkpoint", "while writing the checkpoint '{out}/checkpoints/ckpt_0000"),
])
def test_disk_full(tmp_path, dem, capsys, monkeypatch, target, where):
    monkeypatch.setattr(target, _enospc)
    out = tmp_path / "out"
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", out,
                         "--set", "run.checkpoint_interval=0.1")
    assert_user_error(rc, err, out, "disk full (no space left on device)", where.format(out=out),
                      "free some space or choose another directory with -o")


def test_nearly_full_disk_is_refused_before_hdf5_writes(tmp_path, dem, capsys, monkeypatch):
    """h5py crashes the process when the disk fills during a flush, so a snapshot that would
    not fit uncompressed is refused first: here the disk fills before the final snapshot."""
    import shutil

    real, calls = shutil.disk_usage, []

    def filling_up(path):
        calls.append(path)
        usage = real(path)
        return type(usage)(usage.total, usage.used, usage.free if len(calls) <= 2 else 4096)

    monkeypatch.setattr(shutil, "disk_usage", filling_up)
    out = tmp_path / "out"
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", out)
    assert_user_error(rc, err, out, "disk full (no space left on device: 4096 bytes free, a snapshot needs up to",
                      f"while writing the snapshot at t = 0.5 s to '{out}/snapshots.h5'")
    from warpflow.snapshots import read_snapshots

    assert len(read_snapshots(out / "snapshots.h5")) == 1  # the t = 0 snapshot, intact


def test_device_that_is_not_there(tmp_path, dem, capsys):
    from warpflow._warp import init_warp

    if init_warp().is_cuda_available():
        pytest.skip("this machine has a CUDA device")
    rc, _, err = run_cli(capsys, "run", write_scene(tmp_path, dem), "-o", tmp_path / "out", "--device", "cuda")
    assert_user_error(rc, err, tmp_path / "out", "device 'cuda' is not available on this machine; available: cpu",
                      "Use --device cpu")


# ---------------------------------------------------------------------- as a user runs it


@pytest.mark.parametrize("case", ["missing scene", "not a raster"])
def test_errors_from_a_real_process(tmp_path, case):
    """The installed entry point behaves like main(): status 2, a message, no traceback."""
    if case == "missing scene":
        scene, needle = tmp_path / "nope.toml", "not found"
    else:
        bogus = tmp_path / "dem.asc"
        bogus.write_bytes(b"\x00\x01garbage")
        scene, needle = write_scene(tmp_path, bogus), "is not a raster GDAL can read"
    proc = subprocess.run([sys.executable, "-m", "warpflow.cli", "run", str(scene), "-o", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120, cwd=REPO)
    assert_user_error(proc.returncode, proc.stderr, tmp_path / "out", needle)
    assert proc.stdout == ""
