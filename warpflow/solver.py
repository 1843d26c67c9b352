"""Host side of the single-phase solver: terrain arrays on the device, state buffers, RK steps.

The solver owns Warp arrays only; it knows nothing about scenes, files or schedules (that is
`warpflow.simulation`). Time and the step size live in one-element device arrays, so a step
needs no host round trip and can be captured in a CUDA graph.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from .dem.metrics import pad_bed, terrain_metrics

MAX_BANDS = 16  # bands of rows, each launched from its own CPU thread (warpflow.bands)
#: Slots of a band's reductions (speed, negative-depth events) lie this many elements apart: one
#: 64-byte cache line each. Adjacent slots shared a line that both cores wrote for every cell (the
#: update's atomic_max of the speed), which cost 35 % of Frank Slide's two-thread step.
SLOT_STRIDE = 16
GRAPH_STEPS = 4  # steps per captured CUDA graph (SinglePhaseSolver._replay)
REDUCTION_SLOTS = MAX_BANDS * SLOT_STRIDE  # length of the reduction arrays (fixed: checkpoints fit any thread count)
MIN_BAND_CELLS = 1 << 12  # below this many cells per band, threads cost more than they save
GHOST = 2  # must equal kernels.single_phase.GHOST (checked at construction)

# SSP Runge-Kutta stages as (base_weight, stage_weight): U_out = a U^n + b (U_in + dt L(U_in))
RK_STAGES = {
    "rk2": ((0.0, 1.0), (0.5, 0.5)),
    "rk3": ((0.0, 1.0), (0.75, 0.25), (1.0 / 3.0, 2.0 / 3.0)),
}


@dataclass(frozen=True)
class Boundaries:
    """True where a side is a reflective wall, False where it is open (zero-gradient)."""

    west: bool = False
    east: bool = False
    south: bool = False
    north: bool = False


@dataclass(frozen=True)
class SinglePhaseParameters:
    gravity: float = 9.81
    basal_friction_deg: float = 30.0
    internal_friction_deg: float = 35.0
    earth_pressure: float = 1.0  # hydrostatic K (fluid: 1)
    dry_depth: float = 1e-4
    desingularisation_depth: float = 1e-3
    manning_n: float = 0.0
    navier_k: float = 0.0
    cfl: float = 0.1
    max_dt: float = 0.0
    curvature_cap: float = 2.0


def _sorted_sum(*arrays: np.ndarray) -> np.ndarray:
    """Element-wise sum in ascending order: independent of the order of the arguments."""
    return np.sort(np.stack(arrays), axis=0).sum(axis=0)


def pad_bed_for(z: np.ndarray, width: int, boundaries: "Boundaries") -> np.ndarray:
    """The bed padded by ``width`` ghost layers: linearly extrapolated at open sides, mirrored
    (even reflection about the wall face) at walls, so a wall ghost is the interior's image
    and a lake at rest against a wall on a slope stays at rest."""
    zp = pad_bed(z, width)
    w = width
    ny, nx = z.shape
    if boundaries.west:
        zp[:, :w] = zp[:, 2 * w - 1:w - 1:-1]
    if boundaries.east:
        zp[:, w + nx:] = zp[:, w + nx - 1:nx - 1:-1]
    if boundaries.south:
        zp[:w, :] = zp[2 * w - 1:w - 1:-1, :]
    if boundaries.north:
        zp[w + ny:, :] = zp[w + ny - 1:ny - 1:-1, :]
    return zp


def bed_geometry(z: np.ndarray, dx: float, dy: float, boundaries: "Boundaries | None" = None) -> dict[str, np.ndarray]:
    """Padded terrain arrays the kernels read (float64, shape (ny + 4, nx + 4)).

    ``zx, zy, zxx, zxy, zyy`` are the metrics of MODEL §3.4 on the linearly extrapolated bed
    (mirrored into wall ghosts).
    The bed inside a cell is the bilinear interpolant of the DEM nodes (Kurganov & Petrova
    2007): a corner bed is the mean of its four nodes, a face bed the mean of the face's two
    corners, and the cell bed ``zc`` the mean of its four corners, so that the two face beds of
    either direction average to ``zc`` (the positivity correction needs this). The arrays
    ``d_west ... d_north`` are face bed minus ``zc``: offsets rather than elevations keep
    float32 exact for thin layers on kilometre-high terrain. ``zc`` itself is returned for
    building lakes at rest.
    """
    zp = pad_bed_for(np.asarray(z, dtype=np.float64), GHOST + 1, boundaries or Boundaries())
    # means of four values are summed in sorted order, so a mirrored or transposed DEM gives
    # bitwise the mirrored or transposed bed (the scheme's switches then decide identically)
    corner = 0.25 * _sorted_sum(zp[:-1, :-1], zp[1:, :-1], zp[:-1, 1:], zp[1:, 1:])  # (j-1/2, i-1/2)
    sw, se = corner[:-1, :-1], corner[:-1, 1:]
    nw, ne = corner[1:, :-1], corner[1:, 1:]
    east = 0.5 * (se + ne)
    west = 0.5 * (sw + nw)
    north = 0.5 * (nw + ne)
    south = 0.5 * (sw + se)
    zc = 0.25 * _sorted_sum(sw, se, nw, ne)
    # metrics of the true (extrapolated) terrain inside; wall ghosts get the mirror image, so a
    # ghost's metric equals its mirror cell's and the wall cells keep the terrain's slope
    m = terrain_metrics(pad_bed(np.asarray(z, dtype=np.float64), GHOST), dx, dy)
    metric = {"zx": m.zx.copy(), "zy": m.zy.copy(), "zxx": m.zxx.copy(), "zxy": m.zxy.copy(),
              "zyy": m.zyy.copy()}
    b = boundaries or Boundaries()
    G, ny, nx = GHOST, z.shape[0], z.shape[1]
    for name, a in metric.items():
        x_odd = -1.0 if name in ("zx", "zxy") else 1.0  # odd in x under a mirror x -> -x
        y_odd = -1.0 if name in ("zy", "zxy") else 1.0
        if b.west:
            a[:, :G] = x_odd * a[:, 2 * G - 1:G - 1:-1]
        if b.east:
            a[:, G + nx:] = x_odd * a[:, G + nx - 1:nx - 1:-1]
        if b.south:
            a[:G, :] = y_odd * a[2 * G - 1:G - 1:-1, :]
        if b.north:
            a[G + ny:, :] = y_odd * a[G + ny - 1:ny - 1:-1, :]
    jacobian = np.sqrt(1.0 + (metric["zx"] ** 2 + metric["zy"] ** 2))
    return {
        **metric,
        "d_west": west - zc, "d_east": east - zc, "d_south": south - zc, "d_north": north - zc,
        "zc": zc, "c": 1.0 / jacobian, "jacobian": jacobian,
    }


def kernel_params(kernels, options, parameters: SinglePhaseParameters, dx: float, dy: float,
                  boundaries: Boundaries):
    """The kernels' Params struct of one grid (one batch member) from the physical parameters."""
    import warp as wp

    from .kernels.single_phase import earth_pressure_coefficients

    k_act, k_pass = earth_pressure_coefficients(parameters.internal_friction_deg,
                                                parameters.basal_friction_deg) \
        if options.earth_pressure == "savage_hutter" else (1.0, 1.0)
    k_hydro = parameters.earth_pressure
    p = kernels.Params()
    r = kernels.real
    p.inv_dx = r(1.0 / dx)
    p.inv_dy = r(1.0 / dy)
    p.gravity = r(parameters.gravity)
    p.earth_pressure = r(k_hydro)
    p.k_active = r(k_act)
    p.k_passive = r(k_pass)
    p.k_speed = r(max(k_act, k_pass) if options.earth_pressure == "savage_hutter" else k_hydro)
    p.tan_basal = r(math.tan(math.radians(parameters.basal_friction_deg)))
    p.dry_depth = r(parameters.dry_depth)
    p.desing_depth = r(parameters.desingularisation_depth)
    p.desing_depth4 = r(parameters.desingularisation_depth ** 4)
    p.manning_g_n2 = r(parameters.gravity * parameters.manning_n ** 2)
    p.navier_k = r(parameters.navier_k)
    p.curvature_cap = r(parameters.curvature_cap)
    p.open_sides = wp.types.vector(length=4, dtype=wp.int32)(
        *(0 if wall else 1 for wall in (boundaries.west, boundaries.east, boundaries.south, boundaries.north)))
    return p


