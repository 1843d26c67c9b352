"""Active-region launches and CPU row bands change where and how the kernels run, never what
they compute (issue #6): bitwise the same state as one full-domain, one-thread run."""

from __future__ import annotations

import numpy as np
import pytest

import warpflow.solver
from warpflow import dem
from warpflow.kernels.single_phase import SinglePhaseOptions
from warpflow.solver import Boundaries, SinglePhaseParameters, SinglePhaseSolver

from conftest import options

STEPS = 60


def _granular_pile(active_region: bool = False, threads: int = 1):
    """A granular pile released on rugged terrain (open sides, float64), not yet stepped."""
    terrain = dem.rugged(64, 48, 2.0, amplitude=1.0, base_slope_deg=20.0, seed=3)
    g = terrain.grid
    s = SinglePhaseSolver(terrain.z, g.dx, g.dy, options("granular", precision="float64"),
                          SinglePhaseParameters(basal_friction_deg=15.0, cfl=0.2, dry_depth=1e-4,
                                                desingularisation_depth=1e-3),
                          Boundaries(False, False, False, False), threads=threads,
                          active_region=active_region)
    s.set_state(dem.paraboloid_cap(g, g.x0 + 40.0, g.y0 + 48.0, 12.0, 12.0, 3.0))
    return s


def _granular_run(active_region: bool, threads: int):
    s = _granular_pile(active_region, threads)
    for _ in range(STEPS):
        s.step(1e30)
    return s


def _assert_same_flow(a, b):
    """Bitwise the same time, depth and velocity."""
    assert a.time == b.time
    assert np.array_equal(a.depth(), b.depth())
    for va, vb in zip(a.velocity(), b.velocity()):
        assert np.array_equal(va, vb)


@pytest.mark.parametrize("active_region, threads", [(True, 1), (False, 2), (True, 2), (True, 3)])
def test_regions_and_bands_change_nothing(monkeypatch, active_region, threads):
    """A granular pile collapsing over rugged terrain (open sides, float64), 60 steps: the active
    region (the wet cells' bounding box plus a halo) and two or three row bands in band threads
    (warpflow.bands) give the bitwise same depth, velocity and time as the full domain on one
    thread."""
    reference = _granular_run(False, 1)
    monkeypatch.setattr(warpflow.solver, "MIN_BAND_CELLS", 64)  # bands even on this small grid
    other = _granular_run(active_region, threads)
    assert len(other._bands(0, other.ny, 0, other.nx)) == threads
    _assert_same_flow(other, reference)
    # the flow covered only part of the grid, so the active region really was smaller
    assert (reference.depth() > 0).mean() < 0.8


def _mixture_run(active_region: bool, threads: int, steps: int = 40):
    from warpflow.kernels.two_phase import TwoPhaseOptions
    from warpflow.two_phase_solver import TwoPhaseParameters, TwoPhaseSolver

    terrain = dem.rugged(48, 40, 2.0, amplitude=1.0, base_slope_deg=20.0, seed=5)
    g = terrain.grid
    s = TwoPhaseSolver(terrain.z, g.dx, g.dy, TwoPhaseOptions(precision="float64", pore_pressure=True,
                                                              hypoplasticity=True),
                       TwoPhaseParameters(basal_friction_deg=20.0, cfl=0.2, dry_depth=1e-4,
                                          desingularisation_depth=1e-3, euler=0.00125, euler_basal=0.125,
                                          hypoplastic_number=1.5),
                       Boundaries(False, False, False, False), threads=threads, active_region=active_region)
    pile = dem.paraboloid_cap(g, g.x0 + 30.0, g.y0 + 40.0, 10.0, 10.0, 3.0)
    s.set_state(pile, 0.0, 0.0, solid_fraction=0.6, pore_pressure=0.001, stress=0.1)
    s.track_maxima(1e-3)
    for _ in range(steps):
        s.step(1e30)
    return s


