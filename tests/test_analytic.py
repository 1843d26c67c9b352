"""Checks of the exact reference solutions in warpflow.analytic.

Each solution is checked against the equations it claims to solve: conservation of mass,
jump conditions at the shock, the PDE residual of the smooth parts (which must fall like
dx^2 for centred differences of an exact solution), and the limits that tie the solutions
together (Stoker -> Ritter, Mangeney -> Ritter).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpflow import analytic

G = 9.81


def _trapezoid(y: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def _pde_residual(solution, s: np.ndarray, t: float, dx: float, g_normal: float, accel: float):
    """Centred-difference residuals of h_t + (hu)_s = 0 and
    (hu)_t + (hu^2 + g_normal h^2/2)_s = accel h at the points s, time t."""
    dt = 0.1 * dx

    def fluxes(s_eval, t_eval):
        h, u = solution(s_eval, t_eval)
        return h, h * u, h * u * u + 0.5 * g_normal * h * h

    h_next, q_next, _ = fluxes(s, t + dt)
    h_prev, q_prev, _ = fluxes(s, t - dt)
    _, q_right, f_right = fluxes(s + dx, t)
    _, q_left, f_left = fluxes(s - dx, t)
    h_here, _, _ = fluxes(s, t)
    mass = (h_next - h_prev) / (2 * dt) + (q_right - q_left) / (2 * dx)
    momentum = (q_next - q_prev) / (2 * dt) + (f_right - f_left) / (2 * dx) - accel * h_here
    return np.max(np.abs(mass)), np.max(np.abs(momentum))


def _observed_orders(solution, s, t, g_normal, accel, dx0):
    residuals = np.array([_pde_residual(solution, s, t, dx0 / 2**k, g_normal, accel) for k in range(3)])
    assert np.all(residuals > 0.0), "residual vanished: the test would not measure anything"
    return np.log2(residuals[:-1] / residuals[1:])  # rows: refinements, columns: mass, momentum


# --------------------------------------------------------------------------------------
# Ritter
# --------------------------------------------------------------------------------------


def test_ritter_edges_and_dam_value():
    h0, t = 2.0, 0.7
    c0 = math.sqrt(G * h0)
    x = np.array([-c0 * t - 1e-9, 0.0, 2 * c0 * t - 1e-9, 2 * c0 * t + 1e-9])
    h, u = analytic.ritter(x, t, h0)
    np.testing.assert_allclose(h[:2], [h0, 4 * h0 / 9], rtol=1e-12)  # depth at the dam: 4/9 h0
    np.testing.assert_allclose(u[1], 2 * c0 / 3, rtol=1e-12)
    assert 0.0 < h[2] < 1e-15 and h[3] == 0.0
    h_init, u_init = analytic.ritter(np.array([-1.0, 1.0]), 0.0, h0)
    np.testing.assert_array_equal(h_init, [h0, 0.0])
    np.testing.assert_array_equal(u_init, [0.0, 0.0])


@pytest.mark.parametrize("t", [0.3, 1.0, 2.0])
def test_ritter_conserves_mass(t):
    h0, x0 = 1.0, 3.0
    x = np.linspace(x0 - 20.0, x0 + 20.0, 2_000_001)  # the waves stay inside up to t = 2
    h, _ = analytic.ritter(x, t, h0, x0=x0)
    assert abs(_trapezoid(h, x) - 20.0 * h0) < 1e-6 * 20.0 * h0


def test_ritter_pde_residual_is_second_order():
    h0, t = 1.0, 1.0
    c0 = math.sqrt(G * h0)
    s = np.linspace(-0.7 * c0 * t, 1.7 * c0 * t, 41)

    def solution(x, tt):
        return analytic.ritter(x, tt, h0)

    orders = _observed_orders(solution, s, t, G, 0.0, dx0=0.02)
    assert np.all((orders > 1.8) & (orders < 2.2)), orders


# --------------------------------------------------------------------------------------
# Stoker
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("h_right", [0.9, 0.5, 0.1, 1e-2, 1e-4, 1e-8])
def test_stoker_middle_state_jump_conditions(h_right):
    h_left = 1.0
    h_m, u_m, speed = analytic.stoker_middle_state(h_left, h_right, G)
    mass_jump = speed * (h_m - h_right) - (h_m * u_m - 0.0)
    momentum_jump = speed * (h_m * u_m - 0.0) - (h_m * u_m**2 + 0.5 * G * h_m**2 - 0.5 * G * h_right**2)
    assert abs(mass_jump) <= 1e-10 * math.sqrt(G * h_left) * h_left
    assert abs(momentum_jump) <= 1e-10 * 0.5 * G * h_left**2
    invariant = u_m + 2 * math.sqrt(G * h_m) - 2 * math.sqrt(G * h_left)
    assert abs(invariant) <= 1e-10 * math.sqrt(G * h_left)
    # Lax entropy condition for a right-facing shock: characteristics run into it.
    assert math.sqrt(G * h_right) < speed < u_m + math.sqrt(G * h_m)
    assert h_right < h_m < h_left


def test_stoker_middle_state_limits_and_bad_input():
    assert analytic.stoker_middle_state(1.0, 0.0, G) == (0.0, 2 * math.sqrt(G), 2 * math.sqrt(G))
    assert analytic.stoker_middle_state(1.0, 1.0, G) == (1.0, 0.0, math.sqrt(G))
    with pytest.raises(ValueError, match="h_right"):
        analytic.stoker_middle_state(1.0, 2.0, G)


@pytest.mark.parametrize("t", [0.5, 1.5])
def test_stoker_conserves_mass(t):
    h_left, h_right, x0 = 1.0, 0.2, 0.0
    x = np.linspace(-20.0, 20.0, 4_000_001)
    h, _ = analytic.stoker(x, t, h_left, h_right, x0=x0)
    exact = 20.0 * h_left + 20.0 * h_right  # the velocity is zero at both window ends
    assert abs(_trapezoid(h, x) - exact) < 1e-6 * exact


def test_stoker_wave_structure():
    h_left, h_right, t = 1.0, 0.3, 1.0
    h_m, u_m, speed = analytic.stoker_middle_state(h_left, h_right, G)
    tail = (u_m - math.sqrt(G * h_m)) * t
    x = np.array([tail - 1e-9, tail + 1e-9, speed * t - 1e-9, speed * t + 1e-9])
    h, u = analytic.stoker(x, t, h_left, h_right)
    np.testing.assert_allclose(h[:3], h_m, rtol=1e-8)  # fan joins the middle state continuously
    np.testing.assert_allclose(u[:3], u_m, rtol=1e-8)
    assert h[3] == h_right and u[3] == 0.0


def test_stoker_tends_to_ritter():
    h_left, t = 1.0, 1.0
    x = np.linspace(-10.0, 10.0, 200_001)
    dx = x[1] - x[0]
    h_ritter, u_ritter = analytic.ritter(x, t, h_left)
    differences = []
    for h_right in [1e-2, 1e-4, 1e-6, 1e-8]:
        h, u = analytic.stoker(x, t, h_left, h_right)
        differences.append(np.sum(np.abs(h - h_ritter)) * dx + np.sum(np.abs(h * u - h_ritter * u_ritter)) * dx)
    differences = np.array(differences)
    assert np.all(np.diff(differences) < 0.0), differences
    assert differences[-1] < 2e-3 * differences[0]
    np.testing.assert_array_equal(analytic.stoker(x, t, h_left, 0.0)[0], h_ritter)


def test_stoker_pde_residual_in_fan_is_second_order():
    h_left, h_right, t = 1.0, 0.05, 1.0
    h_m, u_m, _ = analytic.stoker_middle_state(h_left, h_right, G)
    tail = u_m - math.sqrt(G * h_m)
    c_l = math.sqrt(G * h_left)
    s = np.linspace(-0.8 * c_l * t, tail * t - 0.2, 41)

    def solution(x, tt):
        return analytic.stoker(x, tt, h_left, h_right)

    orders = _observed_orders(solution, s, t, G, 0.0, dx0=0.02)
    assert np.all((orders > 1.8) & (orders < 2.2)), orders


# --------------------------------------------------------------------------------------
# Mangeney et al. (2000)
# --------------------------------------------------------------------------------------


def test_mangeney_flat_frictionless_is_ritter():
    x = np.linspace(-15.0, 15.0, 3001)
    for t in [0.0, 0.4, 1.3]:
        h_m, u_m = analytic.mangeney(x, t, 1.5, 0.0, 0.0, s0=1.0)
        h_r, u_r = analytic.ritter(x, t, 1.5, x0=1.0)
        np.testing.assert_allclose(h_m, h_r, rtol=0, atol=1e-15)
        np.testing.assert_allclose(u_m, u_r, rtol=0, atol=1e-15)


@pytest.mark.parametrize("theta_deg, delta_deg", [(35.0, 20.0), (25.0, 25.0), (10.0, 0.0), (-10.0, 0.0)])
def test_mangeney_conserves_mass(theta_deg, delta_deg):
    h0, s0, t = 1.0, 0.0, 1.5
    m = analytic.mangeney_acceleration(theta_deg, delta_deg, G)
    s_rear = s0 - 20.0
    s = np.linspace(s_rear, s0 + 60.0, 2_000_001)
    assert analytic.mangeney_front(t, h0, theta_deg, delta_deg, s0) < s[-1]
    h, u = analytic.mangeney(s, t, h0, theta_deg, delta_deg, s0=s0)
    assert h[0] == h0 and u[0] == pytest.approx(m * t, abs=1e-14)
    # Fixed window: the rigidly sliding reservoir carries h0 * m t through the rear end.
    inflow = h0 * 0.5 * m * t * t
    assert abs(_trapezoid(h, s) - (20.0 * h0 + inflow)) < 1e-6 * 20.0 * h0
    # Material window: its rear end moves with the reservoir, so the mass inside is fixed.
    s_material = np.linspace(s_rear + 0.5 * m * t * t, s0 + 60.0, 2_000_001)
    h_material, _ = analytic.mangeney(s_material, t, h0, theta_deg, delta_deg, s0=s0)
    assert abs(_trapezoid(h_material, s_material) - 20.0 * h0) < 1e-6 * 20.0 * h0


def test_mangeney_front_position():
    h0, theta_deg, delta_deg, s0, t = 0.5, 30.0, 18.0, 2.0, 0.8
    front = analytic.mangeney_front(t, h0, theta_deg, delta_deg, s0)
    c0 = math.sqrt(G * math.cos(math.radians(theta_deg)) * h0)
    m = G * (math.sin(math.radians(theta_deg)) - math.tan(math.radians(delta_deg)) * math.cos(math.radians(theta_deg)))
    assert front == pytest.approx(s0 + 2 * c0 * t + 0.5 * m * t * t, rel=1e-14)
    h, u = analytic.mangeney(np.array([front - 1e-6, front + 1e-6]), t, h0, theta_deg, delta_deg, s0)
    assert 0.0 < h[0] < 1e-12 and h[1] == 0.0
    assert u[0] == pytest.approx(2 * c0 + m * t, rel=1e-6)  # the front moves at ds_f/dt


def test_mangeney_pde_residual_is_second_order():
    h0, theta_deg, delta_deg, t = 1.0, 35.0, 22.0, 1.0
    theta = math.radians(theta_deg)
    m = analytic.mangeney_acceleration(theta_deg, delta_deg, G)
    c0 = math.sqrt(G * math.cos(theta) * h0)
    s = 0.5 * m * t * t + np.linspace(-0.7 * c0 * t, 1.7 * c0 * t, 41)

    def solution(x, tt):
        return analytic.mangeney(x, tt, h0, theta_deg, delta_deg)

    orders = _observed_orders(solution, s, t, G * math.cos(theta), m, dx0=0.02)
    assert np.all((orders > 1.8) & (orders < 2.2)), orders
    # The sliding reservoir solves the equations exactly (up to round-off).
    behind = -c0 * t + 0.5 * m * t * t - 1.0 - np.linspace(0.0, 5.0, 11)
    mass, momentum = _pde_residual(solution, behind, t, 0.01, G * math.cos(theta), m)
    assert mass < 1e-9 and momentum < 1e-9


def test_mangeney_rejects_theta_below_delta():
    with pytest.raises(ValueError, match="theta_deg >= delta_deg"):
        analytic.mangeney(np.zeros(3), 1.0, 1.0, 15.0, 20.0)
    with pytest.raises(ValueError, match="theta_deg >= delta_deg"):
        analytic.mangeney_front(1.0, 1.0, 15.0, 20.0)


# --------------------------------------------------------------------------------------
# Savage-Hutter parabolic cap
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("theta_deg", [0.0, 35.0])
def test_cap_half_length_matches_closed_form(theta_deg):
    h_c0, length0 = 0.3, 1.5
    c = math.cos(math.radians(theta_deg))
    a = 2 * G * c * h_c0 * length0
    timescale = length0 / (2 * math.sqrt(G * c * h_c0))
    for phi in [0.05, 0.5, 1.2, 2.5]:
        t = timescale * (phi + math.sinh(phi) * math.cosh(phi))
        length_exact = length0 * math.cosh(phi) ** 2
        rate_exact = math.sqrt(2 * a * (1 / length0 - 1 / length_exact))
        length, rate = analytic.cap_half_length(t, h_c0, length0, theta_deg, G)
        assert abs(length - length_exact) <= 1e-10 * length_exact
        assert abs(rate - rate_exact) <= 1e-10 * rate_exact


@pytest.mark.parametrize("theta_deg, delta_deg", [(0.0, 0.0), (40.0, 20.0), (-20.0, 0.0)])
def test_cap_conserves_mass(theta_deg, delta_deg):
    h_c0, length0, s_c0 = 0.2, 2.0, 1.0
    area = 4.0 / 3.0 * h_c0 * length0
    for t in [0.0, 0.5, 2.0]:
        s = np.linspace(-60.0, 60.0, 2_400_001)
        h, _ = analytic.savage_hutter_cap(s, t, h_c0, length0, theta_deg, delta_deg, s_c0=s_c0)
        assert h[0] == 0.0 and h[-1] == 0.0
        assert abs(_trapezoid(h, s) - area) < 1e-6 * area


def test_cap_initial_state_and_centre_motion():
    h_c0, length0, theta_deg, delta_deg, s_c0 = 0.2, 2.0, 40.0, 20.0, 1.0
    s = np.linspace(-2.0, 4.0, 61)
    h, u = analytic.savage_hutter_cap(s, 0.0, h_c0, length0, theta_deg, delta_deg, s_c0=s_c0)
    np.testing.assert_allclose(h, h_c0 * np.clip(1 - ((s - s_c0) / length0) ** 2, 0, None), atol=1e-15)
    np.testing.assert_array_equal(u, 0.0)
    t = 1.3
    m = analytic.mangeney_acceleration(theta_deg, delta_deg, G)
    centre = s_c0 + 0.5 * m * t * t
    h, u = analytic.savage_hutter_cap(np.array([centre]), t, h_c0, length0, theta_deg, delta_deg, s_c0=s_c0)
    length, _ = analytic.cap_half_length(t, h_c0, length0, theta_deg, G)
    assert h[0] == pytest.approx(h_c0 * length0 / length, rel=1e-12)
    assert u[0] == pytest.approx(m * t, rel=1e-12)


@pytest.mark.parametrize("theta_deg, delta_deg", [(0.0, 0.0), (40.0, 20.0)])
def test_cap_pde_residual_is_second_order(theta_deg, delta_deg):
    h_c0, length0, t = 0.2, 2.0, 0.8
    theta = math.radians(theta_deg)
    m = analytic.mangeney_acceleration(theta_deg, delta_deg, G)
    length, _ = analytic.cap_half_length(t, h_c0, length0, theta_deg, G)
    s = 0.5 * m * t * t + length * np.linspace(-0.8, 0.8, 33)

    def solution(x, tt):
        return analytic.savage_hutter_cap(x, tt, h_c0, length0, theta_deg, delta_deg)

    orders = _observed_orders(solution, s, t, G * math.cos(theta), m, dx0=0.02)
    assert np.all((orders > 1.8) & (orders < 2.2)), orders


def test_cap_rear_keeps_sliding_downslope():
    # At the validity limit tan(theta) - tan(delta) = 2 h_c0 / L0 the rear speed stays >= 0.
    h_c0, length0, theta_deg = 0.2, 2.0, 40.0
    delta_deg = math.degrees(math.atan(math.tan(math.radians(theta_deg)) - 2 * h_c0 / length0))
    m = analytic.mangeney_acceleration(theta_deg, delta_deg, G)
    for t in [0.01, 0.3, 1.0, 3.0]:
        _, rate = analytic.cap_half_length(t, h_c0, length0, theta_deg, G)
        assert m * t - rate >= -1e-12
    with pytest.raises(ValueError, match="rear of the cap"):
        analytic.savage_hutter_cap(np.zeros(2), 1.0, h_c0, length0, theta_deg, delta_deg + 0.5)


# --------------------------------------------------------------------------------------
# slope <-> grid mapping
# --------------------------------------------------------------------------------------


def test_slope_to_grid_preserves_mass_and_momentum():
    theta_deg, delta_deg, t = 35.0, 15.0, 0.6
    cos_theta = math.cos(math.radians(theta_deg))
    X = np.linspace(-10.0, 30.0, 400_001)
    s = analytic.grid_to_slope(X, theta_deg)
    np.testing.assert_allclose(analytic.slope_to_grid(s, theta_deg), X, rtol=1e-15, atol=1e-13)
    h, u = analytic.savage_hutter_cap(s, t, 0.2, 2.0, theta_deg, delta_deg, s_c0=5.0)
    v_X = analytic.slope_velocity_to_grid(u, theta_deg)
    jacobian = 1.0 / cos_theta  # J = sqrt(1 + z_X^2) on z = -X tan(theta)
    area = 4.0 / 3.0 * 0.2 * 2.0
    assert abs(_trapezoid(jacobian * h, X) - area) < 1e-6 * area
    # The solver's momentum J h v_X = h u per unit X, so its total is the horizontal part,
    # cos(theta) times the along-slope momentum integral(h u ds).
    momentum_slope = _trapezoid(h * u, s)
    assert abs(_trapezoid(jacobian * h * v_X, X) - cos_theta * momentum_slope) < 1e-6 * momentum_slope
    np.testing.assert_allclose(v_X * jacobian, u, rtol=1e-14)
