"""The simulation loop: terrain -> release -> solver -> callbacks -> run.

``Simulation(scene)`` builds the terrain and the release from the scene, owns the solver state
on the device, and advances it with the CFL step, shortened to land exactly on the next time
any time-based callback asks for. The loop does no I/O: writers, progress bars, NaN checks and
stop rules are callbacks (`warpflow.schedule`). Fields come back to the host as numpy arrays in
physical units through `field`.
"""

from __future__ import annotations

import math
import os
import time as _time
from dataclasses import dataclass

import numpy as np

from . import dem
from .scene import Model, Scene, SceneError
from .schedule import Callback, EveryNSteps, Schedule, next_output_time, time_tolerance


class SimulationError(RuntimeError):
    """A run that cannot continue (non-finite state, unsupported combination)."""


FIELD_UNITS = {
    "depth": "m (normal to the bed)",
    "velocity_x": "m/s",
    "velocity_y": "m/s",
    "speed": "m/s (3-D, along the bed)",
    "momentum_x": "m^2/s (h v_x)",
    "momentum_y": "m^2/s (h v_y)",
    "free_surface": "m (z_b + h / c, vertical)",
    "vertical_depth": "m (h / c)",
    "solid_fraction": "1 (nu_s; mixture velocity fields are mass-weighted)",
    "pore_pressure": "1 (extra pore pressure e, units of rho_f g H)",
}


def build_terrain(scene: Scene) -> dem.Terrain:
    """The scene's terrain, synthetic or read from a raster, optionally smoothed."""
    t = scene.terrain
    kind = str(t.kind)
    if kind == "dem":
        from .dem.raster import read_dem

        terrain = read_dem(t.path, crop=tuple(t.crop) or None, resolution=t.resolution or None)
    elif kind == "curved_chute":
        terrain = dem.curved_chute(nx=t.nx, ny=t.ny, dx=t.dx / t.length_scale, length_scale=t.length_scale)
    elif kind == "inclined_plane":
        terrain = dem.inclined_plane(t.nx, t.ny, t.dx, slope_deg=t.slope_deg)
    elif kind == "flat":
        terrain = dem.flat(t.nx, t.ny, t.dx)
    elif kind == "parabolic_bowl":
        terrain = dem.parabolic_bowl(t.nx, t.ny, t.dx, curvature=t.bowl_curvature)
    elif kind == "rugged":
        terrain = dem.rugged(t.nx, t.ny, t.dx, amplitude=t.rugged_amplitude, base_slope_deg=t.slope_deg,
                             seed=t.seed)
    else:  # the scene parser only admits the kinds above
        raise SceneError(f"terrain.kind = {kind!r} is not supported")
    if t.smoothing_passes:
        terrain = dem.smooth_terrain(terrain, t.smoothing_passes)
    return terrain


def build_release(scene: Scene, terrain: dem.Terrain) -> np.ndarray:
    """Initial normal depth h [m] on the terrain grid."""
    r = scene.release
    kind = str(r.kind)
    grid = terrain.grid
    if kind == "paraboloid":
        h = dem.paraboloid_cap(grid, r.x, r.y, r.radius_x, r.semi_axis_y, r.height)
    elif kind == "cylinder":
        h = dem.cylinder_release(grid, r.x, r.y, r.radius_x, r.height)
    elif kind == "chute_cap":
        h = dem.arc_length_cap(grid, terrain.z, r.x, r.y, r.radius_x, r.semi_axis_y, r.height)
    elif kind == "raster":
        from .dem.raster import read_release_raster

        return _scaled(read_release_raster(r.path, terrain, thickness_direction=str(r.thickness_direction)),
                       r.volume, terrain)
    elif kind == "polygon":  # uniform thickness inside the polygons: release.volume if > 0, else height
        from .dem.raster import read_release_polygon

        if r.volume:
            return read_release_polygon(r.path, terrain, volume=r.volume)
        return read_release_polygon(r.path, terrain, thickness=r.height,
                                    thickness_direction=str(r.thickness_direction))
    elif kind == "none":
        h = np.zeros(grid.shape)
    else:
        raise SceneError(f"release.kind = {kind!r} is not supported")
    if str(r.thickness_direction) == "vertical":
        h = dem.vertical_to_normal(h, dem.terrain_metrics(terrain.z, grid.dx, grid.dy))
    return _scaled(h, r.volume, terrain)


