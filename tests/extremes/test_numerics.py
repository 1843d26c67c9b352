"""Extreme numerics: the CFL number at the scene's upper limit (0.25, the positivity limit of the
2-D scheme, warpflow.scene.CFL_POSITIVITY_LIMIT) with both integrators and the two-phase model,
float32 on a 4096-cell channel, and 1e5 steps of a float32 lake at rest.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from warpflow import dem
from warpflow.scene import CFL_POSITIVITY_LIMIT
from warpflow.solver import Boundaries

from conftest import make_solver, strip

from .runs import Probe, assert_sound, energy_speed_bound, max_speed, publish, two_phase_solver

# ------------------------------------------------------------------ CFL 0.25

CFL = CFL_POSITIVITY_LIMIT


@cache
def rough_box(model: str, integrator: str):
    """tests/test_core_conservation.py's collapse: a 5 m paraboloid (radius 16 m) over a rugged
    96 m x 96 m DEM (15 deg base slope, 3 m roughness), walls, 300 steps, at CFL 0.25."""
    terrain = dem.rugged(48, 48, 2.0, amplitude=3.0, base_slope_deg=15.0, seed=3)
    h = dem.paraboloid_cap(terrain.grid, 30.0, 47.0, 16.0, 16.0, 5.0)
    solver = make_solver(terrain.z, 2.0, model=model, basal_friction_deg=15.0, cfl=CFL, dry_depth=5e-6,
                         desingularisation_depth=5e-5, integrator=integrator)
    solver.set_state(h)
    probe = Probe(solver, every=10).run_steps(300)
    q = solver.interior("q")
    walls = float(q[0].sum() + q[-1].sum() + q[:, 0].sum() + q[:, -1].sum()) / float(q.sum())
    return probe.measured(f"cfl_limit[{model},{integrator}]", energy_speed_bound(terrain.z, h), 1e-12,
                          dict(share_in_wall_cells=walls), f"share in the wall cells {walls:.3f}")


@cache
def two_phase_box():
    """The full model's 2-D dam break of tests/test_two_phase_terms.py (a 1 m mixture column over
    a bump in a 6 m x 6 m box, Table B numbers) in physical units (L = 1 m) at CFL 0.25, 3 s."""
    n, dx = 24, 0.25
    x = (np.arange(n) + 0.5) * dx
    X, Y = np.meshgrid(x, x)
    z = 0.3 * np.exp(-((X - 4.0) ** 2 + (Y - 3.0) ** 2))
    h = np.where((X - 2.0) ** 2 + (Y - 2.5) ** 2 < 1.5 ** 2, 1.0, 0.0)
    solver = two_phase_solver("full", z, dx, Boundaries(True, True, True, True), cfl=CFL, density_ratio=1 / 2.4,
                              drag_coefficient=12.0, viscous_number=300.0, navier_number=40.0,
                              basal_friction_deg=36.0, euler=0.00125, euler_basal=0.125, hypoplastic_number=1.5)
    solver.set_state(h, 0.0, 0.0, solid_fraction=0.6, pore_pressure=0.001, stress=0.1)
    probe = Probe(solver, every=5).run_until(3.0)
    peak = float(solver.depth().max())
    return probe.measured("cfl_limit[two_phase_full]", energy_speed_bound(z, h), 1e-12,
                          dict(max_depth=peak), f"max depth {peak:.3f} m (released 1 m)")


CFL_RUNS = [(m, i) for m in ("granular", "fluid") for i in ("rk2", "rk3")]


@pytest.mark.parametrize("model, integrator", CFL_RUNS)
def test_cfl_limit_is_sound(model, integrator, record_property):
    """CFL 0.25: finite, depth >= 0, no positivity failure (the draining factor keeps depths >= 0
    up to this CFL), volume to 1e-12, speeds below the energy bound (37.4 m/s)."""
    m = rough_box(model, integrator)
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.parametrize("model, integrator", CFL_RUNS)
def test_cfl_limit_collapse_reaches_the_walls(model, integrator, record_property):
    """The collapse runs its course at CFL 0.25 as at 0.2: more than 1% of the volume reaches the
    wall cells in 300 steps."""
    m = rough_box(model, integrator)
    publish(record_property, m)
    assert m.end("share_in_wall_cells") > 0.01


def test_cfl_limit_two_phase_is_sound(record_property):
    """Full two-phase model at CFL 0.25: finite, no negative phase depth, each phase's volume to
    1e-12, speeds below the energy bound (8.7 m/s)."""
    m = two_phase_box()
    publish(record_property, m)
    assert_sound(m)


def test_cfl_limit_two_phase_column_collapses(record_property):
    """The 1 m column collapses over the bump (delta_b = 36 deg stops it on the way): its deepest
    point falls below 0.75 m within 3 s."""
    m = two_phase_box()
    publish(record_property, m)
    assert m.end("max_depth") < 0.75


# ------------------------------------------------------------------ float32, 4096 cells

CHANNEL = 4096
CHANNEL_STEPS = 250
ALTITUDE = 2000.0  # m: float32 spacing there is 1.2e-4 m


def channel():
    """128 pools of 32 m between crests 1 m above their troughs, on a bed at 2000 m altitude; the
    pools are filled alternately to 0.8 m and 0.2 m above the troughs' mean level, so every other
    one spills over its crests (wet/dry fronts and overflows along the whole channel)."""
    x = np.arange(CHANNEL) + 0.5
    z = ALTITUDE + 0.5 * np.cos(2.0 * np.pi * x / 32.0)
    pool = (x // 32).astype(int)
    level = ALTITUDE + np.where(pool % 2 == 0, 0.8, 0.2)
    return z, np.maximum(0.0, level - z), pool


def pool_levels(z, h, pool) -> np.ndarray:
    wet = h > 0
    return np.array([(z + h)[(pool == k) & wet].mean() for k in range(pool.max() + 1) if ((pool == k) & wet).any()])


def run_channel(precision: str):
    """The pools on a 4096 x 3 strip (walls), 250 steps; returns the probe, the bed and the depths."""
    z, h, pool = channel()
    solver = make_solver(strip(z, 3), 1.0, precision=precision, cfl=0.2, dry_depth=1e-6, desingularisation_depth=1e-5)
    solver.set_state(strip(h, 3))
    return Probe(solver, every=50).run_steps(CHANNEL_STEPS), z, h, solver.depth()[1]


@cache
def long_channel():
    """float32 and float64 runs of the channel: (float32 record, float64 record)."""
    _, _, pool = channel()
    runs = {p: run_channel(p) for p in ("float32", "float64")}
    depth64 = runs["float64"][3]
    records = []
    for precision, (probe, z, h, depth) in runs.items():
        spread = float(np.std(pool_levels(z, depth, pool)))
        difference = float(np.abs(depth - depth64).sum() / np.abs(depth64).sum())
        records.append(probe.measured(
            f"float32_channel[{precision}]", energy_speed_bound(z, h), 1e-5 if precision == "float32" else 1e-12,
            dict(level_spread=spread, initial_level_spread=0.3, relative_l1_to_float64=difference),
            f"std of the pool levels {spread:.4f} m (0.3 m at release), L1(h - h64)/L1(h64) = {difference:.2e}"))
    return tuple(records)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_long_float32_channel_is_sound(precision, record_property):
    """4096 cells at 2000 m altitude: finite, depth >= 0, no positivity failure, volume to 1e-5
    (float32; float64 1e-12), speeds below the energy bound (11.6 m/s)."""
    m = long_channel()[0 if precision == "float32" else 1]
    publish(record_property, m)
    assert_sound(m)


def test_long_float32_channel_agrees_with_float64(record_property):
    """After 250 steps the float32 depths differ from the float64 run's by at most 1e-5 of the
    float64 depths in L1 (the CFL steps agree too), and the spilling pools have levelled out (std
    of the pool levels below half the initial 0.3 m)."""
    single, double = long_channel()
    publish(record_property, single)
    assert abs(single["simulated_time"] / double["simulated_time"] - 1.0) < 1e-5
    assert single.end("relative_l1_to_float64") <= 1e-5
    assert single.end("level_spread") < 0.5 * single.end("initial_level_spread")


# ------------------------------------------------------------------ 1e5 steps

LONG_STEPS = 100_000
AT_REST_FLOAT32 = 5e-5  # tests/test_core_at_rest.py's float32 bound for O(1 m) depths


@cache
def hundred_thousand_steps():
    """The potential-form lake at rest (level 1 m) in a 16 x 16 bowl z = 0.02 r^2 (shoreline inside
    the domain), float32, 1e5 steps (6485 s)."""
    terrain = dem.parabolic_bowl(16, 16, 1.0, curvature=0.02)
    solver = make_solver(terrain.z, 1.0, pressure_form="potential", precision="float32", cfl=0.2,
                         dry_depth=1e-6, desingularisation_depth=1e-5)
    solver.set_state(solver.lake_at_rest(1.0))
    h0 = solver.depth()
    probe = Probe(solver, every=10_000).run_steps(LONG_STEPS)
    dh = float(np.abs(solver.depth() - h0).max())
    clock = abs(solver.time / (solver.steps * solver.last_dt) - 1.0)
    return probe.measured("hundred_thousand_steps[float32 lake]", AT_REST_FLOAT32, 1e-5,
                          dict(max_depth_change=dh, final_max_speed=max_speed(solver), clock_error=clock),
                          f"max|h - h0| = {dh:.2e} m, t/(N dt) - 1 = {clock:.1e}")


@pytest.mark.slow
def test_hundred_thousand_steps_are_sound(record_property):
    """After 1e5 float32 steps: finite, depth >= 0, no positivity failure, volume to 1e-5, and the
    lake still at rest: max |v| <= 5e-5 m/s (the float32 at-rest bound of test_core_at_rest.py)."""
    m = hundred_thousand_steps()
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.slow
def test_hundred_thousand_steps_leave_the_lake_and_the_clock_exact(record_property):
    """The depths moved by at most 5e-5 m, and the simulated time is the sum of 1e5 equal CFL
    steps: t = N dt to 1e-9 (the float64 clock does not drift)."""
    m = hundred_thousand_steps()
    publish(record_property, m)
    assert m.end("max_depth_change") <= AT_REST_FLOAT32
    assert m.end("clock_error") <= 1e-9
