"""Exact reference solutions for the single-phase specialisations (MODEL.md §10).

The numerical tests compare the solver against these (L1 errors under grid refinement).
Every function is vectorised over the space coordinate, takes a scalar time, and returns
``(h, u)`` as float arrays of the shape of the space argument. Where the depth is zero the
velocity is undefined; it is returned as 0.

Shallow water on a flat, frictionless bed (``h_t + (hu)_x = 0``,
``(hu)_t + (hu^2 + g h^2/2)_x = 0``):

* :func:`ritter`: dam break onto a dry bed (Ritter 1892).
* :func:`stoker`, :func:`stoker_middle_state`: dam break onto a wet bed (Stoker 1957).

Dry granular Savage-Hutter model with K = 1 and Coulomb friction on an inclined plane, in the
along-slope coordinate ``s`` with along-slope speed ``u`` and slope-normal thickness ``h``
(MODEL.md §10 with constant ``c = cos(theta)``, ``kappa = 0``)::

    h_t + (h u)_s = 0
    (h u)_t + (h u^2 + g cos(theta) h^2 / 2)_s = g h (sin(theta) - tan(delta) cos(theta) sgn(u))

* :func:`mangeney`, :func:`mangeney_front`: dam break on the incline (Mangeney et al. 2000).
* :func:`savage_hutter_cap`: parabolic-cap similarity solution (Savage & Hutter 1989).
* :func:`slope_to_grid`, :func:`grid_to_slope`, :func:`slope_velocity_to_grid`: map slope
  coordinates onto the solver's horizontal grid coordinates.

Both granular solutions need the friction term to keep one sign, ``sgn(u) = +1`` wherever
the material moves; they are therefore valid only for the parameter ranges stated in each
docstring, and raise ``ValueError`` outside them. With ``delta = 0`` there is no friction
term and they hold for any slope.

References
----------
Ritter, A. (1892). Die Fortpflanzung der Wasserwellen. Zeitschrift des Vereines Deutscher
    Ingenieure 36(33), 947-954.
Stoker, J. J. (1957). Water Waves. Interscience, New York. (Ch. 10.)
Toro, E. F. (2001). Shock-Capturing Methods for Free-Surface Shallow Flows. Wiley. (Exact
    Riemann solver, shock branch of the wave function.)
Delestre, O. et al. (2013). SWASHES: a compilation of shallow water analytic solutions for
    hydraulic and environmental studies. Int. J. Numer. Meth. Fluids 72, 269-300. (§4.1.)
Mangeney, A., Heinrich, P., Roche, R. (2000). Analytical solution for testing debris
    avalanche numerical models. Pure Appl. Geophys. 157, 1081-1096.
Savage, S. B., Hutter, K. (1989). The motion of a finite mass of granular material down a
    rough incline. J. Fluid Mech. 199, 177-215.
Hutter, K., Siegel, M., Savage, S. B., Nohguchi, Y. (1993). Two-dimensional spreading of a
    granular avalanche down an inclined plane. Part I. Acta Mech. 100, 37-68.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "ritter",
    "stoker",
    "stoker_middle_state",
    "mangeney",
    "mangeney_front",
    "mangeney_acceleration",
    "savage_hutter_cap",
    "cap_half_length",
    "slope_to_grid",
    "grid_to_slope",
    "slope_velocity_to_grid",
]


# --------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------


def _require_positive(name: str, value: float) -> float:
    value = float(value)
    if not (value > 0.0 and math.isfinite(value)):
        raise ValueError(f"{name} = {value!r} must be positive and finite")
    return value


def _require_time(t: float) -> float:
    t = float(t)
    if not (t >= 0.0 and math.isfinite(t)):
        raise ValueError(f"t = {t!r} must be >= 0 and finite")
    return t


def _slope_angles(theta_deg: float, delta_deg: float) -> tuple[float, float]:
    theta_deg, delta_deg = float(theta_deg), float(delta_deg)
    if not -90.0 < theta_deg < 90.0:
        raise ValueError(f"theta_deg = {theta_deg!r} must lie in (-90, 90)")
    if not 0.0 <= delta_deg < 90.0:
        raise ValueError(f"delta_deg = {delta_deg!r} must lie in [0, 90)")
    return math.radians(theta_deg), math.radians(delta_deg)


def _dry_dam_break(xi: np.ndarray, t: float, h0: float, g: float) -> tuple[np.ndarray, np.ndarray]:
    """Ritter's fan about a dam at xi = 0 (reservoir at rest for xi < 0, dry for xi > 0)."""
    h = np.zeros_like(xi)
    u = np.zeros_like(xi)
    if t == 0.0:
        h[xi < 0.0] = h0
        return h, u
    c0 = math.sqrt(g * h0)
    reservoir = xi <= -c0 * t
    fan = (xi > -c0 * t) & (xi < 2.0 * c0 * t)
    speed = xi[fan] / t
    h[reservoir] = h0
    h[fan] = (2.0 * c0 - speed) ** 2 / (9.0 * g)
    u[fan] = (2.0 / 3.0) * (speed + c0)
    return h, u


