"""Mass conservation and positivity of a collapsing pile over rough terrain in a closed box.

The mass fluxes are single-valued at every face, walls mirror bed and state (zero mass flux),
and the draining factor keeps depths >= 0, so the total volume sum(J h) dx dy may change only
by round-off, and the solver's count of real positivity failures (a clip of more than 1% of the
dry tolerance) must stay 0. The pile reaches the walls, whose beds slope (15 deg base slope plus
3 m of roughness), so the wall treatment is part of what is measured.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpflow import dem

from conftest import PRECISIONS, make_solver, record, run_steps, strip

STEPS = 300
RELATIVE_VOLUME_BOUND = {"float64": 1e-12, "float32": 1e-5}
NUMERICS = dict(cfl=0.2, dry_depth=5e-6, desingularisation_depth=5e-5)  # 1e-6 and 1e-5 of the 5 m pile


def rough_box():
    """A 96 m x 96 m rugged DEM and a 5 m paraboloid (radius 16 m) near its upper (west) side."""
    terrain = dem.rugged(48, 48, 2.0, amplitude=3.0, base_slope_deg=15.0, seed=3)
    return terrain.z, dem.paraboloid_cap(terrain.grid, 30.0, 47.0, 16.0, 16.0, 5.0)


def mass_on_walls(solver) -> float:
    q = solver.interior("q")
    return float(q[0].sum() + q[-1].sum() + q[:, 0].sum() + q[:, -1].sum()) * solver.dx * solver.dy


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("model", ["granular", "fluid"])
def test_volume_conserved_and_depth_nonnegative(model, precision):
    z, h = rough_box()
    solver = make_solver(z, 2.0, model=model, precision=precision, basal_friction_deg=15.0, **NUMERICS)
    solver.set_state(h)
    volume0 = solver.volume()
    worst_volume, min_depth = 0.0, math.inf
    for step in range(1, STEPS + 1):
        run_steps(solver, 1)
        if step % 10 == 0:
            worst_volume = max(worst_volume, abs(solver.volume() / volume0 - 1.0))
            min_depth = min(min_depth, float(solver.interior("q").min()))
    failures, clipped = solver.negative_depth_events()
    on_walls = mass_on_walls(solver)
    record(f"conservation[{model},{precision}]", worst_relative_volume_change=worst_volume,
           min_depth=min_depth, positivity_failures=failures, clipped_volume=clipped * solver.dx * solver.dy,
           volume_in_wall_cells=on_walls, simulated_time=solver.time, steps=solver.steps)
    assert np.all(np.isfinite(solver.interior("q"))), "non-finite depth"
    assert on_walls > 0.01 * volume0, f"only {on_walls:.3g} m^3 reached the wall cells: the walls are not tested"
    assert worst_volume < RELATIVE_VOLUME_BOUND[precision], (
        f"relative volume change {worst_volume:.3e} over {STEPS} steps (bound {RELATIVE_VOLUME_BOUND[precision]:.0e})")
    assert min_depth >= 0.0, f"negative depth {min_depth:.3e}"
    assert failures == 0, f"{failures} positivity failures (clipped volume {clipped:.3e})"


def energy_speed_bound(z: np.ndarray, h: np.ndarray, g: float = 9.81) -> float:
    """Fastest a shallow flow released at rest can get: the dry-bed front speed 2 sqrt(g h_max)
    (Ritter) plus free fall over the whole relief, sqrt(2 g (max z - min z)) (Mangeney's m t)."""
    return 2.0 * math.sqrt(g * float(h.max())) + math.sqrt(2.0 * g * (float(z.max()) - float(z.min())))


@pytest.mark.parametrize("model", ["granular", "fluid"])
def test_collapse_on_rough_terrain_keeps_physical_speeds(model):
    """The collapse above, float64: the fastest cell stays below the energy bound (about 39 m/s)
    and the 300 steps cover at least 1 s of flow (CFL steps of at least 0.2 dx / 40 m/s)."""
    z, h = rough_box()
    solver = make_solver(z, 2.0, model=model, basal_friction_deg=15.0, **NUMERICS)
    solver.set_state(h)
    bound, fastest = energy_speed_bound(z, h), 0.0
    for _ in range(STEPS):
        run_steps(solver, 1)
        vx, vy = solver.velocity()
        fastest = max(fastest, float(np.hypot(vx, vy).max()))
    record(f"collapse_speeds[{model}]", max_speed=fastest, speed_bound=bound, simulated_time=solver.time)
    assert fastest < bound, f"max speed {fastest:.3e} m/s exceeds the energy bound {bound:.1f} m/s"
    assert solver.time > 1.0, f"{STEPS} steps reached only t = {solver.time:.3e} s"


def test_front_over_wavy_bed_keeps_physical_speeds():
    """Minimal 1-D case: a 1 m block of water (20 m) released on z = 0.3 sin(2 pi x / 12) + 0.2 x,
    60 steps. Its front must stay below the energy bound (about 22 m/s)."""
    x = np.arange(60.0)
    z = 0.3 * np.sin(2.0 * math.pi * x / 12.0) + 0.2 * x
    h = np.where((x > 20) & (x < 40), 1.0, 0.0)
    solver = make_solver(strip(z), 1.0, cfl=0.2, dry_depth=1e-6, desingularisation_depth=1e-5)
    solver.set_state(strip(h))
    bound, fastest = energy_speed_bound(z, h), 0.0
    for _ in range(60):
        run_steps(solver, 1)
        fastest = max(fastest, float(np.abs(solver.velocity()[0]).max()))
    record("front_over_wavy_bed", max_speed=fastest, speed_bound=bound, simulated_time=solver.time)
    assert fastest < bound, f"max speed {fastest:.3e} m/s exceeds the energy bound {bound:.1f} m/s"
