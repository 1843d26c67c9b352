"""Symmetries of the discrete scheme, bit for bit (float64 and float32, CPU backend).

* A radially symmetric release on an axisymmetric terrain (odd grid, centred) stays symmetric
  under x -> -x, y -> -y and x <-> y.
* A scene on an asymmetric DEM, transposed (DEM, release, dx <-> dy), gives the transposed
  result (v_x <-> v_y); mirrored in x it gives the mirrored result with v_x negated.

The scheme has switches (the KP flatness test, dry depth, desingularisation, draining factor,
dry-neighbour clip, Riemann-invariant bound, static flags). A difference of one ulp between a
run and its mirror image can flip one of them, after which the runs part by 1e-4 and more (a
dry front on rugged terrain did, with the wet scenes still agreeing to 1e-15). So every
expression of the bed, the metrics and the kernels is grouped so that x -> -x and x <-> y map
its floating-point evaluation onto itself: pairs in a fixed order (``(E + W) - 2C``,
``zx zy``, ``vx vy``), sorted sums of four, negation through ``a - b = -(b - a)``, and ties
broken symmetrically (a face without mass flux takes the smaller draining factor). The runs are
then identical bit for bit, and the tests assert exactly that: a bound of round-off would
hide the one-ulp asymmetries that matter. (Warp's CPU code is one operation per statement, so
clang does not contract a*b + c into an FMA; CUDA's fmad contraction is not symmetric, so there
these runs agree only to round-off and the switches may part them.)
Errors are relative to max h and max |v|.
"""

from __future__ import annotations

import numpy as np
import pytest

from warpflow import dem
from warpflow.solver import Boundaries, bed_geometry

from conftest import make_solver, record, run_steps

EXACT = 0.0  # bitwise (module docstring)
NUMERICS = dict(cfl=0.2, dry_depth=1e-6, desingularisation_depth=1e-5)


def run(z, h, steps, dx=1.0, dy=1.0, model="fluid", precision="float64", **parameters):
    solver = make_solver(z, dx, dy=dy, model=model, precision=precision, **NUMERICS, **parameters)
    solver.set_state(h)
    run_steps(solver, steps)
    vx, vy = solver.velocity()
    return solver.depth(), vx, vy


def relative(a, b, scale):
    return float(np.abs(a - b).max() / scale)


def mirror_errors(h, vx, vy) -> dict[str, float]:
    """Departures from the x -> -x, y -> -y and x <-> y symmetries of one state."""
    hs, vs = float(h.max()), max(float(np.abs(vx).max()), float(np.abs(vy).max()), 1e-300)
    return {
        "x_to_minus_x": max(relative(h, h[:, ::-1], hs), relative(vx, -vx[:, ::-1], vs), relative(vy, vy[:, ::-1], vs)),
        "y_to_minus_y": max(relative(h, h[::-1], hs), relative(vx, vx[::-1], vs), relative(vy, -vy[::-1], vs)),
        "x_swap_y": max(relative(h, h.T, hs), relative(vx, vy.T, vs)),
    }


def bowl_release(curvature):
    terrain = dem.parabolic_bowl(41, 41, 1.0, curvature=curvature)  # centre on cell (20, 20)
    return terrain.z, dem.paraboloid_cap(terrain.grid, 20.0, 20.0, 8.0, 8.0, 2.0)


def test_radial_release_in_bowl_stays_symmetric():
    """2 m paraboloid (radius 8 m) collapsing in the bowl z = 0.002 r^2, fluid, 100 steps (4 s)."""
    z, h = bowl_release(0.002)
    state = run(z, h, 100)
    errors = mirror_errors(*state)
    record("bowl_symmetry", max_speed=float(np.abs(state[1]).max()), **errors)
    assert float(np.abs(state[1]).max()) > 0.5, "the release must move for the test to measure anything"
    assert max(errors.values()) == EXACT, f"symmetry errors {errors}"


@pytest.mark.parametrize("model, curvature, steps", [("fluid", 0.01, 400), ("granular", 0.01, 200)])
def test_radial_collapse_in_steeper_bowl_stays_symmetric(model, curvature, steps):
    """Longer runs in a steeper bowl (z = 0.01 r^2); granular: basal friction 10 deg."""
    z, h = bowl_release(curvature)
    state = run(z, h, steps, model=model, basal_friction_deg=10.0)
    errors = mirror_errors(*state)
    record(f"bowl_symmetry_long[{model}]", max_speed=float(np.abs(state[1]).max()), **errors)
    assert max(errors.values()) == EXACT, f"symmetry errors {errors}"


DX, DY = 1.0, 1.25  # unequal spacings, so that transposing must swap them too


