"""Grid, synthetic terrains, smoothing and release shapes."""

import math

import numpy as np
import pytest

from warpflow.dem import (
    Grid,
    Terrain,
    chute_base_elevation,
    chute_cap,
    chute_inclination,
    chute_lateral_weight,
    curved_chute,
    cylinder_release,
    cylinder_surface,
    flat,
    inclined_plane,
    make_terrain,
    paraboloid_cap,
    rugged,
    smooth_binomial,
    smooth_terrain,
    sphere_cap,
    terrain_metrics,
)

# --- Grid and Terrain -------------------------------------------------------------------


def test_grid_coordinates_follow_the_canonical_orientation():
    grid = Grid(nx=5, ny=4, dx=2.0, dy=0.5, x0=10.0, y0=-1.0)
    assert grid.shape == (4, 5)
    np.testing.assert_array_equal(grid.x, [10.0, 12.0, 14.0, 16.0, 18.0])
    np.testing.assert_array_equal(grid.y, [-1.0, -0.5, 0.0, 0.5])
    assert grid.extent == (9.0, -1.25, 19.0, 0.75)
    assert grid.cell_area == 1.0
    X, Y = grid.meshgrid()
    assert X.shape == Y.shape == (4, 5)
    assert X[0, 1] == 12.0 and Y[1, 0] == -0.5  # column i along X, row j along Y


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(nx=2, ny=5, dx=1.0, dy=1.0), "nx"),
        (dict(nx=5, ny=4.0, dx=1.0, dy=1.0), "ny"),
        (dict(nx=5, ny=5, dx=0.0, dy=1.0), "dx"),
        (dict(nx=5, ny=5, dx=1.0, dy=-2.0), "dy"),
        (dict(nx=5, ny=5, dx=float("inf"), dy=1.0), "dx"),
        (dict(nx=5, ny=5, dx=1.0, dy=1.0, x0=float("nan")), "x0"),
        (dict(nx=5, ny=5, dx=1.0, dy=1.0, y0="0"), "y0"),
    ],
)
def test_grid_validation_names_the_field_the_value_and_the_rule(kwargs, field):
    with pytest.raises(ValueError) as err:
        Grid(**kwargs)
    message = str(err.value)
    assert f"Grid.{field} = " in message
    assert repr(kwargs[field]) in message or str(float(kwargs[field])) in message
    assert "must be" in message


def test_grid_is_frozen_and_accepts_numpy_integers():
    grid = Grid(nx=np.int64(5), ny=3, dx=1, dy=2)
    assert type(grid.nx) is int and type(grid.dx) is float
    with pytest.raises(AttributeError):
        grid.nx = 7


def test_terrain_checks_shape_and_keeps_a_read_only_copy():
    grid = Grid(nx=4, ny=3, dx=1.0, dy=1.0)
    with pytest.raises(ValueError, match=r"\(3, 4\)"):
        Terrain(z=np.zeros((4, 3)), grid=grid)
    source = np.zeros((3, 4), dtype=np.float32)
    terrain = Terrain(z=source, grid=grid, crs="EPSG:32651")
    assert terrain.z.dtype == np.float64 and terrain.metadata == {}
    source[0, 0] = 5.0
    assert terrain.z[0, 0] == 0.0
    with pytest.raises(ValueError):
        terrain.z[0, 0] = 1.0


# --- simple synthetic terrains ---------------------------------------------------------


def test_flat_and_inclined_plane():
    assert np.all(flat(5, 4, 1.0, elevation=3.5).z == 3.5)
    terrain = inclined_plane(11, 5, dx=0.5, slope_deg=30.0, x0=2.0)
    X, _ = terrain.grid.meshgrid()
    np.testing.assert_allclose(terrain.z, -X * math.tan(math.radians(30.0)), rtol=1e-15)
    assert terrain.z[0, -1] < terrain.z[0, 0]  # falls towards +X
    with pytest.raises(ValueError, match="slope_deg"):
        inclined_plane(5, 5, 1.0, slope_deg=90.0)


def test_bowl_is_centred_on_the_domain_by_default():
    terrain = make_terrain("parabolic_bowl", nx=21, ny=11, dx=1.0, curvature=0.2)
    j, i = np.unravel_index(np.argmin(terrain.z), terrain.z.shape)
    assert (j, i) == (5, 10)
    assert terrain.z[5, 0] == pytest.approx(0.2 * 10.0**2)


def test_make_terrain_rejects_unknown_kinds_and_parameters():
    with pytest.raises(ValueError) as err:
        make_terrain("volcano", nx=5)
    for kind in ("flat", "inclined_plane", "curved_chute", "parabolic_bowl", "rugged"):
        assert kind in str(err.value)
    with pytest.raises(ValueError, match="slope"):
        make_terrain("flat", nx=5, ny=5, dx=1.0, slope=3.0)
    assert make_terrain("curved_chute", nx=81, ny=37).grid.dx == 1.0


