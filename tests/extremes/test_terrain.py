"""Extreme terrain: 60-80 degree planes, a one-cell cliff, a closed pit, a one-node spike and
grid-scale DEM noise, each with the granular (Savage-Hutter, Coulomb) and the fluid model; the
cliff, the spike and the noise also with the two-phase mixture (``mixture``: two_phase level,
nu_s = 0.5, defaults of TwoPhaseParameters otherwise, inviscid and without Navier friction).

Every case runs float64 with walls on all four sides (mass must stay: relative volume change
<= 1e-12) and asserts no NaN/inf, no negative depth, no positivity failure and a physical speed
bound; a second test per case asserts its end state. Grids are 1 m; dry and desingularisation
depths 1e-5 and 1e-4 m (of the 2 m releases).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from warpflow import dem

from conftest import make_solver, strip

from .runs import (G, Probe, assert_sound, centroid, density_weights, energy_speed_bound,
                   kinetic_energy, max_speed, phase_masses, publish, slope_speed_bound, two_phase_solver)

THIN = dict(dry_depth=1e-5, desingularisation_depth=1e-4, cfl=0.2)
VOLUME_BOUND = 1e-12
MODELS = ("granular", "fluid")
MIXTURE_STEPS = 5000  # a two-phase run whose step collapses stops here


def solver_for(model: str, z: np.ndarray, friction_deg: float):
    """The granular or fluid single-phase solver, or ("mixture") the two_phase level with
    nu_s = 0.5 (set by `release`), all with walls."""
    if model == "mixture":
        from warpflow.solver import Boundaries

        return two_phase_solver("two_phase", z, 1.0, Boundaries(True, True, True, True),
                                basal_friction_deg=friction_deg, **THIN)
    return make_solver(z, 1.0, model=model, basal_friction_deg=friction_deg, **THIN)


def release(solver, h: np.ndarray) -> None:
    if hasattr(solver, "phase_volumes"):
        solver.set_state(h, 0.0, 0.0, solid_fraction=0.5)
    else:
        solver.set_state(h)


def total_mass(solver) -> np.ndarray:
    return sum(phase_masses(solver))

# ------------------------------------------------------------------ 60, 70, 80 degree planes

PLANE_FRICTION = 30.0
PLANE_TIME = 2.0


@cache
def steep_plane(slope_deg: float, model: str):
    """A 2 m paraboloid (radius 5 m) on a 48 x 24 plane of the given slope, 2 s."""
    terrain = dem.inclined_plane(48, 24, 1.0, slope_deg=slope_deg)
    h = dem.paraboloid_cap(terrain.grid, 10.0, 11.5, 5.0, 5.0, 2.0)
    solver = make_solver(terrain.z, 1.0, model=model, basal_friction_deg=PLANE_FRICTION, **THIN)
    solver.set_state(h)
    x0 = centroid(density_weights(solver))
    probe = Probe(solver, every=5).run_until(PLANE_TIME)
    theta = math.radians(slope_deg)
    along = (centroid(density_weights(solver)) - x0) / math.cos(theta)  # dx = 1 m
    a = 2.0 * along / PLANE_TIME ** 2
    g_sin = G * math.sin(theta)
    m = g_sin - (G * math.cos(theta) * math.tan(math.radians(PLANE_FRICTION)) if model == "granular" else 0.0)
    return probe.measured(
        f"steep_plane[{slope_deg:g},{model}]", slope_speed_bound(slope_deg, 2.0, PLANE_TIME), VOLUME_BOUND,
        dict(acceleration=a, coulomb_acceleration=m, g_sin=g_sin),
        f"a_com/(g sin) = {a / g_sin:.3f}, a_com/a_coulomb = {a / m:.3f}")


PLANES = [(s, m) for s in (60.0, 70.0, 80.0) for m in MODELS]


@pytest.mark.parametrize("slope_deg, model", PLANES)
def test_steep_plane_is_sound(slope_deg, model, record_property):
    """Finite, depth >= 0, no positivity failure, volume to 1e-12, and every cell below the
    frictionless bound 2 sqrt(g cos(theta) h0) + g sin(theta) t (23-24 m/s at t = 2 s)."""
    m = steep_plane(slope_deg, model)
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.parametrize("slope_deg, model", PLANES)
def test_steep_plane_moves_downslope_at_the_right_acceleration(slope_deg, model, record_property):
    """The centre of mass moves along the slope by a t^2 / 2. Fluid: pressure is internal, so
    a = g sin(theta); bound 6% (the first-order front diffusion adds 4% at dx = 1 m and halves
    with dx). Granular: friction opposes each cell's velocity, so a lies between the Coulomb
    value g (sin - cos tan(delta)) (all of the mass moving downslope) and g sin(theta); bound
    2% below the first."""
    m = steep_plane(slope_deg, model)
    publish(record_property, m)
    a, g_sin, coulomb = m.end("acceleration"), m.end("g_sin"), m.end("coulomb_acceleration")
    if model == "fluid":
        assert abs(a / g_sin - 1.0) <= 0.06, f"a_com = {a:.3f} m/s^2, g sin(theta) = {g_sin:.3f}"
    else:
        assert 0.98 * coulomb <= a <= g_sin, f"a_com = {a:.3f} m/s^2 not in [{coulomb:.3f}, {g_sin:.3f}]"


# ------------------------------------------------------------------ a 20 m cliff over one cell

CLIFF_EDGE = 30  # last plateau column
CLIFF_TIME = 30.0


def cliff_bed() -> np.ndarray:
    """1-D profile: a 30 degree slope down to x = 30 m, 20 m above a flat runout; the 20 m drop
    lies between two DEM nodes (one cell)."""
    x = np.arange(80, dtype=np.float64)
    return np.where(x <= CLIFF_EDGE, (CLIFF_EDGE - x) * math.tan(math.radians(30.0)) + 20.0, 0.0)


@cache
def cliff(model: str):
    """A 2 m parabolic release (half-width 6 m) at x = 12 m slides over the cliff; walls; 30 s.
    ``mixture``: the two-phase model, nu_s = 0.5."""
    z = cliff_bed()
    x = np.arange(z.size, dtype=np.float64)
    h = np.maximum(0.0, 2.0 * (1.0 - ((x - 12.0) / 6.0) ** 2))
    solver = solver_for(model, strip(z), 20.0)
    release(solver, strip(h))
    probe = Probe(solver, every=5).run_until(CLIFF_TIME, max_steps=MIXTURE_STEPS if model == "mixture" else 200_000)
    q = total_mass(solver)
    runout = solver.zc < 1.0
    share = float(q[runout].sum() / q.sum())
    column = float((solver.depth() / solver.c)[2, CLIFF_EDGE:CLIFF_EDGE + 2].max())
    final = max_speed(solver)
    return probe.measured(
        f"cliff[{model}]", energy_speed_bound(z, h), VOLUME_BOUND,
        dict(runout_share=share, vertical_thickness_on_cliff=column, final_max_speed=final),
        f"share below the cliff {share:.3f}, thickest vertical column on the cliff cells {column:.2f} m, "
        f"final max speed {final:.3g} m/s")


@pytest.mark.parametrize("model", ["granular", "fluid", "mixture"])  # EXT-2, EXT-3, EXT-7 fixed
def test_cliff_is_sound(model, record_property):
    """Finite, depth >= 0, volume to 1e-12, and speeds below the energy bound 2 sqrt(g h0) +
    sqrt(2 g relief) = 35.9 m/s (relief 37.3 m)."""
    m = cliff(model)
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.parametrize("model", ["granular", "fluid", "mixture"])  # EXT-2 fixed
def test_cliff_mass_ends_below_the_cliff(model, record_property):
    """Nothing can stay on an 84 degree face (neither water nor grains with delta = 20 deg) and
    nothing climbs back 20 m: after 30 s at least 90% of the volume lies on the runout (cells whose
    bed is below 1 m); granular material there has stopped (max speed <= 0.01 m/s)."""
    m = cliff(model)
    publish(record_property, m)
    assert m.end("runout_share") >= 0.9, (
        f"only {m.end('runout_share'):.3f} of the volume below the cliff after {CLIFF_TIME:g} s; "
        f"a {m.end('vertical_thickness_on_cliff'):.2f} m vertical column stands on the cliff cells")
    if model == "granular":
        assert m.end("final_max_speed") <= 0.01


# ------------------------------------------------------------------ a closed pit

PIT_RADIUS = 10.0
PIT_TIME = 40.0


def pit_terrain():
    """A paraboloidal pit 5 m deep, radius 10 m, in a flat 32 m x 32 m plain."""
    terrain = dem.flat(32, 32, 1.0)
    X, Y = terrain.grid.meshgrid()
    r = np.hypot(X - 15.5, Y - 15.5)
    return np.where(r < PIT_RADIUS, -5.0 * (1.0 - (r / PIT_RADIUS) ** 2), 0.0), r, terrain.grid


@cache
def pit(model: str):
    """A 2 m paraboloid (radius 4 m) released on the pit wall, 6 m off centre; 40 s."""
    z, r, grid = pit_terrain()
    h = dem.paraboloid_cap(grid, 9.5, 15.5, 4.0, 4.0, 2.0)
    solver = make_solver(z, 1.0, model=model, basal_friction_deg=15.0, **THIN)
    solver.set_state(h)
    energies = []
    probe = Probe(solver, every=10, watch=[lambda s: energies.append(kinetic_energy(s))]).run_until(PIT_TIME)
    q = solver.interior("q")
    inside = float(q[r < PIT_RADIUS].sum() / q.sum())
    ke_share = energies[-1] / max(energies)
    final = max_speed(solver)
    return probe.measured(
        f"pit[{model}]", energy_speed_bound(z, h), VOLUME_BOUND,
        dict(share_in_pit=inside, final_kinetic_energy_share=ke_share, final_max_speed=final),
        f"share in the pit {inside:.4f}, final/peak kinetic energy {ke_share:.2e}, final max speed {final:.3g} m/s")


@pytest.mark.parametrize("model", MODELS)
def test_pit_is_sound(model, record_property):
    """Finite, depth >= 0, volume to 1e-12, speeds below the energy bound (18.6 m/s)."""
    m = pit(model)
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.parametrize("model", MODELS)  # EXT-3 fixed
def test_pit_collects_the_mass_and_it_comes_to_rest(model, record_property):
    """All of the mass ends in the pit (>= 99.9% within its rim) and comes to rest: granular
    (delta = 15 deg) stops, max speed <= 0.01 m/s after 40 s; the frictionless fluid's sloshing
    decays, kinetic energy <= 1% of its peak."""
    m = pit(model)
    publish(record_property, m)
    assert m.end("share_in_pit") >= 0.999
    if model == "granular":
        assert m.end("final_max_speed") <= 0.01, f"still {m.end('final_max_speed'):.3g} m/s after {PIT_TIME:g} s"
    else:
        assert m.end("final_kinetic_energy_share") <= 0.01


# ------------------------------------------------------------------ a one-node spike, DEM noise

ROUGH_SLOPE = 20.0
ROUGH_TIME = 6.0


def spike_bed() -> np.ndarray:
    """A 20 degree plane (48 x 24, 1 m) with one DEM node raised by 10 m at column 24, row 12."""
    z = dem.inclined_plane(48, 24, 1.0, slope_deg=ROUGH_SLOPE).z.copy()
    z[12, 24] += 10.0
    return z


def noisy_bed() -> np.ndarray:
    """The 20 degree plane with uniform grid-scale noise of +-0.5 dx on every node (seed 7)."""
    z = dem.inclined_plane(48, 24, 1.0, slope_deg=ROUGH_SLOPE).z
    return z + np.random.default_rng(7).uniform(-0.5, 0.5, z.shape)


@cache
def rough(kind: str, model: str):
    """A 2 m paraboloid (radius 5 m) at x = 10 m released above the spike / on the noise; 6 s.
    ``mixture``: the two-phase model, nu_s = 0.5."""
    z = spike_bed() if kind == "spike" else noisy_bed()
    grid = dem.flat(48, 24, 1.0).grid
    h = dem.paraboloid_cap(grid, 10.0, 12.0, 5.0, 5.0, 2.0)
    solver = solver_for(model, z, 15.0)
    release(solver, h)
    x0 = centroid(density_weights(solver))
    probe = Probe(solver, every=5).run_until(ROUGH_TIME, max_steps=MIXTURE_STEPS if model == "mixture" else 200_000)
    q = total_mass(solver)
    moved = centroid(density_weights(solver)) - x0
    past = float(q[:, 25:].sum() / q.sum())
    return probe.measured(
        f"{kind}[{model}]", energy_speed_bound(z, h), VOLUME_BOUND,
        dict(centroid_moved_cells=moved, share_past_spike=past),
        f"centroid moved {moved:.1f} cells downslope, share past column 25 {past:.3f}")


@pytest.mark.parametrize("kind, model", [
    ("spike", "granular"),  # EXT-4 fixed (metric of the bilinear bed): 9.2 m/s, was 93
    ("spike", "fluid"),  # 16.9 m/s, was 84
    ("spike", "mixture"),  # EXT-7 fixed: finite, 43 m/s; EXT-4 fixed: 13.7 m/s
    ("noise", "granular"),
    ("noise", "fluid"),
    ("noise", "mixture"),
])
def test_spike_and_noise_are_sound(kind, model, record_property):
    """Finite, depth >= 0, volume to 1e-12, speeds below the energy bound with the relief of the
    spike or the noise included (27.8 / 27.6 m/s)."""
    m = rough(kind, model)
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.parametrize("kind, model", [("spike", "granular"), ("spike", "fluid"),
                                         ("spike", "mixture"),  # EXT-7 fixed
                                         ("noise", "granular"), ("noise", "fluid"), ("noise", "mixture")])
def test_spike_and_noise_do_not_stop_the_flow(kind, model, record_property):
    """The slope (20 deg) exceeds the friction (15 deg): the mass moves on downslope. Spike: at
    least half of the volume has passed it after 6 s (it flows around a one-node obstacle).
    Noise (+-0.5 m, node-to-node slopes up to 53 deg): the centroid moves at least 5 cells."""
    m = rough(kind, model)
    publish(record_property, m)
    if kind == "spike":
        assert m.end("share_past_spike") >= 0.5
    else:
        assert m.end("centroid_moved_cells") >= 5.0
