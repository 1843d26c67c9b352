"""Running one extreme case and measuring it (the shared part of tests/extremes/).

`Probe` watches a solver while it runs (single-phase or two-phase) and keeps what every case
asserts on: the largest 3-D speed of any phase in any cell (and in the cells deeper than 1% of
the release, the "bulk"), the smallest depth, the worst relative volume change (per phase for
two-phase runs), the largest increase of the volume between samples, whether every state
component stayed finite, the solver's count of real positivity failures
(``negative_depth_events``), the steps, the simulated and the wall time.

A case is a function that builds a solver, runs it and returns a `Measured` record: those
numbers plus the stated bounds and the end-state numbers. Case functions are cached
(`functools.cache`), so the "is sound" and "end state" tests of one case share one run, and
each Warp module is compiled once per process (the kernel builders cache them too).
`publish` prints a case's numbers as one ``MEASURED`` line (tests/conftest.py `record`) and
attaches them to the pytest report, where scripts/extremes_report.py collects them into the
table of docs/EXTREMES.md.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from conftest import record

G = 9.81
GHOST = 2
BULK_FRACTION = 0.01  # "bulk" cells: deeper than this share of the release's largest depth


# ------------------------------------------------------------------ fields of either solver


def interior_metric(solver, name: str) -> np.ndarray:
    """The solver's own cell metric (``zx`` or ``zy``) without the ghost layers."""
    return solver.geometry[name].numpy()[GHOST:-GHOST, GHOST:-GHOST].astype(np.float64)