def test_test_surfaces_refuse_domains_reaching_the_radius():
    with pytest.raises(ValueError, match="radius"):
        cylinder_surface(21, 21, 1.0, radius=10.0)  # half-width 10.5
    with pytest.raises(ValueError, match="radius"):
        sphere_cap(21, 21, 0.5, radius=10.0)
    with pytest.raises(ValueError, match="axis"):
        cylinder_surface(5, 5, 0.1, radius=10.0, axis="z")


# --- curved chute (MODEL §6.1) ---------------------------------------------------------

PHI_S = math.radians(40.0)


def test_chute_base_elevation_is_continuous_at_the_kinks():
    for kink in (24.0, 34.0):
        below, above = chute_base_elevation([kink - 1e-9, kink + 1e-9])
        assert abs(above - below) < 1e-8, kink
    assert chute_base_elevation(34.0) == pytest.approx(-24 * math.tan(PHI_S) + 10 / PHI_S * math.log(math.cos(PHI_S)))
    assert chute_base_elevation(80.0) == chute_base_elevation(34.0)  # horizontal runout


def test_chute_base_slope_is_minus_tan_of_the_inclination():
    X = np.linspace(0.3, 79.7, 397)
    X = X[(np.abs(X - 24.0) > 0.01) & (np.abs(X - 34.0) > 0.01)]
    step = 1e-5
    slope = (chute_base_elevation(X + step) - chute_base_elevation(X - step)) / (2 * step)
    np.testing.assert_allclose(slope, -np.tan(chute_inclination(X)), rtol=0, atol=1e-8)
    assert chute_inclination(29.0) == pytest.approx(PHI_S / 2)


