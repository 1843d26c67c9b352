"""Ensembles and calibration (warpflow/ensemble.py, aggregate.py, calibrate.py, ensemble_dask.py):
designs, member scenes that rerun alone bitwise, skipping complete members, failing members,
aggregation against numpy, the critical success index, a 2-worker Dask LocalCluster (also
with a worker killed mid-run), and a smoke run of scripts/frank_ensemble.py.

The scene is a granular paraboloid on a 30 degree plane, 40 x 30 cells, 0.3 s simulated
(about 20 steps): a member takes a fraction of a second once the kernels are cached.
"""

from __future__ import annotations

import csv
import functools
import importlib.util
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

rasterio = pytest.importorskip("rasterio")

from warpflow.calibrate import calibrate, critical_success_index, read_observed, runout_from  # noqa: E402
from warpflow.cli import main  # noqa: E402
from warpflow.ensemble import (build_members, centered_l2_discrepancy, latin_hypercube, make_design,  # noqa: E402
                               parse_vary, prepare_ensemble_dir, run_ensemble, run_member, sobol_points)
from warpflow.scene import load_scene  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
ANGLES = ("15", "20", "25")
THRESHOLDS = (0.01, 0.1)

PLANE = """
[terrain]
kind = "inclined_plane"
slope_deg = 30.0
nx = 40
ny = 30
dx = 0.25

[release]
kind = "paraboloid"
x = 2.0
y = 3.75
radius_x = 1.0
height = 0.3

[physics]
model = "granular"
basal_friction_angle = 20.0

[run]
end_time = 0.3

[output]
arrival_threshold = 0.001
"""


