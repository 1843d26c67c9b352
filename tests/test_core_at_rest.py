"""States at rest stay at rest: the well-balanced and friction-held equilibria of the scheme.

Each test runs 1000 steps (or more) from an exact discrete equilibrium and measures how far the
state has moved: max |v| [m/s] and max |h - h0| [m] (h0 the solver's own initial depth, i.e.
after rounding to the working precision). For O(1 m) depths the bounds are about 100 times the
measured round-off (docs/VERIFICATION.md lists the measured values).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpflow import dem

from conftest import (PRECISIONS, WALLS_ALL, make_solver, read_esri_ascii, record,
                      run_steps, strip)

STEPS = 1000
# max |v| [m/s] and max |h - h0| [m] allowed after STEPS steps of an O(1 m) deep state at rest
ROUND_OFF = {"float64": 1e-13, "float32": 5e-5}
NUMERICS = dict(cfl=0.2, dry_depth=1e-6, desingularisation_depth=1e-5)


def drift(solver, h0) -> tuple[float, float]:
    vx, vy = solver.velocity()
    return float(np.hypot(vx, vy).max()), float(np.abs(solver.depth() - h0).max())


def assert_at_rest(name, solver, h0, bound_v, bound_h, **extra):
    v, dh = drift(solver, h0)
    record(name, max_speed=v, max_depth_change=dh, steps=solver.steps, time=solver.time, **extra)
    assert np.all(np.isfinite(solver.depth())), f"{name}: non-finite depth"
    assert v <= bound_v and dh <= bound_h, (
        f"{name}: after {solver.steps} steps max|v| = {v:.3e} m/s (bound {bound_v:.0e}), "
        f"max|h - h0| = {dh:.3e} m (bound {bound_h:.0e})")


# ----------------------------------------------------------------------------- fluid lakes


@pytest.mark.parametrize("precision", PRECISIONS)
def test_lake_in_parabolic_bowl_stays_at_rest(precision):
    """Potential pressure form: zc + c h = level is the exact discrete rest state on any terrain,
    here a bowl whose shoreline (radius 15.8 m) lies inside the 41 m x 41 m domain."""
    terrain = dem.parabolic_bowl(41, 41, 1.0, curvature=0.004)
    solver = make_solver(terrain.z, 1.0, pressure_form="potential", precision=precision, **NUMERICS)
    solver.set_state(solver.lake_at_rest(1.0))
    h0 = solver.depth()
    assert 0.3 < (h0 > 0).mean() < 0.7 and h0.max() > 0.99, "the lake must have a shoreline"
    run_steps(solver, STEPS)
    assert_at_rest(f"lake_in_bowl[{precision}]", solver, h0, ROUND_OFF[precision], ROUND_OFF[precision])


@pytest.mark.parametrize("pressure_form, precision", [
    ("conservative", "float64"),
    ("conservative", "float32"),
    ("potential", "float64"),
    ("potential", "float32"),
])
def test_lake_on_inclined_plane_stays_at_rest(pressure_form, precision):
    """On a plane c is constant, so both pressure forms are exact for zc + c h = level. The lake
    fills the lower half of a 5-degree strip and is held by the east wall (whose ghosts mirror the
    bed); its level is the bed of the shoreline cell, which starts empty. 3 * STEPS steps: float32
    round-off puts a film into that cell after about 600 steps (BUG-6, fixed: docs/VERIFICATION.md)."""
    terrain = dem.inclined_plane(40, 5, 1.0, slope_deg=5.0)
    solver = make_solver(terrain.z, 1.0, pressure_form=pressure_form, precision=precision,
                         boundaries=WALLS_ALL, **NUMERICS)
    solver.set_state(solver.lake_at_rest(float(terrain.z[0, 20])))
    h0, volume0 = solver.depth(), solver.volume()
    run_steps(solver, 3 * STEPS)
    assert_at_rest(f"lake_on_plane[{pressure_form},{precision}]", solver, h0, ROUND_OFF[precision],
                   ROUND_OFF[precision], relative_volume_change=solver.volume() / volume0 - 1.0)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_lake_with_a_film_in_its_shoreline_cell_stays_at_rest(precision):
    """The plane lake with its level half the dry depth above the shoreline cell's bed: that cell
    holds a film (h = 5e-7 m < dry depth 1e-6 m), which is dry (no velocity, no face depths of
    its own) and, at its faces, an obstacle of its own surface height. Before BUG-6 was fixed the
    film was wet for its own reconstruction and dry for its neighbour's clip: 1.3e-3 m/s in one
    step, float64 too."""
    terrain = dem.inclined_plane(40, 5, 1.0, slope_deg=5.0)
    solver = make_solver(terrain.z, 1.0, precision=precision, boundaries=WALLS_ALL, **NUMERICS)
    solver.set_state(solver.lake_at_rest(float(terrain.z[0, 20]) + 0.5 * NUMERICS["dry_depth"]))
    h0 = solver.depth()
    assert 0.0 < h0[2, 20] < NUMERICS["dry_depth"] and h0[2, 19] == 0.0
    run_steps(solver, STEPS)
    assert_at_rest(f"lake_with_film_shoreline[{precision}]", solver, h0, ROUND_OFF[precision],
                   ROUND_OFF[precision])


@pytest.mark.parametrize("shoreline_depth", [1e-2, 5e-4, 1e-4, 2e-5, 5e-6])
def test_lake_with_a_thin_wet_shoreline_cell_stays_at_rest(shoreline_depth):
    """The plane lake with its level ``shoreline_depth`` above the shoreline cell's bed (float64):
    a wet shoreline cell keeps the flat lake surface up to its faces, so its face depth towards
    the lake is dx tan(5 deg) / 2 = 4.4 cm whatever its own depth: thin ones were stiff beyond
    what the explicit step resolves (BUG-7, 0.40 m/s at 1e-4 m) until the margin rule kept their
    velocity across the shoreline at zero."""
    terrain = dem.inclined_plane(40, 5, 1.0, slope_deg=5.0)
    solver = make_solver(terrain.z, 1.0, boundaries=WALLS_ALL, **NUMERICS)
    solver.set_state(solver.lake_at_rest(float(terrain.z[0, 20]) + shoreline_depth))
    h0 = solver.depth()
    assert 0.99 * shoreline_depth < h0[2, 20] < 1.01 * shoreline_depth and h0[2, 19] == 0.0
    run_steps(solver, STEPS)
    assert_at_rest(f"lake_with_thin_shoreline[{shoreline_depth}]", solver, h0, ROUND_OFF["float64"],
                   ROUND_OFF["float64"])


# ----------------------------------------------------------------------------- friction-held masses


def paraboloid_pile(terrain, height=2.0, radius=30.0):
    g = terrain.grid
    centre_x = g.x0 + 0.5 * (g.nx - 1) * g.dx
    centre_y = g.y0 + 0.5 * (g.ny - 1) * g.dy
    return dem.paraboloid_cap(g, centre_x, centre_y, radius, radius, height)


def slopes_deg(z, dx):
    m = dem.terrain_metrics(z, dx, dx)
    return np.degrees(np.arctan(np.hypot(m.zx, m.zy)))


def free_surface_slope_deg(z, h, dx):
    m = dem.terrain_metrics(z, dx, dx)
    wx, wy = np.gradient(z + h / m.c, dx)
    return np.degrees(np.arctan(np.hypot(wx, wy)))


@pytest.mark.parametrize("precision", PRECISIONS)
def test_pile_on_rugged_dem_held_by_friction(precision):
    """A 2 m paraboloid (radius 30 m) on a rugged 96 m x 96 m DEM (base slope 5 deg, roughness
    0.5 m): bed and free-surface slopes under the pile stay below 9 deg, far below the 35 deg
    basal friction angle, so Coulomb friction holds every cell: v == 0 exactly, h unchanged."""
    terrain = dem.rugged(48, 48, 2.0, amplitude=0.5, base_slope_deg=5.0, seed=1)
    h = paraboloid_pile(terrain)
    wet = h > 0
    assert slopes_deg(terrain.z, 2.0)[wet].max() < 10 and free_surface_slope_deg(terrain.z, h, 2.0)[wet].max() < 15
    solver = make_solver(terrain.z, 2.0, model="granular", precision=precision, basal_friction_deg=35.0, **NUMERICS)
    solver.set_state(h)
    h0 = solver.depth()
    run_steps(solver, STEPS)
    assert_at_rest(f"pile_on_rugged_gentle[{precision}]", solver, h0, 0.0, 0.0)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_pile_on_rough_dem_held_by_friction(precision):
    """The same pile on a rougher DEM (roughness 2 m): bed slopes under the pile up to 16 deg,
    free-surface slopes up to 19 deg, still far below 35 deg, so nothing may move."""
    terrain = dem.rugged(48, 48, 2.0, amplitude=2.0, base_slope_deg=5.0, seed=1)
    h = paraboloid_pile(terrain)
    wet = h > 0
    assert slopes_deg(terrain.z, 2.0)[wet].max() < 17 and free_surface_slope_deg(terrain.z, h, 2.0)[wet].max() < 20
    solver = make_solver(terrain.z, 2.0, model="granular", precision=precision, basal_friction_deg=35.0, **NUMERICS)
    solver.set_state(h)
    h0 = solver.depth()
    run_steps(solver, STEPS)
    assert_at_rest(f"pile_on_rugged_rough[{precision}]", solver, h0, 0.0, 0.0)


FRANK_CROP = (slice(60, 120), slice(40, 100))  # rows (south-up) and columns of a 60 x 60 window
FRANK_FRICTION_DEG = 35.0


@pytest.mark.shared_data
@pytest.mark.parametrize("precision", PRECISIONS)
def test_thin_layer_on_frank_slide_dem_held_by_friction(shared_data, precision):
    """A 0.5 m layer on the cells of a 60 x 60 crop of the Frank Slide DEM (20 m cells) whose
    slope is below the 35 deg friction angle stays exactly at rest; steeper cells stay dry."""
    z, cell, _, _ = read_esri_ascii(shared_data / "frankslide" / "Frankslide_topography.asc")
    z = z[FRANK_CROP]
    assert z.shape == (60, 60) and np.all(np.isfinite(z))
    slope = slopes_deg(z, cell)
    h = np.where(slope < FRANK_FRICTION_DEG, 0.5, 0.0)
    assert 0.5 < (h > 0).mean() < 0.95, "the crop must mix held and steep (dry) cells"
    solver = make_solver(z, cell, model="granular", precision=precision,
                         basal_friction_deg=FRANK_FRICTION_DEG, **NUMERICS)
    solver.set_state(h)
    h0 = solver.depth()
    run_steps(solver, STEPS)
    assert_at_rest(f"frank_slide_layer[{precision}]", solver, h0, 0.0, 0.0,
                   wet_fraction=float((h > 0).mean()), max_slope_wet=float(slope[h > 0].max()))


# ----------------------------------------------------------------------------- release below the friction angle

SLOPE_DEG, FRICTION_DEG = 10.0, 20.0


def gentle_pile_margin_deg() -> float:
    """Steepest free surface of the pile of these tests relative to the horizontal, downslope rim:
    bed 10 deg plus the paraboloid's rim slope 2 H / R = 4/30; must stay below 20 deg."""
    return FRICTION_DEG - (SLOPE_DEG + math.degrees(math.atan(2 * 2.0 / 30.0)))