def test_chute_grid_channel_and_length_scale():
    terrain = curved_chute()
    grid = terrain.grid
    assert (grid.nx, grid.ny, grid.dx, grid.dy) == (161, 73, 0.5, 0.5)
    assert grid.x[-1] == 80.0 and grid.y[-1] == 36.0
    centre_row = terrain.z[36]
    assert grid.y[36] == 18.0
    np.testing.assert_allclose(centre_row, chute_base_elevation(grid.x), rtol=0, atol=1e-13)
    # channel at the side walls: (1/2)^2 / cos(phi) on the slope, nothing on the runout
    channel = 0.25 * chute_lateral_weight(grid.x) / np.cos(chute_inclination(grid.x))
    np.testing.assert_allclose(terrain.z[0] - centre_row, channel, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(terrain.z[-1], terrain.z[0], rtol=1e-15)  # symmetric about Y = 18
    assert terrain.z[0, 10] - centre_row[10] == pytest.approx(0.25 / math.cos(PHI_S))
    assert terrain.z[0, -1] == centre_row[-1]
    lab = curved_chute(length_scale=0.1)
    assert lab.grid.dx == pytest.approx(0.05) and lab.grid.x[-1] == pytest.approx(8.0)
    np.testing.assert_allclose(lab.z, 0.1 * terrain.z, rtol=1e-14)
    finer = curved_chute(nx=321, ny=145, dx=0.25)
    assert finer.grid.y[0] == 0.0 and finer.grid.y[-1] == 36.0


def fit_parabola_vertex_and_roots(x, h):
    """Vertex and roots of the parabola through the samples with h > 0 (exact for a cap)."""
    wet = h > 0
    a, b, c = np.polyfit(x[wet], h[wet], 2)
    vertex = -b / (2 * a)
    half_width = math.sqrt(b * b - 4 * a * c) / (2 * abs(a))
    return vertex, half_width, c - b * b / (4 * a)


@pytest.mark.parametrize("length_scale", [1.0, 0.1])
def test_chute_cap_is_placed_by_arc_length(length_scale):
    terrain = curved_chute(length_scale=length_scale)
    h = chute_cap(terrain.grid, terrain.z, length_scale=length_scale)
    L = length_scale
    centre_row = h[36]
    vertex, half_width, peak = fit_parabola_vertex_and_roots(terrain.grid.x, centre_row)
    assert vertex == pytest.approx(8.0 * math.cos(PHI_S) * L, rel=1e-9)  # X0 = 6.128
    assert vertex / L == pytest.approx(6.128, abs=5e-4)
    assert half_width == pytest.approx(4.0 * math.cos(PHI_S) * L, rel=1e-9)  # 3.064
    assert peak == pytest.approx(2.0 / math.cos(PHI_S) * L, rel=1e-9)  # h0 = 2.611
    across = h[:, 12]  # X = 6, across the slope: semi-axis 4 about Y = 18
    y_vertex, y_half, _ = fit_parabola_vertex_and_roots(terrain.grid.y, across)
    assert y_vertex == pytest.approx(18.0 * L, rel=1e-9)
    assert y_half == pytest.approx(math.sqrt(16.0 - (6.0 / math.cos(PHI_S) - 8.0) ** 2) * L, rel=1e-9)


def test_chute_cap_lies_wholly_on_the_constant_slope():
    # There xi = X / cos(phi_s) exactly; with xi = X the cap would reach X = 12 (A30).
    terrain = curved_chute()
    m = terrain_metrics(terrain.z, terrain.grid.dx, terrain.grid.dy)
    h = chute_cap(terrain.grid, terrain.z)
    assert np.all(h[:, terrain.grid.x > 10.0] == 0.0)
    assert np.all(h[:, terrain.grid.x < 3.0] == 0.0)
    np.testing.assert_allclose(m.zx[:, 1:48], -math.tan(PHI_S), rtol=1e-12)


# --- rugged terrain and smoothing ------------------------------------------------------


def test_rugged_is_deterministic_bounded_and_keeps_the_base_slope():
    kwargs = dict(nx=81, ny=61, dx=5.0, amplitude=4.0, base_slope_deg=20.0)
    first, again, other = rugged(**kwargs, seed=1), rugged(**kwargs, seed=1), rugged(**kwargs, seed=2)
    np.testing.assert_array_equal(first.z, again.z)
    assert np.max(np.abs(first.z - other.z)) > 1.0
    X, Y = first.grid.meshgrid()
    roughness = first.z + X * math.tan(math.radians(20.0))
    assert np.max(np.abs(roughness)) <= 4.0 * 1.01
    assert np.std(roughness) > 0.5
    coefficients, *_ = np.linalg.lstsq(
        np.column_stack([X.ravel(), Y.ravel(), np.ones(X.size)]), first.z.ravel(), rcond=None
    )
    fitted_slope = math.degrees(math.atan(-coefficients[0]))
    assert fitted_slope == pytest.approx(20.0, abs=1.0)
    # grid-scale noise is present: second differences far rougher than the smooth modes
    assert np.std(np.diff(first.z, 2, axis=1)) > 0.01


def test_binomial_smoothing_removes_the_checkerboard_and_keeps_planes_inside():
    j, i = np.indices((12, 15))
    checkerboard = (-1.0) ** (i + j)
    np.testing.assert_allclose(smooth_binomial(checkerboard, 1)[1:-1, 1:-1], 0.0, atol=1e-15)
    plane = 0.3 * i - 1.2 * j + 4.0
    smoothed = smooth_binomial(plane, 3)
    np.testing.assert_allclose(smoothed[3:-3, 3:-3], plane[3:-3, 3:-3], rtol=1e-14)
    np.testing.assert_array_equal(smooth_binomial(plane, 0), plane)
    np.testing.assert_allclose(smooth_binomial(np.full((5, 6), 2.5), 4), 2.5, rtol=1e-15)
    with pytest.raises(ValueError, match="passes"):
        smooth_binomial(plane, -1)


def test_smoothing_a_terrain_records_the_passes():
    terrain = rugged(30, 20, dx=2.0, seed=4)
    twice = smooth_terrain(smooth_terrain(terrain, 1), 2)
    assert twice.metadata["smoothing_passes"] == 3
    np.testing.assert_allclose(twice.z, smooth_binomial(terrain.z, 3), rtol=1e-15)
    rough = terrain_metrics(terrain.z, 2.0, 2.0)
    smooth = terrain_metrics(twice.z, 2.0, 2.0)
    assert np.std(smooth.zxx) < 0.5 * np.std(rough.zxx)


# --- release shapes --------------------------------------------------------------------


def test_paraboloid_cap_volume_matches_the_analytic_value():
    grid = Grid(nx=401, ny=301, dx=0.05, dy=0.05)
    rx, ry, height = 6.0, 4.0, 1.5
    h = paraboloid_cap(grid, x=10.0, y=7.5, radius_x=rx, radius_y=ry, height=height)
    volume = h.sum() * grid.cell_area
    exact = math.pi * rx * ry * height / 2
    assert abs(volume - exact) / exact < 1e-2
    assert h.max() == pytest.approx(height, rel=1e-3)
    coarse = Grid(nx=21, ny=16, dx=1.0, dy=1.0)
    coarse_volume = paraboloid_cap(coarse, 10.0, 7.5, rx, ry, height).sum() * coarse.cell_area
    assert abs(volume - exact) < abs(coarse_volume - exact) or abs(volume - exact) / exact < 1e-4


def test_cylinder_release_fills_cells_whose_centre_is_inside():
    grid = Grid(nx=11, ny=11, dx=1.0, dy=1.0)
    h = cylinder_release(grid, x=5.0, y=5.0, radius=2.0, height=3.0)
    assert set(np.unique(h)) == {0.0, 3.0}
    assert np.count_nonzero(h) == 13  # lattice points with i^2 + j^2 <= 4
    assert h[5, 7] == 3.0 and h[6, 7] == 0.0