@pytest.mark.parametrize("active_region, threads", [(False, 2), (True, 3)])
def test_two_phase_bands_change_nothing(monkeypatch, active_region, threads):
    """The full two-phase model (pore pressure, hypoplastic stress) on rugged terrain, 40 steps:
    row bands in band threads, with or without the active region, give the bitwise same state
    (every field, the maxima) and time as one thread on the full domain."""
    reference = _mixture_run(False, 1)
    monkeypatch.setattr(warpflow.solver, "MIN_BAND_CELLS", 64)
    other = _mixture_run(active_region, threads)
    assert len(other._bands(0, other.ny, 0, other.nx)) == threads
    assert other.time == reference.time
    a, b = other.checkpoint(), reference.checkpoint()
    assert a.keys() == b.keys()
    slots = {"speed_max": np.max, "max_nu": np.max, "negative_count": np.sum}  # one slot per band
    for k in a:
        if k in slots:
            assert slots[k](a[k]) == slots[k](b[k]), k
        elif k == "negative_mass":  # summed over bands in another order
            np.testing.assert_allclose(a[k].sum(), b[k].sum(), rtol=1e-12, atol=0)
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def _count_fills(solver):
    """Count the solver's ghost-fill launches (one thread: every launch goes through _launch)."""
    launches = {"fills": 0}
    original = solver._launch

    def counted(kernel, dim, inputs):
        launches["fills"] += kernel.key.split("__")[-1].startswith("fill_ghosts")
        original(kernel, dim, inputs)

    solver._launch = counted
    return launches


@pytest.mark.parametrize("model", ["granular", "full"])
def test_interior_regions_skip_ghost_fills_and_outflow_matches(model):
    """A pile released clear of the edges on a 20 degree slope, running out through the open
    east edge: while its active region stays two cells clear of every edge the stages skip the
    ghost fills (`warpflow.solver.reaches_ghosts`); once it reaches the edge they run again, and
    the mass leaves. Every field equals the full-domain run's bitwise, which fills the ghosts at
    every stage (checked before, while and after mass crosses the edge)."""
    from warpflow.kernels.two_phase import TwoPhaseOptions
    from warpflow.two_phase_solver import TwoPhaseParameters, TwoPhaseSolver

    terrain = dem.rugged(96, 64, 2.0, amplitude=0.3, base_slope_deg=20.0, seed=2)  # regions: 16-cell steps
    g = terrain.grid
    pile = dem.paraboloid_cap(g, g.x0 + 120.0, g.y0 + 64.0, 8.0, 8.0, 2.0)  # east is downhill
    bounds = Boundaries(False, False, False, False)

    def make(active):
        if model == "granular":
            s = SinglePhaseSolver(terrain.z, g.dx, g.dy, options("granular", precision="float64"),
                                  SinglePhaseParameters(basal_friction_deg=10.0, cfl=0.2, dry_depth=1e-4,
                                                        desingularisation_depth=1e-3), bounds, active_region=active)
            s.set_state(pile)
        else:
            s = TwoPhaseSolver(terrain.z, g.dx, g.dy, TwoPhaseOptions(precision="float64", pore_pressure=True,
                                                                      hypoplasticity=True),
                               TwoPhaseParameters(basal_friction_deg=10.0, cfl=0.2, dry_depth=1e-4,
                                                  desingularisation_depth=1e-3, euler=0.00125, euler_basal=0.125,
                                                  hypoplastic_number=1.5), bounds, active_region=active)
            s.set_state(pile, 0.0, 0.0, solid_fraction=0.6, pore_pressure=0.001, stress=0.1)
        return s

    active, full = make(True), make(False)
    active.region_refresh = full.region_refresh = 1  # the region of every step is its own
    counted = _count_fills(active)
    skipped, volume0 = 0, active.volume()
    for _ in range(400):
        before = counted["fills"]
        active.step(1e30)
        full.step(1e30)
        skipped += counted["fills"] == before
        if active.volume() < 0.9 * volume0:
            break
    assert skipped > 5, "the region never stayed clear of the edges"
    assert counted["fills"] > 0, "the region never reached an edge"
    assert active.volume() < 0.9 * volume0, "no mass left through the east edge"
    a, b = active.checkpoint(), full.checkpoint()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("integrator, threads", [("rk2", 2), ("rk3", 1)])