@pytest.fixture(scope="module")
def plane(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scene") / "plane.toml"
    path.write_text(PLANE)
    return path


def ensemble_args(scene, out, *extra):
    return ["ensemble", str(scene), "-o", str(out), "--vary", "physics.basal_friction_angle=" + ",".join(ANGLES),
            "--thresholds", ",".join(map(str, THRESHOLDS)), *extra]


@pytest.fixture(scope="module")
def serial(plane, tmp_path_factory) -> Path:
    """A 3-member grid ensemble run serially through the CLI, with pictures where possible."""
    out = tmp_path_factory.mktemp("serial") / "ens"
    assert main(ensemble_args(plane, out)) == 0
    return out


def read_tif(path) -> np.ndarray:
    """A map in canonical orientation (rows increase with Y), nodata as NaN, as float64."""
    with rasterio.open(path) as src:
        band = src.read(1, masked=True)
        north_up = src.transform.e < 0
    values = np.ma.filled(band.astype(np.float64), np.nan)
    return values[::-1] if north_up else values


def read_csv(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------- designs


def test_grid_design_is_the_product_of_the_levels(plane):
    base = load_scene(plane)
    angle = parse_vary("physics.basal_friction_angle=15:25:3", base)
    passes = parse_vary("terrain.smoothing_passes=0,2", base)
    limiter = parse_vary("numerics.limiter=minmod,mc", base)
    assert angle.levels == ("15.0", "20.0", "25.0")
    design = make_design([angle, passes, limiter], "grid")
    expected = [dict(zip(("physics.basal_friction_angle", "terrain.smoothing_passes", "numerics.limiter"), combo))
                for combo in itertools.product(angle.levels, passes.levels, limiter.levels)]
    assert design.rows == expected and design.samples == 12
    members = build_members(base, design, "unused")
    assert [m.name for m in members[:2]] == ["m0000", "m0001"]
    assert members[5].parameters == {"physics.basal_friction_angle": 20.0, "terrain.smoothing_passes": 0,
                                     "numerics.limiter": "mc"}
    assert isinstance(members[5].parameters["terrain.smoothing_passes"], int)
    assert members[5].scene.physics.basal_friction_angle == 20.0 and str(members[5].scene.numerics.limiter) == "mc"
    assert not members[5].scene.output.snapshots and str(members[5].scene.run.progress) == "never"


def test_latin_hypercube_has_one_point_in_every_stratum_and_a_seed_repeats_it():
    n, d = 37, 5
    points = latin_hypercube(n, d, np.random.default_rng(3))
    assert points.shape == (n, d) and points.min() >= 0.0 and points.max() < 1.0
    for k in range(d):  # each of the n strata [i/n, (i+1)/n) holds exactly one point in every coordinate
        assert sorted(np.floor(points[:, k] * n).astype(int)) == list(range(n))
    assert np.array_equal(points, latin_hypercube(n, d, np.random.default_rng(3)))
    assert not np.array_equal(points, latin_hypercube(n, d, np.random.default_rng(4)))


def test_sobol_points_are_the_sobol_sequence_and_more_uniform_than_random():
    # the unshifted start of the sequence (Gray-code order), dimensions 1-3
    first = sobol_points(8, 3)
    expected = [[0, 0, 0], [0.5, 0.5, 0.5], [0.75, 0.25, 0.25], [0.25, 0.75, 0.75],
                [0.375, 0.375, 0.625], [0.875, 0.875, 0.125], [0.625, 0.125, 0.875], [0.125, 0.625, 0.375]]
    assert np.array_equal(first, expected)
    n, d = 256, 8
    points = sobol_points(n, d, np.random.default_rng(7))  # digitally shifted
    assert points.min() >= 0.0 and points.max() < 1.0
    for k in range(d):  # a (0, 8, 1)-net in every coordinate, kept by the shift
        assert sorted(np.floor(points[:, k] * n).astype(int)) == list(range(n))
    assert np.array_equal(points, sobol_points(n, d, np.random.default_rng(7)))
    assert not np.array_equal(points, sobol_points(n, d, np.random.default_rng(8)))
    sobol = centered_l2_discrepancy(points)
    random = [centered_l2_discrepancy(np.random.default_rng(s).random((n, d))) for s in range(10)]
    assert sobol < 0.7 * min(random), (sobol, random)


def test_distributions_map_the_unit_interval_within_their_bounds(plane):
    base = load_scene(plane)
    uniform = parse_vary("physics.basal_friction_angle=uniform(10,25)", base)
    normal = parse_vary("physics.basal_friction_angle=normal(20,3,15,22)", base)
    loguniform = parse_vary("release.volume=loguniform(1e-2,1e2)", base)
    passes = parse_vary("terrain.smoothing_passes=uniform(0,4)", base)
    assert float(uniform.text_at(0.0)) == 10.0 and float(uniform.text_at(0.5)) == 17.5
    values = [float(normal.text_at(u)) for u in np.linspace(0, 0.999, 200)]
    assert 15.0 <= min(values) < 15.1 and 21.9 < max(values) <= 22.0 and values == sorted(values)
    assert float(parse_vary("physics.basal_friction_angle=normal(20,3)", base).text_at(0.5)) == pytest.approx(20.0)
    assert float(loguniform.text_at(0.5)) == pytest.approx(1.0)
    assert passes.text_at(0.6) == "2"  # an integer key takes the rounded value
    height = parse_vary("release.height=normal(0.3,0.05,0.2,0.4)", base)
    design = make_design([uniform, height], "lhs", samples=8, seed=5)
    assert design.samples == 8 and design.unit.shape == (8, 2)
    got = sorted(float(r["physics.basal_friction_angle"]) for r in design.rows)
    assert all(10.0 + 15.0 * k / 8 <= v < 10.0 + 15.0 * (k + 1) / 8 for k, v in enumerate(got))  # stratified
    assert all(0.2 <= float(r["release.height"]) <= 0.4 for r in design.rows)
    assert make_design([uniform, height], "lhs", samples=8, seed=5).rows == design.rows


@pytest.mark.parametrize("args, needles", [
    (["--vary", "physics.basal_friction=1,2"], ["--vary 'physics.basal_friction=1,2'", "unknown key",
                                                "physics.basal_friction_angle"]),
    (["--vary", "physics.basal_friction_angle=95,20"], ["physics.basal_friction_angle = 95.0", "allowed: 0 < value < 90"]),
    (["--vary", "physics.basal_friction_angle=uniform(10,25)"], ["is a distribution", "allowed: --design lhs or sobol"]),
    (["--design", "lhs", "--vary", "physics.basal_friction_angle=uniform(10,25)"], ["needs --samples N"]),
    (["--vary", "physics.model=1:3:3"], ["physics.model is a choice, not a number", "allowed: a list"]),
    (["--vary", "physics.basal_friction_angle=gamma(1,2)"], ["gamma(...) is not a known distribution", "uniform(lo,hi)"]),
    (["--vary", "terrain.smoothing_passes=0:3:3"], ["not whole numbers", "allowed: lo:hi:n"]),
    (["--maps", "max_depth,foo", "--vary", "release.x=1,2"], ["--maps", '"foo"', "allowed: a list of distinct names"]),
])
def test_bad_vary_and_maps_are_user_errors(plane, tmp_path, capsys, args, needles):
    rc = main(["ensemble", str(plane), "-o", str(tmp_path / "bad"), *args])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and err.count("warpflow: error:") == 1, err
    flat = " ".join(err.split())
    for needle in needles:
        assert needle in flat, f"{needle!r} not in {flat!r}"
    assert not (tmp_path / "bad").exists()


# ---------------------------------------------------------------------- members


def test_a_member_scene_reruns_alone_bitwise(serial, tmp_path):
    from warpflow.simulation import Simulation

    member = serial / "members" / "m0001"
    scene = load_scene(member / "scene.toml")
    assert scene.physics.basal_friction_angle == 20.0
    sim = Simulation(scene)
    sim.solver.track_maxima(scene.output.arrival_threshold)
    sim.run()
    maxima = sim.solver.maxima()
    alone = {"max_depth": maxima["max_depth"], "max_speed": maxima["max_speed"],
             "arrival_time": maxima["arrival_time"], "deposit_depth": sim.field("depth")}
    for name, values in alone.items():
        written = read_tif(member / f"{name}.tif")
        mine = np.asarray(values, dtype=np.float64).astype(np.float32).astype(np.float64)
        assert np.array_equal(np.isnan(written), np.isnan(mine)), name
        assert np.array_equal(written[~np.isnan(written)], mine[~np.isnan(mine)]), name
    assert main(["run", str(member / "scene.toml"), "-o", str(tmp_path / "alone")]) == 0  # warpflow run, alone
    for name in alone:
        assert np.array_equal(read_tif(tmp_path / "alone" / f"{name}.tif"), read_tif(member / f"{name}.tif"),
                              equal_nan=True), name
    design = json.loads((serial / "design.json").read_text())
    assert [m["parameters"]["physics.basal_friction_angle"] for m in design["members"]] == [15.0, 20.0, 25.0]
    assert read_csv(serial / "design.csv")[1] == {"member": "m0001", "physics.basal_friction_angle": "20.0"}


def test_aggregate_maps_and_outcomes_match_numpy(serial):
    members = [serial / "members" / f"m000{k}" for k in range(3)]
    agg = serial / "aggregate"
    depth = np.stack([read_tif(m / "max_depth.tif") for m in members])
    speed = np.stack([read_tif(m / "max_speed.tif") for m in members])
    arrival = np.stack([read_tif(m / "arrival_time.tif") for m in members])
    for t in THRESHOLDS:
        assert np.array_equal(read_tif(agg / f"probability_max_depth_gt_{t:g}m.tif"),
                              ((depth > t).sum(axis=0) / 3.0).astype(np.float32))
    for name, stack in (("max_depth", depth), ("max_speed", speed)):
        np.testing.assert_allclose(read_tif(agg / f"{name}_mean.tif"), stack.mean(axis=0), rtol=1e-6, atol=1e-7)
        for q in (10, 50, 90):
            np.testing.assert_allclose(read_tif(agg / f"{name}_p{q}.tif"), np.percentile(stack, q, axis=0),
                                       rtol=1e-6, atol=1e-7)
    reached = np.isfinite(arrival)
    assert reached.any(axis=0).sum() > reached.all(axis=0).sum() > 0  # some cells reached by only some members
    with np.errstate(invalid="ignore"), pytest.warns(RuntimeWarning):
        expected_mean = np.nanmean(arrival, axis=0)
    np.testing.assert_allclose(read_tif(agg / "arrival_time_mean.tif"), expected_mean, rtol=1e-6, atol=1e-7)
    with pytest.warns(RuntimeWarning):
        expected_p90 = np.nanpercentile(arrival, 90, axis=0)
    np.testing.assert_allclose(read_tif(agg / "arrival_time_p90.tif"), expected_p90, rtol=1e-6, atol=1e-7)
    assert np.array_equal(read_tif(agg / "arrival_probability.tif"), (reached.sum(axis=0) / 3.0).astype(np.float32))
    with rasterio.open(agg / "max_depth_mean.tif") as a, rasterio.open(members[0] / "max_depth.tif") as b:
        assert a.transform == b.transform and a.crs == b.crs and a.shape == b.shape
    rows = read_csv(agg / "outcomes.csv")
    for row, member in zip(rows, members):
        footprint = json.loads((member / "summary.json").read_text())["extra"]["footprint"]
        assert row["status"] == "complete"
        assert float(row["runout_length_m"]) == footprint["runout_length"]
        assert float(row["affected_area_m2"]) == footprint["affected_area"]
        assert float(row["deposit_volume_m3"]) == footprint["deposit_volume"]
        assert float(row["max_speed_m_per_s"]) == np.nanmax(read_tif(member / "max_speed.tif"))
    runouts = [float(r["runout_length_m"]) for r in rows]
    assert runouts[0] >= runouts[1] >= runouts[2]  # more friction, shorter runout
    from warpflow.render import rendering_available

    if rendering_available()[0]:
        assert (agg / "probability_max_depth_gt_0.1m.png").stat().st_size > 1000
        assert (agg / "outcome_runout_length_vs_physics.basal_friction_angle.png").is_file()


def test_aggregate_through_a_memory_map_row_by_row_gives_the_same_maps(serial, tmp_path, monkeypatch):
    import shutil

    from warpflow import aggregate as aggregate_module

    copy = tmp_path / "ens"
    shutil.copytree(serial, copy, ignore=shutil.ignore_patterns("aggregate", "calibration"))
    monkeypatch.setattr(aggregate_module, "STACK_MEMORY_BYTES", 1)  # every stack on disk
    monkeypatch.setattr(aggregate_module, "BLOCK_BYTES", 1)  # one row per block
    result = aggregate_module.aggregate(copy, thresholds=THRESHOLDS, png=False, log=lambda *a, **k: None)
    tifs = [f for f in result["files"] if f.endswith(".tif")]
    assert len(tifs) == 15  # 2 probabilities, 3 x (mean + 3 percentiles), arrival probability
    for file in tifs:
        assert np.array_equal(read_tif(copy / "aggregate" / file), read_tif(serial / "aggregate" / file),
                              equal_nan=True), file
    assert not list((copy / "aggregate").glob(".stack-*"))  # the memory maps are removed


def test_calibration_ranks_the_observed_member_first(serial):
    observed = serial / "members" / "m0001" / "deposit_depth.tif"
    report = calibrate(serial, observed, footprint="deposit_depth", tolerance=0.0, png=False)
    best = report["best"][0]
    assert best["member"] == "m0001" and best["csi"] == 1.0 and best["runout_difference"] == 0.0
    assert best["depth_rmse"] == 0.0 and best["misses"] == best["false_alarms"] == 0
    assert report["within_tolerance"] == ["m0001"]
    assert report["parameter_ranges_within_tolerance"] == {"physics.basal_friction_angle": {"min": 20.0, "max": 20.0}}
    threshold = report["threshold_m"]
    assert threshold == 0.001  # the members' output.arrival_threshold
    obs = read_tif(observed)
    for row in read_csv(serial / "calibration" / "calibration.csv"):
        model = read_tif(serial / "members" / row["member"] / "deposit_depth.tif")
        a, b = np.nan_to_num(model) > threshold, np.nan_to_num(obs) > threshold
        hits, misses, false_alarms = (a & b).sum(), (~a & b).sum(), (a & ~b).sum()
        assert float(row["csi"]) == hits / (hits + misses + false_alarms)
        assert int(row["hits"]) == hits and int(row["misses"]) == misses and int(row["false_alarms"]) == false_alarms
        assert float(row["depth_rmse_m"]) == pytest.approx(np.sqrt(np.mean((model - obs) ** 2)), rel=1e-12)
    ranks = [r["member"] for r in read_csv(serial / "calibration" / "calibration.csv")]
    assert ranks[0] == "m0001" and sorted(ranks) == ["m0000", "m0001", "m0002"]


def test_critical_success_index_and_polygon_observation_by_hand(serial, tmp_path):
    modelled = np.zeros((4, 5), bool)
    observed = np.zeros((4, 5), bool)
    modelled[0:2, 0:4] = True  # 8 cells
    observed[1:3, 1:5] = True  # 8 cells, 3 shared
    assert critical_success_index(modelled, observed) == {"csi": 3 / 13, "hits": 3, "misses": 5, "false_alarms": 5}
    assert np.isnan(critical_success_index(np.zeros((2, 2), bool), np.zeros((2, 2), bool))["csi"])

    from warpflow.aggregate import read_map

    reference = read_map(serial / "members" / "m0000" / "max_depth.tif")
    grid = reference.terrain.grid  # cell centres at 0, 0.25, ...; edges half a cell beyond
    ring = [[0.875, 0.875], [1.875, 0.875], [1.875, 1.375], [0.875, 1.375], [0.875, 0.875]]
    path = tmp_path / "outline.geojson"
    path.write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    obs = read_observed(path, reference, threshold=0.01)
    expected = np.zeros(grid.shape, bool)
    expected[4:6, 4:8] = True  # y centres 1.0, 1.25 (rows 4, 5); x centres 1.0 .. 1.75 (columns 4..7)
    assert obs.kind == "polygon" and obs.depth is None and np.array_equal(obs.affected, expected)
    assert runout_from(expected, grid, (0.0, 1.0)) == pytest.approx(np.hypot(1.75, 0.25))


def test_rerun_skips_complete_members_and_reruns_a_missing_one(serial, plane, capsys):
    summaries = sorted((serial / "members").glob("m*/summary.json"))
    stamps = [p.stat().st_mtime_ns for p in summaries]
    assert main(ensemble_args(plane, serial, "--no-png")) == 0
    out = capsys.readouterr().out
    assert "3 complete before" in out and "0 done, 3 complete before, 0 failed" in out
    assert [p.stat().st_mtime_ns for p in summaries] == stamps
    before = read_tif(serial / "members" / "m0002" / "max_depth.tif")
    (serial / "members" / "m0002" / "summary.json").unlink()
    assert main(ensemble_args(plane, serial, "--no-png")) == 0
    out = capsys.readouterr().out
    assert "1 done, 2 complete before, 0 failed" in out
    assert np.array_equal(read_tif(serial / "members" / "m0002" / "max_depth.tif"), before)
    assert [p.stat().st_mtime_ns for p in summaries[:2]] == stamps[:2]
    # another design in the same directory is refused
    rc = main(["ensemble", str(plane), "-o", str(serial), "--vary", "physics.basal_friction_angle=16,21"])
    err = capsys.readouterr().err
    assert rc == 2 and "holds another ensemble design" in " ".join(err.split())


def test_a_failing_member_is_reported_and_the_others_complete(plane, tmp_path, capsys):
    out = tmp_path / "ens"
    # release.x = 100 m is off the 10 m long plane: that member fails when it runs (zero released volume)
    args = ["ensemble", str(plane), "-o", str(out), "--vary", "release.x=100.0,2.0", "--no-png"]
    assert main(args) == 3
    captured = capsys.readouterr()
    assert "1 done, 0 complete before, 1 failed" in captured.out
    assert "m0000" in captured.err and "released volume is zero" in captured.err
    error = (out / "members" / "m0000" / "error.txt").read_text()
    assert "SceneError" in error and "released volume is zero" in error
    assert not (out / "members" / "m0000" / "summary.json").exists()
    assert (out / "members" / "m0001" / "summary.json").is_file()
    report = json.loads((out / "report.json").read_text())
    assert (report["done"], report["failed"]) == (1, 1)
    assert "released volume is zero" in report["results"][0]["error"]
    agg = json.loads((out / "aggregate" / "aggregate.json").read_text())
    assert agg["complete"] == ["m0001"] and agg["left_out"] == {"m0000": "failed"}
    assert [r["status"] for r in read_csv(out / "aggregate" / "outcomes.csv")] == ["failed", "complete"]
    assert main(args) == 3  # a rerun tries the failed member again and skips the complete one
    assert "0 done, 1 complete before, 1 failed" in capsys.readouterr().out


# ---------------------------------------------------------------------- Dask


def _members(plane, out, angles):
    base = load_scene(plane)
    design = make_design([parse_vary("physics.basal_friction_angle=" + ",".join(angles), base)], "grid")
    members = build_members(base, design, out)
    prepare_ensemble_dir(out, design, members)
    return members


def test_local_cluster_of_two_workers_runs_four_members(plane, serial, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    import logging

    out = tmp_path / "ens"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster:  # warpflow ensemble --scheduler ADDRESS
        rc = main(["ensemble", str(plane), "-o", str(out), "--vary", "physics.basal_friction_angle=15,20,25,30",
                   "--scheduler", cluster.scheduler_address, "--no-png"])
    assert rc == 0 and "4 done, 0 complete before, 0 failed" in capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    assert [r["status"] for r in report["results"]] == ["done"] * 4
    assert all(r["worker"] and r["device"] == "cpu" for r in report["results"])
    for k in range(3):  # the same members as the serial ensemble, bitwise (in other processes)
        for name in ("max_depth", "deposit_depth", "arrival_time"):
            a = read_tif(out / "members" / f"m000{k}" / f"{name}.tif")
            b = read_tif(serial / "members" / f"m000{k}" / f"{name}.tif")
            assert np.array_equal(a, b, equal_nan=True), (k, name)
    assert len(json.loads((out / "aggregate" / "aggregate.json").read_text())["complete"]) == 4


def die_once(scene, outdir, *, marker, victim, **kwargs):
    """A member runner whose ``victim`` member kills its own worker process the first time."""
    if Path(outdir).name == victim and not Path(marker).exists():
        Path(marker).write_text(str(os.getpid()))
        os._exit(17)
    return run_member(scene, outdir, **kwargs)


def test_a_killed_worker_is_replaced_and_the_ensemble_completes(plane, tmp_path):
    pytest.importorskip("distributed")
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test module
    marker = tmp_path / "killed"
    members = _members(plane, tmp_path / "ens", ("15", "20", "25", "30"))
    runner = functools.partial(die_once, marker=str(marker), victim="m0001")
    results = run_ensemble(members, workers=2, retries=2, runner=runner)
    assert marker.exists(), "the victim never ran"
    assert [r["status"] for r in results] == ["done"] * 4
    assert all((m.outdir / "summary.json").is_file() for m in members)
    victim = next(r for r in results if r["member"] == "m0001")
    assert victim["worker"].split(":")[-1] != marker.read_text()  # finished by another process


def test_gpu_pinning_follows_the_worker_number():
    pytest.importorskip("distributed")
    from warpflow import ensemble
    from warpflow.ensemble_dask import PinDevice

    class Worker:
        name = None

    try:
        for name, device in ((0, "cuda:4"), (1, "cuda:6"), (2, "cuda:4"), ("gpu-3", "cuda:6"), ("host", "cuda:4")):
            Worker.name = name
            PinDevice([4, 6]).setup(Worker())
            assert ensemble.WORKER_DEVICE == device, name
    finally:
        ensemble.WORKER_DEVICE = None


def test_import_warpflow_and_the_ensemble_modules_do_not_import_dask():
    code = ("import sys, warpflow, warpflow.ensemble, warpflow.aggregate, warpflow.calibrate, warpflow.cli; "
            "warpflow.cli._parser(); print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "[]"


# ---------------------------------------------------------------------- the script


@pytest.mark.shared_data
@pytest.mark.skipif(not (SHARED_DATA / "frankslide").is_dir(),
                    reason=f"Frank Slide data not found in {SHARED_DATA / 'frankslide'} (../shared/data is not part "
                           "of the repository)")
def test_frank_ensemble_script_few_steps(tmp_path):
    spec = importlib.util.spec_from_file_location("warpflow_script_frank_ensemble", REPO / "scripts" / "frank_ensemble.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    summary = module.main(["--members", "2", "--end-time", "0.5", "--workers", "0", "--no-png", "-o", str(tmp_path)])
    assert summary["report"]["done"] == 2 and summary["report"]["failed"] == 0
    assert summary["best"] == "m0000"  # delta = 10 is the member nearest 15 of (10, 25): the stand-in itself
    assert (tmp_path / "aggregate" / "probability_max_depth_gt_1m.tif").is_file()
    rows = read_csv(tmp_path / "calibration" / "calibration.csv")
    assert rows[0]["member"] == "m0000" and float(rows[0]["csi"]) == 1.0
