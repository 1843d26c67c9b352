"""Extreme thicknesses: a 1e-6 m film on a slope (above, between and below the scheme's thin-layer
depths), a 200 m release on a 45 degree slope, a 200 m granular block, and releases touching the
domain boundary (wall and open).

1-D problems run on 5-row strips with walls on the south and north sides, float64.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from warpflow import dem
from warpflow.solver import Boundaries

from conftest import make_solver, strip

from .runs import (G, Probe, assert_sound, centroid, density_weights, energy_speed_bound, finding,
                   phase_masses, publish, slope_speed_bound, two_phase_solver)

VOLUME_BOUND = 1e-12
MODELS = ("granular", "fluid")

# ------------------------------------------------------------------ a 1e-6 m film

FILM = 1e-6
FILM_SLOPE = 30.0
FILM_TIME = 20.0
# (dry depth, desingularisation depth) relative to the film
FILM_REGIMES = {
    "above": (1e-8, 1e-7),  # the film is an ordinary wet layer
    "between": (5e-7, 5e-6),  # wet, below the desingularisation depth (v = m / q, Riemann-bounded: EXT-6)
    "below": (1e-5, 1e-4),  # the film is dry: no velocity, no sources
}


@cache
def film(regime: str, model: str):
    """A 1e-6 m film over 16 cells of a 64-cell 30 degree strip (walls), released at rest; 20 s."""
    dry, desing = FILM_REGIMES[regime]
    z = dem.inclined_plane(64, 5, 1.0, slope_deg=FILM_SLOPE).z
    x = np.arange(64)
    h = strip(np.where((x >= 8) & (x < 24), FILM, 0.0))
    solver = make_solver(z, 1.0, model=model, basal_friction_deg=20.0, cfl=0.2, dry_depth=dry,
                         desingularisation_depth=desing)
    solver.set_state(h)
    h0 = solver.depth()
    x0 = centroid(density_weights(solver))
    steps = []
    probe = Probe(solver, every=1, watch=[lambda s: steps.append(s.last_dt)]).run_until(FILM_TIME)
    first_dt = steps[1]
    q = solver.interior("q")
    at_wall = float(q[:, -8:].sum() / q.sum())
    moved = centroid(density_weights(solver)) - x0
    unchanged = bool(np.array_equal(solver.depth(), h0)) and probe.max_speed == 0.0
    bound = min(slope_speed_bound(FILM_SLOPE, FILM, FILM_TIME), energy_speed_bound(z, h))
    return probe.measured(
        f"film[{regime},{model}]", bound, VOLUME_BOUND,
        dict(first_dt=first_dt, share_at_east_wall=at_wall, centroid_moved_cells=moved, unchanged=unchanged),
        f"first dt {first_dt:.3g} s, share in the 8 cells at the downslope wall {at_wall:.3f}, "
        f"centroid moved {moved:.3g} cells, unchanged {unchanged}")


@pytest.mark.parametrize("regime, model", [
    ("above", "granular"), ("above", "fluid"),  # EXT-6: the gravity time-step limit fixed these
    ("between", "granular"), ("between", "fluid"), ("below", "granular"), ("below", "fluid"),
])
def test_film_is_sound(regime, model, record_property):
    """Finite, depth >= 0, volume to 1e-12, and speeds below the smaller of two physical bounds:
    the slope bound 2 sqrt(g c h) + g sin(theta) t and the energy bound 2 sqrt(g h) +
    sqrt(2 g relief) (26.7 m/s; a film cannot gain more energy than its fall)."""
    m = film(regime, model)
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.parametrize("regime, model", [
    ("above", "granular"), ("above", "fluid"),  # EXT-6: the idempotent thin-layer velocity fixed these
    ("between", "granular"), ("between", "fluid"), ("below", "granular"), ("below", "fluid"),
])
def test_film_end_state(regime, model, record_property):
    """Above the thin-layer depths the film is an ordinary flow: in 20 s it slides at least
    g (sin - cos tan(delta)) t^2 / 2 = 360 m (granular) down the 64 m strip, so >= 90% of it lies
    in the 8 cells at the downslope wall. Between them it is a thin layer (only twice the dry
    depth, it stops where it spreads below it): it may lag but must not move upslope (centroid
    displacement >= 0). Below the dry depth it is dry: exactly unchanged, no velocity."""
    m = film(regime, model)
    publish(record_property, m)
    if regime == "above":
        assert m.end("share_at_east_wall") >= 0.9, (
            f"{m.end('share_at_east_wall'):.3f} at the wall; the first step was {m.end('first_dt'):.3g} s long")
    elif regime == "between":
        assert m.end("centroid_moved_cells") >= 0.0
    else:
        assert m.end("unchanged")


# ------------------------------------------------------------------ 200 m thick

THICK_SLOPE = 45.0
THICK_TIME = 10.0
THICK_NUMERICS = dict(cfl=0.2, dry_depth=1e-3, desingularisation_depth=1e-2)


@cache
def thick_on_steep_slope(model: str):
    """A 200 m parabolic release (half-width 150 m) on a 45 degree strip, 10 m cells, 10 s."""
    z = dem.inclined_plane(128, 5, 10.0, slope_deg=THICK_SLOPE).z
    x = np.arange(128) * 10.0
    h = strip(np.maximum(0.0, 200.0 * (1.0 - ((x - 200.0) / 150.0) ** 2)))
    solver = make_solver(z, 10.0, model=model, basal_friction_deg=30.0, **THICK_NUMERICS)
    solver.set_state(h)
    x0 = centroid(density_weights(solver))
    probe = Probe(solver, every=5).run_until(THICK_TIME)
    theta = math.radians(THICK_SLOPE)
    a = 2.0 * (centroid(density_weights(solver)) - x0) * 10.0 / math.cos(theta) / THICK_TIME ** 2
    g_sin = G * math.sin(theta)
    coulomb = g_sin - (G * math.cos(theta) * math.tan(math.radians(30.0)) if model == "granular" else 0.0)
    return probe.measured(
        f"thick_200m_on_45deg[{model}]", slope_speed_bound(THICK_SLOPE, 200.0, THICK_TIME), VOLUME_BOUND,
        dict(acceleration=a, coulomb_acceleration=coulomb, g_sin=g_sin),
        f"a_com/(g sin) = {a / g_sin:.3f}, a_com/a_coulomb = {a / coulomb:.3f}")


@pytest.mark.parametrize("model", MODELS)
def test_thick_release_on_steep_slope_is_sound(model, record_property):
    """Finite, depth >= 0, volume to 1e-12, speeds below 2 sqrt(g cos(theta) 200 m) + g sin(theta) t
    = 144 m/s at t = 10 s."""
    m = thick_on_steep_slope(model)
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.parametrize("model", MODELS)
def test_thick_release_on_steep_slope_accelerates_as_gravity_allows(model, record_property):
    """Centre-of-mass acceleration along the slope: fluid g sin(theta) within 3%; granular between
    the Coulomb value (2% below) and g sin(theta) (its upslope-moving rear is pushed down by
    friction, so it exceeds the Coulomb value)."""
    m = thick_on_steep_slope(model)
    publish(record_property, m)
    a, g_sin, coulomb = m.end("acceleration"), m.end("g_sin"), m.end("coulomb_acceleration")
    if model == "fluid":
        assert abs(a / g_sin - 1.0) <= 0.03
    else:
        assert 0.98 * coulomb <= a <= g_sin


@cache
def tall_granular_block():
    """A 200 m x 400 m rectangular granular block on a 10 degree strip, delta = 20 deg; 10 s."""
    z = dem.inclined_plane(128, 5, 10.0, slope_deg=10.0).z
    x = np.arange(128) * 10.0
    h = strip(np.where((x >= 400.0) & (x < 800.0), 200.0, 0.0))
    solver = make_solver(z, 10.0, model="granular", basal_friction_deg=20.0, **THICK_NUMERICS)
    solver.set_state(h)
    wet0 = int((solver.depth()[2] > 0.01).sum())
    probe = Probe(solver, every=5).run_until(THICK_TIME)
    grown = int((solver.depth()[2] > 0.01).sum()) - wet0
    return probe.measured(
        "tall_granular_block", slope_speed_bound(10.0, 200.0, THICK_TIME), VOLUME_BOUND,
        dict(wet_cells_gained=grown), f"wet cells (h > 1 cm) gained {grown}")


def test_tall_granular_block_is_sound(record_property):
    """Finite, depth >= 0, volume to 1e-12, speeds below 2 sqrt(g cos h) + g sin t (105 m/s)."""
    m = tall_granular_block()
    publish(record_property, m)
    assert_sound(m)


def test_tall_granular_block_collapses(record_property):
    """A 200 m vertical face of grains cannot stand: its edge feels a pressure gradient of order
    g h / dx, far beyond what Coulomb friction (tan 20 deg) holds, so the block spreads; in 10 s a
    dam-break front (2 sqrt(g h) = 89 m/s) would cross many 10 m cells. Asserted: at least 5 more
    wet cells (h > 1 cm)."""
    m = tall_granular_block()
    publish(record_property, m)
    assert m.end("wet_cells_gained") >= 5


# ------------------------------------------------------------------ touching the boundary

BOUNDARY_TIME = 8.0
BOUNDARY_NUMERICS = dict(cfl=0.2, dry_depth=1e-5, desingularisation_depth=1e-4)


@cache
def touching(kind: str, side: str):
    """Releases whose edge lies on the domain boundary (``side``: "wall" or "open" there):

    * ``dam``: a 1 m deep, 10 m long water block against the west side of a flat 64 m strip;
    * ``mixture_dam``: the same block of a two-phase mixture (two_phase level, nu_s = 0.5);
    * ``pile``: a granular paraboloid (1 m, half-width 10 m) centred on the west boundary cell of
      a 10 degree strip, delta = 20 deg (friction holds it);
    * ``outflow``: a 1 m deep water block against the east (downslope) side of a 10 degree strip.
    The other end is a wall."""
    x = np.arange(64)
    wall = side == "wall"
    if kind in ("dam", "mixture_dam"):
        z, h, model = np.zeros(64), np.where(x < 10, 1.0, 0.0), "fluid"
        sides = Boundaries(west=wall, east=True, south=True, north=True)
    elif kind == "pile":
        z = -x * math.tan(math.radians(10.0))
        h, model = np.maximum(0.0, 1.0 - (x / 10.0) ** 2), "granular"
        sides = Boundaries(west=wall, east=True, south=True, north=True)
    else:
        z, h, model = -x * math.tan(math.radians(10.0)), np.where(x >= 54, 1.0, 0.0), "fluid"
        sides = Boundaries(west=True, east=wall, south=True, north=True)
    if kind == "mixture_dam":
        solver = two_phase_solver("two_phase", strip(z), 1.0, sides, **BOUNDARY_NUMERICS)
        solver.set_state(strip(h), 0.0, 0.0, solid_fraction=0.5)
    else:
        solver = make_solver(strip(z), 1.0, model=model, basal_friction_deg=20.0, boundaries=sides,
                             **BOUNDARY_NUMERICS)
        solver.set_state(strip(h))
    h0 = solver.depth()
    probe = Probe(solver, every=1).run_until(BOUNDARY_TIME)
    d = solver.depth()[2]
    wet = np.flatnonzero(d > 1e-3)
    front = int(wet.max()) if wet.size else -1
    ratio = probe.volume_ratio()
    q = sum(phase_masses(solver))
    last = float(q[:, -10:].sum() / q.sum())
    unchanged = bool(np.array_equal(solver.depth(), h0)) and probe.max_speed == 0.0
    return probe.measured(
        f"touching_boundary[{kind},{side}]", energy_speed_bound(z, h), VOLUME_BOUND if wall else None,
        dict(front_cell=front, volume_ratio=ratio, largest_volume_increase=probe.volume_increase,
             share_in_last_10_cells=last, unchanged=unchanged),
        f"V/V0 = {ratio:.6f}, largest increase between steps {probe.volume_increase:.2e}, front cell {front}, "
        f"share in the last 10 cells {last:.3f}, unchanged {unchanged}")


TOUCHING = [(k, s) for k in ("dam", "mixture_dam", "pile", "outflow") for s in ("wall", "open")]


@pytest.mark.parametrize("kind, side", TOUCHING)
def test_release_touching_the_boundary_is_sound(kind, side, record_property):
    """Finite, depth >= 0, no positivity failure, speeds below the energy bound; with a wall there,
    volume to 1e-12 (with an open side the volume is checked in the end-state test)."""
    m = touching(kind, side)
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.parametrize("kind, side", [
    ("dam", "wall"), ("dam", "open"),  # EXT-5 fixed: open faces pass no mass inwards
    ("mixture_dam", "wall"), ("mixture_dam", "open"),
    ("pile", "wall"), ("pile", "open"),
    ("outflow", "wall"), ("outflow", "open"),
])
def test_release_touching_the_boundary_end_state(kind, side, record_property):
    """An open side lets mass out, never in: the volume never grows between steps (by more than
    1e-14 of V0). Dam: the water spreads east (front past cell 30 after 8 s; Ritter's front
    2 sqrt(g h) t would be at 50 m); the mixture (delta_b = 25 deg) at least 3 m beyond its 10 m.
    Pile: friction holds it, wall or open: exactly unchanged.
    Outflow: through the open side more than half of the water has left after 8 s; against the
    wall >= 90% lies in the last 10 cells."""
    m = touching(kind, side)
    publish(record_property, m)
    if side == "open":
        assert m.end("largest_volume_increase") <= 1e-14, (
            f"the volume grew: V/V0 = {m.end('volume_ratio'):.6f} through an outflow-only boundary")
    if kind == "dam":
        assert m.end("front_cell") >= 30
    elif kind == "mixture_dam":
        assert m.end("front_cell") >= 13
    elif kind == "pile":
        assert m.end("unchanged")
    elif side == "open":
        assert m.end("volume_ratio") < 0.5
    else:
        assert m.end("share_in_last_10_cells") >= 0.9


# ------------------------------------------------------------------ a thin mixture layer carries its stress


def test_thin_mixture_layer_keeps_a_uniform_stress_uniform(record_property):
    """BUG-9 (docs/VERIFICATION.md): a uniform hypoplastic stress Z_33 = 0.1, carried by a 0.5 mm
    mixture film (between the dry depth 0.1 mm and the desingularisation depth 1 mm) that a 5 cm
    layer pushes down a rough 30 deg slope, for 400 steps. Without the hypoplastic source
    (f_s0 = 0) and with equal densities (no relative-flux term), Z is a pure tracer, so no cell may
    end above 0.1. Measured: 0.089 now; 0.60 before thin layers stored their desingularised Z
    content (draining cells kept their content, so their ratio ratcheted up)."""
    rng = np.random.default_rng(3)
    ny, nx, dx = 24, 64, 0.5
    x = (np.arange(nx) + 0.5) * dx
    z = -x[None, :] * math.tan(math.radians(30.0)) + 0.02 * rng.standard_normal((ny, nx))
    h = np.where((x > 2.0) & (x < 6.0), 0.05, np.where((x >= 6.0) & (x < 20.0), 5e-4, 0.0))[None, :] * np.ones((ny, 1))
    solver = two_phase_solver("hypo", z, dx, Boundaries(True, True, True, True), basal_friction_deg=20.0,
                              f_s0=0.0, density_ratio=1.0)
    solver.set_state(h, 0.0, 0.0, solid_fraction=0.5, stress=0.1)
    for _ in range(400):
        solver.step(1e30)
    qs = solver.interior("qs")
    ratio = solver.interior("z33")[qs > 0] / qs[qs > 0]
    record_property("max_z33", float(ratio.max()))
    assert np.isfinite(ratio).all()
    assert ratio.max() <= 0.1 * (1 + 1e-12), f"Z_33 grew to {ratio.max():.3g} in a thin layer (BUG-9)"