def test_two_phase_primitives_stay_those_of_their_buffers(integrator, threads):
    """The two-phase stencils read primitives that the update and the ghost fills store with the
    state (no per-stage primitives kernel): after every step, each Runge-Kutta buffer's array
    equals the primitives computed afresh from that buffer, in every cell of the padded grid
    (regions recomputed every step, a pile running out through the open east edge, two bands or
    the three buffers of RK3); the run matches the full domain's bitwise."""
    from warpflow.kernels.two_phase import TwoPhaseOptions
    from warpflow.solver import GHOST, cell_dim
    from warpflow.two_phase_solver import TwoPhaseParameters, TwoPhaseSolver

    terrain = dem.rugged(96, 64, 2.0, amplitude=0.3, base_slope_deg=20.0, seed=2)
    g = terrain.grid
    pile = dem.paraboloid_cap(g, g.x0 + 150.0, g.y0 + 64.0, 8.0, 8.0, 2.0)

    def make(active):
        s = TwoPhaseSolver(terrain.z, g.dx, g.dy, TwoPhaseOptions(precision="float64", pore_pressure=True,
                                                                  hypoplasticity=True),
                           TwoPhaseParameters(basal_friction_deg=10.0, cfl=0.2, dry_depth=1e-4,
                                              desingularisation_depth=1e-3, euler=0.00125, euler_basal=0.125,
                                              hypoplastic_number=1.5),
                           Boundaries(False, False, False, False), integrator=integrator, threads=threads,
                           active_region=active)
        s.set_state(pile, 0.0, 0.0, solid_fraction=0.6, pore_pressure=0.001, stress=0.1)
        return s

    active, full = make(True), make(False)
    active.region_refresh = 1
    k = active.kernels
    rows, cols = active.ny + 2 * GHOST, active.nx + 2 * GHOST
    fresh = active.wp.zeros_like(active.prims[0])
    volume0 = active.volume()
    for step in range(120):
        active.step(1e30)
        full.step(1e30)
        for b, (buf, stored) in enumerate(zip(active._buffers, active.prims)):
            active.wp.launch(k.primitives, dim=cell_dim(k, rows, cols), inputs=[
                buf, active.geometry["zx"], active.geometry["zy"], active.params, fresh, 0, 0, cols])
            np.testing.assert_array_equal(stored.numpy(), fresh.numpy(), err_msg=f"step {step}, buffer {b}")
    assert active.volume() < 0.99 * volume0, "no mass left through the east edge"
    a, b = active.checkpoint(), full.checkpoint()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


class _InOrder:
    """A stand-in `BandRunner` that runs the bands of each segment one after another in
    ``order``, on the calling thread, after filling the scratch arrays (primitives, faces,
    draining factors) with NaN in the four rows either side of each shared band edge: a band
    that read there, within a segment, anything it did not write itself in that segment reads
    NaN in one of the orders, and the NaN spreads into the state (with threads it would be a race
    that rarely shows)."""

    def __init__(self, solver, order):
        self.solver, self.order = solver, order

    def _poison(self):
        from warpflow.solver import GHOST

        s = self.solver
        edges = [b0 for b0, _ in s._bands(0, s.ny, 0, s.nx)[1:]]
        # (the two-phase primitives are stored with the state by the stage before, not scratch)
        prim = list(s.primitives.values()) if hasattr(s, "primitives") else []
        for arrays, offset in ((prim + [s.theta], GHOST), ([s.faces_x, s.faces_y], 0)):
            for a in arrays:
                v = a.numpy()  # a view of the CPU array
                for edge in edges:
                    v[..., edge - 4 + offset:edge + 4 + offset, :] = 1e30

    def run(self, program):
        for segment in program:
            if len(segment) > 1:
                self._poison()
            for band in self.order:
                for command in segment[band] if band < len(segment) else ():
                    command.launch()


