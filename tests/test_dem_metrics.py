"""Terrain metrics (MODEL.md §3.3, §3.4) against closed forms."""

import math
import subprocess
import sys

import numpy as np
import pytest

from warpflow.dem import (
    curvature,
    cylinder_surface,
    inclined_plane,
    pad_bed,
    parabolic_bowl,
    rugged,
    sphere_cap,
    surface_speed,
    terrain_metrics,
    vertical_to_normal,
)

ROUND_OFF = 1e-12
interior = (slice(1, -1), slice(1, -1))  # away from the linearly extrapolated ghost layer


def metrics_of(terrain):
    return terrain_metrics(terrain.z, terrain.grid.dx, terrain.grid.dy)


def observed_order(errors):
    """log2 of successive error ratios under halving of the spacing."""
    errors = np.asarray(errors)
    return np.log2(errors[:-1] / errors[1:])


# --- padding --------------------------------------------------------------------------


def test_pad_bed_reproduces_a_plane_exactly():
    x = 0.3 + 0.7 * np.arange(9)
    y = -1.0 + 0.4 * np.arange(6)
    X, Y = np.meshgrid(x, y)
    z = 2.0 - 0.8 * X + 1.7 * Y
    w = 3
    zp = pad_bed(z, width=w)
    assert zp.shape == (6 + 2 * w, 9 + 2 * w)
    xp = 0.3 + 0.7 * np.arange(-w, 9 + w)
    yp = -1.0 + 0.4 * np.arange(-w, 6 + w)
    Xp, Yp = np.meshgrid(xp, yp)
    np.testing.assert_allclose(zp, 2.0 - 0.8 * Xp + 1.7 * Yp, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(zp[w:-w, w:-w], z)


def test_pad_bed_continues_the_edge_slope_of_a_curved_bed():
    z = np.array([[0.0, 1.0, 4.0, 9.0]] * 3)  # X^2 along each row
    zp = pad_bed(z, width=2)
    np.testing.assert_array_equal(zp[2, :2], [2 * 0.0 - 2 * 1.0 + 0.0, 2 * 0.0 - 1.0])  # 3z0-2z1, 2z0-z1
    np.testing.assert_array_equal(zp[2, -2:], [2 * 9.0 - 4.0, 3 * 9.0 - 2 * 4.0])


def test_pad_bed_rejects_a_negative_width():
    with pytest.raises(ValueError, match="width"):
        pad_bed(np.zeros((4, 4)), width=-1)


# --- inclined plane: exact to round-off -------------------------------------------------


@pytest.mark.parametrize("slope_deg", [10.0, 30.0, 40.0])
def test_inclined_plane_metrics_are_exact(slope_deg):
    terrain = inclined_plane(17, 11, dx=0.5, dy=0.25, slope_deg=slope_deg)
    m = metrics_of(terrain)
    theta = math.radians(slope_deg)
    ones = np.ones(terrain.grid.shape)
    np.testing.assert_allclose(m.zx, -math.tan(theta) * ones, rtol=ROUND_OFF)
    np.testing.assert_allclose(m.jacobian, ones / math.cos(theta), rtol=ROUND_OFF)
    np.testing.assert_allclose(m.c, math.cos(theta) * ones, rtol=ROUND_OFF)
    np.testing.assert_allclose(m.normal_x, math.sin(theta) * ones, rtol=ROUND_OFF)
    np.testing.assert_allclose(m.a11, math.cos(theta) ** 2 * ones, rtol=ROUND_OFF)
    np.testing.assert_allclose(m.a22, ones, rtol=ROUND_OFF)
    np.testing.assert_allclose(m.cell_area_surface, ones * 0.5 * 0.25 / math.cos(theta), rtol=ROUND_OFF)
    scale = math.tan(theta) / 0.25**2  # round-off level of a second difference
    for exactly_zero in (m.zy, m.normal_y, m.a12):
        np.testing.assert_allclose(exactly_zero, 0.0, atol=ROUND_OFF)
    for second in (m.zxx, m.zxy, m.zyy):
        np.testing.assert_allclose(second, 0.0, atol=ROUND_OFF * scale)


def test_metrics_arrays_are_read_only():
    m = metrics_of(inclined_plane(5, 5, dx=1.0))
    with pytest.raises(ValueError):
        m.zx[0, 0] = 1.0


def test_metrics_refuse_missing_data():
    z = np.zeros((5, 5))
    z[2, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        terrain_metrics(z, 1.0, 1.0)


# --- curved surfaces: analytic values and second-order convergence ----------------------

RADIUS = 10.0
SIDE = 8.0  # domain [-4, 4]^2, corner distance 5.7 < R/sqrt(2)
RESOLUTIONS = (21, 41, 81)  # nested: the coarse nodes are nodes of every finer grid


def sphere_exact(X, Y):
    s = np.sqrt(RADIUS**2 - X**2 - Y**2)
    return {
        "zx": -X / s,
        "zy": -Y / s,
        "zxx": -(RADIUS**2 - Y**2) / s**3,
        "zxy": -X * Y / s**3,
        "zyy": -(RADIUS**2 - X**2) / s**3,
        "jacobian": RADIUS / s,
        "normal_x": X / RADIUS,
        "normal_y": Y / RADIUS,
        "c": s / RADIUS,
    }


def cylinder_exact(X, Y):
    s = np.sqrt(RADIUS**2 - Y**2)
    zeros = np.zeros_like(X)
    return {
        "zx": zeros,
        "zy": -Y / s,
        "zxx": zeros,
        "zxy": zeros,
        "zyy": -(RADIUS**2) / s**3,
        "jacobian": RADIUS / s,
        "normal_x": zeros,
        "normal_y": Y / RADIUS,
        "c": s / RADIUS,
    }


def coarse_interior_nodes(n):
    """Index of the coarsest grid's interior nodes within a nested grid of n x n nodes."""
    stride = (n - 1) // (RESOLUTIONS[0] - 1)
    return (slice(stride, -stride, stride), slice(stride, -stride, stride))


def errors_under_refinement(make, exact, names):
    """Max error on the coarse grid's interior nodes, for each resolution."""
    errors = {name: [] for name in names}
    for n in RESOLUTIONS:
        terrain = make(n)
        m = metrics_of(terrain)
        pick = coarse_interior_nodes(n)
        X, Y = terrain.grid.meshgrid()
        reference = exact(X[pick], Y[pick])
        for name in names:
            errors[name].append(np.max(np.abs(getattr(m, name)[pick] - reference[name])))
    return errors


SPHERE_FIELDS = ["zx", "zy", "zxx", "zxy", "zyy", "jacobian", "normal_x", "normal_y", "c"]


def test_sphere_cap_metrics_converge_at_second_order():
    errors = errors_under_refinement(
        lambda n: sphere_cap(n, n, SIDE / (n - 1), RADIUS), sphere_exact, SPHERE_FIELDS
    )
    for name in SPHERE_FIELDS:
        assert errors[name][-1] < 1e-3, (name, errors[name])
        orders = observed_order(errors[name])
        assert np.all((orders > 1.8) & (orders < 2.2)), (name, orders)


def test_cylinder_metrics_converge_at_second_order_and_are_exact_along_the_axis():
    errors = errors_under_refinement(
        lambda n: cylinder_surface(n, n, SIDE / (n - 1), RADIUS, axis="x"),
        cylinder_exact,
        ["zy", "zyy", "jacobian", "normal_y", "c", "zx", "zxx", "zxy"],
    )
    for name in ("zy", "zyy", "jacobian", "normal_y", "c"):
        orders = observed_order(errors[name])
        assert np.all((orders > 1.8) & (orders < 2.2)), (name, orders)
    for name in ("zx", "zxx", "zxy"):  # z does not vary along the axis
        assert max(errors[name]) < 1e-10, (name, errors[name])


def test_cylinder_about_y_is_the_transpose():
    along_x = metrics_of(cylinder_surface(21, 21, 0.4, RADIUS, axis="x"))
    along_y = metrics_of(cylinder_surface(21, 21, 0.4, RADIUS, axis="y"))
    np.testing.assert_allclose(along_y.zxx, along_x.zyy.T, rtol=1e-14)
    np.testing.assert_allclose(along_y.normal_x, along_x.normal_y.T, rtol=1e-14)


def test_curvature_sums_over_x_y_and_z_on_a_sphere():
    # On a sphere n = r/R, so v_j d_j n_i = v_i/R and kappa = |v|^2/R with the 3-D speed.
    # A sum over X and Y alone would give (vx^2 + vy^2)/R instead.
    vx, vy = 1.3, -0.7
    errors = []
    for n in RESOLUTIONS:
        terrain = sphere_cap(n, n, SIDE / (n - 1), RADIUS)
        m = metrics_of(terrain)
        X, Y = terrain.grid.meshgrid()
        exact_zx, exact_zy = sphere_exact(X, Y)["zx"], sphere_exact(X, Y)["zy"]
        expected = (vx**2 + vy**2 + (exact_zx * vx + exact_zy * vy) ** 2) / RADIUS
        pick = coarse_interior_nodes(n)
        errors.append(np.max(np.abs(curvature(m, vx, vy)[pick] - expected[pick])))
        horizontal_only = (vx**2 + vy**2) / RADIUS
    assert errors[-1] < 1e-4
    assert np.max(np.abs(expected - horizontal_only)) > 100 * errors[-1]
    orders = observed_order(errors)
    assert np.all((orders > 1.8) & (orders < 2.2)), orders


def test_bowl_curvature_matches_the_closed_form():
    a = 0.05
    terrain = parabolic_bowl(31, 25, dx=0.5, curvature=a)
    m = metrics_of(terrain)
    X, Y = terrain.grid.meshgrid()
    xc, yc = terrain.metadata["center"]
    c_exact = 1.0 / np.sqrt(1.0 + (2 * a * (X - xc)) ** 2 + (2 * a * (Y - yc)) ** 2)
    rng = np.random.default_rng(3)
    vx, vy = rng.normal(size=(2,) + terrain.grid.shape)
    expected = -c_exact * (2 * a * vx**2 + 2 * a * vy**2)
    np.testing.assert_allclose(curvature(m, vx, vy)[interior], expected[interior], rtol=1e-12)
    assert np.all(curvature(m, vx, vy)[interior] < 0)  # concave bed: kappa < 0


def test_surface_speed_is_the_length_of_the_tangent_vector():
    terrain = inclined_plane(7, 7, dx=1.0, slope_deg=30.0)
    m = metrics_of(terrain)
    # moving straight down the slope at horizontal speed u: 3-D speed u/cos(theta)
    np.testing.assert_allclose(surface_speed(m, 2.0, 0.0), 2.0 / math.cos(math.radians(30.0)), rtol=1e-14)
    np.testing.assert_allclose(surface_speed(m, 0.0, 2.0), 2.0, rtol=1e-14)


# --- algebraic identities on a rough bed -----------------------------------------------


@pytest.fixture
def rough_metrics():
    terrain = rugged(40, 30, dx=2.0, amplitude=6.0, base_slope_deg=35.0, seed=7)
    return metrics_of(terrain)


def test_A_is_the_inverse_of_the_metric_tensor(rough_metrics):
    m = rough_metrics
    g = np.stack(
        [
            np.stack([1 + m.zx**2, m.zx * m.zy], axis=-1),
            np.stack([m.zx * m.zy, 1 + m.zy**2], axis=-1),
        ],
        axis=-2,
    )
    A = np.stack([np.stack([m.a11, m.a12], axis=-1), np.stack([m.a12, m.a22], axis=-1)], axis=-2)
    assert np.max(np.abs(m.zx)) > 1.0  # the identities are tested on steep ground too
    np.testing.assert_allclose(A @ g, np.broadcast_to(np.eye(2), A.shape), rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.jacobian * m.c, 1.0, rtol=1e-15)
    np.testing.assert_allclose(m.normal_x**2 + m.normal_y**2 + m.c**2, 1.0, rtol=1e-14)


def test_gravity_identity_c_n_equals_minus_surface_gradient_of_z(rough_metrics):
    # MODEL §9 intro: J h c n_i = -J h (grad_s z_b)_i with (grad_s z_b)_i = A_{1i} zx + A_{2i} zy.
    m = rough_metrics
    np.testing.assert_allclose(m.c * m.normal_x, -(m.a11 * m.zx + m.a12 * m.zy), rtol=0, atol=1e-15)
    np.testing.assert_allclose(m.c * m.normal_y, -(m.a12 * m.zx + m.a22 * m.zy), rtol=0, atol=1e-15)


def test_vertical_column_to_normal_thickness():
    m = metrics_of(inclined_plane(5, 5, dx=1.0, slope_deg=60.0))
    np.testing.assert_allclose(vertical_to_normal(np.full((5, 5), 2.0), m), 1.0, rtol=1e-14)


# --- layering --------------------------------------------------------------------------


def test_importing_dem_loads_no_warp():
    code = "import sys, warpflow.dem; assert 'warp' not in sys.modules, 'warp imported'; print('ok')"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "ok" in result.stdout, result.stderr