# --------------------------------------------------------------------------------------
# Ritter: dry-bed dam break
# --------------------------------------------------------------------------------------


def ritter(x, t: float, h0: float, x0: float = 0.0, g: float = 9.81) -> tuple[np.ndarray, np.ndarray]:
    """Dam break onto a dry, flat, frictionless bed (Ritter 1892).

    Initial state: ``h = h0, u = 0`` for ``x < x0``; ``h = 0`` for ``x > x0``. With
    ``c0 = sqrt(g h0)`` and ``xi = x - x0``, for ``t > 0``::

        xi <= -c0 t            h = h0,                        u = 0
        -c0 t < xi < 2 c0 t    h = (2 c0 - xi/t)^2 / (9 g),   u = (2/3)(xi/t + c0)
        xi >= 2 c0 t           h = 0,                         u = 0

    Valid for all ``t >= 0`` on an unbounded domain (or a bounded one whose ends the waves
    have not reached: the rear of the fan moves at ``-c0``, the front at ``2 c0``).
    At ``t = 0`` the initial step is returned.
    """
    h0 = _require_positive("h0", h0)
    g = _require_positive("g", g)
    t = _require_time(t)
    xi = np.asarray(x, dtype=float) - float(x0)
    return _dry_dam_break(xi, t, h0, g)


# --------------------------------------------------------------------------------------
# Stoker: wet-bed dam break
# --------------------------------------------------------------------------------------


def _bracketed_newton(f, fprime, lo: float, hi: float, rtol: float = 1e-15, max_iter: int = 200) -> float:
    """Root of ``f`` with a sign change on [lo, hi], lo >= 0: Newton safeguarded by bisection.

    A Newton step is taken when it stays inside the current bracket and is less than half
    the previous step (as in rtsafe); otherwise the bracket is bisected, geometrically while
    it spans more than a factor 4, so that a root near a tiny ``lo`` takes few steps.
    """
    f_lo = f(lo)
    if f_lo == 0.0:
        return lo
    x = 0.5 * (lo + hi)
    previous_step = hi - lo
    for _ in range(max_iter):
        fx = f(x)
        if fx == 0.0:
            return x
        if (fx > 0.0) == (f_lo > 0.0):
            lo, f_lo = x, fx
        else:
            hi = x
        if hi - lo <= rtol * hi:
            return 0.5 * (lo + hi)
        dfx = fprime(x)
        x_newton = x - fx / dfx if dfx != 0.0 else math.nan
        if lo < x_newton < hi and abs(x_newton - x) < 0.5 * previous_step:
            step = abs(x_newton - x)
            x = x_newton
            if step <= rtol * abs(x):
                return x
        else:
            x_mid = math.sqrt(lo * hi) if lo > 0.0 and hi > 4.0 * lo else 0.5 * (lo + hi)
            step = abs(x_mid - x)
            x = x_mid
        previous_step = step
    raise RuntimeError("Newton/bisection did not converge")  # pragma: no cover