@pytest.mark.parametrize("precision", PRECISIONS)
def test_release_on_gentle_incline_strip_does_not_move(precision):
    """1-D strip: paraboloid profile (height 2 m, half-width 30 m, 2 m cells) on a 10 deg plane
    with basal friction 20 deg; the steepest surface is 17.6 deg, so friction holds it forever."""
    assert gentle_pile_margin_deg() > 2.0
    x = 2.0 * np.arange(48)
    z = strip(-x * math.tan(math.radians(SLOPE_DEG)))
    h = strip(np.maximum(0.0, 2.0 * (1.0 - ((x - 47.0) / 30.0) ** 2)))
    solver = make_solver(z, 2.0, model="granular", precision=precision, basal_friction_deg=FRICTION_DEG, **NUMERICS)
    solver.set_state(h)
    h0 = solver.depth()
    run_steps(solver, 2 * STEPS)
    assert_at_rest(f"release_on_incline_strip[{precision}]", solver, h0, 0.0, 0.0)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_release_on_gentle_incline_does_not_move(precision):
    """2-D: the paraboloid pile (height 2 m, radius 30 m) on the 10 deg plane, friction 20 deg."""
    terrain = dem.inclined_plane(48, 48, 2.0, slope_deg=SLOPE_DEG)
    solver = make_solver(terrain.z, 2.0, model="granular", precision=precision, basal_friction_deg=FRICTION_DEG, **NUMERICS)
    solver.set_state(paraboloid_pile(terrain))
    h0 = solver.depth()
    run_steps(solver, STEPS)
    assert_at_rest(f"release_on_incline_2d[{precision}]", solver, h0, 0.0, 0.0)