def init_cell_arrays(solver, shape) -> None:
    """The per-cell arrays the single-phase kernels read besides the state (shared by
    SinglePhaseSolver and BatchedSinglePhaseSolver, ``shape`` the padded state shape): the cell
    metric c, J, A_nn along x and y, computed once from ``geometry`` zx, zy; and per stage the
    desingularised velocities and Riemann invariants (``primitives``)."""
    wp, g = solver.wp, solver.geometry
    for name in ("c", "jac", "ann_x", "ann_y"):
        g[name] = wp.zeros(shape, dtype=solver.real, device=solver.device)
    wp.launch(solver.kernels.cell_metrics, dim=shape, inputs=[g["zx"], g["zy"]],
              outputs=[g["c"], g["jac"], g["ann_x"], g["ann_y"]], device=solver.device)
    solver.primitives = {name: wp.zeros(shape, dtype=solver.real, device=solver.device) for name in ("vx", "vy", "r")}


def reset_work_arrays(solver) -> None:
    """Put every array a step reads besides the state (buffer 0) and its static flags back as a
    new solver has them: the other Runge-Kutta buffers and their flags zero, the faces and the
    per-stage primitives zero, the draining factors one (the two-phase solver's primitives are
    recomputed from every buffer afterwards, `_refresh_primitives`). `set_state` and `restore`
    call it, so a solver rewound in place continues exactly as a new one given the same state.
    Without it, the cells just outside the active region (which its stencils read) kept what
    later steps had left in the other buffers, and a full-model run rewound to step 40 after
    step 440 moved mass at its front differently from a fresh solver (up to 1e-4 in a step)."""
    for buf in solver._buffers[1:]:
        for arr in (buf.values() if isinstance(buf, dict) else (buf,)):
            arr.zero_()
    for arr in solver._static[1:]:
        arr.zero_()
    solver.faces_x.zero_()
    solver.faces_y.zero_()
    solver.theta.fill_(1.0)
    prim = getattr(solver, "primitives", None)
    for arr in (prim.values() if isinstance(prim, dict) else ()):
        arr.zero_()


def used_slots(solver) -> int:
    """How many reduction slots the clock scans: band k writes slot k SLOT_STRIDE."""
    return (solver.threads - 1) * SLOT_STRIDE + 1  # threads <= MAX_BANDS (init_launch_settings)


#: how a reduction array's slots combine (the others are per-element arrays, restored as saved)
SLOT_REDUCTIONS = {"speed_max": np.max, "max_nu": np.max, "negative_count": np.sum, "negative_mass": np.sum}