def stoker_middle_state(h_left: float, h_right: float, g: float = 9.81) -> tuple[float, float, float]:
    """Middle state and shock speed of the wet-bed dam break (Stoker 1957; Toro 2001 §5).

    Both sides start at rest, ``h_left >= h_right >= 0``. The left rarefaction keeps the
    Riemann invariant ``u + 2 sqrt(g h)`` of the reservoir; the right shock satisfies the
    Rankine-Hugoniot conditions::

        S (h_m - h_r) = h_m u_m                                   (mass)
        S h_m u_m     = h_m u_m^2 + g (h_m^2 - h_r^2) / 2          (momentum)

    Eliminating ``S`` gives ``u_m = (h_m - h_r) sqrt(g (1/h_m + 1/h_r) / 2)``, so ``h_m`` is the
    root in ``(h_r, h_l)`` of the strictly decreasing function::

        F(h) = 2 (sqrt(g h_l) - sqrt(g h)) - (h - h_r) sqrt(g (1/h + 1/h_r) / 2)

    solved by safeguarded Newton to machine precision. Then
    ``u_m = 2 (sqrt(g h_l) - sqrt(g h_m))`` and ``S = h_m u_m / (h_m - h_r)``.

    Limits: ``h_right = 0`` returns Ritter's front ``(0, 2 c_l, 2 c_l)``;
    ``h_right = h_left`` returns ``(h_l, 0, sqrt(g h_l))`` (vanishing shock, moving at the
    characteristic speed).

    Returns ``(h_m, u_m, shock_speed)``.
    """
    h_l = _require_positive("h_left", h_left)
    g = _require_positive("g", g)
    h_r = float(h_right)
    if not 0.0 <= h_r <= h_l:
        raise ValueError(f"h_right = {h_r!r} must lie in [0, h_left = {h_l!r}]")
    c_l = math.sqrt(g * h_l)
    if h_r == 0.0:
        return 0.0, 2.0 * c_l, 2.0 * c_l
    if h_r == h_l:
        return h_l, 0.0, c_l

    def shock_factor(h: float) -> float:
        return math.sqrt(0.5 * g * (1.0 / h + 1.0 / h_r))

    def residual(h: float) -> float:
        return 2.0 * (c_l - math.sqrt(g * h)) - (h - h_r) * shock_factor(h)

    def residual_slope(h: float) -> float:
        q = shock_factor(h)
        return -math.sqrt(g / h) - q + (h - h_r) * g / (4.0 * q * h * h)

    h_m = _bracketed_newton(residual, residual_slope, h_r, h_l)
    u_m = 2.0 * (c_l - math.sqrt(g * h_m))
    shock_speed = h_m * u_m / (h_m - h_r)
    return h_m, u_m, shock_speed


def stoker(
    x, t: float, h_left: float, h_right: float, x0: float = 0.0, g: float = 9.81
) -> tuple[np.ndarray, np.ndarray]:
    """Dam break onto a wet, flat, frictionless bed (Stoker 1957; SWASHES §4.1.1).

    Initial state at rest: ``h = h_left`` for ``x < x0``, ``h = h_right`` for ``x > x0``,
    ``h_left >= h_right >= 0``. With ``c_l = sqrt(g h_left)``, ``(h_m, u_m, S)`` from
    :func:`stoker_middle_state`, ``c_m = sqrt(g h_m)`` and ``xi = x - x0``, for ``t > 0``::

        xi <= -c_l t                  h = h_left,                    u = 0
        -c_l t < xi <= (u_m - c_m) t  h = (2 c_l - xi/t)^2 / (9 g),  u = (2/3)(xi/t + c_l)
        (u_m - c_m) t < xi < S t      h = h_m,                       u = u_m
        xi >= S t                     h = h_right,                   u = 0

    Valid for all ``t >= 0`` on an unbounded domain (bounded: until a wave reaches an end).
    ``h_right = 0`` gives :func:`ritter`. At ``t = 0`` the initial step is returned.
    """
    h_m, u_m, shock_speed = stoker_middle_state(h_left, h_right, g)
    t = _require_time(t)
    h_l, h_r = float(h_left), float(h_right)
    xi = np.asarray(x, dtype=float) - float(x0)
    if h_r == 0.0:
        return _dry_dam_break(xi, t, h_l, g)
    h = np.where(xi < 0.0, h_l, h_r)
    u = np.zeros_like(xi)
    if t == 0.0 or h_r == h_l:
        return h, u
    c_m = math.sqrt(g * h_m)
    h_fan, u_fan = _dry_dam_break(xi, t, h_l, g)
    fan = xi <= (u_m - c_m) * t
    middle = (~fan) & (xi < shock_speed * t)
    h = np.where(fan, h_fan, np.where(middle, h_m, h_r))
    u = np.where(fan, u_fan, np.where(middle, u_m, 0.0))
    return h, u


# --------------------------------------------------------------------------------------
# Granular dam break on an incline (Mangeney et al. 2000)
# --------------------------------------------------------------------------------------