def _scaled(h: np.ndarray, volume: float, terrain: dem.Terrain) -> np.ndarray:
    if not volume:
        return h
    m = dem.terrain_metrics(terrain.z, terrain.grid.dx, terrain.grid.dy)
    current = float((h * m.jacobian).sum() * terrain.grid.cell_area)
    if current <= 0:
        raise SceneError(f"release.volume = {volume} was asked for, but the release shape has zero volume")
    return h * (volume / current)


def check_release(scene: Scene, terrain: dem.Terrain, depth: np.ndarray) -> None:
    """Refuse a release that puts no material on the terrain, or puts it where the DEM has no data
    (SceneError naming the [release] section, what it asked for and the terrain's extent)."""
    r = scene.release
    kind = str(r.kind)
    g = terrain.grid
    xmin, ymin, xmax, ymax = g.extent
    extent = f"the terrain covers x in [{xmin:.6g}, {xmax:.6g}] m, y in [{ymin:.6g}, {ymax:.6g}] m"
    if not np.any(np.asarray(depth) > 0):
        if kind == "none":
            asked = 'release.kind = "none" releases nothing'
        elif kind in ("raster", "polygon"):
            asked = f"release.path = {r.path!r} puts no thickness on the terrain"
        else:
            where = "arc length" if kind == "chute_cap" else "centre"
            asked = (f'release.kind = "{kind}" with {where} (x, y) = ({r.x:.6g}, {r.y:.6g}) m, radius_x = '
                     f"{r.radius_x:.6g} m, radius_y = {r.semi_axis_y:.6g} m puts no material on the terrain ({extent})")
        raise SceneError(f"released volume is zero: {asked}", subject="[release]", source=scene.source,
                         allowed="a release with thickness > 0 on the terrain (move release.x / release.y inside "
                                 "the terrain, or enlarge the release)")
    mask = terrain.metadata.get("nodata_mask") if terrain.metadata else None
    if mask is not None:
        bad = (np.asarray(depth) > 0) & np.asarray(mask, dtype=bool)
        if bad.any():
            j, i = (int(k[0]) for k in np.nonzero(bad))
            raise SceneError(
                f"puts material on {int(bad.sum())} cells where the DEM {terrain.metadata.get('source', '')!r} has "
                f"no data (filled), the first at x = {g.x[i]:.6g} m, y = {g.y[j]:.6g} m",
                subject="[release]", source=scene.source,
                allowed="a release on valid DEM cells only (move release.x / release.y, or crop the DEM)")


def make_solver(scene: Scene, terrain: dem.Terrain, device: str, precision: str):
    """The compiled specialisation the scene requires, and nothing more."""
    from .solver import SinglePhaseSolver

    model = str(scene.physics.model)
    if model in (Model.TWO_PHASE, Model.FULL):
        return make_two_phase_solver(scene, terrain, device, precision)
    if model not in (Model.GRANULAR, Model.FLUID):
        raise SceneError(
            f"physics.model = {model!r} is not available in this version; allowed: granular, fluid, two_phase, full"
        )
    options, parameters, walls = single_phase_setup(scene, precision)
    nm = scene.numerics
    g = terrain.grid
    return SinglePhaseSolver(terrain.z, g.dx, g.dy, options, parameters, walls, str(nm.integrator), device,
                             threads=cpu_threads(nm.cpu_threads), active_region=nm.active_region,
                             fast_math=nm.cuda_fast_math)