def restored_slots(name: str, saved, length: int) -> np.ndarray:
    """A checkpointed array for a solver array of ``length`` elements. A reduction array is
    folded into slot 0 (its max or sum), which the clock and the event counts read the same
    whatever thread count or slot layout wrote it (exact for the speeds and counts; a saved
    sum over several bands is re-associated)."""
    saved = np.asarray(saved)
    if name in SLOT_REDUCTIONS:
        folded = np.zeros(length, dtype=saved.dtype)
        folded[0] = SLOT_REDUCTIONS[name](saved)
        return folded
    return saved


def _argument_key(value):
    """What identifies a launch argument: the object itself for arrays and structs (the solver
    keeps them for its lifetime), the value for numbers."""
    if isinstance(value, (bool, int, float, np.generic)):
        return (type(value), value)
    if hasattr(value, "value") and not hasattr(value, "ptr"):
        # a Warp scalar (wp.float32(0.5)): made afresh at each call, identified by its value
        return (type(value), value.value)
    return id(value)


#: Recorded CPU launches kept per solver (launch sets of the regions in use; oldest dropped first).
MAX_RECORDED_LAUNCHES = 512


def recorded(solver, kernel, dim, inputs):
    """The recorded CPU launch (`warp.Launch`) of ``kernel`` over ``dim`` with ``inputs``:
    recorded once per distinct (kernel, dimensions, arguments) and kept, since a step repeats the
    same launches with the same arrays until the active region changes; replaying one skips
    Warp's argument packing (about 50-70 us of Python per launch, more than a small kernel's work)."""
    key = (kernel, dim if isinstance(dim, int) else tuple(dim), tuple(_argument_key(x) for x in inputs))
    commands = solver._commands
    command = commands.get(key)
    if command is None:
        command = solver.wp.launch(kernel, dim=dim, inputs=inputs, device=solver.device, record_cmd=True)
        if len(commands) >= MAX_RECORDED_LAUNCHES:
            commands.pop(next(iter(commands)))
        commands[key] = (command, inputs)  # the inputs keep the ids of the key alive
        return command
    return command[0]


def launch(solver, kernel, dim, inputs, stream=None) -> None:
    """``wp.launch`` on the solver's device (CUDA: on ``stream``, default the device's current
    one); on the CPU a `recorded` launch, replayed, or while a step is being assembled for the
    band threads (`run_step`) a one-band phase of it."""
    if not solver.device.is_cpu:
        solver.wp.launch(kernel, dim=dim, inputs=inputs, device=solver.device, block_dim=solver.block_dim,
                         stream=stream)
        return
    command = recorded(solver, kernel, dim, inputs)
    if solver._program is not None:
        solver._program.append(([command], False))
    else:
        command.launch()


def cell_dim(kernels, rows: int, cols: int) -> tuple[int, int]:
    """Launch dimensions of a per-cell kernel over rows x cols: a thread per cell, or a thread
    per row where the kernels loop over the columns (``kernels.row_loop``, the CPU builds)."""
    return (rows, 1) if kernels.row_loop else (rows, cols)


def run_phase(solver, launches, follows: bool = False, side: bool = False, join: bool = False) -> None:
    """Independent launches (one per band of rows) of one phase of a step. On the CPU with band
    threads, while `run_step` assembles the step, the phase joins its program (``follows``: it
    reads nothing the phase before it wrote in other bands, so no barrier is needed in between);
    otherwise the launches run in order.

    On CUDA a ``side`` phase runs on the solver's side stream after everything launched so far,
    alongside the phases after it, until a ``join`` phase, which waits for it first (in a captured
    graph: parallel branches; results are the same, the phases in between touch nothing it does).
    On the CPU both flags change nothing."""
    stream = None
    if solver.device.is_cpu:
        if solver._program is not None:
            solver._program.append(([None if x is None else recorded(solver, *x) for x in launches], follows))
            return
    elif solver.side_stream and (side or join):
        wp = solver.wp
        main = wp.get_stream(solver.device)
        if join and solver._side_pending:
            main.wait_stream(solver._side_stream)
            solver._side_pending = False
        if side:
            if solver._side_stream is None:
                solver._side_stream = wp.Stream(solver.device)
            stream = solver._side_stream
            stream.wait_stream(main)
            solver._side_pending = True
    for x in launches:
        if x is not None:  # a band with nothing to do in this phase
            if stream is None:
                solver._launch(*x)  # the solver's hook (scripts/bench_breakdown.py times each launch there)
            else:
                solver._launch(*x, stream=stream)


def halo_rows(bands, r0: int, r1: int) -> list[tuple[int, int]]:
    """Per band (b0, b1) of the region's rows r0..r1: the rows [e0, e1) whose draining factors
    and faces the band computes itself, one row beyond each edge it shares with another band
    (from primitives two rows further out). The update of a band then reads only what its own
    thread wrote this stage, so a stage needs one meeting of the threads instead of four; the
    rows at a shared edge are computed by both bands, from the same inputs by the same code:
    the same values (about 2 % more face work at two bands on Frank Slide)."""
    return [(b0 - (b0 > r0), b1 + (b1 < r1)) for b0, b1 in bands]


def ghost_phases(solver, bands, x_launch, y_launch) -> None:
    """The ghost-cell fills of a stage as phases: ``x_launch(row0, rows)`` gives the west/east
    launch over padded rows row0.., ``y_launch(k0, layers)`` the south/north one over ghost
    layers k0.. (0..G-1 south, G..2G-1 north). With several bands each band fills the ghost
    columns of its own rows (band 0 and the last also the rows beyond the region), then band 0
    the south rows and the last band the north rows: what they read is what their own update and
    west/east fill wrote (``follows``, no meeting)."""
    rows = solver.ny + 2 * GHOST
    if bands is None or len(bands) == 1:
        solver._phase([x_launch(0, rows)], follows=bands is not None)
        solver._phase([y_launch(0, 2 * GHOST)], follows=bands is not None)
        return
    n = len(bands)
    edges = [0] + [b0 + GHOST for b0, _ in bands[1:]] + [rows]
    solver._phase([x_launch(lo, hi - lo) for lo, hi in zip(edges[:-1], edges[1:])], follows=True)
    solver._phase([y_launch(0, GHOST)] + [None] * (n - 2) + [y_launch(GHOST, GHOST)], follows=True)