def mangeney_acceleration(theta_deg: float, delta_deg: float, g: float = 9.81) -> float:
    """Net along-slope acceleration of moving material, ``m = g (sin(theta) - tan(delta) cos(theta))``."""
    theta, delta = _slope_angles(theta_deg, delta_deg)
    return g * (math.sin(theta) - math.tan(delta) * math.cos(theta))


def _check_mangeney_validity(theta_deg: float, delta_deg: float, m: float) -> None:
    if float(delta_deg) > 0.0 and m < 0.0:
        raise ValueError(
            f"mangeney: theta_deg = {theta_deg!r} < delta_deg = {delta_deg!r} (m = {m:.6g} < 0): "
            "friction holds the reservoir and the accelerating-frame solution does not apply; "
            "it needs theta_deg >= delta_deg (or delta_deg = 0)"
        )


def mangeney(
    s, t: float, h0: float, theta_deg: float, delta_deg: float, s0: float = 0.0, g: float = 9.81
) -> tuple[np.ndarray, np.ndarray]:
    """Granular dam break on an inclined plane (Mangeney, Heinrich & Roche 2000).

    Savage-Hutter model, K = 1, Coulomb friction angle ``delta``, plane of inclination
    ``theta`` (positive: ``s`` points downslope). Initially an infinite reservoir at rest,
    ``h = h0`` for ``s < s0``, dry for ``s > s0``. While ``sgn(u) = +1`` wherever material
    moves, the source is the constant ``m = g (sin(theta) - tan(delta) cos(theta))``, and in
    the frame ``s' = s - s0 - m t^2/2``, ``u' = u - m t`` the equations are frictionless
    shallow water with gravity ``g cos(theta)``: Ritter's solution. With
    ``c0 = sqrt(g cos(theta) h0)``, for ``t > 0``::

        s' <= -c0 t            h = h0,                                  u = m t
        -c0 t < s' < 2 c0 t    h = (2 c0 - s'/t)^2 / (9 g cos(theta)),  u = (2/3)(s'/t + c0) + m t
        s' >= 2 c0 t           h = 0,                                   u = 0

    Behind the rarefaction the whole (infinite) reservoir slides rigidly with ``u = m t``:
    its thickness stays ``h0`` and its material points move by ``m t^2/2``. The rear edge
    of the fan is at ``s0 - c0 t + m t^2/2``, the front at :func:`mangeney_front`.

    Validity:

    * ``delta = 0``: any ``theta`` in (-90, 90) (no friction term, so no sign condition).
    * ``delta > 0``: ``theta >= delta`` (``m >= 0``). Then ``u >= m t >= 0`` everywhere, with
      ``u > 0`` in the fan; for ``m = 0`` the reservoir stays at rest, held by friction that
      exactly balances gravity. For ``theta < delta`` friction holds the reservoir while the
      fan decelerates, the source is not uniform and this solution does not hold: raises
      ``ValueError``.
    * A numerical domain has a finite reservoir: the solution holds there only while the
      rear boundary is behind the fan's rear edge and supplies the rigidly sliding state
      (e.g. an inflow ``h = h0, u = m t``); a closed back wall sends a wave after ``t`` with
      ``c0 t`` = distance from wall to dam.

    Returns ``(h, u)`` in slope coordinates (slope-normal thickness, along-slope speed); see
    :func:`slope_to_grid` for the solver's horizontal coordinates. At ``t = 0`` the step.
    """
    h0 = _require_positive("h0", h0)
    g = _require_positive("g", g)
    t = _require_time(t)
    theta, _ = _slope_angles(theta_deg, delta_deg)
    m = mangeney_acceleration(theta_deg, delta_deg, g)
    _check_mangeney_validity(theta_deg, delta_deg, m)
    g_normal = g * math.cos(theta)
    s_frame = np.asarray(s, dtype=float) - float(s0) - 0.5 * m * t * t
    h, u = _dry_dam_break(s_frame, t, h0, g_normal)
    u = np.where(h > 0.0, u + m * t, 0.0)
    return h, u


