"""Term-by-term checks of the two-phase model (kernels/two_phase.py, MODEL §4, §5, §9).

Each test isolates one term on a state where the others vanish and compares with an exact
reference: the drag and pore-pressure relaxation rates, the inclined-plane acceleration of
MODEL §8.1, the reduction to the single-phase fluid scheme, the identity of the model levels
when the extra fields are switched off by their numbers, objectivity of the hypoplastic
source, conservation, positivity and the states at rest. Everything runs in scaled units
(g = 1, L = 1), so the host conversions are the identity.

Only the specialisations in ``OPTIONS`` are compiled (a Warp module build each per process).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpflow.kernels.single_phase import SinglePhaseOptions
from warpflow.kernels.two_phase import TwoPhaseOptions
from warpflow.solver import Boundaries, SinglePhaseParameters, SinglePhaseSolver
from warpflow.two_phase_solver import TwoPhaseParameters, TwoPhaseSolver

OPTIONS = {
    "two_phase": TwoPhaseOptions(precision="float64"),
    "pore": TwoPhaseOptions(precision="float64", pore_pressure=True),
    "hypo": TwoPhaseOptions(precision="float64", hypoplasticity=True),
    "full": TwoPhaseOptions(precision="float64", pore_pressure=True, hypoplasticity=True),
}
OPEN = Boundaries()
WALLS = Boundaries(west=True, east=True, south=True, north=True)
STRIP = Boundaries(south=True, north=True)

# Table B (dam break) in scaled units; dry and desingularisation depths as the scenes use them
DAM = dict(gravity=1.0, length_scale=1.0, density_ratio=1 / 2.4, drag_coefficient=12.0, viscous_number=300.0,
           navier_number=40.0, basal_friction_deg=36.0, dry_depth=1e-4, desingularisation_depth=1e-3)


def solver(level, z, dx, boundaries=OPEN, **parameters) -> TwoPhaseSolver:
    prm = TwoPhaseParameters(**{**dict(gravity=1.0, length_scale=1.0, dry_depth=1e-4,
                                       desingularisation_depth=1e-3), **parameters})
    return TwoPhaseSolver(np.asarray(z, float), dx, dx, OPTIONS[level], prm, boundaries, "rk2", "cpu")


def steps(s, n):
    for _ in range(n):
        s.step(1e30)


def dam_break_bed(nx=60, ny=4, dx=0.1):
    x = (np.arange(nx) + 0.5) * dx
    z = 0.15 * np.exp(-((x - 3.5) / 0.5) ** 2) - 0.02 * x  # a bump on a gentle slope
    h = np.where(x < 2.0, np.maximum(0.0, 0.8 - z), 0.0)
    return np.repeat(z[None], ny, 0), np.repeat(h[None], ny, 0), dx


# ------------------------------------------------------------------ exchange terms


def test_drag_relaxes_the_slip_at_the_analytic_rate():
    """Uniform layer, no gradients: d(v_s - v_f)/dt = -c_D (nu_s + nu_f / r)(v_s - v_f) (MODEL §4.2-4.3),
    r nu_s v_s + nu_f v_f conserved. The exchange is implicit on each stage output with the stage's
    share of dt, so the factor per step is (1 + 1/(1 + x))/2 / (1 + x/2), x = lambda dt, exactly;
    its continuous limit is exp(-lambda t).

    The open boundaries admit outflow only, so the solid's inflow at the west side and the fluid's
    at the east are cut: the strip is long enough (120 columns) that the middle 16, which are
    measured, lie outside the numerical domain of dependence of both sides (4 cells per step)
    for the 12 steps run."""
    nu, alpha, cd = 0.6, 0.4, 5.0
    shape = (6, 120)
    middle = (slice(None), slice(52, 68))
    s = solver("two_phase", np.zeros(shape), 1.0, drag_coefficient=cd, navier_number=0.0,
               viscous_number=math.inf, density_ratio=alpha, basal_friction_deg=1e-12)
    s.set_state(np.full(shape, 1.0), 0.3, 0.0, solid_fraction=nu, fluid_velocity_x=-0.2)
    lam = cd * (nu + (1 - nu) * alpha)
    r = 1 / alpha
    mix0 = r * nu * 0.3 + (1 - nu) * -0.2
    t, predicted = 0.0, 0.5
    errors = []
    for _ in range(12):
        s.step(1e30)
        dt = s.last_dt
        t += dt
        predicted *= 0.5 * (1 + 1 / (1 + lam * dt)) / (1 + 0.5 * lam * dt)
        slip = (s.solid_velocity()[0] - s.fluid_velocity()[0])[middle]
        assert np.ptp(slip) == 0.0  # uniform: no spurious gradients
        assert slip[2, 2] == pytest.approx(predicted, rel=1e-12)
        errors.append(abs(slip[2, 2] / 0.5 - math.exp(-lam * t)))
        mix = r * nu * s.solid_velocity()[0][middle][2, 2] + (1 - nu) * s.fluid_velocity()[0][middle][2, 2]
        assert mix == pytest.approx(mix0, rel=1e-13)
    # first order in lambda dt against the exponential (local error (lambda dt)^2)
    assert max(errors) < 2.0 * lam * dt
    assert t > 1.0 / lam  # the slip has decayed by more than e


def test_large_drag_does_not_limit_the_step():
    """dt stays the CFL step for c_D = 1e6 (point-implicit 2x2 exchange) and the phases lock
    (measured away from the outflow-only boundaries, which cut each phase's inflow: the middle
    columns lie outside their domain of dependence for the one step)."""
    s = solver("two_phase", np.zeros((6, 16)), 1.0, drag_coefficient=1e6, navier_number=0.0,
               viscous_number=math.inf, basal_friction_deg=1e-12)
    s.set_state(np.full((6, 16), 1.0), 0.3, 0.0, solid_fraction=0.5, fluid_velocity_x=-0.2)
    s.step(1e30)
    assert s.last_dt == pytest.approx(0.1 * 1.0 / (0.3 + 1.0), rel=1e-12)
    slip = (s.solid_velocity()[0] - s.fluid_velocity()[0])[:, 6:10]
    assert np.abs(slip).max() < 1e-5  # L-stable: locked within the first step
    assert np.all(np.isfinite(s.interior("msx")))


def test_inclined_plane_acceleration():
    """MODEL §8.1: a uniform thick layer on a plane of angle theta with strong drag accelerates as
    dv_X/dt = a cos(theta), a = [r nu_s (sin theta - tan delta (1 - alpha) cos theta) + nu_f sin theta]
    / (r nu_s + nu_f).

    The upstream (west) boundary admits no inflow, so a rarefaction enters from it at about
    v + c (12 m in the 2 s); the velocity is measured downstream of it, in columns 36-43 of 48."""
    theta, delta, alpha, nu = math.radians(35.0), 25.0, 0.4, 0.5
    nx, dx = 48, 1.0
    x = np.arange(nx) * dx
    z = np.repeat((-x * math.tan(theta))[None], 5, 0)
    s = solver("two_phase", z, dx, drag_coefficient=1e3, navier_number=0.0, viscous_number=math.inf,
               density_ratio=alpha, basal_friction_deg=delta)
    s.set_state(np.full(z.shape, 2.0), 0.0, 0.0, solid_fraction=nu)
    r = 1 / alpha
    a = (r * nu * (math.sin(theta) - math.tan(math.radians(delta)) * (1 - alpha) * math.cos(theta))
         + (1 - nu) * math.sin(theta)) / (r * nu + 1 - nu)
    while s.time < 2.0:
        s.step(2.0)
    vx = s.velocity()[0][:, 36:44]
    assert np.ptp(vx) < 1e-12 * abs(vx).max()
    assert vx[2, 3] == pytest.approx(a * math.cos(theta) * 2.0, rel=1e-10)
    # strong drag: the phases move together to O(1/c_D)
    assert abs(s.solid_velocity()[0][2, 39] - s.fluid_velocity()[0][2, 39]) < 1e-3 * vx[2, 3]


# ------------------------------------------------------------------ reductions


def _fluid_pair(z, h, dx, boundaries):
    two = solver("two_phase", z, dx, boundaries, viscous_number=math.inf, navier_number=0.0, drag_coefficient=12.0)
    two.set_state(h, 0.0, 0.0, solid_fraction=0.0)
    one = SinglePhaseSolver(z, dx, dx, SinglePhaseOptions(precision="float64", model="fluid"),
                            SinglePhaseParameters(gravity=1.0, dry_depth=1e-4, desingularisation_depth=1e-3),
                            boundaries, "rk2", "cpu")
    one.set_state(h)
    return one, two


def test_pure_fluid_is_the_single_phase_fluid_scheme():
    """nu_s = 0 (no viscosity, no Navier friction): the two-phase fluid runs the single-phase
    shallow-water scheme. A wave over a bump in a walled basin (wet everywhere) for 300 steps.

    The pressure-gravity, flux and wet/dry code is the same arithmetic: with the single-phase
    kernel's Riemann-invariant velocity bound (a guard the two-phase kernel does not have, see
    docs/MODEL_NOTES.md) removed, the two agree to 4e-16. That bound also acts in this smooth
    flow, so the stated tolerance is 2e-3 of the depth and 5% of the largest speed."""
    nx, ny, dx = 60, 4, 0.1
    x = (np.arange(nx) + 0.5) * dx
    zb = 0.15 * np.exp(-((x - 3.0) / 0.5) ** 2)  # flat at the walls (the ghost treatments differ on slopes)
    h = np.maximum(0.0, 0.6 + 0.1 * np.exp(-((x - 1.5) / 0.4) ** 2) - zb)
    one, two = _fluid_pair(np.repeat(zb[None], ny, 0), np.repeat(h[None], ny, 0), dx, WALLS)
    for _ in range(5):  # the same arithmetic, up to the bound acting on round-off at the walls
        one.step(1e30)
        two.step(1e30)
    np.testing.assert_allclose(two.depth(), one.depth(), rtol=0, atol=1e-10)
    while one.time < 3.0:
        one.step(3.0)
    while two.time < 3.0:
        two.step(3.0)
    vmax = np.abs(one.velocity()[0]).max()
    assert vmax > 0.03  # the wave did travel
    np.testing.assert_allclose(two.depth(), one.depth(), rtol=0, atol=2e-3 * h.max())
    np.testing.assert_allclose(two.fluid_velocity()[0], one.velocity()[0], rtol=0, atol=0.05 * vmax)
    assert np.all(two.interior("qs") == 0) and np.all(two.interior("msx") == 0)


def test_pure_fluid_dam_break_matches_the_single_phase_fluid():
    """The same reduction on a dry-bed dam break over a bump; with the single-phase velocity bound
    and its thin-film rules differing (docs/MODEL_NOTES.md) the stated tolerance is 1% of the
    depth in L1 and the front (last cell with h > 1e-3) within one cell, past the bump's crest at
    x = 3.5 (measured: both fronts in cell 35, centre x = 3.55; a cell or two further before both kernels
    stopped momentum towards blocked faces, BUG-10: the front now loses its momentum where it meets
    a dry cell above its surface on the bump's upslope side, instead of keeping it until the
    surface rises)."""
    z, h, dx = dam_break_bed()
    one, two = _fluid_pair(z, h, dx, WALLS)
    while one.time < 1.5:
        one.step(1.5)
    while two.time < 1.5:
        two.step(1.5)
    h1, h2 = one.depth(), two.depth()
    assert np.abs(h2 - h1).sum() < 0.01 * h1.sum()
    front = [np.flatnonzero(d[1] > 1e-3).max() for d in (h1, h2)]
    x_front = (np.array(front) + 0.5) * dx  # cell centres
    assert abs(front[0] - front[1]) <= 1 and x_front.min() > 3.5  # the front passed the bump crest at x = 3.5


@pytest.mark.parametrize("level", ["pore", "hypo", "full"])
def test_levels_agree_when_their_numbers_vanish(level):
    """With Eu = Eu|_b = N_Z = 0 the extra fields evolve but act on nothing: every level reproduces
    the two_phase level to round-off on a mixture dam break over a bump."""
    z, h, dx = dam_break_bed()
    runs = {}
    for lv in ("two_phase", level):
        s = solver(lv, z, dx, WALLS, **{**DAM, "euler": 0.0, "euler_basal": 0.0, "hypoplastic_number": 0.0})
        s.set_state(h, 0.0, 0.0, solid_fraction=0.6, pore_pressure=0.001, stress=0.1)
        while s.time < 1.5:
            s.step(1.5)
        runs[lv] = s
    a, b = runs["two_phase"], runs[level]
    assert a.steps == b.steps
    for name in a.FIELDS:
        np.testing.assert_allclose(b.interior(name), a.interior(name), rtol=0, atol=1e-14, err_msg=name)
    if b.options.pore_pressure:
        assert np.abs(b.pore_pressure()).max() > 0.01  # e did evolve
    if b.options.hypoplasticity:
        tr = b.stress()["trace"][b.depth() > 0.05]
        assert np.ptp(tr) > 1e-4  # so did Z


# ------------------------------------------------------------------ conservation, rest


def test_phase_masses_conserved_and_positive_with_walls():
    """Full model, 2-D dam break of a mixture column in a closed box over a bump: both phase masses
    are conserved to round-off, no depth turns negative, nothing becomes non-finite."""
    n, dx = 24, 0.25
    x = (np.arange(n) + 0.5) * dx
    X, Y = np.meshgrid(x, x)
    z = 0.3 * np.exp(-((X - 4.0) ** 2 + (Y - 3.0) ** 2))
    h = np.where((X - 2.0) ** 2 + (Y - 2.5) ** 2 < 1.5 ** 2, 1.0, 0.0)
    s = solver("full", z, dx, WALLS, **{**DAM, "euler": 0.00125, "euler_basal": 0.125, "hypoplastic_number": 1.5})
    s.set_state(h, 0.0, 0.0, solid_fraction=0.6, pore_pressure=0.001, stress=0.1)
    qs0, qf0 = s.interior("qs").sum(), s.interior("qf").sum()
    while s.time < 3.0:
        s.step(3.0)
    assert s.interior("qs").sum() == pytest.approx(qs0, rel=1e-13, abs=0)
    assert s.interior("qf").sum() == pytest.approx(qf0, rel=1e-13, abs=0)
    assert s.negative_depth_events()[0] == 0
    for name in s.FIELDS:
        assert np.all(np.isfinite(s.interior(name))), name
    assert s.interior("qs").min() >= 0 and s.interior("qf").min() >= 0
    assert np.abs(s.velocity()[0]).max() > 0.1  # it did flow


def test_lake_at_rest_of_a_pure_fluid_with_a_shoreline():
    """nu_s = 0 on an inclined plane (c constant) against a wall: w = level stays exactly at rest,
    the shoreline crossing cells (dry-neighbour clipping) included."""
    nx, dx = 30, 0.2
    x = (np.arange(nx) + 0.5) * dx
    z = np.repeat((x * math.tan(math.radians(10.0)))[None], 4, 0)
    s = solver("two_phase", z, dx, Boundaries(west=True, south=True, north=True))
    h = s.lake_at_rest(0.5)
    assert 5 < np.count_nonzero(h[0]) < nx - 5
    s.set_state(h, 0.0, 0.0, solid_fraction=0.0)
    steps(s, 200)
    np.testing.assert_allclose(s.depth(), h, rtol=0, atol=1e-14)
    assert np.abs(s.interior("mfx")).max() < 1e-14


def test_friction_held_solid_stays_at_rest_on_a_slope():
    """nu_s = 1 (no fluid) cap on a 10 degree plane with delta_b = 35 degrees, alpha = 0.4: the
    effective friction tan(delta)(1 - alpha) = 0.42 exceeds the bed slope 0.18 plus the cap's
    steepest surface slope 0.08 (the solid feels the full hydrostatic gradient, buoyancy included,
    but only (1 - alpha) of its weight as friction); with the static-face rule (§9 finding 5)
    nothing moves at all."""
    nx, dx = 40, 0.25
    x = (np.arange(nx) + 0.5) * dx
    X, Y = np.meshgrid(x, x[:24])
    z = -X * math.tan(math.radians(10.0))
    h = 0.1 * np.maximum(0.0, 1.0 - ((X - 5.0) / 2.5) ** 2 - ((Y - 3.0) / 2.0) ** 2)
    s = solver("two_phase", z, dx, OPEN, basal_friction_deg=35.0, density_ratio=0.4)
    s.set_state(h, 0.0, 0.0, solid_fraction=1.0)
    steps(s, 300)
    np.testing.assert_array_equal(s.depth(), h)
    assert np.abs(s.interior("msx")).max() == 0.0 and np.abs(s.interior("msy")).max() == 0.0


# ------------------------------------------------------------------ pore pressure


def test_pore_pressure_diffusion_decays_at_the_analytic_rate():
    """Uniform layer at rest: e(t) = e0 exp(-2 kappa t / h^2) (MODEL §4.4) for a fixed, enlarged
    kappa_hat; the point-implicit factor per step is (1 + 1/(1 + k dt))/2 / (1 + k dt/2) exactly."""
    kappa, depth = 0.02, 0.5
    k = 2 * kappa / depth ** 2
    s = solver("full", np.zeros((5, 5)), 0.5, pore_diffusivity=kappa, diffusivity_closure=False,
               euler_basal=0.0)
    s.set_state(np.full((5, 5), depth), 0.0, 0.0, solid_fraction=0.5, pore_pressure=2.0, stress=0.1)
    t, predicted, errors = 0.0, 2.0, []
    for _ in range(60):
        s.step(1e30)
        t += s.last_dt
        predicted *= 0.5 * (1 + 1 / (1 + k * s.last_dt)) / (1 + 0.5 * k * s.last_dt)
        e = s.pore_pressure()
        assert np.ptp(e) == 0.0
        assert e[2, 2] == pytest.approx(predicted, rel=1e-12)
        errors.append(abs(e[2, 2] / 2.0 - math.exp(-k * t)))
    assert max(errors) < 2.0 * k * s.last_dt
    assert math.exp(-k * t) < 0.95  # it did decay measurably


def test_pore_pressure_stays_within_the_liquefaction_bounds():
    """Clamp of §9 finding 10: -c/Eu|_b <= e <= e_sat = [(1-alpha) c - kappa_s + alpha kappa_f]/(Eu|_b alpha)
    on a flowing, strongly contractive mixture (e is driven up to saturation)."""
    nx, dx = 40, 0.5
    x = np.arange(nx) * dx
    z = np.repeat((-x * math.tan(math.radians(30.0)))[None], 4, 0)
    alpha, eub = 0.4, 0.1
    s = solver("pore", z, dx, STRIP, density_ratio=alpha, euler_basal=eub, euler=eub / 100, basal_friction_deg=25.0)
    h = np.where((x > 3) & (x < 8), 1.0, 0.0)
    s.set_state(np.repeat(h[None], 4, 0), 0.0, 0.0, solid_fraction=0.55, pore_pressure=0.001)
    while s.time < 4.0:
        s.step(4.0)
    e = s.pore_pressure()
    wet = s.depth() > 1e-3
    e_sat = (1 - alpha) * math.cos(math.radians(30.0)) / (eub * alpha)  # plane: kappa = 0
    assert e[wet].max() <= e_sat * (1 + 1e-12)
    assert e[wet].max() > 0.5 * e_sat  # the contractive dilatancy did load it (§9 finding 10)
    assert e[wet].min() >= -math.cos(math.radians(30.0)) / eub


# ------------------------------------------------------------------ hypoplasticity


def _probe(z, grad, slope, nu, **parameters):
    import warp as wp

    s = solver("full", np.zeros((3, 3)), 1.0, **parameters)
    k = s.kernels  # the probe of the solver's own build (its Params struct)
    out = wp.zeros((len(z), 9), dtype=wp.float64)
    wp.launch(k.probe_hypoplastic, dim=len(z), inputs=[
        wp.array(np.asarray(z, float), dtype=wp.float64), wp.array(np.asarray(grad, float), dtype=wp.float64),
        wp.array(np.asarray(slope, float), dtype=wp.float64), wp.array(np.asarray(nu, float), dtype=wp.float64),
        s.params, out], device="cpu")
    return out.numpy()


def test_hypoplastic_source_is_objective():
    """s(R T R^T, R D R^T) = R s(T, D) R^T for rotations about the normal, s = 0 for a rigid spin
    (D = 0) with omega the spin rate, and the isotropic initial state Z^ab = Z0 A_ab is the same
    physical state on a 40 degree plane as on a flat bed (§9 finding 2)."""
    rng = np.random.default_rng(3)
    z = np.array([0.12, 0.07, 0.02, 0.1])
    grad = rng.normal(size=4)
    rows_z, rows_g = [], []
    angles = np.linspace(0.0, 2 * np.pi, 7)
    for phi in angles:
        rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        t2 = rot @ np.array([[z[0], z[2]], [z[2], z[1]]]) @ rot.T
        # grad rows: (d_X v_X, d_X v_Y, d_Y v_X, d_Y v_Y) = L^T; L' = R L R^T
        lmat = np.array([[grad[0], grad[2]], [grad[1], grad[3]]])
        l2 = rot @ lmat @ rot.T
        rows_z.append([t2[0, 0], t2[1, 1], t2[0, 1], z[3]])
        rows_g.append([l2[0, 0], l2[1, 0], l2[0, 1], l2[1, 1]])
    out = _probe(rows_z, rows_g, np.zeros((len(angles), 2)), np.full(len(angles), 0.55))
    s0 = np.array([[out[0, 0], out[0, 2]], [out[0, 2], out[0, 1]]])
    assert np.abs(s0).max() > 1e-6  # a measurable source
    for k, phi in enumerate(angles):
        rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        expected = rot @ s0 @ rot.T
        got = np.array([[out[k, 0], out[k, 2]], [out[k, 2], out[k, 1]]])
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)
        assert out[k, 3] == pytest.approx(out[0, 3], abs=1e-15)  # s^33
        assert out[k, 4] == pytest.approx(out[0, 4], abs=1e-15)  # spin rate
    # rigid spin: v = omega (-Y, X)
    spin = _probe([z], [[0.0, 0.7, -0.7, 0.0]], [[0.0, 0.0]], [0.55])
    assert np.abs(spin[0, :4]).max() == 0.0 and spin[0, 6] == 0.0
    assert spin[0, 4] == pytest.approx(0.7, rel=1e-15)
    # isotropic Z0 A on a 40 degree plane: tr T = 3 Z0; a uniaxial stretch along the slope
    # (rate 0.3 per unit arc length) gives the same physical source as on a flat bed
    zx = -math.tan(math.radians(40.0))
    c = 1 / math.sqrt(1 + zx * zx)
    z0 = 0.1
    iso = [z0 * c * c, z0, 0.0, z0]  # Z^11 = Z0 c^2 (1 + zy^2), Z^22 = Z0 (1 + zx^2) c^2 = Z0
    d_arc = 0.3
    # v along the slope: v_X = u c, d_s = c d_X, so d_X v_X = d_arc c^2 ... with v_X = s-speed * c
    sloped = _probe([iso], [[d_arc, 0.0, 0.0, 0.0]], [[zx, 0.0]], [0.55])
    flat = _probe([[z0, z0, 0.0, z0]], [[d_arc, 0.0, 0.0, 0.0]], [[0.0, 0.0]], [0.55])
    assert sloped[0, 5] == pytest.approx(3 * z0, rel=1e-14)
    # v = (v_X, 0, z_X v_X) on the plane: the speed along the slope is v_X / c and the arc length
    # s = X / c, so d(speed)/ds = d_X v_X: the same physical stretching as on the flat bed, and
    # s^11 = (g^1 . t)^2 s_tt = c^2 s_tt (t the unit tangent), s^22 and s^33 unchanged
    assert sloped[0, 6] == pytest.approx(flat[0, 6], rel=1e-12)
    assert sloped[0, 0] == pytest.approx(c * c * flat[0, 0], rel=1e-12)
    assert sloped[0, 1] == pytest.approx(flat[0, 1], rel=1e-12)
    assert sloped[0, 3] == pytest.approx(flat[0, 3], rel=1e-12)
    assert abs(flat[0, 0]) > 1e-6


def test_rigid_rotation_rotates_z_and_nothing_else():
    """A rigid rotation v = omega (-Y, X) of a uniform layer with an anisotropic Z (f_s0 = 0, so
    only the Jaumann terms act; no friction, which would spin the rotation down): in each step
    the components rotate by omega dt while tr Z, det Z and Z^33 stay the same to round-off, and
    h stays uniform. Each step restarts from the exact rotation (the open boundaries bend the
    velocity field near the edges), with the Z of the previous step."""
    n, dx, omega = 28, 0.5, 0.4
    x = (np.arange(n) - (n - 1) / 2) * dx
    X, Y = np.meshgrid(x, x)
    s = solver("full", np.zeros((n, n)), dx, OPEN, f_s0=0.0, drag_coefficient=0.0, navier_number=0.0,
               viscous_number=math.inf, basal_friction_deg=1e-12)
    z11, z22, z12, z33 = 0.15, 0.05, 0.03, 0.1
    inner = (slice(11, -11), slice(11, -11))
    tensor = np.array([[z11, z12], [z12, z22]])
    state = (z11, z22, z12, z33)
    for _ in range(5):
        s.set_state(np.full((n, n), 1.0), -omega * Y, omega * X, solid_fraction=0.5, stress=state)
        s.step(1e30)
        phi = omega * s.last_dt
        rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        tensor = rot @ tensor @ rot.T
        st = s.stress()
        np.testing.assert_allclose(st["z11"][inner], tensor[0, 0], rtol=0, atol=1e-15)
        np.testing.assert_allclose(st["z22"][inner], tensor[1, 1], rtol=0, atol=1e-15)
        np.testing.assert_allclose(st["z12"][inner], tensor[0, 1], rtol=0, atol=1e-15)
        np.testing.assert_allclose(st["trace"][inner], z11 + z22 + z33, rtol=0, atol=1e-15)
        det = st["z11"] * st["z22"] - st["z12"] ** 2
        np.testing.assert_allclose(det[inner], z11 * z22 - z12 ** 2, rtol=0, atol=1e-15)
        np.testing.assert_allclose(st["z33"][inner], z33, rtol=0, atol=1e-15)
        assert np.ptp(s.depth()[inner]) < 1e-14
        state = tuple(np.where(np.isfinite(st[k]), st[k], 0.0) for k in ("z11", "z22", "z12", "z33"))
    assert abs(tensor[0, 1] - z12) > 1e-3  # the components did rotate measurably


def test_checkpoint_restore_continues_bitwise():
    """`checkpoint` / `restore` (warpflow.checkpoint): the restored run repeats the original's next
    steps bit for bit, maxima included."""
    z, h, dx = dam_break_bed()
    s = solver("full", z, dx, WALLS, **{**DAM, "euler": 0.00125, "euler_basal": 0.125, "hypoplastic_number": 1.5})
    s.set_state(h, 0.0, 0.0, solid_fraction=0.6, pore_pressure=0.001, stress=0.1)
    s.track_maxima(1e-3)
    steps(s, 20)
    saved = s.checkpoint()
    steps(s, 15)
    first = {k: v.copy() for k, v in s.checkpoint().items()}
    s.restore(saved)
    steps(s, 15)
    second = s.checkpoint()
    assert first.keys() == second.keys()
    for k in first:
        np.testing.assert_array_equal(second[k], first[k], err_msg=k)
    assert s.steps == 35