def cuda_fast_math(device, requested: bool | None) -> bool:
    """Whether a solver on ``device`` compiles its kernels with CUDA fast math: ``requested``
    (None: `kernels.limiters.CUDA_FAST_MATH`) on a CUDA device, never on the CPU."""
    from .kernels.limiters import CUDA_FAST_MATH

    return bool(device.is_cuda and (CUDA_FAST_MATH if requested is None else requested))


def maxima_args(solver, last: bool) -> list:
    """The hazard-maxima arguments of an update launch: the last stage of a step records the
    maxima of the cells it writes where they are tracked (`track_maxima`); otherwise stand-ins
    that the kernel does not touch."""
    if solver.max_depth is None:
        stub = getattr(solver, "_maxima_stub", None)
        if stub is None:
            wp = solver.wp
            stub = solver._maxima_stub = [
                solver.time_arr, solver.real(0.0), wp.zeros((1, 1), dtype=solver.real, device=solver.device),
                wp.zeros((1, 1), dtype=solver.real, device=solver.device),
                wp.zeros((1, 1), dtype=wp.float64, device=solver.device), 0]
        return stub
    return [solver.time_arr, solver.arrival_depth, solver.max_depth, solver.max_speed, solver.arrival_time,
            int(bool(last))]


def reaches_ghosts(solver, region) -> bool:
    """Whether the stages of a step on ``region`` (r0, r1, c0, c1) need their ghost fills: the
    region updates a cell that ghost cells copy (within GHOST cells of an edge), or its stencils
    (two cells beyond it) read ghost cells. A region clear of both changes no cell a ghost copies
    and reads no ghost, so every ghost stays as its last fill left it, which is what a fill would
    write again: skipping the fills changes nothing (4 of the 16 launches of a step)."""
    r0, r1, c0, c1 = region
    return min(r0, c0) < GHOST or r1 > solver.ny - GHOST or c1 > solver.nx - GHOST


def run_step(solver, region) -> None:
    """One step of ``solver`` (its ``_step_launches``) on the CPU: with band threads, its phases
    are assembled into a program and run by the `BandRunner` with a barrier between dependent
    phases. The program of a region is kept and run again (assembling it is about 160 us of
    Python, 3-5 % of a Frank Slide step): every launch argument is an array or struct the solver
    keeps, or a number fixed by its frozen parameters; the key holds what may be replaced (the
    hazard-maxima arrays, the parameters)."""
    runner = solver._runner
    if runner is None:
        solver._step_launches(region)
        return
    from .bands import segments

    key = None
    if solver._program_cache is not None:
        key = (region, id(solver.max_depth), solver.parameters)  # frozen: hashed by value
        program = solver._program_cache.get(key)
        if program is not None:
            runner.run(program)
            return
    solver._program = phases = []
    try:
        solver._step_launches(region)
    finally:
        solver._program = None
    program = segments(phases)
    if key is not None:
        if len(solver._program_cache) >= 16:
            solver._program_cache.pop(next(iter(solver._program_cache)))
        solver._program_cache[key] = program
    runner.run(program)


def init_launch_settings(solver, threads: int, active_region: bool) -> None:
    """How a solver launches (shared by SinglePhaseSolver, TwoPhaseSolver and BatchedSolver):
    CPU band threads for row bands (Warp releases the GIL during a CPU launch; warpflow.bands),
    the active region and how often it is recomputed, and the CUDA graphs of replayed steps."""
    solver.threads = min(MAX_BANDS, max(1, int(threads))) if solver.device.is_cpu else 1
    solver._runner = None
    # CUDA: side phases on a second stream (`run_phase`) with WARPFLOW_CUDA_SIDE_STREAM=1, else in
    # order on one stream (results do not depend on it). Off by default: not yet run on a GPU
    solver.side_stream = os.environ.get("WARPFLOW_CUDA_SIDE_STREAM", "0") == "1"
    solver._side_stream = None  # the side stream, made when first used
    solver._side_pending = False  # side work launched and not yet joined
    solver._program = None  # the phases of the step being assembled (run_step)
    solver._program_cache = {}  # assembled programs by region (run_step); None: assemble every step
    if solver.threads > 1:
        import weakref

        from .bands import BandRunner

        solver._runner = BandRunner(solver.threads - 1)
        weakref.finalize(solver, solver._runner.close)
    # CUDA threads per block of the step's kernels (Warp's default 256); WARPFLOW_CUDA_BLOCK_DIM
    # overrides it for scripts/bench_kernels.py sweeps (results do not depend on it)
    solver.block_dim = int(os.environ.get("WARPFLOW_CUDA_BLOCK_DIM", "256"))
    solver.active_region = bool(active_region)
    solver.region_refresh = 8 if solver.device.is_cpu else 32
    solver.use_graphs = True
    solver._graphs = {}
    solver._graph_region_now = None  # the region of the graphs being replayed (_graph_region)
    solver.region_cell_chunks = 0  # sum over chunks of region cells x chunk steps (bench_scenes: mean region size)
    solver._commands = {}  # recorded CPU launches (`recorded`)