def mangeney_front(
    t: float, h0: float, theta_deg: float, delta_deg: float, s0: float = 0.0, g: float = 9.81
) -> float:
    """Front position of :func:`mangeney`: ``s_f = s0 + 2 c0 t + m t^2/2``, ``c0 = sqrt(g cos(theta) h0)``.

    Same validity as :func:`mangeney`.
    """
    h0 = _require_positive("h0", h0)
    g = _require_positive("g", g)
    t = _require_time(t)
    theta, _ = _slope_angles(theta_deg, delta_deg)
    m = mangeney_acceleration(theta_deg, delta_deg, g)
    _check_mangeney_validity(theta_deg, delta_deg, m)
    c0 = math.sqrt(g * math.cos(theta) * h0)
    return float(s0) + 2.0 * c0 * t + 0.5 * m * t * t


# --------------------------------------------------------------------------------------
# Savage-Hutter parabolic cap
# --------------------------------------------------------------------------------------


def cap_half_length(
    t: float, h_c0: float, half_length0: float, theta_deg: float, g: float = 9.81, steps_per_timescale: int = 2000
) -> tuple[float, float]:
    """Half-length ``L(t)`` of the parabolic cap and its rate ``L'(t)``, cap released at rest.

    ``L'' = 2 g cos(theta) h_c / L`` with ``h_c L = h_c0 L0`` (see :func:`savage_hutter_cap`),
    ``L(0) = L0``, ``L'(0) = 0``, integrated by classical RK4 with a fixed step of at most
    ``T / steps_per_timescale``, ``T = L0 / (2 sqrt(g cos(theta) h_c0))``. The ODE has the
    closed form (used as the test oracle) ``L = L0 cosh(phi)^2``,
    ``t = T (phi + sinh(phi) cosh(phi))``: energy ``L'^2/2 + a/L = a/L0`` with
    ``a = 2 g cos(theta) h_c0 L0``. The default step gives a relative error below 1e-12.
    """
    t = _require_time(t)
    h_c0 = _require_positive("h_c0", h_c0)
    length0 = _require_positive("half_length0", half_length0)
    g = _require_positive("g", g)
    theta, _ = _slope_angles(theta_deg, 0.0)
    a = 2.0 * g * math.cos(theta) * h_c0 * length0
    timescale = length0 / (2.0 * math.sqrt(g * math.cos(theta) * h_c0))
    n_steps = max(1, math.ceil(t / timescale * steps_per_timescale))
    dt = t / n_steps

    def rate(length: float, speed: float) -> tuple[float, float]:
        return speed, a / (length * length)

    length, speed = length0, 0.0
    if t == 0.0:
        return length, speed
    for _ in range(n_steps):
        k1l, k1v = rate(length, speed)
        k2l, k2v = rate(length + 0.5 * dt * k1l, speed + 0.5 * dt * k1v)
        k3l, k3v = rate(length + 0.5 * dt * k2l, speed + 0.5 * dt * k2v)
        k4l, k4v = rate(length + dt * k3l, speed + dt * k3v)
        length += dt / 6.0 * (k1l + 2.0 * k2l + 2.0 * k3l + k4l)
        speed += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return length, speed