def speed_3d(solver, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """|v| of a bed-tangent velocity with horizontal components (vx, vy): sqrt(vx^2 + vy^2 + vz^2),
    vz = zx vx + zy vy with the solver's metric (what the kernels and the max-speed map use);
    inf where the square overflows."""
    vz = interior_metric(solver, "zx") * vx + interior_metric(solver, "zy") * vy
    with np.errstate(over="ignore"):
        return np.sqrt(vx * vx + vy * vy + vz * vz)


def is_two_phase(solver) -> bool:
    return hasattr(solver, "phase_volumes")


def phase_velocities(solver):
    """Every velocity field: the single-phase model's, or the solid's and the fluid's."""
    if is_two_phase(solver):
        return [solver.solid_velocity(), solver.fluid_velocity()]
    return [solver.velocity()]


def phase_masses(solver) -> list[np.ndarray]:
    """Conserved masses per cell: q = J h, or q_s and q_f (scaled units) of a two-phase run."""
    if is_two_phase(solver):
        return [solver.interior("qs"), solver.interior("qf")]
    return [solver.interior("q")]


def phase_depths(solver) -> list[np.ndarray]:
    """Normal depth [m] of each phase (h, or h nu_s and h nu_f)."""
    scale = getattr(solver, "length_scale", 1.0) / solver.jacobian
    return [m * scale for m in phase_masses(solver)]


def cell_speeds(solver) -> np.ndarray:
    """Largest 3-D speed of any phase in each cell."""
    return np.max([speed_3d(solver, vx, vy) for vx, vy in phase_velocities(solver)], axis=0)


def max_speed(solver) -> float:
    return float(cell_speeds(solver).max())


def kinetic_energy(solver) -> float:
    """sum of q |v|^2 / 2 over the cells and phases (per unit density and cell area)."""
    return float(sum((q * speed_3d(solver, vx, vy) ** 2).sum() / 2.0
                     for q, (vx, vy) in zip(phase_masses(solver), phase_velocities(solver))))


def density_weights(solver) -> np.ndarray:
    """Mass per cell in units of the fluid density: q, or r q_s + q_f (r = rho_s / rho_f)."""
    if is_two_phase(solver):
        return solver.interior("qs") / solver.parameters.density_ratio + solver.interior("qf")
    return solver.interior("q")


def centroid(weights: np.ndarray, axis: int = 1) -> float:
    """Weighted mean cell index along ``axis`` (1 = X, the columns; 0 = Y, the rows)."""
    index = np.arange(weights.shape[axis], dtype=np.float64)
    per_line = weights.sum(axis=1 - axis)
    return float((per_line * index).sum() / per_line.sum())


# ------------------------------------------------------------------ physical bounds


def energy_speed_bound(z: np.ndarray, h: np.ndarray) -> float:
    """Fastest a shallow flow released at rest can get: the dry-bed front speed 2 sqrt(g h_max)
    (Ritter) plus free fall over the whole relief sqrt(2 g (max z - min z)) (as
    tests/test_core_conservation.py)."""
    return 2.0 * math.sqrt(G * float(np.max(h))) + math.sqrt(2.0 * G * (float(np.max(z)) - float(np.min(z))))


def slope_speed_bound(slope_deg: float, h_max: float, t: float) -> float:
    """Frictionless bound on a plane, released at rest: the dry-bed front 2 sqrt(g cos(theta) h_max)
    plus what gravity adds along the slope in the time t, g sin(theta) t."""
    theta = math.radians(slope_deg)
    return 2.0 * math.sqrt(G * math.cos(theta) * h_max) + G * math.sin(theta) * t


# ------------------------------------------------------------------ one run


class Probe:
    """Measurements of one run, sampled every ``every`` steps and at the end of each run call.

    ``watch`` functions are called with the solver at every sample (end-state histories)."""

    def __init__(self, solver, every: int = 1, watch=()):
        self.solver = solver
        self.every = max(1, int(every))
        self.watch = list(watch)
        self.volumes0 = [float(m.sum()) for m in phase_masses(solver)]
        self.bulk_depth = BULK_FRACTION * float(sum(phase_depths(solver)).max())
        self.max_speed = 0.0
        self.bulk_max_speed = 0.0
        self.min_depth = math.inf
        self.worst_volume = 0.0
        self.volume_increase = 0.0
        self.finite = True
        self.wall = 0.0
        self.target_time = math.nan
        self._last_volume = sum(self.volumes0)
        self.sample()

    def sample(self):
        s = self.solver
        raw = s.state.numpy() if not isinstance(s.state, dict) else np.stack([a.numpy() for a in s.state.values()])
        if not np.all(np.isfinite(raw)):
            self.finite = False
            return
        masses = phase_masses(s)
        depths = phase_depths(s)
        self.min_depth = min(self.min_depth, min(float(h.min()) for h in depths))
        for m, v0 in zip(masses, self.volumes0):
            if v0 > 0:
                self.worst_volume = max(self.worst_volume, abs(float(m.sum()) / v0 - 1.0))
        total = sum(float(m.sum()) for m in masses)
        self.volume_increase = max(self.volume_increase, (total - self._last_volume) / sum(self.volumes0))
        self._last_volume = total
        speeds = cell_speeds(s)
        self.max_speed = max(self.max_speed, float(speeds.max()))
        bulk = sum(depths) >= self.bulk_depth
        if bulk.any():
            self.bulk_max_speed = max(self.bulk_max_speed, float(speeds[bulk].max()))
        for fn in self.watch:
            fn(s)

    def run_steps(self, steps: int) -> "Probe":
        """Advance ``steps`` CFL steps (no output time in the way)."""
        start = time.perf_counter()
        done = 0
        while done < steps and self.finite:
            chunk = min(self.every, steps - done)
            self.solver.advance(1.0e30, max_steps=chunk)
            done += chunk
            self.sample()
        self.wall += time.perf_counter() - start
        return self

    def run_until(self, t_end: float, max_steps: int = 200_000) -> "Probe":
        """Advance to exactly ``t_end`` [s] (the last step is shortened), at most ``max_steps``
        steps in all (a run whose step collapses stops there and fails `assert_sound`)."""
        self.target_time = t_end
        start = time.perf_counter()
        s = self.solver
        while s.time < t_end and s.steps < max_steps and self.finite:
            s.advance(t_end, max_steps=self.every)
            self.sample()
        self.wall += time.perf_counter() - start
        return self

    def volume_ratio(self, phase: int | None = None) -> float:
        """V / V0 now, of the total or of one phase."""
        masses = phase_masses(self.solver)
        if phase is None:
            return sum(float(m.sum()) for m in masses) / sum(self.volumes0)
        return float(masses[phase].sum()) / self.volumes0[phase]

    def measured(self, case: str, speed_bound: float, volume_bound: float | None, end: dict,
                 end_state: str) -> "Measured":
        s = self.solver
        events, clipped = s.negative_depth_events()
        return Measured(case=case, values=dict(
            steps=s.steps, simulated_time=s.time, target_time=self.target_time, wall_time=self.wall,
            max_speed=self.max_speed, bulk_max_speed=self.bulk_max_speed, speed_bound=speed_bound,
            worst_relative_volume_change=self.worst_volume,
            volume_bound=math.nan if volume_bound is None else volume_bound,
            largest_volume_increase=self.volume_increase, min_depth=self.min_depth,
            negative_depth_events=events, clipped_mass=clipped, finite=self.finite,
            end_state=end_state, **{f"end_{k}": v for k, v in end.items()}))


@dataclass
class Measured:
    """What one case measured: the common numbers, its bounds and its end-state numbers."""

    case: str
    values: dict = field(default_factory=dict)

    def __getitem__(self, key):
        return self.values[key]

    def end(self, key):
        return self.values[f"end_{key}"]


def publish(record_property, m: Measured) -> None:
    """Print the case's numbers (``MEASURED extremes/<case>: ...``) and attach them to the report."""
    record(f"extremes/{m.case}", **m.values)
    record_property("case", m.case)
    for key, value in m.values.items():
        record_property(key, value)


def assert_sound(m: Measured) -> None:
    """What every case asserts: finite, no negative depth, no positivity failure, mass conserved
    to its bound (not asserted where the bound is NaN: open boundaries), speeds below the bound."""
    v = m.values
    assert v["finite"], f"{m.case}: non-finite state after {v['steps']} steps (t = {v['simulated_time']:.4g} s)"
    if not math.isnan(v["target_time"]):
        assert v["simulated_time"] >= v["target_time"], (
            f"{m.case}: the run stalled at t = {v['simulated_time']:.4g} s after {v['steps']} steps "
            f"(target {v['target_time']:g} s; the time step collapsed)")
    assert v["min_depth"] >= 0.0, f"{m.case}: negative depth {v['min_depth']:.3e}"
    assert v["negative_depth_events"] == 0, (
        f"{m.case}: {v['negative_depth_events']} positivity failures (clipped mass {v['clipped_mass']:.3e})")
    if not math.isnan(v["volume_bound"]):
        assert v["worst_relative_volume_change"] <= v["volume_bound"], (
            f"{m.case}: relative volume change {v['worst_relative_volume_change']:.3e} "
            f"(bound {v['volume_bound']:.0e})")
    assert v["max_speed"] <= v["speed_bound"], (
        f"{m.case}: max speed {v['max_speed']:.4g} m/s (cells deeper than {BULK_FRACTION:.0%} of the release: "
        f"{v['bulk_max_speed']:.4g}) exceeds the physical bound {v['speed_bound']:.4g} m/s")


# ------------------------------------------------------------------ defects found by this suite

# Failures of the scheme that these cases found (docs/EXTREMES.md has the reproductions and the
# numbers). A test that fails because of one is marked xfail(strict=True) with its id: it keeps
# measuring and turns into a failure (XPASS) the day the defect is fixed; then remove the marker.
FINDINGS = {
    "EXT-1": "EXT-1 (fixed: a held rim next to a dry cell feels the dry-bed pressure where that push alone "
             "exceeds its Coulomb limit, K (c h)^2 / Delta > 4 tan(delta) h) a flat-topped granular block "
             "never collapsed: the static-face rule treated its dry neighbours as held cells, so its edge "
             "cell felt only its own pressure on both faces",
    "EXT-2": "EXT-2 (fixed: grad c of the conservative pressure is MC-limited, so the flat cell at the "
             "foot of a cliff is not pushed away from it; a face with a spurious surface step passes "
             "donor-cell advection only, each side its own pressure, also against a held granular cell, "
             "and in the fluid and two-phase kernels across a metric jump of more than 3x where a side "
             "reconstructed its thickness: 0.990 / 1.000 / 1.000 below the cliff, 33.5 / 29.7 / 32.8 m/s) "
             "at a one-cell cliff (J jumps from 1.15 to 10 and back to 1) the KT diffusion acts "
             "on mass in units J_f^2 c h but on momentum in units J h v, so in the cliff cell it removes "
             "momentum about 3x faster than mass: a numerical drag that holds the water on the 84 deg "
             "face near 3.5 m/s, where it piles up into a 10-15 m vertical column; the same momentum "
             "diffusion hands the cliff cell's large q v to the thin cell above the edge (47 m/s). "
             "Removing the drag alone is no fix (tried): the horizontal velocity carried into the J = 10 "
             "cell turns into 10x the 3-D speed (no normal impulse at the convex break), 430 m/s; and the "
             "mass diffusion's J_f^2 = 30 pumps mass back up from the runout (docs/EXTREMES.md)",
    "EXT-3": "EXT-3 (fixed: a cell held in a stage whose input was static is at rest; a face between a "
             "moving and a held wet cell, or whose reconstructed surface step opposes that of the cell "
             "averages, passes donor-cell advection only: final max speed 0) a granular deposit in a pit "
             "never came to rest: its rim on the pit wall (bed "
             "slope > delta) settled into a discrete steady state that moves without moving mass "
             "(KT mass diffusion back up the wall, at the held pile's own wave speed, balances the "
             "advective flux; the rim's gravity excess goes into the held cell as diffusive momentum, "
             "which friction destroys; kinetic energy constant)",
    "EXT-4": "EXT-4 (fixed: zx, zy are the cell means of the bilinear bed's gradient, dem.terrain_metrics) "
             "thin cells (h ~ 1e-4 to 1e-2 m) next to a one-node spike reached 3x the energy bound; "
             "their bilinear bed offsets described a 58 deg bed while their centred metric (J, c, the "
             "Riemann bound's gravity allowance) saw the 20 deg plane",
    "EXT-5": "EXT-5 an open boundary is not outflow-only: the ghost copies the boundary cell's depth "
             "with its normal velocity clipped to 0, so the KT flux 0.5 q_b v_b carries mass in "
             "wherever the boundary cell moves into the domain (+1.3% of a dam break's volume in 16 s)",
    "EXT-6": "EXT-6 (fixed: time step dt <= CFL sqrt(dx / (g sin theta)), first dt 0.09 s; a wet layer "
             "below the desingularisation depth keeps v = m / q, bounded by the Riemann-invariant max "
             "principle, so the thin-layer reset is idempotent: 96.7-97.1% at the wall) a 1e-6 m film on "
             "a 30 deg slope left a trail: after 20 s 84-85% of it lay in the 8 cells at the downslope "
             "wall, not the >= 90% a sliding film reaches. The trail was frozen at half the "
             "desingularisation depth: the thin-layer reset m := q v_des, desingularised again at the "
             "next load, damped a layer below that depth by v_des/v (0.34) every stage",
    "EXT-7": "EXT-7 the two-phase kernel has no bound on thin-cell speeds (the single-phase "
             "Riemann-invariant max principle): a mixture at a one-cell cliff reaches 6-7e3 m/s, on "
             "the spike its velocities overflow, and the time step collapses",
}


def finding(*ids: str):
    """``xfail(strict=True)`` for a test that fails because of the named FINDINGS."""
    import pytest

    return pytest.mark.xfail(strict=True, reason="; ".join(FINDINGS[i] for i in ids))


# ------------------------------------------------------------------ two-phase runs on a plane

TWO_PHASE_LEVELS = {  # the specialisations of tests/test_two_phase_terms.py (compiled once)
    "two_phase": dict(),
    "pore": dict(pore_pressure=True),
    "hypo": dict(hypoplasticity=True),
    "full": dict(pore_pressure=True, hypoplasticity=True),
}
PLANE_FRICTION_2P = 25.0
PLANE_LENGTH_2P = 96  # cells of 0.5 m: the front stays clear of the east wall


def two_phase_solver(level: str, z: np.ndarray, dx: float, boundaries, **parameters):
    """A float64 CPU two-phase solver in physical units (g = 9.81, L = 1 m); ``parameters`` go to
    TwoPhaseParameters over inviscid, Navier-free defaults (so that no basal force acts on the
    fluid and the mixture's acceleration on a plane has exact bounds)."""
    from warpflow.kernels.two_phase import TwoPhaseOptions
    from warpflow.two_phase_solver import TwoPhaseParameters, TwoPhaseSolver

    defaults = dict(gravity=G, length_scale=1.0, basal_friction_deg=PLANE_FRICTION_2P, navier_number=0.0,
                    viscous_number=math.inf, dry_depth=1e-4, desingularisation_depth=1e-3, cfl=0.2)
    options = TwoPhaseOptions(precision="float64", **TWO_PHASE_LEVELS[level])
    return TwoPhaseSolver(np.asarray(z, dtype=np.float64), dx, dx, options,
                          TwoPhaseParameters(**{**defaults, **parameters}), boundaries, "rk2", "cpu")


def two_phase_plane(case: str, level: str, solid_fraction: float, slope_deg: float = 35.0, t_end: float = 2.5,
                    pore_pressure: float = 0.0, stress: float = 0.1, **parameters) -> Measured:
    """A 1 m deep, 5 m long mixture block on a strip of the given slope (walls), released at rest.

    End-state numbers: the along-slope acceleration of the density-weighted centre of mass
    (``acceleration``), of each phase's centroid, the Coulomb value of MODEL §8.1 for the whole
    mixture, g (sin - w_s (1 - alpha) tan(delta) cos) with w_s = r nu_s / (r nu_s + nu_f) (all of the
    solid sliding downslope, no pore pressure), and the largest solid fraction, slip and |e|."""
    from warpflow.solver import Boundaries

    dx = 0.5
    z = np.repeat((-(np.arange(PLANE_LENGTH_2P) * dx) * math.tan(math.radians(slope_deg)))[None], 4, 0)
    x = (np.arange(PLANE_LENGTH_2P) + 0.5) * dx
    h = np.repeat(np.where((x > 3.0) & (x < 8.0), 1.0, 0.0)[None], 4, 0)
    solver = two_phase_solver(level, z, dx, Boundaries(True, True, True, True), **parameters)
    solver.set_state(h, 0.0, 0.0, solid_fraction=solid_fraction, pore_pressure=pore_pressure, stress=stress)
    def centroids():
        phases = [centroid(m) if m.sum() > 0 else 0.0 for m in phase_masses(solver)]
        return [centroid(density_weights(solver))] + phases

    start = centroids()
    probe = Probe(solver, every=5).run_until(t_end)
    theta = math.radians(slope_deg)
    now = centroids()
    a_mix, a_solid, a_fluid = (2.0 * (b - a) * dx / math.cos(theta) / t_end ** 2 for a, b in zip(start, now))
    prm = solver.parameters
    r = 1.0 / prm.density_ratio
    w_s = r * solid_fraction / (r * solid_fraction + 1.0 - solid_fraction)
    g_sin = G * math.sin(theta)
    tan_delta = math.tan(math.radians(prm.basal_friction_deg))
    coulomb = g_sin - G * w_s * (1.0 - prm.density_ratio) * tan_delta * math.cos(theta)
    wet = solver.depth() > 1e-3
    slip = np.abs(speed_3d(solver, *solver.solid_velocity()) - speed_3d(solver, *solver.fluid_velocity()))
    both = (solver.interior("qs") > 0) & (solver.interior("qf") > 0) & wet
    e = solver.pore_pressure()
    end = dict(acceleration=a_mix, solid_acceleration=a_solid, fluid_acceleration=a_fluid,
               coulomb_acceleration=coulomb, g_sin=g_sin, max_solid_fraction=solver.max_solid_fraction(),
               max_slip=float(slip[both].max()) if both.any() else 0.0,
               max_pore_pressure=float(e[wet].max()), min_pore_pressure=float(e[wet].min()),
               max_depth=float(solver.depth().max()))
    text = (f"a_com/(g sin) = {a_mix / g_sin:.3f}, a_com/a_coulomb = {a_mix / coulomb:.3f}, max nu_s = "
            f"{end['max_solid_fraction']:.3f}, max slip {end['max_slip']:.2g} m/s")
    if solver.options.pore_pressure:
        text += f", e in [{end['min_pore_pressure']:.3g}, {end['max_pore_pressure']:.3g}]"
    return probe.measured(case, slope_speed_bound(slope_deg, 1.0, t_end), 1e-12, end, text)