class SinglePhaseSolver:
    """Dry granular or fluid model on one grid; see kernels/single_phase.py for the scheme."""

    FIELDS = ("q", "mx", "my")

    def __init__(self, z, dx, dy, options, parameters: SinglePhaseParameters,
                 boundaries: Boundaries = Boundaries(), integrator: str = "rk2", device: str = "cpu",
                 threads: int = 1, active_region: bool = False, fast_math: bool | None = None):
        from ._warp import init_warp
        from .kernels.single_phase import FACE_COMPONENTS
        from .kernels.single_phase import GHOST as KG
        from .kernels.single_phase import build_single_phase

        assert KG == GHOST
        wp = init_warp()
        if integrator not in RK_STAGES:
            raise ValueError(f"integrator {integrator!r} is not one of {', '.join(RK_STAGES)}")
        self.wp = wp
        self.options = options
        self.parameters = parameters
        self.boundaries = boundaries
        self.integrator = integrator
        self.device = wp.get_device(device)
        self.kernels = build_single_phase(options, row_loop=self.device.is_cpu,
                                          fast_math=cuda_fast_math(self.device, fast_math))
        self.real = self.kernels.real
        self.np_real = np.float64 if options.precision == "float64" else np.float32
        z = np.asarray(z, dtype=np.float64)
        self.ny, self.nx = z.shape
        self.dx, self.dy = float(dx), float(dy)

        geometry = bed_geometry(z, self.dx, self.dy, boundaries)
        self.zc = geometry["zc"][GHOST:-GHOST, GHOST:-GHOST]
        self.c = geometry["c"][GHOST:-GHOST, GHOST:-GHOST]
        self.jacobian = geometry["jacobian"][GHOST:-GHOST, GHOST:-GHOST]
        names = ("zx", "zy", "zxx", "zxy", "zyy", "d_west", "d_east", "d_south", "d_north")
        self.geometry = {k: wp.array(geometry[k].astype(self.np_real), dtype=self.real, device=self.device)
                         for k in names}

        shape = (self.ny + 2 * GHOST, self.nx + 2 * GHOST)
        nbuf = 3 if integrator == "rk3" else 2
        self._buffers = [
            {f: wp.zeros(shape, dtype=self.real, device=self.device) for f in self.FIELDS}
            for _ in range(nbuf)
        ]
        self._static = [wp.zeros(shape, dtype=wp.int32, device=self.device) for _ in range(nbuf)]
        init_cell_arrays(self, shape)
        self.faces_x = wp.zeros((FACE_COMPONENTS, self.ny, self.nx + 1), dtype=self.real, device=self.device)
        self.faces_y = wp.zeros((FACE_COMPONENTS, self.ny + 1, self.nx), dtype=self.real, device=self.device)
        self.theta = wp.ones(shape, dtype=self.real, device=self.device)
        self.time_arr = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.dt_arr = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.target_arr = wp.zeros(1, dtype=wp.float64, device=self.device)
        self.speed_max = wp.zeros(REDUCTION_SLOTS, dtype=self.real, device=self.device)
        self.negative_count = wp.zeros(REDUCTION_SLOTS, dtype=wp.int32, device=self.device)
        self.negative_mass = wp.zeros(REDUCTION_SLOTS, dtype=wp.float64, device=self.device)
        self.step_count = wp.zeros(1, dtype=wp.int64, device=self.device)
        self.max_depth = None
        init_launch_settings(self, threads, active_region)
        self._bounds = wp.zeros(4, dtype=wp.int32, device=self.device)
        if self.device.is_cuda:  # graph capture needs every module loaded beforehand
            from .kernels import clock

            wp.load_module(clock, device=self.device)
            wp.load_module(self.kernels.update.module, device=self.device)

        self.params = kernel_params(self.kernels, options, parameters, self.dx, self.dy, boundaries)

    # ------------------------------------------------------------------ state in / out

    @property
    def state(self):
        return self._buffers[0]

    def set_state(self, depth, velocity_x=None, velocity_y=None):
        """Set the state from normal depth h [m] and horizontal velocity components [m/s]."""
        wp = self.wp
        h = np.asarray(depth, dtype=np.float64)
        if h.shape != (self.ny, self.nx):
            raise ValueError(f"depth has shape {h.shape}; the grid is {(self.ny, self.nx)}")
        if not np.all(np.isfinite(h)) or np.any(h < 0):
            raise ValueError("depth must be finite and >= 0 everywhere")
        vx = np.zeros_like(h) if velocity_x is None else np.broadcast_to(velocity_x, h.shape)
        vy = np.zeros_like(h) if velocity_y is None else np.broadcast_to(velocity_y, h.shape)
        reset_work_arrays(self)
        q = self.jacobian * h
        values = {"q": q, "mx": q * vx, "my": q * vy}
        shape = (self.ny + 2 * GHOST, self.nx + 2 * GHOST)
        for f, v in values.items():
            padded = np.zeros(shape, dtype=self.np_real)
            padded[GHOST:-GHOST, GHOST:-GHOST] = v
            self.state[f].assign(wp.array(padded, dtype=self.real, device=self.device))
        static = np.zeros(shape, dtype=np.int32)
        static[GHOST:-GHOST, GHOST:-GHOST] = ((values["mx"] == 0) & (values["my"] == 0)).astype(np.int32)
        self._static[0].assign(wp.array(static, dtype=wp.int32, device=self.device))
        self._fill_ghosts(0)
        self._initial_speed()

    def lake_at_rest(self, level: float) -> np.ndarray:
        """Depths of the scheme's exact discrete lake at rest, zc + c h = level (MODEL §9 f. 6)."""
        return np.maximum(0.0, (level - self.zc) / self.c)

    def interior(self, name: str) -> np.ndarray:
        return self.state[name].numpy()[GHOST:-GHOST, GHOST:-GHOST].astype(np.float64)

    def depth(self) -> np.ndarray:
        return self.interior("q") / self.jacobian

    def velocity(self):
        """Horizontal velocity components (plain ratio, zero where dry)."""
        q = self.interior("q")
        with np.errstate(divide="ignore", invalid="ignore"):
            vx = np.where(q > 0, self.interior("mx") / q, 0.0)
            vy = np.where(q > 0, self.interior("my") / q, 0.0)
        return vx, vy

    def volume(self) -> float:
        """Volume = sum of J h dX dY (normal depth times bed surface area) [m^3]."""
        return float(self.interior("q").sum() * self.dx * self.dy)

    @property
    def time(self) -> float:
        return float(self.time_arr.numpy()[0])

    @time.setter
    def time(self, value: float):
        self.time_arr.fill_(float(value))

    @property
    def last_dt(self) -> float:
        return float(self.dt_arr.numpy()[0])

    def negative_depth_events(self) -> tuple[int, float]:
        return int(self.negative_count.numpy().sum()), float(self.negative_mass.numpy().sum())

    # ------------------------------------------------------------------ checkpoints

    def checkpoint(self) -> dict[str, np.ndarray]:
        """Everything the next step depends on, as host arrays (raw, padded, solver precision):
        restoring it gives a bitwise-identical continuation on the same device and precision."""
        d = {f"state_{f}": self.state[f].numpy().copy() for f in self.FIELDS}
        d["static"] = self._static[0].numpy().copy()
        for name in ("time_arr", "dt_arr", "speed_max", "step_count", "negative_count", "negative_mass"):
            d[name] = getattr(self, name).numpy().copy()
        if self.max_depth is not None:
            for name in ("max_depth", "max_speed", "arrival_time"):
                d[name] = getattr(self, name).numpy().copy()
        return d

    def restore(self, d: dict[str, np.ndarray]):
        """Inverse of `checkpoint` (into a new solver or this one: the continuation is the same)."""
        wp = self.wp
        reset_work_arrays(self)
        for f in self.FIELDS:
            self.state[f].assign(wp.array(np.asarray(d[f"state_{f}"]), dtype=self.real, device=self.device))
        self._static[0].assign(wp.array(np.asarray(d["static"]), dtype=wp.int32, device=self.device))
        for name in ("time_arr", "dt_arr", "speed_max", "step_count", "negative_count", "negative_mass"):
            arr = getattr(self, name)
            arr.assign(wp.array(restored_slots(name, d[name], arr.shape[0]), dtype=arr.dtype, device=self.device))
        if "max_depth" in d:
            if self.max_depth is None:
                self.track_maxima(float(self.arrival_depth) if hasattr(self, "arrival_depth") else 0.0)
            for name in ("max_depth", "max_speed", "arrival_time"):
                arr = getattr(self, name)
                arr.assign(wp.array(np.asarray(d[name]), dtype=arr.dtype, device=self.device))

    # ------------------------------------------------------------------ hazard maxima

    def track_maxima(self, arrival_depth: float):
        """Start accumulating max depth, max speed and arrival time on the device."""
        wp = self.wp
        shape = (self.ny, self.nx)
        self.max_depth = wp.zeros(shape, dtype=self.real, device=self.device)
        self.max_speed = wp.zeros(shape, dtype=self.real, device=self.device)
        self.arrival_time = wp.full(shape, -1.0, dtype=wp.float64, device=self.device)
        self._graphs.clear()  # captured CUDA steps hold the launch arguments: the old maxima arrays or none
        self.arrival_depth = self.real(arrival_depth)
        self._accumulate()

    def _accumulate(self):
        s = self.state
        self.wp.launch(self.kernels.accumulate_maxima, dim=cell_dim(self.kernels, self.ny, self.nx), inputs=[
            s["q"], s["mx"], s["my"], self.geometry["zx"], self.geometry["zy"], self.params,
            self.time_arr, self.arrival_depth, self.max_depth, self.max_speed, self.arrival_time, 0, 0, self.nx],
            device=self.device)

    def maxima(self) -> dict[str, np.ndarray]:
        """max_depth [m], max_speed [m/s], arrival_time [s] (NaN where never reached)."""
        arrival = self.arrival_time.numpy().astype(np.float64)
        return {
            "max_depth": self.max_depth.numpy().astype(np.float64),
            "max_speed": self.max_speed.numpy().astype(np.float64),
            "arrival_time": np.where(arrival < 0, np.nan, arrival),
        }

    # ------------------------------------------------------------------ stepping

    def _fill_ghosts(self, b: int, bands=None):
        """Ghost cells of buffer ``b``: at once, or as the last phases of a stage over ``bands``
        (`ghost_phases`)."""
        buf = self._buffers[b]
        bd = self.boundaries
        fields = [buf["q"], buf["mx"], buf["my"], self._static[b], self.geometry["zx"], self.geometry["zy"]]
        ghost_phases(self, bands,
                     lambda row0, rows: (self.kernels.fill_ghosts_x, (rows, 2 * GHOST),
                                         fields + [self.nx, int(bd.west), int(bd.east), row0]),
                     lambda k0, layers: (self.kernels.fill_ghosts_y, (layers, self.nx + 2 * GHOST),
                                         fields + [self.ny, int(bd.south), int(bd.north), k0]))

    def _initial_speed(self):
        wp = self.wp
        self.speed_max.zero_()
        s = self.state
        wp.launch(self.kernels.initial_speed, dim=(self.ny, self.nx),
                  inputs=[s["q"], s["mx"], s["my"], self.geometry["zx"], self.geometry["zy"],
                          self.params, self.speed_max], device=self.device)

    # ------------------------------------------------------------------ regions

    def full_region(self):
        return (0, self.ny, 0, self.nx)

    def wet_region(self, halo: int):
        """Bounding box (r0, r1, c0, c1) of cells with any mass, grown by ``halo`` cells
        (clipped to the grid), or None when the domain is empty."""
        if self.device.is_cuda:  # reduce on the device, copy 4 integers
            big = np.iinfo(np.int32).max
            self._bounds.assign(np.array([big, -1, big, -1], dtype=np.int32))
            self.wp.launch(self.kernels.wet_bounds, dim=(self.ny, self.nx), inputs=[self.state["q"], self._bounds],
                           device=self.device)
            rmin, rmax, cmin, cmax = (int(v) for v in self._bounds.numpy())
            if rmax < 0:
                return None
        else:
            q = self.state["q"].numpy()[GHOST:-GHOST, GHOST:-GHOST]
            rows = np.flatnonzero(q.any(axis=1))
            if rows.size == 0:
                return None
            cols = np.flatnonzero(q.any(axis=0))
            rmin, rmax, cmin, cmax = rows[0], rows[-1], cols[0], cols[-1]
        return (max(0, rmin - halo), min(self.ny, rmax + 1 + halo),
                max(0, cmin - halo), min(self.nx, cmax + 1 + halo))

    def _launch(self, kernel, dim, inputs, stream=None):
        launch(self, kernel, dim, inputs, stream)

    def _bands(self, r0: int, r1: int, c0: int, c1: int):
        """Row bands of the region for the CPU worker threads (results do not depend on them), at
        least GHOST rows each: the ghost fills of band 0 and the last band read that many of
        their own rows (`ghost_phases`)."""
        n = max(1, min(self.threads, MAX_BANDS, (r1 - r0) * (c1 - c0) // MIN_BAND_CELLS, (r1 - r0) // GHOST))
        edges = [r0 + (r1 - r0) * k // n for k in range(n + 1)]
        return list(zip(edges[:-1], edges[1:]))

    def _phase(self, launches, follows: bool = False, side: bool = False, join: bool = False):
        """One phase of a step: independent launches, one per band of rows (`run_phase`)."""
        run_phase(self, launches, follows, side, join)

    def _step_launches(self, region):
        """All launches of one Runge-Kutta step restricted to ``region`` (cells outside are dry
        and stay dry, see `advance`)."""
        k = self.kernels
        g = self.geometry
        r0, r1, c0, c1 = region
        # CUDA: the clock, and each stage's face_y, run on the side stream alongside the
        # primitives and face_x; the draining factors wait for them (run_phase)
        self._phase([self._clock_launch()], side=True)
        dim = self._launch_dim
        def cells(rows, cols):  # a per-cell kernel's launch (cell_dim)
            return dim(*cell_dim(k, rows, cols))

        arg = self._kernel_arg
        stages = RK_STAGES[self.integrator]
        plan = [(0, 0, 1), (1, 0, 0)] if self.integrator == "rk2" else [(0, 0, 1), (1, 0, 2), (2, 0, 0)]
        bands = self._bands(r0, r1, c0, c1)
        # rows of each band's own faces and draining factors (halo_rows): one meeting per stage;
        # the primitives of every cell their stencils read, two cells beyond (padded indices;
        # GHOST = 2: always inside the padded array)
        halos = halo_rows(bands, r0, r1)
        edges = reaches_ghosts(self, region)
        pc0, pc1 = c0 + GHOST - 2, c1 + GHOST + 2
        pv = self.primitives
        for n, ((a, b), (src, base, dst)) in enumerate(zip(stages, plan)):
            last = n == len(stages) - 1
            bi, bb, bo = self._buffers[src], self._buffers[base], self._buffers[dst]
            self._phase([(k.primitives, cells(e1 - e0 + 4, pc1 - pc0), [
                bi["q"], bi["mx"], bi["my"], g["zx"], g["zy"], g["c"], g["jac"], arg,
                pv["vx"], pv["vy"], pv["r"], e0 + GHOST - 2, pc0, pc1 - pc0]) for e0, e1 in halos])
            self._phase([(k.face_y, cells(e1 - e0 + 1, c1 - c0), [
                bi["q"], pv["vx"], pv["vy"], self._static[src], g["c"], g["jac"], g["ann_y"], g["d_south"],
                g["d_north"], arg, self.faces_y, e0, c0, c1 - c0]) for e0, e1 in halos], follows=True, side=True)
            self._phase([(k.face_x, cells(e1 - e0, c1 - c0 + 1), [
                bi["q"], pv["vx"], pv["vy"], self._static[src], g["c"], g["jac"], g["ann_x"], g["d_west"],
                g["d_east"], arg, self.faces_x, e0, c0, c1 - c0 + 1]) for e0, e1 in halos], follows=True)
            self._phase([(k.drain, cells(e1 - e0, c1 - c0), [
                bi["q"], self.faces_x, self.faces_y, self.dt_arr, arg, self.theta, e0, c0, c1 - c0])
                for e0, e1 in halos], follows=True, join=True)
            self._phase([(k.update, cells(b1 - b0, c1 - c0), [
                bi["q"], bi["mx"], bi["my"], self._static[src], bb["q"], bb["mx"], bb["my"],
                self.faces_x, self.faces_y, self.theta,
                g["zx"], g["zy"], g["zxx"], g["zxy"], g["zyy"], g["d_west"], g["d_east"], g["d_south"], g["d_north"],
                g["c"], g["jac"], pv["vx"], pv["vy"], pv["r"],
                self.dt_arr, self.real(a), self.real(b), arg,
                bo["q"], bo["mx"], bo["my"], self._static[dst],
                self.speed_max, int(last), self.negative_count, self.negative_mass, *maxima_args(self, last),
                b0, c0, c1 - c0, slot])
                for slot, (b0, b1) in zip(range(0, REDUCTION_SLOTS, SLOT_STRIDE), bands)], follows=True)
            if edges:
                self._fill_ghosts(dst, bands)

    def _clock_launch(self):
        """The launch that picks dt and advances time (one clock)."""
        from .kernels.clock import choose_dt

        prm = self.parameters
        return (choose_dt, 1, [self.speed_max, used_slots(self), self.time_arr, self.target_arr,
                               self.wp.float64(prm.cfl), self.wp.float64(prm.max_dt), self.dt_arr, self.step_count])

    def _launch_dim(self, *shape):
        """Launch dimensions of a per-cell kernel over ``shape`` (rows, columns)."""
        return shape

    @property
    def _kernel_arg(self):
        """The parameter argument of the kernels."""
        return self.params

    # ------------------------------------------------------------------ stepping

    @property
    def steps(self) -> int:
        return int(self.step_count.numpy()[0])

    def step(self, t_target: float):
        """One full Runge-Kutta step, dt CFL-limited and shortened to land exactly on t_target."""
        self.advance(t_target, max_steps=1)

    def advance(self, t_target: float, max_steps: int = 1 << 30) -> int:
        """Step until ``t_target`` is reached or ``max_steps`` steps are taken; returns the number
        of steps taken.

        With ``active_region`` the launches cover only the bounding box of the wet cells grown
        by a halo wide enough for every step until the box is recomputed: mass crosses at most
        one face per Runge-Kutta stage, and the reconstruction reads two cells further, so cells
        outside the box are dry and stay exactly as they are (identical results). On CUDA the
        steps of one box are captured once as a graph and replayed.
        """
        self.target_arr.fill_(float(t_target))
        start = self.steps
        refresh = self.region_refresh
        stages = len(RK_STAGES[self.integrator])
        while True:
            done = self.steps - start
            if done >= max_steps or self.time >= t_target:
                return done
            chunk = min(refresh, max_steps - done)
            region = self.full_region()
            if self.active_region:
                region = self.wet_region(halo=chunk * stages + GHOST)
                if region is None:  # nothing to move: jump to the target
                    self.time_arr.fill_(float(t_target))
                    return done
                region = self._quantised(region)
                if self.device.is_cuda and self.use_graphs:
                    region = self._graph_region(region)
            self.region_cell_chunks += (region[1] - region[0]) * (region[3] - region[2]) * chunk
            if self.device.is_cuda and self.use_graphs:
                self._replay(region, chunk)
            else:
                for _ in range(chunk):
                    run_step(self, region)
                    if self.time >= t_target:
                        break

    def _graph_region(self, needed):
        """The region whose captured graph the next chunk replays, containing ``needed``: the last
        one while it still contains it, else ``needed`` grown by a quarter of its extent on every
        side (at least 32 cells). A larger region computes the same (its extra cells are dry and
        stay dry, exiting early), and a spreading flow then needs a new graph a few times instead
        of at almost every chunk (each capture and instantiation costs about as much as running
        the chunk's launches one by one: Colima's early phase ran slower than the full domain)."""
        last = self._graph_region_now
        r0, r1, c0, c1 = needed
        if last is not None and last[0] <= r0 and r1 <= last[1] and last[2] <= c0 and c1 <= last[3]:
            return last
        gr = max(32, (r1 - r0) // 4)
        gc = max(32, (c1 - c0) // 4)
        region = self._quantised((max(0, r0 - gr), min(self.ny, r1 + gr), max(0, c0 - gc), min(self.nx, c1 + gc)))
        self._graph_region_now = region
        return region

    def _quantised(self, region, q: int = 16):
        """Round a region outwards to multiples of q cells (fewer distinct CUDA graphs)."""
        r0, r1, c0, c1 = region
        return (r0 // q * q, min(self.ny, -(-r1 // q) * q), c0 // q * q, min(self.nx, -(-c1 // q) * q))

    def _replay(self, region, chunk: int):
        """``chunk`` steps on ``region`` as CUDA graph replays: a graph of GRAPH_STEPS steps
        replayed chunk // GRAPH_STEPS times, then one of the remainder. Short graphs: capturing one
        costs a Python launch (about 20 us) per kernel in it plus the instantiation, so a 32-step
        graph (about 480 launches) of each new region cost about 10 ms, more than Colima's early
        steps themselves; replaying a short graph several times costs a few microseconds of host
        time per replay, which the device's work overlaps."""
        per = min(chunk, GRAPH_STEPS)
        for _ in range(chunk // per):
            self.wp.capture_launch(self._graph(region, per))
        if chunk % per:
            self.wp.capture_launch(self._graph(region, chunk % per))

    def _graph(self, region, steps: int):
        """The captured graph of ``steps`` steps on ``region`` (kept for the 64 latest keys)."""
        wp = self.wp
        key = (region, steps)
        graph = self._graphs.get(key)
        if graph is None:
            with wp.ScopedCapture(device=self.device) as capture:
                for _ in range(steps):
                    self._step_launches(region)
            graph = self._graphs[key] = capture.graph
            if len(self._graphs) > 64:
                self._graphs.pop(next(iter(self._graphs)))
        return graph