@pytest.mark.parametrize("order", [(0, 1), (1, 0), (2, 1, 0), (1, 0, 2)])
def test_bands_read_only_their_own_writes_within_a_segment(monkeypatch, order):
    """Each band computes the faces and draining factors of its rows plus one row beyond each
    shared edge (`halo_rows`) and fills its own ghost cells (`ghost_phases`), so a stage is one
    segment without meetings: with the bands of each segment run one after the other, in either
    order, the granular pile and the full two-phase mixture come out bitwise the same as on one
    band."""
    reference = _granular_run(False, 1)
    mixture = _mixture_run(False, 1)
    monkeypatch.setattr(warpflow.solver, "MIN_BAND_CELLS", 64)
    threads = len(order)
    s = _granular_pile(False, threads)
    s._runner = _InOrder(s, order)
    for _ in range(STEPS):
        s.step(1e30)
    assert len(s._bands(0, s.ny, 0, s.nx)) == threads
    _assert_same_flow(s, reference)

    from warpflow.two_phase_solver import TwoPhaseSolver

    steps = []
    real_init = TwoPhaseSolver.__init__

    def init_in_order(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        self._runner = _InOrder(self, order)
        steps.append(self)

    monkeypatch.setattr(TwoPhaseSolver, "__init__", init_in_order)
    other = _mixture_run(False, threads)
    assert steps and len(other._bands(0, other.ny, 0, other.nx)) == threads
    a, b = other.checkpoint(), mixture.checkpoint()
    for k in a.keys() - {"speed_max", "max_nu", "negative_count", "negative_mass"}:  # slots: one per band
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_cuda_cell_kernels_equal_cpu_row_loops(monkeypatch):
    """CUDA's build of the per-cell kernels (a thread per cell: the row loop unrolled by hand,
    `kernels.limiters.make_cell_kernel`) run here on the CPU gives bitwise the granular pile and
    the full two-phase mixture (every field) of the CPU build (a thread per row)."""
    import warpflow.kernels.single_phase as single_phase
    import warpflow.kernels.two_phase as two_phase

    row_loop = (_granular_run(False, 1), _mixture_run(False, 1))
    for module, name in ((single_phase, "build_single_phase"), (two_phase, "build_two_phase")):
        build = getattr(module, name)
        monkeypatch.setattr(module, name, lambda options, row_loop=False, fast_math=False, build=build: build(options, False))
    per_cell = (_granular_run(False, 1), _mixture_run(False, 1))
    assert all(s.kernels.row_loop for s in row_loop) and not any(s.kernels.row_loop for s in per_cell)
    _assert_same_flow(per_cell[0], row_loop[0])
    a, b = per_cell[1].checkpoint(), row_loop[1].checkpoint()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


class _Recorder:
    """A stand-in for a recorded launch: notes (segment, band) in a shared log."""

    def __init__(self, log, tag, fail=False):
        self.log, self.tag, self.fail = log, tag, fail

    def launch(self):
        if self.fail:
            raise ValueError(f"launch {self.tag} failed")
        self.log.append(self.tag)


def test_band_runner_orders_segments_and_reports_errors():
    """warpflow.bands: every band of a segment runs before any band of the next one (barrier),
    a band's launches run in order, an error in a worker band reaches the caller after the
    others finished the program, and the runner keeps working afterwards and closes."""
    import threading

    from warpflow.bands import BandRunner, segments

    log = []
    lock = threading.Lock()

    class Locked(_Recorder):
        def launch(self):
            with lock:
                super().launch()

    runner = BandRunner(2)
    program = [[[Locked(log, (s, b, n)) for n in range(2)] for b in range(3)] for s in range(4)]
    for _ in range(3):
        log.clear()
        runner.run(program)
        assert len(log) == 4 * 3 * 2
        assert [t[0] for t in log] == sorted(t[0] for t in log)  # segments in order
        for b in range(3):
            assert [t for t in log if t[1] == b] == [(s, b, n) for s in range(4) for n in range(2)]
    bad = [[[Locked(log, "a")], [Locked(log, "b")]], [[Locked(log, "c")], [_Recorder(log, "d", fail=True)]],
           [[Locked(log, "e")], [Locked(log, "f")]]]
    log.clear()
    with pytest.raises(ValueError, match="launch d failed"):
        runner.run(bad)
    assert set(log) == {"a", "b", "c", "e"}  # the failing band stops, the others finish
    log.clear()
    runner.run(program)
    assert len(log) == 24
    runner.close()
    runner.close()
    assert not any(t.is_alive() for t in runner._threads)
    with pytest.raises(RuntimeError, match="after close"):
        runner.run(program)
    # phases -> segments: a phase that follows joins the one before, one-band phases run together
    x = [segments([(["p0", "p1"], False), (["f0", "f1"], False), (["g0", "g1"], True), (["c"], False),
                   (["d"], False), (["u0", "u1"], False)])]
    assert x[0] == [[["p0"], ["p1"]], [["f0", "g0"], ["f1", "g1"]], [["c", "d"]], [["u0"], ["u1"]]]


def test_graph_regions_grow_rarely_and_always_contain_the_wet_box():
    """CUDA replays one captured graph per region (`SinglePhaseSolver._graph_region`): the region
    is kept while it contains the wet box plus halo, and otherwise grows by a quarter of the box
    (at least 32 cells) on each side, clipped to the grid and quantised. (Any region containing
    the box computes the same: test_regions_and_bands_change_nothing, the full domain being the
    largest.)"""
    terrain = dem.rugged(300, 200, 2.0, amplitude=1.0, base_slope_deg=20.0, seed=3)
    g = terrain.grid
    s = SinglePhaseSolver(terrain.z, g.dx, g.dy, options("granular", precision="float32"),
                          SinglePhaseParameters(), Boundaries())
    first = s._graph_region((100, 120, 150, 170))
    assert first == (64, 160, 112, 208)  # 20 cells grown by 32 each side, then to multiples of 16
    assert s._graph_region((90, 150, 120, 200)) == first  # still inside: the same graph
    grown = s._graph_region((50, 170, 100, 290))
    assert grown[0] <= 50 - 30 and grown[1] >= 170 + 30 and grown[2] <= 100 - 47 and grown[3] == 300
    assert all(v % 16 == 0 or v in (s.ny, s.nx) for v in grown)
    regions = {s._graph_region((100 - k, 120 + k, 150 - k, 170 + k)) for k in range(0, 100)}
    assert len(regions) <= 6  # a spreading flow: a handful of graphs, not one per chunk


def test_graph_replays_in_short_graphs_equal_stepping():
    """`SinglePhaseSolver._replay` (the CUDA path: a chunk as GRAPH_STEPS-step graph replays plus
    one graph of the remainder), run here on Warp's CPU graph capture: 7 chunks of 9 steps give
    the bitwise same state, time and step count as 63 steps launched one by one."""
    replayed, stepped = _granular_pile(), _granular_pile()
    for s in (replayed, stepped):
        s.target_arr.fill_(1e30)
    for _ in range(7):
        replayed._replay(replayed.full_region(), 9)
    for _ in range(63):
        stepped._step_launches(stepped.full_region())
    assert warpflow.solver.GRAPH_STEPS < 9 and 9 % warpflow.solver.GRAPH_STEPS  # both graph kinds were used
    assert {key[1] for key in replayed._graphs} == {warpflow.solver.GRAPH_STEPS, 9 % warpflow.solver.GRAPH_STEPS}
    assert replayed.steps == stepped.steps == 63
    _assert_same_flow(replayed, stepped)


def test_checkpoint_of_a_banded_run_restores_into_one_thread(monkeypatch):
    """A checkpoint written by a two-band run (its speed in slot SLOT_STRIDE) restored into a
    one-thread solver (whose clock reads slot 0 only): the reduction slots are folded into slot 0,
    so the next steps take the same dt and give the bitwise same state as the banded run."""
    monkeypatch.setattr(warpflow.solver, "MIN_BAND_CELLS", 64)
    banded = _granular_run(False, 2)
    saved = banded.checkpoint()
    assert saved["speed_max"][warpflow.solver.SLOT_STRIDE] > 0  # the second band's slot is in use
    single = _granular_pile()
    single.restore(saved)
    for s in (banded, single):
        for _ in range(20):
            s.step(1e30)
    _assert_same_flow(single, banded)


def test_band_runner_defers_an_interrupt_to_the_end_of_the_step():
    """Ctrl-C (SIGINT) in the middle of a step's program: every band still runs every segment
    (the threads meet at every barrier), KeyboardInterrupt arrives when `run` returns, and the
    runner works normally afterwards (no meeting left half-done)."""
    import signal

    from warpflow.bands import BandRunner

    import os

    class Interrupt(_Recorder):  # a Ctrl-C arriving while a worker band runs
        def launch(self):
            super().launch()
            os.kill(os.getpid(), signal.SIGINT)

    log = []
    runner = BandRunner(1)
    program = [[[_Recorder(log, (0, 0))], [_Recorder(log, (0, 1))]],
               [[_Recorder(log, (1, 0))], [Interrupt(log, (1, 1))]],
               [[_Recorder(log, (2, 0))], [_Recorder(log, (2, 1))]]]
    with pytest.raises(KeyboardInterrupt):
        runner.run(program)
    assert sorted(log) == [(s, b) for s in range(3) for b in range(2)]
    log.clear()
    runner.run([[[_Recorder(log, "a")], [_Recorder(log, "b")]], [[_Recorder(log, "c")], [_Recorder(log, "d")]]])
    assert sorted(log) == ["a", "b", "c", "d"]
    runner.close()


def test_fast_math_reaches_only_cuda_builds():
    """numerics.cuda_fast_math compiles the CUDA kernels with Warp's fast_math option; a CPU
    solver always builds the IEEE kernels (the option would only cost a second CPU compile)."""
    from warpflow.kernels.single_phase import build_single_phase
    from warpflow.scene import default_scene
    from warpflow.simulation import Simulation
    from warpflow.solver import cuda_fast_math

    class Cuda:
        is_cuda = True

    class Cpu:
        is_cuda = False

    assert cuda_fast_math(Cuda(), True) and not cuda_fast_math(Cuda(), False)
    assert not cuda_fast_math(Cpu(), True)
    fast = build_single_phase(options("granular"), row_loop=False, fast_math=True)
    ieee = build_single_phase(options("granular"), row_loop=False, fast_math=False)
    assert fast.update.module.options["fast_math"] and not ieee.update.module.options["fast_math"]
    sim = Simulation(default_scene().replace(**{"numerics.cuda_fast_math": True}), device="cpu")
    assert not sim.solver.kernels.update.module.options["fast_math"]


@pytest.mark.parametrize("model", ["granular", "full"])
def test_maxima_recorded_by_the_update_equal_a_separate_pass(monkeypatch, model):
    """The last stage's update records the hazard maxima of the cells it writes
    (`record_maxima`): bitwise the max depth, max speed and arrival time of the separate
    accumulate_maxima pass over the whole grid after every step, which it replaced."""
    import warpflow.two_phase_solver

    original = warpflow.solver.maxima_args

    def args(solver, last):
        if getattr(solver, "separate_pass", False):  # the update leaves the maxima alone
            return [solver.time_arr, solver.arrival_depth, solver.max_depth, solver.max_speed, solver.arrival_time, 0]
        return original(solver, last)

    monkeypatch.setattr(warpflow.solver, "maxima_args", args)
    monkeypatch.setattr(warpflow.two_phase_solver, "maxima_args", args)
    if model == "granular":
        fused, separate = _granular_pile(True), _granular_pile(True)
        for s in (fused, separate):
            s.track_maxima(0.05)
    else:
        fused, separate = (_mixture_run(True, 1, steps=0) for _ in range(2))
    separate.separate_pass = True
    for _ in range(40):
        fused.step(1e30)
        separate.step(1e30)
        separate._accumulate()
    a, b = fused.maxima(), separate.maxima()
    assert (a["max_depth"] > 0).sum() > 50 and np.isfinite(a["arrival_time"]).sum() > 20
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_side_phases_fork_from_and_join_the_main_stream():
    """`run_phase` on CUDA (stand-in streams): a side phase waits for everything on the main
    stream, launches on the side stream, and the next join phase waits for it before its own
    launches; with the side stream off (the default) every phase launches on the main stream in
    order."""
    from types import SimpleNamespace

    from warpflow.solver import run_phase

    log = []

    class Stream:
        def __init__(self, name):
            self.name = name

        def wait_stream(self, other):
            log.append(f"{self.name} waits {other.name}")

    main = Stream("main")
    wp = SimpleNamespace(get_stream=lambda device: main, Stream=lambda device: Stream("side"))

    def make(side_stream):
        solver = SimpleNamespace(device=SimpleNamespace(is_cuda=True, is_cpu=False), wp=wp, side_stream=side_stream,
                                 _side_stream=None, _side_pending=False, _program=None)
        solver._launch = lambda kernel, dim, inputs, stream=None: log.append(
            f"{kernel} on {'main' if stream is None else stream.name}")
        return solver

    for side_stream, expected in (
            (True, ["side waits main", "clock on side", "primitives on main", "side waits main", "face_y on side",
                    "face_x on main", "main waits side", "drain on main", "update on main"]),
            (False, ["clock on main", "primitives on main", "face_y on main", "face_x on main", "drain on main",
                     "update on main"])):
        log.clear()
        solver = make(side_stream)
        run_phase(solver, [("clock", 1, [])], side=True)
        run_phase(solver, [("primitives", 1, [])])
        run_phase(solver, [("face_y", 1, [])], follows=True, side=True)
        run_phase(solver, [("face_x", 1, [])], follows=True)
        run_phase(solver, [("drain", 1, [])], follows=True, join=True)
        run_phase(solver, [("update", 1, [])], follows=True)
        assert log == expected
        assert not solver._side_pending


def test_track_maxima_drops_captured_steps():
    """CUDA graphs hold their launches' arguments, so steps captured before `track_maxima` would
    record no maxima, or into the arrays of an earlier call: it drops them (here a stand-in in
    the cache of a CPU solver)."""
    s = _granular_pile()
    s._graphs[((0, 1, 0, 1), 4)] = object()
    s.track_maxima(0.01)
    assert not s._graphs