def single_phase_setup(scene: Scene, precision: str):
    """(SinglePhaseOptions, SinglePhaseParameters, Boundaries) of a granular or fluid scene: the
    kernel specialisation, the physical parameters and the walls (`make_solver`, and the batched
    members of warpflow/batched.py)."""
    from .kernels.single_phase import SinglePhaseOptions
    from .solver import Boundaries, SinglePhaseParameters

    ph, nm = scene.physics, scene.numerics
    model = str(ph.model)
    options = SinglePhaseOptions(
        precision=precision, model=model, limiter=str(nm.limiter), theta=float(nm.theta),
        flux=str(nm.flux), curvature=bool(ph.curvature), pressure_form=str(ph.pressure_form),
        earth_pressure=str(ph.earth_pressure) if model == "granular" else "hydrostatic",
        fluid_friction=str(ph.fluid_friction) if model == "fluid" else "none",
        static_face_rule=bool(nm.static_face_rule),
    )
    parameters = SinglePhaseParameters(
        gravity=ph.gravity, basal_friction_deg=ph.basal_friction_angle,
        internal_friction_deg=ph.internal_friction_angle, earth_pressure=1.0,
        dry_depth=nm.dry_tolerance, desingularisation_depth=nm.desingularisation_depth,
        manning_n=ph.manning_n, navier_k=ph.navier_coefficient, cfl=nm.cfl, max_dt=nm.max_dt,
        curvature_cap=ph.curvature_cap,
    )
    walls = Boundaries(*(str(getattr(nm, f"boundary_{s}")) == "wall" for s in ("west", "east", "south", "north")))
    return options, parameters, walls


def make_two_phase_solver(scene: Scene, terrain: dem.Terrain, device: str, precision: str):
    """The two-phase specialisation (MODEL §4): ``model = "two_phase"`` has no pore pressure and no
    hypoplasticity unless ``physics.pore_pressure`` / ``physics.hypoplasticity`` switch them on
    (the intermediate levels); ``model = "full"`` has both."""
    from .kernels.two_phase import TwoPhaseOptions
    from .solver import Boundaries
    from .two_phase_solver import TwoPhaseParameters, TwoPhaseSolver

    ph, nm = scene.physics, scene.numerics
    full = ph.model is Model.FULL
    options = TwoPhaseOptions(
        precision=precision, limiter=str(nm.limiter), theta=float(nm.theta), flux=str(nm.flux),
        curvature=bool(ph.curvature), pressure_form=str(ph.pressure_form),
        pore_pressure=full or bool(ph.pore_pressure), hypoplasticity=full or bool(ph.hypoplasticity),
        static_face_rule=bool(nm.static_face_rule),
        buoyancy_reduced_centrifugal=bool(ph.buoyancy_reduced_centrifugal),
        pore_pressure_in_wave_speed=bool(ph.pore_pressure_in_wave_speed),
        clamp_pore_pressure=bool(ph.clamp_pore_pressure), tension_cap=bool(ph.tension_cap),
        z_normal_flux_correction=bool(ph.z_normal_flux_correction),
    )
    parameters = TwoPhaseParameters(
        gravity=ph.gravity, length_scale=ph.length_scale, basal_friction_deg=ph.basal_friction_angle,
        internal_friction_deg=ph.internal_friction_angle, density_ratio=ph.density_ratio,
        drag_coefficient=ph.drag_coefficient, viscous_number=ph.viscous_number,
        navier_number=ph.navier_number, navier_scaling=str(ph.navier_scaling), euler=ph.euler,
        euler_basal=ph.euler_basal, hypoplastic_number=ph.hypoplastic_number, permeability=ph.permeability,
        compressibility=ph.compressibility, critical_solid_fraction=ph.critical_solid_fraction,
        max_solid_fraction=ph.max_solid_fraction, grain_scale=ph.grain_scale,
        dilatancy_k1=ph.dilatancy_k1, dilatancy_k2=ph.dilatancy_k2,
        fluid_viscosity_diffusion=ph.fluid_viscosity_diffusion, stiffness=ph.stiffness, f_s0=ph.f_s0,
        f_D0=ph.f_D0, exponent_e0=ph.exponent_e0, exponent_pe0=ph.exponent_pe0, exponent_pn=ph.exponent_pn,
        sigma0=ph.sigma0, tension_theta=ph.tension_theta, z_ramp_solid_fraction=ph.z_ramp_solid_fraction,
        curvature_cap=ph.curvature_cap, dry_depth=nm.dry_tolerance,
        desingularisation_depth=nm.desingularisation_depth, cfl=nm.cfl, max_dt=nm.max_dt,
    )
    walls = Boundaries(*(str(getattr(nm, f"boundary_{s}")) == "wall" for s in ("west", "east", "south", "north")))
    g = terrain.grid
    return TwoPhaseSolver(terrain.z, g.dx, g.dy, options, parameters, walls, str(nm.integrator), device,
                          threads=cpu_threads(nm.cpu_threads), active_region=nm.active_region,
                          fast_math=nm.cuda_fast_math)