def savage_hutter_cap(
    s,
    t: float,
    h_c0: float,
    half_length0: float,
    theta_deg: float,
    delta_deg: float,
    s_c0: float = 0.0,
    g: float = 9.81,
) -> tuple[np.ndarray, np.ndarray]:
    """Parabolic-cap similarity solution on an inclined plane (Savage & Hutter 1989, K = 1).

    Same model as :func:`mangeney`. A cap at rest at ``t = 0``,
    ``h = h_c0 (1 - ((s - s_c0)/L0)^2)`` for ``|s - s_c0| < L0`` (``L0 = half_length0``),
    stays a parabolic cap with a linear velocity profile::

        xi = (s - s_c(t)) / L(t),   |xi| < 1
        h  = h_c(t) (1 - xi^2),     u = u_c(t) + xi L'(t);   h = u = 0 outside

    Substituting into the equations (derivation): along a material line ``xi = const``
    (speed ``s_c' + xi L'``, which is ``u`` if ``u_c = s_c'``) mass gives
    ``D h / D t = -h u_s = -h L'/L``, i.e. ``(h_c L)' = 0``: ``h_c L = h_c0 L0 = (3/4) V``
    with ``V`` the cap area. Momentum, ``D u / D t = m - g cos(theta) h_s``, gives
    ``s_c'' + xi L'' = m + 2 g cos(theta) h_c xi / L``, so, term by term in ``xi``::

        s_c = s_c0 + m t^2 / 2,   u_c = m t,   m = g (sin(theta) - tan(delta) cos(theta))
        L'' = 2 g cos(theta) h_c / L = 2 g cos(theta) h_c0 L0 / L^2,   L(0) = L0, L'(0) = 0

    The half-length comes from :func:`cap_half_length` (RK4).

    Validity: the friction term must have ``sgn(u) = +1`` over the whole cap for all
    ``t > 0``. The slowest point is the rear, ``u = m t - L'(t)``, whose acceleration
    ``m - L''`` grows with time (``L''`` decreases as ``L`` grows), so the condition is
    ``m >= L''(0) = 2 g cos(theta) h_c0 / L0``, i.e.
    ``tan(theta) - tan(delta) >= 2 h_c0 / L0`` (the rear's surface slope must not let the
    pressure gradient win over gravity minus friction). With ``delta = 0`` any ``theta`` in
    (-90, 90) is valid. Outside this range raises ``ValueError``. Unbounded plane; a
    numerical domain must hold the cap.

    Returns ``(h, u)`` in slope coordinates; see :func:`slope_to_grid`.
    """
    h_c0 = _require_positive("h_c0", h_c0)
    length0 = _require_positive("half_length0", half_length0)
    g = _require_positive("g", g)
    t = _require_time(t)
    theta, _ = _slope_angles(theta_deg, delta_deg)
    m = mangeney_acceleration(theta_deg, delta_deg, g)
    rear_yield = 2.0 * g * math.cos(theta) * h_c0 / length0
    if float(delta_deg) > 0.0 and m < rear_yield * (1.0 - 1e-12):
        raise ValueError(
            f"savage_hutter_cap: m = {m:.6g} < 2 g cos(theta) h_c0 / L0 = {rear_yield:.6g} "
            f"(theta_deg = {theta_deg!r}, delta_deg = {delta_deg!r}, h_c0 = {h_c0!r}, "
            f"half_length0 = {length0!r}): the rear of the cap would not slide downslope; "
            "needs tan(theta) - tan(delta) >= 2 h_c0 / L0 (or delta_deg = 0)"
        )
    length, rate = cap_half_length(t, h_c0, length0, theta_deg, g)
    h_c = h_c0 * length0 / length
    s_c = float(s_c0) + 0.5 * m * t * t
    xi = (np.asarray(s, dtype=float) - s_c) / length
    inside = np.abs(xi) < 1.0
    h = np.where(inside, h_c * (1.0 - xi * xi), 0.0)
    u = np.where(inside, m * t + xi * rate, 0.0)
    return h, u


# --------------------------------------------------------------------------------------
# slope coordinates <-> solver grid coordinates
# --------------------------------------------------------------------------------------


def slope_to_grid(s, theta_deg: float) -> np.ndarray:
    """Horizontal grid coordinate ``X = s cos(theta)`` of the along-slope coordinate ``s``.

    The solver works on the plane ``z_b = -X tan(theta)`` in graph coordinates (MODEL.md
    §3.3): ``J = 1/cos(theta)``, ``c = cos(theta)``. The mapping of a slope-coordinate
    solution ``(h, u)(s)`` onto the solver's state at ``X`` is:

    * position: ``s = X / cos(theta)`` (:func:`grid_to_slope`), taking ``s = 0`` at ``X = 0``;
    * depth: the solver's ``h`` is the same slope-normal thickness, unchanged; its
      conserved mass ``J h = h / cos(theta)`` per unit horizontal length, so that
      ``integral(J h dX) = integral(h ds)``;
    * velocity: the horizontal component of the bed-tangent velocity is
      ``v_X = u cos(theta)`` (:func:`slope_velocity_to_grid`); the 3-D speed is ``|u|``;
      the conserved momentum ``J h v_X = h u``.
    """
    theta, _ = _slope_angles(theta_deg, 0.0)
    return np.asarray(s, dtype=float) * math.cos(theta)


def grid_to_slope(x, theta_deg: float) -> np.ndarray:
    """Along-slope coordinate ``s = X / cos(theta)``; inverse of :func:`slope_to_grid`."""
    theta, _ = _slope_angles(theta_deg, 0.0)
    return np.asarray(x, dtype=float) / math.cos(theta)


def slope_velocity_to_grid(u, theta_deg: float) -> np.ndarray:
    """Horizontal velocity component ``v_X = u cos(theta)`` of the along-slope speed ``u``."""
    theta, _ = _slope_angles(theta_deg, 0.0)
    return np.asarray(u, dtype=float) * math.cos(theta)