def transposed_and_mirrored_errors(z, h, steps, **kwargs) -> dict[str, float]:
    h0, vx0, vy0 = run(z, h, steps, DX, DY, **kwargs)
    ht, vxt, vyt = run(z.T, h.T, steps, DY, DX, **kwargs)
    hm, vxm, vym = run(z[:, ::-1], h[:, ::-1], steps, DX, DY, **kwargs)
    hs, vs = float(h0.max()), max(float(np.abs(vx0).max()), float(np.abs(vy0).max()), 1e-300)
    return {
        "transposed": max(relative(ht.T, h0, hs), relative(vyt.T, vx0, vs), relative(vxt.T, vy0, vs)),
        "mirrored_x": max(relative(hm[:, ::-1], h0, hs), relative(-vxm[:, ::-1], vx0, vs), relative(vym[:, ::-1], vy0, vs)),
        "max_speed": vs,
    }


def test_wet_scene_on_asymmetric_dem_transposes_and_mirrors():
    """A lake over a smoothed rugged 48 x 40 DEM with a 0.5 m hump on it: everywhere wet, 300 steps."""
    terrain = dem.smooth_terrain(dem.rugged(48, 40, DX, dy=DY, amplitude=1.0, base_slope_deg=3.0, seed=5), 2)
    z = terrain.z
    lake = make_solver(z, DX, dy=DY).lake_at_rest(float(z.max()) + 0.5)
    h = lake + dem.paraboloid_cap(terrain.grid, 16.0, 22.0, 7.0, 6.0, 0.5)
    errors = transposed_and_mirrored_errors(z, h, 300)
    record("asymmetric_wet_scene", **errors)
    assert errors["max_speed"] > 0.1
    assert errors["transposed"] == EXACT and errors["mirrored_x"] == EXACT, f"errors {errors}"


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("model", ["fluid", "granular"])
def test_dry_front_scene_on_asymmetric_dem_transposes_and_mirrors(model, precision):
    """A 1.5 m paraboloid released on a dry rugged 48 x 40 DEM (roughness 1 m, 8 deg), 100 steps:
    fronts, thin films, draining and the wall cells exercise every switch of the scheme."""
    terrain = dem.rugged(48, 40, DX, dy=DY, amplitude=1.0, base_slope_deg=8.0, seed=5)
    h = dem.paraboloid_cap(terrain.grid, 20.0, 22.0, 7.0, 6.0, 1.5)
    errors = transposed_and_mirrored_errors(terrain.z, h, 100, model=model, precision=precision,
                                            basal_friction_deg=12.0)
    record(f"asymmetric_dry_front_scene[{model},{precision}]", **errors)
    assert errors["max_speed"] > 0.5, "the release must move for the test to measure anything"
    assert errors["transposed"] == EXACT and errors["mirrored_x"] == EXACT, f"errors {errors}"


@pytest.mark.parametrize("walls", ["all", "none", "west_north"])
def test_bed_geometry_of_transposed_and_mirrored_dem_is_bitwise_their_image(walls):
    """The terrain arrays the kernels read (metrics, bed offsets, ghosts included) of a
    transposed or x-mirrored DEM are bit for bit the transposed or mirrored arrays (with the
    odd ones negated), for walls and for open (linearly extrapolated) sides."""
    sides = {"all": "wens", "none": "", "west_north": "wn"}[walls]
    b = Boundaries(west="w" in sides, east="e" in sides, south="s" in sides, north="n" in sides)
    b_t = Boundaries(west=b.south, east=b.north, south=b.west, north=b.east)
    b_m = Boundaries(west=b.east, east=b.west, south=b.south, north=b.north)
    z = dem.rugged(23, 17, DX, dy=DY, amplitude=1.0, base_slope_deg=8.0, seed=3).z
    g = bed_geometry(z, DX, DY, b)
    g_t = bed_geometry(z.T.copy(), DY, DX, b_t)
    g_m = bed_geometry(z[:, ::-1].copy(), DX, DY, b_m)
    transposed = {"zx": "zy", "zy": "zx", "zxx": "zyy", "zyy": "zxx", "zxy": "zxy",
                  "d_west": "d_south", "d_east": "d_north", "d_south": "d_west", "d_north": "d_east",
                  "zc": "zc", "c": "c", "jacobian": "jacobian"}
    mirrored = {"d_west": "d_east", "d_east": "d_west"}
    for name, other in transposed.items():
        np.testing.assert_array_equal(g_t[other], g[name].T, err_msg=f"transposed {name} -> {other}")
    for name in transposed:
        sign = -1.0 if name in ("zx", "zxy") else 1.0
        np.testing.assert_array_equal(g_m[mirrored.get(name, name)], sign * g[name][:, ::-1],
                                      err_msg=f"mirrored {name}")