def cpu_threads(requested: int) -> int:
    """Worker threads for CPU launches: ``requested``, or one per available core when 0."""
    if requested:
        return requested
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class RunStats:
    steps: int
    simulated_time: float
    wall_time: float
    cells: int
    stop_reason: str

    @property
    def cell_updates_per_second(self) -> float:
        return self.cells * self.steps / self.wall_time if self.wall_time > 0 else float("nan")


class Simulation:
    """A scene's state on a device and the loop that advances it.

    ``device`` is a Warp device name ("cpu", "cuda", "cuda:0"); ``precision`` overrides
    ``numerics.precision``. ``terrain`` and ``release_depth`` override what the scene builds.
    """

    def __init__(self, scene: Scene, device: str = "cpu", precision: str | None = None,
                 terrain: dem.Terrain | None = None, release_depth: np.ndarray | None = None):
        self.scene = scene
        self.device = device
        self.precision = str(precision or scene.numerics.precision)
        self.terrain = terrain if terrain is not None else build_terrain(scene)
        self.grid = self.terrain.grid
        depth = build_release(scene, self.terrain) if release_depth is None else np.asarray(release_depth, float)
        self.solver = make_solver(scene, self.terrain, device, self.precision)
        r = scene.release
        velocity = (np.where(depth > 0, r.velocity_x, 0.0), np.where(depth > 0, r.velocity_y, 0.0))
        if scene.physics.model in (Model.TWO_PHASE, Model.FULL):
            self.solver.set_state(depth, *velocity, solid_fraction=r.solid_fraction,
                                  pore_pressure=r.pore_pressure, stress=r.stress)
        else:
            self.solver.set_state(depth, *velocity)
        self.released_volume = self.solver.volume()
        self.callbacks: list[Callback] = []
        self.step = 0
        self.wall_time = 0.0
        self._stop_reason: str | None = None
        self.add_callback(_nan_check, EveryNSteps(scene.run.nan_check_interval), name="nan_check")

    # ------------------------------------------------------------------ callbacks

    def add_callback(self, func, schedule: Schedule, name: str = "") -> Callback:
        cb = Callback(func, schedule, name or getattr(func, "__name__", "callback"))
        self.callbacks.append(cb)
        return cb

    def stop(self, reason: str = "stopped by a callback", final: bool = True):
        """Ask the loop to stop after the current step (for stop rules and signal handlers).

        ``final=False`` also skips the end-of-run callbacks (an interrupted run writes no final
        snapshot, so that resuming it gives the same snapshots as an uninterrupted run)."""
        self._stop_reason = reason
        self._stop_final = final

    # ------------------------------------------------------------------ loop

    @property
    def time(self) -> float:
        return self.solver.time

    def run(self, end_time: float | None = None, max_steps: int | None = None) -> RunStats:
        """Advance to ``end_time`` (default ``run.end_time``), calling the callbacks.

        ``max_steps`` stops after that many steps of this call; without it the scene's
        ``run.max_steps`` counts every step of the simulation, those before a `restore_state`
        included, so a resumed run stops where an uninterrupted one would. A `stop` asked for
        during the step that reaches the end time leaves the run complete (reason "end_time").
        """
        end = float(self.scene.run.end_time if end_time is None else end_time)
        if max_steps is None:
            limit, counted_from = self.scene.run.max_steps, 0
        else:
            limit, counted_from = max_steps, self.step
        self._stop_reason = None
        self._stop_final = True
        start_step = self.step
        if self.step == 0:
            for cb in self.callbacks:
                if cb.schedule.due(self.step, self.time):
                    cb.func(self)
        wall0 = _time.perf_counter()
        self._running_since = wall0
        reason = "end_time"
        chunk = 1 if self.solver.device.is_cpu else self.solver.region_refresh
        try:
            while self.time < end - time_tolerance(end):
                target = min(end, next_output_time(self.callbacks, self.time))
                steps = self.solver.advance(target, max_steps=chunk)
                self.step += steps
                t = self.time
                if not math.isfinite(t):  # a NaN time would end the loop as if it were complete
                    self.check_finite()
                    raise SimulationError(f"non-finite time t = {t} after step {self.step} (time step "
                                          f"{self.solver.last_dt}); the state itself is finite")
                for cb in self.callbacks:
                    if cb.schedule.due(self.step, t):
                        cb.func(self)
                if self._stop_reason and t < end - time_tolerance(end):
                    reason = self._stop_reason
                    break
                if limit and self.step - counted_from >= limit:
                    reason = "max_steps"
                    break
        finally:
            self._running_since = None
        elapsed = _time.perf_counter() - wall0
        self.wall_time += elapsed
        if reason == "end_time" or self._stop_final:
            for cb in self.callbacks:
                if cb.schedule.final(self.step, self.time):
                    cb.func(self)
        return RunStats(self.step - start_step, self.time, elapsed, self.grid.nx * self.grid.ny, reason)

    # ------------------------------------------------------------------ restart

    def checkpoint_state(self) -> dict:
        """What a restart needs: the solver's ``checkpoint()`` arrays (bitwise) and the loop's
        step count, time, wall time so far and released volume (`warpflow.checkpoint`)."""
        wall = self.wall_time
        running_since = getattr(self, "_running_since", None)
        if running_since is not None:
            wall += _time.perf_counter() - running_since
        return {"solver": self.solver.checkpoint(), "step": self.step, "time": self.time,
                "wall_time": wall, "released_volume": self.released_volume}

    def restore_state(self, state: dict):
        """Inverse of `checkpoint_state`. The schedules of the callbacks added so far are reset
        to the restored time, so outputs already written are not written again: add the
        callbacks first."""
        self.solver.restore(state["solver"])
        self.step = int(state["step"])
        self.wall_time = float(state.get("wall_time", 0.0))
        self.released_volume = float(state["released_volume"])
        t = self.time
        for cb in self.callbacks:
            cb.schedule.reset(t)

    # ------------------------------------------------------------------ fields

    def field(self, name: str) -> np.ndarray:
        """A field on the (ny, nx) grid, canonical orientation, physical units (FIELD_UNITS)."""
        s = self.solver
        if name == "depth":
            return s.depth()
        if name in ("velocity_x", "velocity_y"):
            return s.velocity()[0 if name.endswith("x") else 1]
        if name == "speed":
            vx, vy = s.velocity()
            return dem.surface_speed(self._metrics, vx, vy)
        if name in ("momentum_x", "momentum_y"):
            return s.depth() * s.velocity()[0 if name.endswith("x") else 1]
        if name == "vertical_depth":
            return s.depth() / self._metrics.c
        if name == "free_surface":
            return self.terrain.z + s.depth() / self._metrics.c
        if name == "solid_fraction":  # the single-phase models: granular is all solid, fluid none
            if hasattr(s, "solid_fraction"):
                return s.solid_fraction()
            dry = s.depth() <= 0
            return np.where(dry, 0.0, 1.0 if self.scene.physics.model is Model.GRANULAR else 0.0)
        if name == "pore_pressure":
            return s.pore_pressure() if hasattr(s, "pore_pressure") else np.zeros(self.grid.shape)
        raise KeyError(f"unknown field {name!r}; available: {', '.join(FIELD_UNITS)}")

    def fields(self, names) -> dict[str, np.ndarray]:
        return {n: self.field(n) for n in names}

    @property
    def _metrics(self):
        if not hasattr(self, "_metrics_cache"):
            self._metrics_cache = dem.terrain_metrics(self.terrain.z, self.grid.dx, self.grid.dy)
        return self._metrics_cache

    def volume(self) -> float:
        return self.solver.volume()

    def check_finite(self):
        """Raise SimulationError naming time, step, cell and field where the state is not finite."""
        for name in self.solver.FIELDS:
            a = self.solver.interior(name)
            bad = ~np.isfinite(a)
            if bad.any():
                j, i = np.argwhere(bad)[0]
                x, y = self.grid.x[i], self.grid.y[j]
                raise SimulationError(
                    f"non-finite {name} at t = {self.time:.6g} s, step {self.step}, cell [j={j}, i={i}] "
                    f"(x = {x:.6g}, y = {y:.6g}); {int(bad.sum())} cells affected"
                )


def _nan_check(sim: Simulation):
    sim.check_finite()


__all__ = ["Simulation", "SimulationError", "RunStats", "build_terrain", "build_release", "check_release",
           "make_solver", "FIELD_UNITS"]
