"""Batched members (warpflow/batched.py): members of one grid stepped together in the same kernel
launches give bitwise the results of each member run alone (CPU, float64), and an ensemble run
through `run_batch` with batching writes the same summary.json numbers and maps as without.

The scene: a granular pile on a rugged 20 degree slope, 40 x 32 cells of 2 m, open sides; the
members differ in the basal friction angle, the release thickness and the end time (about 10 to
60 steps each). Two Warp modules are compiled (the one-grid and the batched build of one
specialisation), once per session.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from warpflow.batched import BatchedSinglePhaseSolver, batch_group_key, step_members
from warpflow.scene import parse_scene
from warpflow.simulation import build_release, build_terrain, single_phase_setup
from warpflow.solver import SinglePhaseSolver

SCENE = """
[terrain]
kind = "rugged"
nx = 40
ny = 32
dx = 2.0
slope_deg = 20.0
rugged_amplitude = 1.0
seed = 3

[release]
kind = "paraboloid"
x = 20.0
y = 32.0
radius_x = 10.0
height = 3.0

[physics]
model = "granular"
basal_friction_angle = 20.0

[numerics]
precision = "float64"
cfl = 0.2
cpu_threads = 1

[run]
end_time = 2.0

[output]
snapshots = false
arrival_threshold = 0.01
"""

# (basal friction angle [deg], release height [m], end time [s]) of the members
MEMBERS = [(12.0, 3.0, 3.0), (18.0, 2.0, 2.0), (25.0, 3.0, 3.0), (15.0, 1.5, 1.0)]
ARRIVAL = 0.01


def member_scene(angle: float, height: float, end_time: float):
    return parse_scene(SCENE, overrides=[f"physics.basal_friction_angle={angle}", f"release.height={height}",
                                         f"run.end_time={end_time}"])


def _solver_inputs():
    scenes = [member_scene(*m) for m in MEMBERS]
    terrain = build_terrain(scenes[0])
    depths = [build_release(s, terrain) for s in scenes]
    options, _, walls = single_phase_setup(scenes[0], "float64")
    parameters = [single_phase_setup(s, "float64")[1] for s in scenes]
    return terrain, depths, options, parameters, walls, [s.run.end_time for s in scenes]


def _alone(active_region: bool):
    """Each member in its own SinglePhaseSolver, stepped as Simulation.run does on the CPU."""
    terrain, depths, options, parameters, walls, ends = _solver_inputs()
    g = terrain.grid
    solvers = []
    for depth, p, end in zip(depths, parameters, ends):
        s = SinglePhaseSolver(terrain.z, g.dx, g.dy, options, p, walls, active_region=active_region)
        s.set_state(depth)
        s.track_maxima(ARRIVAL)
        while s.time < end:
            s.advance(end, max_steps=1)
        solvers.append(s)
    return solvers


def _together(active_region: bool, threads: int):
    terrain, depths, options, parameters, walls, ends = _solver_inputs()
    g = terrain.grid
    b = BatchedSinglePhaseSolver(terrain.z, g.dx, g.dy, options, parameters, walls, threads=threads,
                                 active_region=active_region)
    b.set_state(depths)
    b.track_maxima(ARRIVAL)
    ends = np.array(ends)
    while (b.times() < ends).any():
        times = b.times()
        b.advance(np.where(times < ends, ends, times), max_steps=1)  # members at their end are held
    return b


@pytest.fixture(scope="module")
def alone():
    return {active: _alone(active) for active in (False, True)}


@pytest.mark.parametrize("active_region, threads, cuda_cells", [(False, 1, False), (True, 1, False), (True, 2, False),
                                                              (True, 1, True)])
def test_a_batch_gives_bitwise_each_member_run_alone(alone, monkeypatch, active_region, threads, cuda_cells):
    """Four members (friction 12-25 degrees, release 1.5-3 m, end 1-3 s: 10 to 60 steps) stepped
    together: each member's final state, static flags, time, step count, negative-depth count,
    maximum depth, maximum speed and arrival time are bitwise those of its own run; also with
    the active region (the union of the members' wet boxes), with two CPU row bands, and with the
    kernels CUDA builds (a thread per cell, `kernels.limiters.make_cell_kernel`) against the
    members' CPU runs (a thread per row)."""
    import warpflow.batched
    import warpflow.kernels.single_phase as single_phase

    monkeypatch.setattr(warpflow.batched, "MIN_BAND_CELLS", 64)  # bands even on this small grid
    if cuda_cells:
        build = single_phase.build_single_phase
        monkeypatch.setattr(single_phase, "build_single_phase", lambda options, row_loop=False, fast_math=False: build(options, False))
    batch = _together(active_region, threads)
    assert batch.kernels.row_loop is not cuda_cells
    if threads > 1:
        assert len(batch._bands(0, batch.ny, 0, batch.nx)) == threads
    singles = alone[active_region]
    steps = [s.steps for s in singles]
    assert len(set(steps)) == len(steps) and batch.batch_steps == max(steps)  # each member kept its own dt
    for m, single in enumerate(singles):
        mine, own = batch.member_checkpoint(m), single.checkpoint()
        for key in ("state_q", "state_mx", "state_my", "static", "time_arr", "step_count", "negative_count",
                    "max_depth", "max_speed", "arrival_time"):
            assert np.array_equal(mine[key], own[key]), (m, key)
        assert (single.depth() > 0).sum() > 0 and np.isfinite(single.maxima()["arrival_time"]).any()
    # and the members differ (a batch that copied one member into all would not pass above, but say it)
    assert not np.array_equal(batch.member_checkpoint(0)["state_q"], batch.member_checkpoint(2)["state_q"])


def test_a_zero_step_keeps_the_cfl_speed():
    """A step with dt = 0 (a member held at its end in a batch; a CUDA graph chunk running past
    its target) changes nothing, the CFL speed it read included: the next step is the one taken
    without it (it used to be one step over the whole next interval)."""
    terrain, depths, options, parameters, walls, _ = _solver_inputs()
    g = terrain.grid
    runs = []
    for zero_steps in (0, 3):
        s = SinglePhaseSolver(terrain.z, g.dx, g.dy, options, parameters[0], walls)
        s.set_state(depths[0])
        s.advance(0.5)
        for _ in range(zero_steps):  # as the steps of a graph chunk after its target
            s._step_launches(s.full_region())
        assert s.time == 0.5
        s.advance(1.0, max_steps=1)
        runs.append(s)
    assert runs[1].steps == runs[0].steps and 0.0 < runs[1].last_dt == runs[0].last_dt < 0.1
    assert np.array_equal(runs[1].depth(), runs[0].depth())


def test_step_members_and_group_keys():
    """`step_members` runs the scenes as Simulation.run would (end time, per-member step counts);
    scenes with other numerics, a two-phase model or snapshots are not batched with them."""
    scenes = [member_scene(*m) for m in MEMBERS[:2]]
    outcomes = step_members(scenes, device="cpu")
    assert [o.stop_reason for o in outcomes] == ["end_time", "end_time"]
    assert [float(o.state["time_arr"][0]) for o in outcomes] == [3.0, 2.0]
    assert outcomes[0].summary_extra["batch"]["members"] == 2
    key = batch_group_key(scenes[0])
    assert key == batch_group_key(scenes[1])
    for other in (["numerics.cfl=0.1"], ["physics.model=full"], ["output.snapshots=true"]):
        changed = parse_scene(SCENE, overrides=other)
        assert batch_group_key(changed) != key


# ---------------------------------------------------------------------- through run_batch

rasterio = pytest.importorskip("rasterio")


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("batched") / "slope.toml"
    path.write_text(SCENE)
    return path


def _ensemble(scene_file, out, batched: bool):
    from warpflow.ensemble import build_members, make_design, parse_vary, prepare_ensemble_dir, run_ensemble
    from warpflow.scene import load_scene

    base = load_scene(scene_file)
    factors = [parse_vary("physics.basal_friction_angle=14,24", base), parse_vary("release.height=1.5,3.0", base)]
    design = make_design(factors, "grid")
    members = build_members(base, design, out)
    prepare_ensemble_dir(out, design, members)
    return members, run_ensemble(members, batched=batched)


def _numbers(summary: dict) -> dict:
    """summary.json without what depends on the wall clock or says how the member was stepped."""
    out = {k: v for k, v in summary.items() if k not in ("wall_time", "cell_updates_per_second")}
    out["extra"] = {k: v for k, v in summary["extra"].items() if k != "batch"}
    return out


def read_tif(path) -> np.ndarray:
    with rasterio.open(path) as src:
        return src.read(1).astype(np.float64)


def test_run_batch_with_batching_writes_what_members_run_alone_write(scene_file, tmp_path):
    """A 2 x 2 grid design (friction 14, 24 degrees x release 1.5, 3 m) run through run_ensemble /
    run_batch with and without batching: every member's summary.json numbers (volumes, mass
    change, steps, simulated time, footprint, ...) and maps are the same; the batched members
    say so in their result and in summary.json (``extra.batch``)."""
    members, batched = _ensemble(scene_file, tmp_path / "batched", batched=True)
    _, single = _ensemble(scene_file, tmp_path / "single", batched=False)
    assert [r["status"] for r in batched] == [r["status"] for r in single] == ["done"] * 4
    assert [r.get("batch") for r in batched] == [4] * 4 and all("batch" not in r for r in single)
    steps = set()
    for m in members:
        a = json.loads((tmp_path / "batched" / "members" / m.name / "summary.json").read_text())
        b = json.loads((tmp_path / "single" / "members" / m.name / "summary.json").read_text())
        assert a["extra"]["batch"]["members"] == 4 and "batch" not in b["extra"]
        assert _numbers(a) == _numbers(b), m.name
        steps.add(a["steps"])
        for name in ("deposit_depth", "max_depth", "max_speed", "arrival_time"):
            x = read_tif(tmp_path / "batched" / "members" / m.name / f"{name}.tif")
            y = read_tif(tmp_path / "single" / "members" / m.name / f"{name}.tif")
            assert np.array_equal(x, y, equal_nan=True), (m.name, name)
    assert len(steps) > 1  # the members took different numbers of steps


def test_a_failing_batch_falls_back_to_members_one_after_another(scene_file, tmp_path, monkeypatch):
    """If stepping the batch fails as a whole (here: made to raise), its members run one after
    another and complete; each result carries a note saying so."""
    import warpflow.batched

    def broken(*args, **kwargs):
        raise MemoryError("out of device memory (simulated)")

    monkeypatch.setattr(warpflow.batched, "step_members", broken)
    members, results = _ensemble(scene_file, tmp_path / "ens", batched=True)
    assert [r["status"] for r in results] == ["done"] * 4
    assert all("batch" not in r for r in results)
    assert all(any("as one batch failed (MemoryError: out of device memory (simulated))" in w for w in r["warnings"])
               for r in results)
    assert all((m.outdir / "summary.json").is_file() for m in members)
