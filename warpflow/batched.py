"""Batched members: several runs of the single-phase model on one grid, stepped together.

``BatchedSinglePhaseSolver`` holds N members of one grid in one set of device arrays: a state
array is (N (ny + 2G), nx + 2G), member m owning the padded rows m (ny + 2G) ... (m + 1)(ny + 2G)
- 1, ghosts included (the contiguous reshape of an ensemble axis); the terrain arrays are tiled
once per member. The kernels are the single-grid kernels built with
``SinglePhaseOptions(batched=True)``: one launch of shape (member, row, column) covers every
member, reads each member's own ``Params`` (friction, dry depth, ...) from an array, and touches
only that member's interior rows, so no member sees another's cells.

Time-step policy: **every member keeps its own dt and time.** `kernels.clock.choose_dt_members`
picks each member's CFL step from that member's own speed slots and lands it on that member's
own target; a member at its target takes dt = 0, and then its cells are copied (bitwise
unchanged: copied, not recombined by the Runge-Kutta weights) and its face and draining kernels
return at once while the others go on. Each member thus takes exactly the steps it takes alone,
and a batched run gives bitwise the results of each member run alone (tests/test_batched.py,
CPU, float32 and float64). The batch runs as long as its slowest member; a finished member costs
one copy per stage until then. (The alternative, one dt for the whole batch, would be simpler
but would change every member but the slowest.)

`step_members` runs a group of scenes that differ only in physics parameters, release and run
length, as `warpflow.simulation.Simulation.run` would run each of them, and returns each member's
final solver state in the form of ``SinglePhaseSolver.checkpoint()``; `warpflow.ensemble.run_batch`
hands it to `warpflow.outputs.run_to_directory` (``stepped=``), which writes that member's maps and
summary.json as for a member run alone. Only the granular and fluid models are batched; two-phase
members run one after another.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .solver import GHOST, MAX_BANDS, MIN_BAND_CELLS, REDUCTION_SLOTS, RK_STAGES, Boundaries, SinglePhaseParameters, \
    SinglePhaseSolver, bed_geometry, cell_dim, cuda_fast_math, init_cell_arrays, init_launch_settings, kernel_params, \
    launch, run_step, used_slots

#: Largest number of cells (members x grid) stepped in one batch; larger groups are split.
MAX_BATCH_CELLS = 1 << 24
#: The region (r0, r1, c0, c1) of a member that computes nothing (no cell, no face is inside).
EMPTY_REGION = (0, -1, 0, -1)


class BatchedSinglePhaseSolver:
    """N members of the dry granular or fluid model on one grid (see the module docstring).

    ``parameters`` holds one `SinglePhaseParameters` per member; they may differ in anything but
    ``cfl`` and ``max_dt`` (the numerics of the batch). Arrays indexed by member: ``time_arr``,
    ``dt_arr``, ``target_arr``, ``step_count`` (N); ``speed_max``, ``negative_count``,
    ``negative_mass`` (N x REDUCTION_SLOTS slots, member m's from m REDUCTION_SLOTS)."""

    FIELDS = ("q", "mx", "my")

    def __init__(self, z, dx, dy, options, parameters: Sequence[SinglePhaseParameters],
                 boundaries: Boundaries = Boundaries(), integrator: str = "rk2", device: str = "cpu",
                 threads: int = 1, active_region: bool = False, fast_math: bool | None = None):
        from ._warp import init_warp
        from .kernels.single_phase import FACE_COMPONENTS, build_single_phase

        wp = init_warp()
        if integrator not in RK_STAGES:
            raise ValueError(f"integrator {integrator!r} is not one of {', '.join(RK_STAGES)}")
        parameters = list(parameters)
        if not parameters:
            raise ValueError("a batch needs at least one member")
        numerics = {(p.cfl, p.max_dt) for p in parameters}
        if len(numerics) > 1:
            raise ValueError(f"the members of a batch share cfl and max_dt; got {sorted(numerics)}")
        self.wp = wp
        self.options = dataclasses.replace(options, batched=True)
        self.parameters = parameters
        self.members = len(parameters)
        self.boundaries = boundaries
        self.integrator = integrator
        self.device = wp.get_device(device)
        self.kernels = build_single_phase(self.options, row_loop=self.device.is_cpu,
                                          fast_math=cuda_fast_math(self.device, fast_math))
        self.real = self.kernels.real
        self.np_real = np.float64 if options.precision == "float64" else np.float32
        z = np.asarray(z, dtype=np.float64)
        self.ny, self.nx = z.shape
        self.dx, self.dy = float(dx), float(dy)
        self.member_rows = self.ny + 2 * GHOST  # padded rows of one member
        n, rows, width = self.members, self.member_rows, self.nx + 2 * GHOST

        geometry = bed_geometry(z, self.dx, self.dy, boundaries)
        self.jacobian = geometry["jacobian"][GHOST:-GHOST, GHOST:-GHOST]
        names = ("zx", "zy", "zxx", "zxy", "zyy", "d_west", "d_east", "d_south", "d_north")
        self.geometry = {k: wp.array(np.tile(geometry[k].astype(self.np_real), (n, 1)), dtype=self.real,
                                     device=self.device) for k in names}
        shape = (n * rows, width)
        nbuf = 3 if integrator == "rk3" else 2
        self._buffers = [{f: wp.zeros(shape, dtype=self.real, device=self.device) for f in self.FIELDS}
                         for _ in range(nbuf)]
        self._static = [wp.zeros(shape, dtype=wp.int32, device=self.device) for _ in range(nbuf)]
        init_cell_arrays(self, shape)
        # face rows are padded rows minus GHOST, as the kernels index them: member m's faces are
        # rows m (ny + 2G) + 0 .. ny (the rows between members are never written)
        self.faces_x = wp.zeros((FACE_COMPONENTS, n * rows - 2 * GHOST, self.nx + 1), dtype=self.real,
                                device=self.device)
        self.faces_y = wp.zeros((FACE_COMPONENTS, n * rows - 2 * GHOST + 1, self.nx), dtype=self.real,
                                device=self.device)
        self.theta = wp.ones(shape, dtype=self.real, device=self.device)
        self.time_arr = wp.zeros(n, dtype=wp.float64, device=self.device)
        self.dt_arr = wp.zeros(n, dtype=wp.float64, device=self.device)
        self.target_arr = wp.zeros(n, dtype=wp.float64, device=self.device)
        self.step_count = wp.zeros(n, dtype=wp.int64, device=self.device)
        self.speed_max = wp.zeros(n * REDUCTION_SLOTS, dtype=self.real, device=self.device)
        self.negative_count = wp.zeros(n * REDUCTION_SLOTS, dtype=wp.int32, device=self.device)
        self.negative_mass = wp.zeros(n * REDUCTION_SLOTS, dtype=wp.float64, device=self.device)
        self._bounds = wp.zeros(4 * n, dtype=wp.int32, device=self.device)
        self._regions = wp.zeros(4 * n, dtype=wp.int32, device=self.device)  # each member's (r0, r1, c0, c1)
        self._regions_now = None
        self.max_depth = None
        self.batch_steps = 0  # steps of the batch (each member's own count is step_count)
        init_launch_settings(self, threads, active_region)
        self._program_cache = None  # _step_launches counts the batch steps: assemble each step
        if self.device.is_cuda:  # graph capture needs every module loaded beforehand
            from .kernels import clock

            wp.load_module(clock, device=self.device)
            wp.load_module(self.kernels.update.module, device=self.device)

        structs = [kernel_params(self.kernels, self.options, p, self.dx, self.dy, boundaries) for p in parameters]
        self._member_params = wp.array(structs, dtype=self.kernels.Params, device=self.device)
        batch = self.kernels.Batch()
        batch.members = self._member_params
        batch.dt = self.dt_arr
        batch.regions = self._regions
        batch.rows = rows
        batch.slots = REDUCTION_SLOTS
        self.batch = batch

    # ------------------------------------------------------------------ state in / out

    @property
    def state(self):
        return self._buffers[0]

    def _rows(self, m: int) -> slice:
        """Member m's padded rows."""
        return slice(m * self.member_rows, (m + 1) * self.member_rows)

    def set_state(self, depths, velocities_x=None, velocities_y=None):
        """Every member's state from its normal depth h [m] and horizontal velocity [m/s] (lists
        of (ny, nx) arrays, or None for rest), as `SinglePhaseSolver.set_state` does for one."""
        wp = self.wp
        if len(depths) != self.members:
            raise ValueError(f"{len(depths)} depths for {self.members} members")
        shape = (self.members * self.member_rows, self.nx + 2 * GHOST)
        padded = {f: np.zeros(shape, dtype=self.np_real) for f in self.FIELDS}
        static = np.zeros(shape, dtype=np.int32)
        for m, depth in enumerate(depths):
            h = np.asarray(depth, dtype=np.float64)
            if h.shape != (self.ny, self.nx):
                raise ValueError(f"member {m}: depth has shape {h.shape}; the grid is {(self.ny, self.nx)}")
            if not np.all(np.isfinite(h)) or np.any(h < 0):
                raise ValueError(f"member {m}: depth must be finite and >= 0 everywhere")
            vx = np.zeros_like(h) if velocities_x is None or velocities_x[m] is None \
                else np.broadcast_to(velocities_x[m], h.shape)
            vy = np.zeros_like(h) if velocities_y is None or velocities_y[m] is None \
                else np.broadcast_to(velocities_y[m], h.shape)
            q = self.jacobian * h
            values = {"q": q, "mx": q * vx, "my": q * vy}
            inner = (slice(m * self.member_rows + GHOST, (m + 1) * self.member_rows - GHOST), slice(GHOST, -GHOST))
            for f, v in values.items():
                padded[f][inner] = v
            static[inner] = ((values["mx"] == 0) & (values["my"] == 0)).astype(np.int32)
        for f in self.FIELDS:
            self.state[f].assign(wp.array(padded[f], dtype=self.real, device=self.device))
        self._static[0].assign(wp.array(static, dtype=wp.int32, device=self.device))
        self._fill_ghosts(0)
        self.speed_max.zero_()
        s = self.state
        wp.launch(self.kernels.initial_speed, dim=(self.members, self.ny, self.nx),
                  inputs=[s["q"], s["mx"], s["my"], self.geometry["zx"], self.geometry["zy"], self.batch,
                          self.speed_max], device=self.device)

    def interior(self, name: str, m: int) -> np.ndarray:
        rows = self._rows(m)
        return self.state[name].numpy()[rows][GHOST:-GHOST, GHOST:-GHOST].astype(np.float64)

    def depth(self, m: int) -> np.ndarray:
        return self.interior("q", m) / self.jacobian

    def finite(self, m: int) -> bool:
        """True if member m's state is finite everywhere (on CUDA from a sum on the device: a NaN
        or infinity anywhere makes it non-finite; no copy of the state)."""
        if self.device.is_cpu:
            return all(np.isfinite(self.interior(f, m)).all() for f in self.FIELDS)
        rows = self._rows(m)
        return all(math.isfinite(float(self.wp.utils.array_sum(self.state[f][rows]))) for f in self.FIELDS)

    def times(self) -> np.ndarray:
        return self.time_arr.numpy().astype(np.float64)

    def member_steps(self) -> np.ndarray:
        return self.step_count.numpy().astype(np.int64)

    def host_arrays(self) -> dict[str, np.ndarray]:
        """Every array `member_checkpoint` reads, copied to the host once."""
        d = {f"state_{f}": self.state[f].numpy() for f in self.FIELDS}
        d["static"] = self._static[0].numpy()
        names = ["time_arr", "dt_arr", "step_count", "speed_max", "negative_count", "negative_mass"]
        if self.max_depth is not None:
            names += ["max_depth", "max_speed", "arrival_time"]
        d.update({name: getattr(self, name).numpy() for name in names})
        return d

    def member_checkpoint(self, m: int, host: dict | None = None) -> dict[str, np.ndarray]:
        """Member m as ``SinglePhaseSolver.checkpoint()`` of its own run: restoring it into a
        solver of the member's scene gives that solver the member's state, time, step count and
        hazard maxima. ``host``: `host_arrays()` (one copy from the device for all members)."""
        a = self.host_arrays() if host is None else host
        rows = self._rows(m)
        slots = slice(m * REDUCTION_SLOTS, (m + 1) * REDUCTION_SLOTS)
        maps = slice(m * self.member_rows, m * self.member_rows + self.ny)
        parts = {"time_arr": slice(m, m + 1), "dt_arr": slice(m, m + 1), "step_count": slice(m, m + 1),
                 "speed_max": slots, "negative_count": slots, "negative_mass": slots,
                 "max_depth": maps, "max_speed": maps, "arrival_time": maps}
        return {name: array[parts.get(name, rows)].copy() for name, array in a.items()}

    def maxima(self, m: int) -> dict[str, np.ndarray]:
        """Member m's max_depth [m], max_speed [m/s], arrival_time [s] (NaN where never reached)."""
        d = self.member_checkpoint(m)
        arrival = d["arrival_time"].astype(np.float64)
        return {"max_depth": d["max_depth"].astype(np.float64), "max_speed": d["max_speed"].astype(np.float64),
                "arrival_time": np.where(arrival < 0, np.nan, arrival)}

    def hold(self, m: int, time: float):
        """Keep member m at ``time`` from now on (its target; a non-finite member is set to 0 s so
        that its dt is 0 and its cells are only copied)."""
        times = self.time_arr.numpy()
        times[m] = time if math.isfinite(time) else 0.0
        self.time_arr.assign(self.wp.array(times, dtype=self.wp.float64, device=self.device))

    # ------------------------------------------------------------------ hazard maxima

    def track_maxima(self, arrival_depth: float):
        """Start accumulating every member's max depth, max speed and arrival time. The maps
        are indexed like the face rows: member m's rows are m (ny + 2G) ... + ny - 1."""
        wp = self.wp
        shape = (self.members * self.member_rows - 2 * GHOST, self.nx)
        self.max_depth = wp.zeros(shape, dtype=self.real, device=self.device)
        self.max_speed = wp.zeros(shape, dtype=self.real, device=self.device)
        self.arrival_time = wp.full(shape, -1.0, dtype=wp.float64, device=self.device)
        self._graphs.clear()  # captured CUDA steps hold the launch arguments: the old maxima arrays or none
        self.arrival_depth = self.real(arrival_depth)
        self._set_regions(np.tile(np.array(self.full_region()), (self.members, 1)))
        s = self.state
        wp.launch(self.kernels.accumulate_maxima, dim=(self.members, *cell_dim(self.kernels, self.ny, self.nx)),
                  inputs=[s["q"], s["mx"], s["my"], self.geometry["zx"], self.geometry["zy"], self.batch, self.time_arr,
                          self.arrival_depth, self.max_depth, self.max_speed, self.arrival_time, 0, 0, self.nx],
                  device=self.device)

    # ------------------------------------------------------------------ stepping

    def _fill_ghosts(self, b: int, bands=None):
        """Ghost cells of buffer ``b`` in one launch per direction, after a meeting of the band
        threads (each member's rows are spread over all bands)."""
        buf = self._buffers[b]
        bd = self.boundaries
        # west/east ghost columns row by row: every padded row of every member (the kernel is the
        # single-grid one; each row only reads itself)
        launch(self, self.kernels.fill_ghosts_x, (self.members * self.member_rows, 2 * GHOST), [
            buf["q"], buf["mx"], buf["my"], self._static[b],
            self.geometry["zx"], self.geometry["zy"], self.nx, int(bd.west), int(bd.east), 0])
        launch(self, self.kernels.fill_ghosts_y, (self.members, 2 * GHOST, self.nx + 2 * GHOST), [
            buf["q"], buf["mx"], buf["my"], self._static[b],
            self.geometry["zx"], self.geometry["zy"], self.ny, int(bd.south), int(bd.north), 0])

    def full_region(self):
        return (0, self.ny, 0, self.nx)

    def member_regions(self, halo: int, members: np.ndarray):
        """Each member's bounding box (r0, r1, c0, c1) of the cells with mass, grown by ``halo``
        and clipped to the grid (rows counted within the member), as an (N, 4) array; and the
        mask of the ``members`` (boolean) that hold no mass. Members outside ``members`` and
        those without mass get an empty box."""
        n = self.members
        if self.device.is_cuda:
            big = np.iinfo(np.int32).max
            self._bounds.assign(np.tile(np.array([big, -1, big, -1], dtype=np.int32), n))
            self.wp.launch(self.kernels.wet_bounds, dim=(n, self.ny, self.nx),
                           inputs=[self.state["q"], self._bounds], device=self.device)
            bounds = self._bounds.numpy().reshape(n, 4).astype(np.int64)
            has_mass = bounds[:, 1] >= 0
        else:
            q = self.state["q"].numpy().reshape(n, self.member_rows, -1)[:, GHOST:-GHOST, GHOST:-GHOST]
            rows, cols = q.any(axis=2), q.any(axis=1)
            has_mass = rows.any(axis=1)
            bounds = np.stack([rows.argmax(axis=1), self.ny - 1 - rows[:, ::-1].argmax(axis=1),
                               cols.argmax(axis=1), self.nx - 1 - cols[:, ::-1].argmax(axis=1)], axis=1)
        boxes = np.stack([np.maximum(0, bounds[:, 0] - halo), np.minimum(self.ny, bounds[:, 1] + 1 + halo),
                          np.maximum(0, bounds[:, 2] - halo), np.minimum(self.nx, bounds[:, 3] + 1 + halo)], axis=1)
        live = members & has_mass
        boxes[~live] = EMPTY_REGION
        return boxes, members & ~has_mass

    def _set_regions(self, boxes: np.ndarray):
        boxes = np.ascontiguousarray(boxes, dtype=np.int32)
        if self._regions_now is None or not np.array_equal(boxes, self._regions_now):
            self._regions.assign(self.wp.array(boxes.ravel(), dtype=self.wp.int32, device=self.device))
            self._regions_now = boxes

    def _quantised(self, region, q: int = 16):
        """Round a region outwards to multiples of q cells (fewer distinct CUDA graphs)."""
        r0, r1, c0, c1 = region
        return (r0 // q * q, min(self.ny, -(-r1 // q) * q), c0 // q * q, min(self.nx, -(-c1 // q) * q))

    def _bands(self, r0: int, r1: int, c0: int, c1: int):
        cells = self.members * (r1 - r0) * (c1 - c0)
        n = max(1, min(self.threads, MAX_BANDS, r1 - r0, cells // MIN_BAND_CELLS))
        edges = [r0 + (r1 - r0) * k // n for k in range(n + 1)]
        return list(zip(edges[:-1], edges[1:]))

    def _launch(self, kernel, dim, inputs, stream=None):
        launch(self, kernel, dim, inputs, stream)

    _phase = SinglePhaseSolver._phase  # bands of rows of every member (run_phase)

    def _step_launches(self, region):
        """One Runge-Kutta step of every member, restricted to ``region`` (rows within a member):
        the single-phase step's launches with the member axis in front (the hooks below)."""
        SinglePhaseSolver._step_launches(self, region)
        self.batch_steps += 1

    def _clock_launch(self):
        """One clock per member: its own dt, time, target and step count."""
        from .kernels.clock import choose_dt_members

        prm = self.parameters[0]
        return (choose_dt_members, self.members, [self.speed_max, used_slots(self), self.time_arr, self.target_arr,
                                                  self.wp.float64(prm.cfl), self.wp.float64(prm.max_dt),
                                                  self.dt_arr, self.step_count])

    def _launch_dim(self, *shape):
        return (self.members,) + shape

    @property
    def _kernel_arg(self):
        return self.batch

    def advance(self, targets, max_steps: int = 1 << 30) -> int:
        """Step every member towards its own target (one value, or one per member) until all
        have reached theirs or ``max_steps`` batch steps are taken; returns the batch steps
        taken. A member at its target takes dt = 0 (its cells are copied), so each member's run
        is the one `SinglePhaseSolver.advance` gives it alone; with ``active_region`` the launches
        cover the union of the moving members' wet boxes plus the halo of one refresh period
        (see `SinglePhaseSolver.advance`), which changes nothing either. On CUDA the steps of one
        region are captured as a graph and replayed."""
        wp = self.wp
        goal = np.broadcast_to(np.asarray(targets, dtype=np.float64), (self.members,)).copy()
        self.target_arr.assign(wp.array(goal, dtype=wp.float64, device=self.device))
        start = self.batch_steps
        stages = len(RK_STAGES[self.integrator])
        while True:
            done = self.batch_steps - start
            moving = self.times() < goal
            if done >= max_steps or not moving.any():
                return done
            chunk = min(self.region_refresh, max_steps - done)
            if self.active_region:
                boxes, empty = self.member_regions(chunk * stages + GHOST, moving)
                if empty.any():  # nothing to move: such a member jumps to its target, as alone
                    times = self.times()
                    times[empty] = goal[empty]
                    self.time_arr.assign(wp.array(times, dtype=wp.float64, device=self.device))
                    moving &= ~empty
                    if not moving.any():
                        return done
                boxes[moving] = [self._quantised(tuple(b)) for b in boxes[moving]]
            else:
                boxes = np.tile(np.array(self.full_region()), (self.members, 1))
                boxes[~moving] = EMPTY_REGION
            # every member computes only its own box (a member at its target: none, so its state
            # is not even copied); the launches cover their union
            self._set_regions(boxes)
            live = boxes[moving]
            region = (int(live[:, 0].min()), int(live[:, 1].max()), int(live[:, 2].min()), int(live[:, 3].max()))
            if self.device.is_cuda and self.use_graphs:
                self._replay(region, chunk)
            else:
                for _ in range(chunk):
                    run_step(self, region)
                    if (self.times() >= goal).all():
                        break

    def _replay(self, region, chunk: int):
        wp = self.wp
        key = (region, chunk)
        graph = self._graphs.get(key)
        if graph is None:
            steps = self.batch_steps
            with wp.ScopedCapture(device=self.device) as capture:
                for _ in range(chunk):
                    self._step_launches(region)
            self.batch_steps = steps
            graph = self._graphs[key] = capture.graph
            if len(self._graphs) > 64:
                self._graphs.pop(next(iter(self._graphs)))
        wp.capture_launch(graph)
        self.batch_steps += chunk


# --------------------------------------------------------------------------------------------
# Running scenes as one batch
# --------------------------------------------------------------------------------------------


@dataclass
class SteppedMember:
    """A member stepped in a batch, for `warpflow.outputs.run_to_directory` (``stepped=``):
    ``state`` is its solver checkpoint, ``steps`` its own step count, ``wall_time`` its share of
    the batch's stepping wall time, ``summary_extra`` what its summary.json says about the batch."""

    state: dict
    steps: int
    stop_reason: str
    wall_time: float
    summary_extra: dict


def batch_group_key(scene, precision: str | None = None) -> str | None:
    """Scenes with equal keys can be stepped as one batch: the same grid, model, kernel
    specialisation, [numerics] and arrival threshold; they may differ in the other physics
    parameters, the release and the run length. None where batching does not apply: the
    two-phase models, and members that write snapshots (their output times shorten dt)."""
    import json

    from .scene import Model
    from .simulation import single_phase_setup

    if scene.physics.model not in (Model.GRANULAR, Model.FLUID) or scene.output.snapshots:
        return None
    options, _, walls = single_phase_setup(scene, str(precision or scene.numerics.precision))
    return json.dumps([scene.terrain.to_dict(), scene.numerics.to_dict(), repr(options), repr(walls),
                       scene.output.arrival_threshold], sort_keys=True, default=str)


def step_members(scenes: Sequence, *, device: str = "cpu", precision: str | None = None, terrain=None,
                 release_depths: Sequence | None = None) -> list:
    """Step ``scenes`` (equal `batch_group_key`) together, each as `Simulation.run` runs it
    alone: to ``run.end_time`` or ``run.max_steps``, its state checked for NaN every
    ``run.nan_check_interval`` steps; in batches of at most `MAX_BATCH_CELLS` cells. Returns per
    scene a `SteppedMember`, or None where the member cannot be set up or became non-finite (run
    it alone: it fails there with its own message). Errors of a batch as a whole (device memory,
    a bug) propagate. ``terrain`` and ``release_depths`` override what the scenes build (as for
    `Simulation`)."""
    from .simulation import build_release, build_terrain, check_release

    keys = {batch_group_key(s, precision) for s in scenes}
    if None in keys or len(keys) != 1:
        raise ValueError("step_members: the scenes do not form one batch (batch_group_key differs or is None)")
    precision = str(precision or scenes[0].numerics.precision)
    terrain = build_terrain(scenes[0]) if terrain is None else terrain
    ready = []  # (index, scene, depth)
    for k, scene in enumerate(scenes):
        try:
            if release_depths is None:
                depth = build_release(scene, terrain)
            else:
                depth = np.asarray(release_depths[k], dtype=np.float64)
            check_release(scene, terrain, depth)
        except Exception:  # noqa: BLE001 - reported when the member runs alone
            continue
        ready.append((k, scene, depth))
    outcomes: list = [None] * len(scenes)
    if len(ready) < 2:  # nothing to share: a member left alone runs alone
        return outcomes
    size = max(2, MAX_BATCH_CELLS // terrain.z.size)
    for start in range(0, len(ready), size):
        part = ready[start:start + size]
        for (k, _, _), outcome in zip(part, _step_batch([s for _, s, _ in part], [d for _, _, d in part], terrain,
                                                        device, precision)):
            outcomes[k] = outcome
    return outcomes


def _step_batch(scenes, depths, terrain, device: str, precision: str) -> list:
    """One batch of `step_members`: the loop of `Simulation.run` for every member at once."""
    import time as _time

    from .schedule import EveryNSteps, time_tolerance
    from .simulation import cpu_threads, single_phase_setup

    first = scenes[0]
    options, _, walls = single_phase_setup(first, precision)
    parameters = [single_phase_setup(scene, precision)[1] for scene in scenes]
    nm = first.numerics
    g = terrain.grid
    solver = BatchedSinglePhaseSolver(terrain.z, g.dx, g.dy, options, parameters, walls, str(nm.integrator), device,
                                      threads=cpu_threads(nm.cpu_threads), active_region=nm.active_region,
                                      fast_math=nm.cuda_fast_math)
    velocities = [[np.where(d > 0, getattr(scene.release, f"velocity_{c}"), 0.0) for scene, d in zip(scenes, depths)]
                  for c in ("x", "y")]
    solver.set_state(depths, *velocities)
    solver.track_maxima(first.output.arrival_threshold)

    n = len(scenes)
    ends = np.array([float(scene.run.end_time) for scene in scenes])
    limits = [int(scene.run.max_steps) for scene in scenes]
    nan_checks = [EveryNSteps(scene.run.nan_check_interval) for scene in scenes]
    for check in nan_checks:
        check.due(0, 0.0)  # the check of the initial state (finite: set_state refuses anything else)
    running = np.ones(n, dtype=bool)
    failed = np.zeros(n, dtype=bool)
    reasons = [""] * n
    held = np.zeros(n)
    chunk = 1 if solver.device.is_cpu else solver.region_refresh  # as Simulation.run
    wall0 = _time.perf_counter()
    while running.any():
        solver.advance(np.where(running, ends, held), max_steps=chunk)
        times, steps = solver.times(), solver.member_steps()
        for m in np.flatnonzero(running):
            t = times[m]
            stop = None
            if not math.isfinite(t) or (nan_checks[m].due(int(steps[m]), t) and not solver.finite(m)):
                failed[m] = True
                stop = "non-finite"
            elif limits[m] and steps[m] >= limits[m]:
                stop = "max_steps"
            elif t >= ends[m] - time_tolerance(ends[m]):
                stop = "end_time"
            if stop is not None:
                running[m] = False
                reasons[m] = stop
                held[m] = t if math.isfinite(t) else 0.0  # its target from now on: dt = 0
                if not math.isfinite(t):
                    solver.hold(m, held[m])
    wall = _time.perf_counter() - wall0
    steps = solver.member_steps()
    host = solver.host_arrays()
    return [None if failed[m] else SteppedMember(
        state=solver.member_checkpoint(m, host), steps=int(steps[m]), stop_reason=reasons[m], wall_time=wall / n,
        summary_extra={"batch": {"members": n, "position": m, "stepping_wall_time": wall,
                                 "batch_steps": solver.batch_steps}})
        for m in range(n)]
