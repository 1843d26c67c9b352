"""Two-phase debris-flow kernels: solid + fluid, optional extra pore pressure and hypoplastic stress.

The model of Heß, Tai & Wang (2019) as specified in MODEL.md §2-§5 with the corrections of §9,
on the geometry of §3.3 (graph parameterisation xi = X, eta = Y), in the paper's SCALED units
(MODEL §1: lengths / L, time / sqrt(L/g), gravity 1; the host converts).  Choices and their
reasons are recorded in docs/MODEL_NOTES.md.

State (conservative, per unit d xi d eta, one padded ``(F, rows, columns)`` array; MODEL §2.2):
``qs = J h nu_s``, ``qf = J h nu_f``, ``(msx, msy) = J h nu_s v_s``, ``(mfx, mfy) = J h nu_f v_f``,
with pore pressure ``qe = J h nu_f e`` and with hypoplasticity ``(z11, z22, z12, z33) =
J h nu_s (Z^11, Z^22, Z^12, Z^33)`` (contravariant components, MODEL §9 finding 2).  A
specialisation without pore pressure has no ``qe`` component and no e code; one without
hypoplasticity has no Z components and no Z code (``wp.static``).

The discretisation mirrors kernels/single_phase.py (read its docstring first):

* Mixture ``w = zc + c h`` is reconstructed with the dry-neighbour hydrostatic clipping, so the
  mixture's lake at rest is exact; the solid fraction, both phase velocities and the tracers
  e, Z are reconstructed as primitives.  Each phase's mass diffusion acts on jumps of
  ``c h nu_a`` (a share of the w jump), each tracer's on ``c h nu_a (tracer)``, so a uniform
  tracer stays uniform to round-off.
* Hydrostatic pressure, gravity, the solid's buoyancy and the extra thermodynamic buoyancy
  (MODEL §4.2, §4.3, §9 finding 3) add up, exactly, to: each phase gets its volume share
  ``nu_a`` of the mixture's hydrostatic pressure-gravity force ``-J [G_i(c h^2/2) + h G_i(z_b)]``
  plus ``-(r-1) nu_a / rho J (c h^2/2) G_i(nu_s)`` (the gradient of the mixture density).  The
  first is discretised exactly as the single-phase cell-own-metric form (exactly well-balanced);
  the second with face-average differences of ``nu_s`` (§9 finding 17).  A pure fluid
  (``nu_s = 0``) therefore runs the single-phase fluid scheme.
* Surface gradients of other face quantities ``q`` (extra pore pressure, spherical N_Z
  tension, the loading of the pore pressure) are ``J G_i(q) = J A_{alpha i} (q_+ - q_-)/Delta``
  with the cell's own metric and face averages of the reconstructed states; the N_Z tension
  flux, the viscous stress and the tracer fluxes are conservative face fluxes.
* Fluxes are stored once per face; the draining factor (Bollermann et al. 2013) is computed per
  phase from that phase's outgoing mass fluxes and scales that phase's mass, momentum and
  tracer fluxes, so neither phase mass can become negative.
* Drag and Navier friction are integrated point-implicitly as one 2x2 system per velocity
  component (exact momentum exchange, no step-size limit from large c_D or small h), then
  Coulomb friction clips the solid momentum with N_eff from the stage input (MODEL §5.5,
  §9 finding 14).  Pore-pressure diffusion is point-implicit.
* The Jaumann spin of Z is applied once per step as an exact rotation about the bed normal
  (an objective integrator: a rigid rotation rotates Z and leaves its invariants unchanged to
  round-off); the hypoplastic source s is evaluated in 3-D Cartesian form (§9 finding 2).
* Static-face rule (§9 finding 5): a face between two cells whose momenta are zero and whose
  solid is held by Coulomb friction (or which are dry) gets no numerical diffusion.
* A face whose reconstructed surface step opposes that of the cell averages, across a jump of
  the metric (c ratio > 3) where a side reconstructed its thickness, passes each phase's
  donor-cell advection only, each side feeling its own pressure (single_phase's FACE_UPHILL;
  EXT-2, docs/EXTREMES.md). The conservative pressure's grad c is MC-limited (EXT-2).
* Velocities, e and Z are desingularised with a fixed depth (§9 finding 1).
"""

import math
from dataclasses import dataclass

import warp as wp

from .limiters import (cuda_options, make_capped_momentum, make_cell_kernel, make_columns_end, make_limiter,
                       make_metric_gradient, make_negative_clip, make_obstructed, make_store_maxima, new_module)

GHOST = 2
NCELL = 15  # components of a cell's primitives (vecC, the C_* indices of _build)


@dataclass(frozen=True)
class TwoPhaseOptions:
    """Everything that changes the generated code. One compiled module per distinct value."""

    precision: str = "float32"  # "float32" | "float64"
    limiter: str = "minmod"
    theta: float = 1.5
    flux: str = "kt"  # "kt" | "central_upwind"
    curvature: bool = True
    pressure_form: str = "conservative"  # "conservative" (paper) | "potential" (§9 finding 6 (iv))
    pore_pressure: bool = False  # evolve e (MODEL §4.4)
    hypoplasticity: bool = False  # evolve Z (MODEL §4.5)
    static_face_rule: bool = True  # §9 finding 5
    # MODEL §9 guards
    buoyancy_reduced_centrifugal: bool = True  # finding 7
    pore_pressure_in_wave_speed: bool = True  # finding 8
    clamp_pore_pressure: bool = True  # finding 10
    tension_cap: bool = True  # finding 4
    z_normal_flux_correction: bool = True  # finding 9
    # thin layers store desingularised e and Z contents, as they do momentum (BUG-9); False only
    # to reproduce the unbounded growth in docs/VERIFICATION.md
    thin_tracer_reset: bool = True
    # Z kept in the cone tr T >= 0, |dev T| <= tr T (BUG-9); False only to reproduce the blow-up
    admissible_stress: bool = True
    # a phase moving towards a face of zero inner depth stops there (BUG-10)
    blocked_face_rule: bool = True


def state_fields(options: TwoPhaseOptions) -> tuple[str, ...]:
    """Names of the state components, in storage order (MODEL §2.2)."""
    names = ["qs", "qf", "msx", "msy", "mfx", "mfy"]
    if options.pore_pressure:
        names.append("qe")
    if options.hypoplasticity:
        names += ["z11", "z22", "z12", "z33"]
    return tuple(names)


def face_components(options: TwoPhaseOptions) -> tuple[str, ...]:
    """Names of the quantities stored per face, in order (x faces: normal = X, tangential = Y).

    mass_s/f, momentum fluxes (solid normal, tangential, fluid normal, tangential), the
    pressure moment S the left cell feels, the two sides' inner depths and effective beds (as
    single_phase.py), the face solid fraction, the viscous flux (normal, tangential momentum
    component), the moment S the right cell feels (differs only at a face with a spurious
    surface step, EXT-2); with
    pore pressure: the e flux, the face values of nu_s h e and nu_f h e, and of h nu_s; with
    hypoplasticity: the four Z fluxes, the N_Z tension flux (normal, tangential component),
    the spherical tension, the face solid velocity (normal, tangential) and the relative flux
    J h nu_f (v_s - v_f) . n.
    """
    names = ["mass_s", "mass_f", "mom_sn", "mom_st", "mom_fn", "mom_ft", "moment",
             "h_left", "bed_left", "h_right", "bed_right", "nu_face", "visc_n", "visc_t", "moment_right"]
    if options.pore_pressure:
        names += ["flux_e", "e_solid", "e_fluid", "hnu_face"]
    if options.hypoplasticity:
        names += ["flux_z11", "flux_z22", "flux_z12", "flux_z33", "tension_n", "tension_t",
                  "spherical", "vs_face_n", "vs_face_t", "relative_flux"]
    return tuple(names)


_CACHE: dict[tuple[TwoPhaseOptions, bool, bool, str], object] = {}


def build_two_phase(options: TwoPhaseOptions, row_loop: bool = False, fast_math: bool = False):
    """Return (and cache per process) the kernels specialised for ``options``; ``row_loop``
    (CPU): the per-cell kernels run a thread per row looping over its ``ncols`` columns;
    ``fast_math``: CUDA fast math (single_phase.build_single_phase)."""
    key = (options, bool(row_loop), bool(fast_math), cuda_options())
    if key not in _CACHE:
        _CACHE[key] = _build(options, bool(row_loop), bool(fast_math))
    return _CACHE[key]


def _build(opt: TwoPhaseOptions, row_loop: bool, fast_math: bool):
    real = wp.float64 if opt.precision == "float64" else wp.float32
    pore = opt.pore_pressure
    hypo = opt.hypoplasticity
    use_curvature = opt.curvature
    conservative_pressure = opt.pressure_form == "conservative"
    central_upwind = opt.flux == "central_upwind"
    static_rule = opt.static_face_rule
    reduced_centrifugal = opt.buoyancy_reduced_centrifugal
    e_in_speed = opt.pore_pressure_in_wave_speed and pore
    clamp_e = opt.clamp_pore_pressure and pore
    cap_tension = opt.tension_cap
    z_normal_fix = opt.z_normal_flux_correction
    thin_reset = opt.thin_tracer_reset
    admissible = opt.admissible_stress and opt.hypoplasticity
    blocked_rule = opt.blocked_face_rule
    G = GHOST
    module = new_module("warpflow_two_phase_", (opt, row_loop), fast_math)  # one compile per specialisation
    limited = make_limiter(real, opt.limiter, opt.theta, module=module)
    metric_gradient = make_metric_gradient(real, module=module)  # conservative pressure's grad c (EXT-2)
    obstructed = make_obstructed(real, module=module)  # blocked faces of the update (BUG-10)
    clip_negative = make_negative_clip(real, module=module)  # the update's negative masses, counted
    capped_momentum = make_capped_momentum(real, module=module)  # the Riemann-invariant bound
    store_maxima = make_store_maxima(real, module=module)  # the hazard maxima of a cell
    columns_end = make_columns_end(row_loop, module=module)  # per-cell threads' columns (row_loop)
    cell_kernel = make_cell_kernel(row_loop, module=module)  # their kernels: a row or a cell per thread


    # ----------------------------------------------------------- component indices
    fields = state_fields(opt)
    NFIELDS = len(fields)
    F_QS, F_QF, F_MSX, F_MSY, F_MFX, F_MFY = (fields.index(n) for n in ("qs", "qf", "msx", "msy", "mfx", "mfy"))
    F_QE = fields.index("qe") if pore else 0
    F_Z11 = fields.index("z11") if hypo else 0
    F_Z22 = F_Z11 + 1
    F_Z12 = F_Z11 + 2
    F_Z33 = F_Z11 + 3
    faces = face_components(opt)
    NFACE = len(faces)
    K = {name: k for k, name in enumerate(faces)}
    K_MS, K_MF, K_SN, K_ST, K_FN, K_FT = (K[n] for n in ("mass_s", "mass_f", "mom_sn", "mom_st", "mom_fn", "mom_ft"))
    K_S, K_HL, K_BL, K_HR, K_BR, K_NU = (K[n] for n in ("moment", "h_left", "bed_left", "h_right", "bed_right", "nu_face"))
    K_VN, K_VT = K["visc_n"], K["visc_t"]
    K_SR = K["moment_right"]
    K_E = K.get("flux_e", 0)
    K_ES = K.get("e_solid", 0)
    K_EF = K.get("e_fluid", 0)
    K_HNU = K.get("hnu_face", 0)
    K_Z11 = K.get("flux_z11", 0)
    K_Z22 = K.get("flux_z22", 0)
    K_Z12 = K.get("flux_z12", 0)
    K_Z33 = K.get("flux_z33", 0)
    K_TN = K.get("tension_n", 0)
    K_TT = K.get("tension_t", 0)
    K_SPH = K.get("spherical", 0)
    K_UN = K.get("vs_face_n", 0)
    K_UT = K.get("vs_face_t", 0)
    K_REL = K.get("relative_flux", 0)

    # a cell's primitives in a face frame (n, t): for y faces the x/y components are swapped
    C_H, C_NU, C_VSN, C_VST, C_VFN, C_VFT, C_E, C_ZNN, C_ZTT, C_ZNT, C_Z33, C_ZN, C_ZT, C_C, C_J = range(15)
    # one side of a face after reconstruction
    S_H, S_BED, S_NU, S_VSN, S_VST, S_VFN, S_VFT, S_E, S_ZNN, S_ZTT, S_ZNT, S_Z33, S_THIN = range(13)

    vec3 = wp.types.vector(length=3, dtype=real)
    vec4 = wp.types.vector(length=4, dtype=real)
    vecC = wp.types.vector(length=NCELL, dtype=real)
    # the primitives a stage stores per cell: only the components the switched-on terms use,
    # then the Riemann invariant
    stored = [C_H, C_NU, C_VSN, C_VST, C_VFN, C_VFT] + ([C_E] if pore else []) + \
        ([C_ZNN, C_ZTT, C_ZNT, C_Z33] if hypo else []) + [C_ZN, C_ZT, C_C, C_J]
    NSTORED = len(stored)
    P_RIEMANN = NSTORED
    P_H = stored.index(C_H)
    NPRIM = NSTORED + 1
    STORED = wp.constant(wp.types.vector(length=NSTORED, dtype=wp.int32)(*stored))
    vecS = wp.types.vector(length=13, dtype=real)
    vecF = wp.types.vector(length=NFACE, dtype=real)
    mat33 = wp.types.matrix(shape=(3, 3), dtype=real)

    class Params:
        inv_dx: real
        inv_dy: real
        nx: int
        ny: int
        walls: wp.types.vector(length=4, dtype=wp.int32)  # west, east, south, north: 1 = reflective
        inv_time_scale: real  # dt is stored in seconds; the kernels work in units of sqrt(L/g)
        dry_depth: real  # below this (scaled) depth a cell or a phase is dry
        desing_depth: real  # velocities and ratios are desingularised below this depth (§9 finding 1)
        desing_depth4: real  # (desingularisation depth)^4
        curvature_cap: real  # concave curvature bounded at -cap c (0 = none, §9 finding 16)
        tan_basal: real  # tan(delta_b)
        alpha: real  # alpha_rho = rho_f / rho_s
        r: real  # rho_s / rho_f = 1 / alpha_rho
        drag: real  # c_D
        navier: real  # theta_b / N_R (or theta_b literally, MODEL A3)
        inv_nr: real  # 1 / N_R
        euler: real  # Eu
        euler_basal: real  # Eu|_b
        # pore pressure (MODEL §4.4)
        kappa_base: real  # a fixed scaled diffusivity added to the closure (tests)
        kappa_closure: real  # k_0 rho_f g H sqrt(L/g) / (a_D mu_f H^2)
        nu_crit: real  # nu_C
        nu_max: real  # nu_max
        grain2: real  # (delta_P / H)^2
        k1: real
        k2: real
        inv_compressibility: real  # 1 / a_D
        sigma0: real
        # hypoplasticity (MODEL §4.5)
        n_z: real  # N_Z
        a_z: real  # a_Z
        fb_denominator: real  # 3 + a_Z^2 - sqrt(3) a_Z (A19)
        exponent_pn: real
        f_s0: real
        f_d0: real
        exponent_e0: real
        exponent_pe0: real
        void_crit: real  # e_c = (1 - nu_C) / nu_C
        z_min: real
        tension_theta: real
        nu_contact: real  # Z terms ramp to zero below this (§9 finding 12)

    Params = wp.struct(Params, module=module)

    # ================================================================ geometry and recovery

    @wp.func(module=module)
    def normal_c(zx: real, zy: real) -> real:
        """c = n_Z = 1/J (MODEL §3.3)."""
        return real(1.0) / wp.sqrt(real(1.0) + zx * zx + zy * zy)

    @wp.func(module=module)
    def desingularised_ratio(q: real, qu: real, p: Params) -> real:
        """u = sqrt(2) q (qu) / sqrt(q^4 + max(q^4, eps^4)), eps a fixed depth (MODEL §5.4, §9 f. 1, 20).

        Used for the phase velocities (q = h nu_a) and the tracers e (q = h nu_f), Z (q = h nu_s).
        Where q >= eps the root is sqrt(2) q^2 and u = qu / q exactly (no square root: most cells)."""
        q4 = q * q * q * q
        if q4 >= p.desing_depth4:
            return qu / q
        return real(1.4142135623730951) * q * qu / wp.sqrt(q4 + p.desing_depth4)

    @wp.func(module=module)
    def curvature_kappa(vx: real, vy: real, zxx: real, zxy: real, zyy: real, c: real) -> real:
        """kappa(v) = -c (z_XX v_X^2 + 2 z_XY v_X v_Y + z_YY v_Y^2) (MODEL §3.3, A5)."""
        return -c * (zxx * vx * vx + real(2.0) * zxy * vx * vy + zyy * vy * vy)

    @wp.func(module=module)
    def bounded_curvature(kappa: real, c: real, p: Params) -> real:
        """kappa clipped to [-cap c, c]: the normal load (c - kappa)^+ never turns negative
        (MODEL §9 finding 16) and a noisy concave DEM cannot multiply it beyond 1 + cap."""
        k = wp.min(kappa, c)
        if p.curvature_cap > real(0.0):
            k = wp.max(k, -p.curvature_cap * c)
        return k

    @wp.func(module=module)
    def load_cell(state: wp.array3d(dtype=real), zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
                  row: int, col: int, p: Params) -> vecC:
        """Primitives of one cell in Cartesian orientation (n = X, t = Y): h, nu_s, v_s, v_f, e, Z."""
        out = vecC()
        gx = zx[row, col]
        gy = zy[row, col]
        c = normal_c(gx, gy)
        jac = real(1.0) / c
        qs = state[F_QS, row, col]
        qf = state[F_QF, row, col]
        q = qs + qf
        hs = qs * c
        hf = qf * c
        out[C_H] = q * c
        if q > real(0.0):
            out[C_NU] = qs / q
        out[C_VSN] = desingularised_ratio(hs, state[F_MSX, row, col] * c, p)
        out[C_VST] = desingularised_ratio(hs, state[F_MSY, row, col] * c, p)
        out[C_VFN] = desingularised_ratio(hf, state[F_MFX, row, col] * c, p)
        out[C_VFT] = desingularised_ratio(hf, state[F_MFY, row, col] * c, p)
        if wp.static(pore):
            out[C_E] = desingularised_ratio(hf, state[F_QE, row, col] * c, p)
        if wp.static(hypo):
            out[C_ZNN] = desingularised_ratio(hs, state[F_Z11, row, col] * c, p)
            out[C_ZTT] = desingularised_ratio(hs, state[F_Z22, row, col] * c, p)
            out[C_ZNT] = desingularised_ratio(hs, state[F_Z12, row, col] * c, p)
            out[C_Z33] = desingularised_ratio(hs, state[F_Z33, row, col] * c, p)
        out[C_ZN] = gx
        out[C_ZT] = gy
        out[C_C] = c
        out[C_J] = jac
        return out

    @wp.func(module=module)
    def orient_x(cell: vecC) -> vecC:
        """x faces: the face frame is (n, t) = (X, Y)."""
        return cell

    @wp.func(module=module)
    def orient_y(cell: vecC) -> vecC:
        """y faces: (n, t) = (Y, X): swap every x/y pair (velocities, Z^11/Z^22, slopes)."""
        out = cell
        out[C_VSN] = cell[C_VST]
        out[C_VST] = cell[C_VSN]
        out[C_VFN] = cell[C_VFT]
        out[C_VFT] = cell[C_VFN]
        out[C_ZNN] = cell[C_ZTT]
        out[C_ZTT] = cell[C_ZNN]
        out[C_ZN] = cell[C_ZT]
        out[C_ZT] = cell[C_ZN]
        return out

    # ================================================================ physical terms (point functions)

    @wp.func(module=module)
    def wave_speed(h: real, c: real, ann: real, e: real, p: Params) -> real:
        """sqrt(A_nn (c h + Eu e^+)), the pressure part of the local speed (MODEL §5.3, §9 finding 8)."""
        load = c * h
        if wp.static(e_in_speed):
            load = load + p.euler * wp.max(e, real(0.0))
        return wp.sqrt(ann * load)

    @wp.func(module=module)
    def solid_pressure_nu_term(p: Params) -> real:
        """Coefficient of J (c h^2/2) G_i(nu_s) from the solid's own pressure
        p^s = (1-alpha) nu_s c h^2/2 (MODEL §4.2): the product rule gives -(1-alpha)."""
        return -(real(1.0) - p.alpha)

    @wp.func(module=module)
    def extra_buoyancy(nu_f: real, rho: real, p: Params) -> real:
        """Extra thermodynamically consistent buoyancy of the solid, coefficient of
        J (c h^2/2) G_i(nu_s): + alpha nu_f (r-1)/rho (MODEL §4.2).  The fluid's counterpart is
        -nu_f (r-1)/rho (MODEL §4.3)."""
        return p.alpha * nu_f * (p.r - real(1.0)) / rho

    @wp.func(module=module)
    def buoyancy_nu_term(nu_f: real, rho: real, p: Params):
        """nu_s-gradient coefficients (solid, fluid) of J (c h^2/2) G_i(nu_s).

        Solid: own pressure -(1-alpha) + extra buoyancy; its buoyancy -alpha nu_s J G_i(c h^2/2)
        (§9 finding 3) joins its pressure's nu_s J G_i(c h^2/2) in the mixture hydrostatic share.
        Fluid: own pressure p^f = nu_f c h^2/2 gives +1, the buoyancy reaction
        -(J h^2 c/2) G_i(nu_s) gives -1, and the extra buoyancy -nu_f (r-1)/rho (MODEL §4.3).
        Both sum to -(r-1) nu_a / rho: the gradient of the mixture density (MODEL_NOTES)."""
        solid = solid_pressure_nu_term(p) + extra_buoyancy(nu_f, rho, p)
        own_pressure = real(1.0)  # p^f = nu_f c h^2/2 and d nu_f = -d nu_s
        reaction = real(-1.0)  # the solid's buoyancy acting back on the fluid
        fluid = own_pressure + reaction - nu_f * (p.r - real(1.0)) / rho
        return solid, fluid

    @wp.func(module=module)
    def coulomb_bracket(c: real, kappa_s: real, kappa_f: real, e: real, p: Params) -> real:
        """Per unit h nu_s, the effective basal normal stress before the Z correction
        (MODEL §4.2): (1-alpha) c - kappa_s [+ alpha kappa_f] - Eu|_b alpha e; the alpha kappa_f
        term is the buoyancy-reduced centrifugal form of §9 finding 7 (switch)."""
        bracket = (real(1.0) - p.alpha) * c - kappa_s
        if wp.static(reduced_centrifugal):
            bracket = bracket + p.alpha * kappa_f
        if wp.static(pore):
            bracket = bracket - p.euler_basal * p.alpha * e
        return bracket

    @wp.func(module=module)
    def coulomb_normal_stress(h: real, nu_s: real, bracket: real, z_normal: real) -> real:
        """N_eff = max{0, h nu_s [bracket] - (N_Z/r) rho h c (Z : grad grad z_b)} (MODEL §4.2,
        §9 findings 7, 9), in solid-momentum units."""
        return wp.max(real(0.0), h * nu_s * bracket - z_normal)

    @wp.func(module=module)
    def coulomb_clip(mx: real, my: real, zx: real, zy: real, friction: real, dt: real):
        """m <- m max(0, 1 - dt F_c / |m|_3D): Coulomb friction stops, never reverses (MODEL §5.5)."""
        vz = zx * mx + zy * my
        mag = wp.sqrt(mx * mx + my * my + vz * vz)
        factor = real(0.0)
        if mag > real(0.0):
            factor = wp.max(real(0.0), real(1.0) - dt * friction / mag)
        return mx * factor, my * factor, factor

    @wp.func(module=module)
    def navier_friction_rate(h: real, p: Params) -> real:
        """Rate of the fluid basal Navier friction -J theta_hat nu_f v_f = -(theta_hat/h) m_f (MODEL §4.3, A3)."""
        return p.navier / h

    @wp.func(module=module)
    def drag_coefficients(nu_s: real, nu_f: real, h: real, dt: real, p: Params) -> vec4:
        """(A1, B1, A2, B2 + n) of the backward-Euler drag and Navier system (MODEL §4.2, §4.3, §5.4).

        Drag J (c_D/r) nu_s nu_f h (v_f - v_s) on the solid, its reaction on the fluid, Navier
        friction on the fluid; with masses M_a = J h nu_a and momenta m_a the implicit step is
            (1 + A1) ms - B1 mf = Ps,   -A2 ms + (1 + B2 + n) mf = Pf,
        A1 = dt c_D nu_f / r, B1 = dt c_D nu_s / r, A2 = dt c_D nu_f, B2 = dt c_D nu_s,
        n = dt theta_hat / h.  Without Navier friction r ms + mf is conserved exactly and the
        slip decays by 1/(1 + dt c_D (nu_s + nu_f/r))."""
        return vec4(dt * p.drag * nu_f / p.r, dt * p.drag * nu_s / p.r, dt * p.drag * nu_f,
                    dt * p.drag * nu_s + dt * navier_friction_rate(h, p))

    @wp.func(module=module)
    def exchange_and_friction(psx: real, psy: real, pfx: real, pfy: real, k: vec4, zx: real, zy: real,
                              friction: real, dt: real):
        """Drag and Navier friction (implicit) together with Coulomb friction (by clipping) on the
        stage output (MODEL §5.4, §5.5, §9 finding 14).

        With the solid held (ms = 0) the fluid has mf = Pf / (1 + B2 + n) and the solid receives the
        net push R = Ps + B1 mf; friction F_c holds it if |R|_3D <= dt F_c.  Otherwise the solution
        of the 2x2 system with the friction -dt F_c R/|R| added is ms = (1 + B2 + n)/det (1 - dt F_c/|R|) R:
        friction resists the push including the drag, stops but never reverses.
        Returns (msx, msy, mfx, mfy, clip factor)."""
        a1 = k[0]
        b1 = k[1]
        a2 = k[2]
        bn = real(1.0) + k[3]
        det = (real(1.0) + a1) * bn - a2 * b1
        rx = psx + b1 * pfx / bn
        ry = psy + b1 * pfy / bn
        rx, ry, factor = coulomb_clip(rx, ry, zx, zy, friction, dt)
        msx = bn / det * rx
        msy = bn / det * ry
        return msx, msy, (pfx + a2 * msx) / bn, (pfy + a2 * msy) / bn, factor

    # ---------------------------------------------------------------- pore pressure (MODEL §4.4)

    @wp.func(module=module)
    def pore_pressure_diffusivity(nu_s: real, sigma_b: real, p: Params) -> real:
        """kappa_hat = k_m nu_s (sigma_b + sigma_0) rho_f g H sqrt(L/g) / (a_D mu_f H^2),
        k_m = k_0 exp((nu_C - nu_s)/0.04) (MODEL §4.4); nu_s clipped at nu_max (§9 f. 20)."""
        nu = wp.min(nu_s, p.nu_max)
        return p.kappa_base + p.kappa_closure * wp.exp((p.nu_crit - nu) / real(0.04)) * nu * (sigma_b + p.sigma0)

    @wp.func(module=module)
    def pore_pressure_diffusion(kappa: real, h: real, dt: real) -> real:
        """Point-implicit factor of the decay -2 kappa_hat J e / h (times nu_f, i.e.
        d(J h nu_f e)/dt = -2 kappa_hat (J h nu_f e) / h^2; MODEL §4.4): 1/(1 + 2 dt kappa / h^2)."""
        return real(1.0) / (real(1.0) + real(2.0) * dt * kappa / (h * h))

    @wp.func(module=module)
    def shear_rate(speed_s: real, h: real, p: Params) -> real:
        """gamma_dot = 2 |v_s| / max(h, h_dry) (MODEL A16, D-Claw)."""
        return real(2.0) * speed_s / wp.max(h, p.dry_depth)

    @wp.func(module=module)
    def equilibrium_solid_fraction(shear: real, sigma_b: real, p: Params) -> real:
        """nu_eq = nu_C / (1 + sqrt(N)), N = (gamma_dot/N_R) / (r gamma_dot^2 (delta_P/H)^2 + sigma_b) (MODEL §4.4, A17)."""
        den = p.r * shear * shear * p.grain2 + sigma_b
        number = real(0.0)
        if den > real(0.0):
            number = shear * p.inv_nr / den
        return p.nu_crit / (real(1.0) + wp.sqrt(number))

    @wp.func(module=module)
    def dilatancy(h: real, jac: real, nu_s: real, shear: real, sigma_b: real, p: Params) -> real:
        """-J h (gamma_dot / alpha_D) tan psi, tan psi = k1 (nu_s - k2 nu_eq),
        1/alpha_D = nu_s (sigma_b + sigma_0) / a_D (MODEL §4.4, A14, A15); nu_s <= nu_max (§9 f. 20).
        Contraction (tan psi < 0) raises e."""
        nu = wp.min(nu_s, p.nu_max)
        tan_psi = p.k1 * (nu - p.k2 * equilibrium_solid_fraction(shear, sigma_b, p))
        inv_alpha_d = nu * (sigma_b + p.sigma0) * p.inv_compressibility
        return -jac * h * shear * inv_alpha_d * tan_psi

    @wp.func(module=module)
    def compression_source(h: real, c: real, loading: real, p: Params) -> real:
        """(Sigma/2) J D^f(h nu_s)/Dt with Sigma = (r-1) c h (MODEL §4.4, A13); ``loading`` is
        J D^f(h nu_s)/Dt = -[Div(h nu_s (v_s - v_f)) + h nu_s Div(v_f)]: loading raises e."""
        return real(0.5) * (p.r - real(1.0)) * c * h * loading

    @wp.func(module=module)
    def pore_pressure_bounds(c: real, bracket_without_e: real, p: Params):
        """-c/Eu|_b <= e <= e_sat = bracket/(Eu|_b alpha): total pore pressure >= 0 and
        sigma_b >= 0 (MODEL §9 finding 10); no bound where Eu|_b = 0 (e has no basal effect)."""
        low = real(-1.0e30)
        high = real(1.0e30)
        if p.euler_basal > real(0.0):
            low = -c / p.euler_basal
            high = wp.max(bracket_without_e, real(0.0)) / (p.euler_basal * p.alpha)
        return low, high

    # ---------------------------------------------------------------- hypoplasticity (MODEL §4.5)

    @wp.func(module=module)
    def contact_ramp(nu_s: real, p: Params) -> real:
        """Z terms ramp linearly from 0 at nu_contact/2 to 1 at nu_contact (MODEL §9 finding 12)."""
        if p.nu_contact <= real(0.0):
            return real(1.0)
        return wp.clamp(real(2.0) * nu_s / p.nu_contact - real(1.0), real(0.0), real(1.0))

    @wp.func(module=module)
    def tangential_trace(znn: real, ztt: real, znt: real, zn: real, zt: real) -> real:
        """Invariant in-plane trace Z_tr = g_ab Z^ab (MODEL §9 finding 2, A8)."""
        return (real(1.0) + zn * zn) * znn + (real(1.0) + zt * zt) * ztt + real(2.0) * zn * zt * znt

    @wp.func(module=module)
    def tension_factor(h: real, nu_s: real, c: real, e: real, z_tr: real, p: Params) -> real:
        """Ramp times cap of the N_Z tension: the isotropic tension
        tau = N_Z (1-alpha) h nu_s Z_tr + (N_Z/r) rho h Z_tr/2 is capped at theta p^s,
        p^s = (1-alpha) nu_s c h^2/2 - Eu alpha nu_s h e (MODEL §9 finding 4, switch)."""
        f = contact_ramp(nu_s, p)
        if wp.static(cap_tension):
            rho = p.r * nu_s + (real(1.0) - nu_s)
            tau = p.n_z * h * z_tr * ((real(1.0) - p.alpha) * nu_s + real(0.5) * rho / p.r)
            if tau > real(0.0):
                ps = (real(1.0) - p.alpha) * nu_s * c * h * h * real(0.5)
                if wp.static(pore):
                    ps = ps - p.euler * p.alpha * nu_s * h * e
                f = f * wp.clamp(p.tension_theta * ps / tau, real(0.0), real(1.0))
        return f

    @wp.func(module=module)
    def z_tension_flux(jac: real, h: real, nu_s: real, z_an: real, factor: real, p: Params) -> real:
        """(N_Z/r) J rho h Z^{a n}: the hypoplastic tension through a face of normal n, for the
        momentum component a (enters the flux with a minus sign, MODEL §4.2, §4.6)."""
        rho = p.r * nu_s + (real(1.0) - nu_s)
        return factor * p.n_z / p.r * jac * rho * h * z_an

    @wp.func(module=module)
    def spherical_tension(h: real, nu_s: real, z_tr: real, factor: real, p: Params) -> real:
        """N_Z (1-alpha) h nu_s Z_tr, whose surface gradient J G_i(.) is the hypoplastic
        spherical term of the solid momentum (MODEL §4.2 with §9 finding 3; sign A7)."""
        return factor * p.n_z * (real(1.0) - p.alpha) * h * nu_s * z_tr

    @wp.func(module=module)
    def z_normal_curvature(h: real, nu_s: real, z11: real, z22: real, z12: real,
                           zxx: real, zxy: real, zyy: real, factor: real, p: Params) -> real:
        """(N_Z/r) rho h (Z : grad grad z_b): the normal part of the tension flux's surface
        divergence; it is removed from the X, Y momentum (source -(.) n_i) and from N_eff
        (-(.) c) (MODEL §9 finding 9, switch)."""
        rho = p.r * nu_s + (real(1.0) - nu_s)
        return factor * p.n_z / p.r * rho * h * (z11 * zxx + real(2.0) * z12 * zxy + z22 * zyy)

    @wp.func(module=module)
    def surface_frame(zx: real, zy: real):
        """g_1 = (1, 0, z_X), g_2 = (0, 1, z_Y), n, and the reciprocal g^1, g^2 (MODEL §3.2-3.3)."""
        c = normal_c(zx, zy)
        g1 = vec3(real(1.0), real(0.0), zx)
        g2 = vec3(real(0.0), real(1.0), zy)
        n = vec3(-zx * c, -zy * c, c)
        c2 = c * c
        a11 = c2 * (real(1.0) + zy * zy)
        a12 = -c2 * zx * zy
        a22 = c2 * (real(1.0) + zx * zx)
        return g1, g2, n, a11 * g1 + a12 * g2, a12 * g1 + a22 * g2

    @wp.func(module=module)
    def stress_tensor(z11: real, z22: real, z12: real, z33: real, g1: vec3, g2: vec3, n: vec3) -> mat33:
        """T = Z^ab g_a (x) g_b + Z^33 n (x) n, the 3-D Cartesian tensor (MODEL §9 finding 2), written
        out for g_1 = (1, 0, z_X), g_2 = (0, 1, z_Y) (`surface_frame`): no products with their zeros."""
        zx = g1[2]
        zy = g2[2]
        t02 = z11 * zx + z12 * zy + z33 * n[0] * n[2]
        t12 = z22 * zy + z12 * zx + z33 * n[1] * n[2]
        t01 = z12 + z33 * n[0] * n[1]
        t22 = z11 * zx * zx + z22 * zy * zy + real(2.0) * z12 * zx * zy + z33 * n[2] * n[2]
        return mat33(z11 + z33 * n[0] * n[0], t01, t02,
                     t01, z22 + z33 * n[1] * n[1], t12,
                     t02, t12, t22)

    @wp.func(module=module)
    def strain_rate_and_spin(dv1: vec3, dv2: vec3, gu1: vec3, gu2: vec3, n: vec3):
        """D = P sym(L) P - tr(.) n (x) n (isochoric column) and the spin rate omega = n . axial(P skw(L) P),
        L = sum_a d_a v (x) g^a with the 3-D tangent velocity (MODEL §9 finding 2).

        Evaluated without the projector products: with S = sym(L), a = S n, b = n . a and |n| = 1,
        P S P = S - n (x) a - a (x) n + b n (x) n and tr(P S P) = tr S - b; and P [w]x P = [(n . w) n]x,
        so n . axial(P W P) = n . axial(W) (the same D and omega to round-off, a third of the work)."""
        lg = wp.outer(dv1, gu1) + wp.outer(dv2, gu2)
        sym = real(0.5) * (lg + wp.transpose(lg))
        a = sym @ n
        b = wp.dot(n, a)
        d = sym - wp.outer(n, a) - wp.outer(a, n) + (real(2.0) * b - wp.trace(sym)) * wp.outer(n, n)
        omega = real(0.5) * ((lg[2, 1] - lg[1, 2]) * n[0] + (lg[0, 2] - lg[2, 0]) * n[1] + (lg[1, 0] - lg[0, 1]) * n[2])
        return d, omega

    @wp.func(module=module)
    def hypoplastic_material(nu_s: real, tr_z: real, p: Params):
        """f_s = f_s0 f_b (e_c/e_v)^p_e0, f_b = (tr Z^+/(3 + a^2 - sqrt3 a))^p_n,
        f_D = f_D0 ((nu_max - nu)^+/(nu_max - nu_C))^e_0 (MODEL §4.5, A19, A20); nu <= nu_max (§9 f. 20)."""
        nu = wp.min(nu_s, p.nu_max)
        f_b = wp.pow(wp.max(tr_z, real(0.0)) / p.fb_denominator, p.exponent_pn)
        void = (real(1.0) - nu) / wp.max(nu, real(1.0e-6))
        f_s = p.f_s0 * f_b * wp.pow(p.void_crit / void, p.exponent_pe0)
        f_d = p.f_d0 * wp.pow(wp.max(p.nu_max - nu, real(0.0)) / (p.nu_max - p.nu_crit), p.exponent_e0)
        return f_s, f_d

    @wp.func(module=module)
    def hypoplastic_source(t: mat33, d: mat33, nu_s: real, p: Params) -> mat33:
        """s = f_s [a_Z D + T (T:D)/(tr T)^2 + f_D a_Z |D| (T + dev T)/tr T] (MODEL §4.5, seed Eq. 6),
        evaluated on the 3-D Cartesian tensors (so it is objective); s = 0 where tr T <= Z_min."""
        tr_t = wp.trace(t)
        if tr_t <= p.z_min:
            return mat33()
        f_s, f_d = hypoplastic_material(nu_s, tr_t, p)
        norm_d = wp.sqrt(wp.ddot(d, d))
        eye = wp.identity(n=3, dtype=real)
        dev = t - (tr_t / real(3.0)) * eye
        return f_s * (p.a_z * d + (wp.ddot(t, d) / (tr_t * tr_t)) * t
                      + (f_d * p.a_z * norm_d / tr_t) * (t + dev))

    @wp.func(module=module)
    def jaumann_rotation(t: mat33, n: vec3, angle: real) -> mat33:
        """R T R^T, R the rotation by ``angle`` about the bed normal: the exact solution of the
        Jaumann terms dT/dt = W T - T W for the spin W = omega [n]x over one step (seed Eq. 1d,
        MODEL §4.5 A10); it keeps every invariant of T to round-off."""
        k = mat33(real(0.0), -n[2], n[1], n[2], real(0.0), -n[0], -n[1], n[0], real(0.0))
        rot = wp.identity(n=3, dtype=real) + wp.sin(angle) * k + (real(1.0) - wp.cos(angle)) * (k @ k)
        return rot @ t @ wp.transpose(rot)

    @wp.func(module=module)
    def contravariant(s: mat33, gu1: vec3, gu2: vec3, n: vec3):
        """s^ab = g^a . s . g^b and s^33 = n . s . n (MODEL §9 finding 2)."""
        return (wp.dot(gu1, s @ gu1), wp.dot(gu2, s @ gu2), wp.dot(gu1, s @ gu2), wp.dot(n, s @ n))

    @wp.func(module=module)
    def admissible_stress(z11: real, z22: real, z12: real, z33: real, zx: real, zy: real):
        """Z (or its content J h nu_s Z: the set is a cone) returned to the admissible states
        tr T >= 0 and |dev T| <= tr T (BUG-9, docs/MODEL_NOTES.md). The source's T (T:D)/(tr T)^2
        grows like |dev T|^2/(tr T)^2: unbounded where an explicit step leaves tr T near 0 with a
        finite deviator. The cone is far wider than any frictional limit (|dev T|/tr T at most
        about 0.5), so admissible states are not touched; tr T <= 0 (no tension under the
        convention of MODEL §9 finding 12) holds no stress, and the source keeps it at 0."""
        g1, g2, n, gu1, gu2 = surface_frame(zx, zy)
        t = stress_tensor(z11, z22, z12, z33, g1, g2, n)
        tr_t = wp.trace(t)
        if tr_t <= real(0.0):
            return real(0.0), real(0.0), real(0.0), real(0.0)
        iso = (tr_t / real(3.0)) * wp.identity(n=3, dtype=real)
        dev = t - iso
        norm = wp.sqrt(wp.ddot(dev, dev))
        if norm <= tr_t:
            return z11, z22, z12, z33
        return contravariant(iso + (tr_t / norm) * dev, gu1, gu2, n)

    # ================================================================ faces

    @wp.func(module=module)
    def limited_face(u_m: real, u_0: real, u_p: real, sign: real) -> real:
        """u_0 +- slope/2 with the limited slope (MODEL §5.2)."""
        return u_0 + sign * real(0.5) * limited(u_0 - u_m, u_p - u_0)

    @wp.func(module=module)
    def tracer_face(cm: vecC, c0: vecC, cp: vecC, k: int, sign: real, p: Params) -> real:
        """A primitive tracer (nu_s, e, Z) at a face; a dry neighbour repeats the cell's value."""
        um = cm[k]
        up = cp[k]
        if cm[C_H] <= p.dry_depth:
            um = c0[k]
        if cp[C_H] <= p.dry_depth:
            up = c0[k]
        return limited_face(um, c0[k], up, sign)

    @wp.func(module=module)
    def side_state(cm: vecC, c0: vecC, cp: vecC, dplus_m: real, dminus_0: real, dplus_0: real,
                   dminus_p: real, sign: real, p: Params) -> vecS:
        """State of the centre cell on its plus (sign = 1) or minus (sign = -1) face.

        w = zc + c h relative to the centre cell's bed with the Kurganov-Petrova positivity
        correction wherever the surface is not flat (as single_phase.reconstruct: a lake keeps
        its flat surface and is exact), then the solid fraction, both velocities, e and Z as
        limited primitives."""
        out = vecS()
        w0 = c0[C_C] * c0[C_H]
        wm = (dminus_0 - dplus_m) + cm[C_C] * cm[C_H]
        wp_ = (dplus_0 - dminus_p) + cp[C_C] * cp[C_H]
        slope = limited(w0 - wm, wp_ - w0)
        w_minus = w0 - real(0.5) * slope
        w_plus = w0 + real(0.5) * slope
        # flat to within the round-off of the terms whose cancellation makes a lake flat
        scale = (wp.abs(dminus_0) + wp.abs(dplus_0)) + (wp.abs(dplus_m) + wp.abs(dminus_p)) + wp.abs(w0)
        flat = wp.abs(slope) <= real(1.0e-5) * (scale + p.desing_depth)
        if (not flat) and w0 < wp.abs(dplus_0 - dminus_0):
            # thinner than the bed's rise across the cell: reconstruct the thickness c h, not w
            # (single_phase.reconstruct: face depths in [0, 2h], set by h and not by the DEM)
            thick = limited(w0 - cm[C_C] * cm[C_H], cp[C_C] * cp[C_H] - w0)
            w_minus = dminus_0 + (w0 - real(0.5) * thick)
            w_plus = dplus_0 + (w0 + real(0.5) * thick)
            out[S_THIN] = real(1.0)
        elif not flat:
            if w_minus < dminus_0:
                w_minus = dminus_0
                w_plus = real(2.0) * w0 - dminus_0
            elif w_plus < dplus_0:
                w_plus = dplus_0
                w_minus = real(2.0) * w0 - dplus_0
        w_side = w_minus
        d_side = dminus_0
        if sign > real(0.0):
            w_side = w_plus
            d_side = dplus_0
        h = (w_side - d_side) / c0[C_C]
        bed = d_side
        if c0[C_H] <= p.dry_depth:
            # a dry cell (a film at most) has no face depths of its own (BUG-6, single_phase)
            h = real(0.0)
        if h <= real(0.0):
            h = real(0.0)
            bed = wp.min(w_side, d_side)
        out[S_H] = h
        out[S_BED] = bed
        if h > real(0.0):
            out[S_NU] = wp.clamp(tracer_face(cm, c0, cp, C_NU, sign, p), real(0.0), real(1.0))
            out[S_VSN] = limited_face(cm[C_VSN], c0[C_VSN], cp[C_VSN], sign)
            out[S_VST] = limited_face(cm[C_VST], c0[C_VST], cp[C_VST], sign)
            out[S_VFN] = limited_face(cm[C_VFN], c0[C_VFN], cp[C_VFN], sign)
            out[S_VFT] = limited_face(cm[C_VFT], c0[C_VFT], cp[C_VFT], sign)
            if wp.static(pore):
                out[S_E] = tracer_face(cm, c0, cp, C_E, sign, p)
            if wp.static(hypo):
                out[S_ZNN] = tracer_face(cm, c0, cp, C_ZNN, sign, p)
                out[S_ZTT] = tracer_face(cm, c0, cp, C_ZTT, sign, p)
                out[S_ZNT] = tracer_face(cm, c0, cp, C_ZNT, sign, p)
                out[S_Z33] = tracer_face(cm, c0, cp, C_Z33, sign, p)
        return out

    @wp.func(module=module)
    def dry_neighbour_clip(h_face: real, bed_face: real, c_own: real, d_own: real, d_other: real,
                           h_other: real, c_other: real, p: Params):
        """Depth and effective bed offset of a face state next to a dry cell (single_phase.py):
        the obstacle is the dry cell's surface, bed plus the film it may hold (BUG-6)."""
        if h_other > p.dry_depth:
            return h_face, bed_face
        rise = wp.max(real(0.0), c_other * h_other - d_other)
        level = c_own * h_face
        if level > rise:
            return (level - rise) / c_own, bed_face + rise
        return real(0.0), bed_face + level

    @wp.func(module=module)
    def viscous_flux(c1: vecC, c2: vecC, vis_n: vec4, vis_t: vec4, h_face: real,
                     inv_dn: real, inv_dt: real, p: Params):
        """(1/N_R) J h tau_{a n} through a face, a = n, t (MODEL §4.3, A33):
        tau_{a n} = sum_j 2 D^f_{a j} A_{n j}, D^f_ij = (G_j(v_i) + G_i(v_j))/2; the normal
        derivative from the two cells, the tangential one from their neighbours
        (``vis_n``/``vis_t`` hold v_f n/t at cell 1 +t, cell 1 -t, cell 2 +t, cell 2 -t)."""
        zn = real(0.5) * (c1[C_ZN] + c2[C_ZN])
        zt = real(0.5) * (c1[C_ZT] + c2[C_ZT])
        c = normal_c(zn, zt)
        c2_ = c * c
        ann = c2_ * (real(1.0) + zt * zt)
        att = c2_ * (real(1.0) + zn * zn)
        ant = -c2_ * zn * zt
        dn_vn = (c2[C_VFN] - c1[C_VFN]) * inv_dn
        dn_vt = (c2[C_VFT] - c1[C_VFT]) * inv_dn
        dt_vn = real(0.25) * (vis_n[0] - vis_n[1] + vis_n[2] - vis_n[3]) * inv_dt
        dt_vt = real(0.25) * (vis_t[0] - vis_t[1] + vis_t[2] - vis_t[3]) * inv_dt
        # G_n = A_nn d_n + A_tn d_t, G_t = A_nt d_n + A_tt d_t
        d_nn = ann * dn_vn + ant * dt_vn
        d_tt = ant * dn_vt + att * dt_vt
        d_nt = real(0.5) * ((ant * dn_vn + att * dt_vn) + (ann * dn_vt + ant * dt_vt))
        tau_nn = real(2.0) * (d_nn * ann + d_nt * ant)
        tau_tn = real(2.0) * (d_nt * ann + d_tt * ant)
        scale = p.inv_nr * h_face / c
        return scale * tau_nn, scale * tau_tn

    @wp.func(module=module)
    def face_from_stencil(c0: vecC, c1: vecC, c2: vecC, c3: vecC, dm: vec4, dp: vec4,
                          vis_n: vec4, vis_t: vec4, both_static: int, inv_dn: real, inv_dt: real,
                          p: Params) -> vecF:
        """Everything stored for the face between stencil cells 1 (left) and 2 (right) of 0..3.

        KT: H = (F_L + F_R)/2 - a/2 (U_R - U_L); central-upwind (Kurganov-Noelle-Petrova 2001)
        likewise; mass and tracer jumps are taken in c h nu_a (times J_f^2), so a lake at rest
        and a uniform tracer see no numerical diffusion (single_phase.face_flux)."""
        out = vecF()
        sl = side_state(c0, c1, c2, dp[0], dm[1], dp[1], dm[2], real(1.0), p)
        sr = side_state(c1, c2, c3, dp[1], dm[2], dp[2], dm[3], real(-1.0), p)
        hl, bl = dry_neighbour_clip(sl[S_H], sl[S_BED], c1[C_C], dp[1], dm[2], c2[C_H], c2[C_C], p)
        hr, br = dry_neighbour_clip(sr[S_H], sr[S_BED], c2[C_C], dm[2], dp[1], c1[C_H], c1[C_C], p)
        if hl == real(0.0):
            sl[S_VSN] = real(0.0)
            sl[S_VST] = real(0.0)
            sl[S_VFN] = real(0.0)
            sl[S_VFT] = real(0.0)
        if hr == real(0.0):
            sr[S_VSN] = real(0.0)
            sr[S_VST] = real(0.0)
            sr[S_VFN] = real(0.0)
            sr[S_VFT] = real(0.0)
        cl = c1[C_C]
        cr = c2[C_C]
        jl = c1[C_J]
        jr = c2[C_J]
        ann_l = cl * cl * (real(1.0) + c1[C_ZT] * c1[C_ZT])
        ann_r = cr * cr * (real(1.0) + c2[C_ZT] * c2[C_ZT])
        nul = sl[S_NU]
        nur = sr[S_NU]
        qsl = jl * hl * nul
        qsr = jr * hr * nur
        qfl = jl * hl * (real(1.0) - nul)
        qfr = jr * hr * (real(1.0) - nur)
        # conserved "depth" shares c h nu_a whose jumps drive the mass diffusion
        wsl = cl * hl * nul
        wsr = cr * hr * nur
        wfl = cl * hl * (real(1.0) - nul)
        wfr = cr * hr * (real(1.0) - nur)
        jf = real(0.5) * (jl + jr)
        jf2 = jf * jf
        sp_l = wave_speed(hl, cl, ann_l, sl[S_E], p)
        sp_r = wave_speed(hr, cr, ann_r, sr[S_E], p)
        xl = (cl * hl) * (cl * hl)
        xr = (cr * hr) * (cr * hr)
        # advective fluxes of each side: [mass_s, mass_f, sn, st, fn, ft]
        fsl = qsl * sl[S_VSN]
        fsr = qsr * sr[S_VSN]
        ffl = qfl * sl[S_VFN]
        ffr = qfr * sr[S_VFN]
        wl = real(0.5)
        wr = real(0.5)
        d = real(0.0)  # coefficient of the jumps: -a/2 (KT) or a+ a-/(a+ - a-) (CU)
        if wp.static(central_upwind):
            vmax_l = wp.max(sl[S_VSN], sl[S_VFN])
            vmax_r = wp.max(sr[S_VSN], sr[S_VFN])
            vmin_l = wp.min(sl[S_VSN], sl[S_VFN])
            vmin_r = wp.min(sr[S_VSN], sr[S_VFN])
            ap = wp.max(wp.max(vmax_l + sp_l, vmax_r + sp_r), real(0.0))
            am = wp.min(wp.min(vmin_l - sp_l, vmin_r - sp_r), real(0.0))
            if wp.static(static_rule):
                if both_static == 1:
                    ap = real(0.0)
                    am = real(0.0)
            span = ap - am
            if span > real(1.0e-12):
                wl = ap / span
                wr = -am / span
                d = ap * am / span
        else:
            a_l = wp.max(wp.abs(sl[S_VSN]), wp.abs(sl[S_VFN])) + sp_l
            a_r = wp.max(wp.abs(sr[S_VSN]), wp.abs(sr[S_VFN])) + sp_r
            a = wp.max(a_l, a_r)
            if wp.static(static_rule):
                if both_static == 1:
                    a = real(0.0)
            d = -real(0.5) * a
        # a face whose reconstructed surface step opposes the step of w = z + c h between the cell
        # averages, across a jump of the metric (one side's c more than 3 times the other's: a
        # grid-scale cliff) where a side reconstructed its thickness (a layer thinner than its
        # bed's rise): the step exists only in the reconstruction, so its Riemann problem is spurious
        # (single_phase.face_from_stencil, FACE_UPHILL). At the foot of a one-cell cliff its mass
        # diffusion pumped the pool below back up the cliff and its mean pressure pushed the film
        # on the cliff cell with the pool's load: a 13 m vertical column stood on the 84 deg face
        # (EXT-2). Such a face passes each phase's donor-cell advection only, each side feeling its
        # own pressure (moment for the left cell, moment_right for the right one)
        uphill = int(0)
        ws_l = wl
        ws_r = wr
        wf_l = wl
        wf_r = wr
        cell_jump = (dp[1] - dm[2]) + (c2[C_C] * c2[C_H] - c1[C_C] * c1[C_H])
        cliff = wp.abs(cr - cl) > real(0.5) * (cr + cl)
        if (cr * hr - cl * hl) * cell_jump < real(0.0) and cliff and sl[S_THIN] + sr[S_THIN] > real(0.0):
            uphill = 1
            d = real(0.0)
            ws_l = real(0.0)
            ws_r = real(0.0)
            wf_l = real(0.0)
            wf_r = real(0.0)
            if fsl > real(0.0):
                ws_l = real(1.0)
            if fsr < real(0.0):
                ws_r = real(1.0)
            if ffl > real(0.0):
                wf_l = real(1.0)
            if ffr < real(0.0):
                wf_r = real(1.0)
        out[K_MS] = ws_l * fsl + ws_r * fsr + d * jf2 * (wsr - wsl)
        out[K_MF] = wf_l * ffl + wf_r * ffr + d * jf2 * (wfr - wfl)
        out[K_SN] = ws_l * fsl * sl[S_VSN] + ws_r * fsr * sr[S_VSN] + d * (qsr * sr[S_VSN] - qsl * sl[S_VSN])
        out[K_ST] = ws_l * fsl * sl[S_VST] + ws_r * fsr * sr[S_VST] + d * (qsr * sr[S_VST] - qsl * sl[S_VST])
        out[K_FN] = wf_l * ffl * sl[S_VFN] + wf_r * ffr * sr[S_VFN] + d * (qfr * sr[S_VFN] - qfl * sl[S_VFN])
        out[K_FT] = wf_l * ffl * sl[S_VFT] + wf_r * ffr * sr[S_VFT] + d * (qfr * sr[S_VFT] - qfl * sl[S_VFT])
        out[K_S] = wl * xl + wr * xr
        out[K_SR] = out[K_S]
        if uphill == 1:
            out[K_S] = xl
            out[K_SR] = xr
        out[K_HL] = hl
        out[K_BL] = bl
        out[K_HR] = hr
        out[K_BR] = br
        # face solid fraction, mass-weighted so that a dry side does not count (§9 finding 17)
        if qsl + qfl + qsr + qfr > real(0.0):
            out[K_NU] = (qsl + qsr) / (qsl + qfl + qsr + qfr)
        if c1[C_H] > p.dry_depth and c2[C_H] > p.dry_depth:
            vn, vt = viscous_flux(c1, c2, vis_n, vis_t, real(0.5) * (hl + hr), inv_dn, inv_dt, p)
            out[K_VN] = vn
            out[K_VT] = vt
        if wp.static(pore):
            el = sl[S_E]
            er = sr[S_E]
            out[K_E] = wf_l * ffl * el + wf_r * ffr * er + d * jf2 * (wfr * er - wfl * el)
            out[K_ES] = real(0.5) * (hl * nul * el + hr * nur * er)
            out[K_EF] = real(0.5) * (hl * (real(1.0) - nul) * el + hr * (real(1.0) - nur) * er)
            out[K_HNU] = real(0.5) * (hl * nul + hr * nur)
        if wp.static(hypo):
            out[K_Z11] = ws_l * fsl * sl[S_ZNN] + ws_r * fsr * sr[S_ZNN] + d * jf2 * (wsr * sr[S_ZNN] - wsl * sl[S_ZNN])
            out[K_Z22] = ws_l * fsl * sl[S_ZTT] + ws_r * fsr * sr[S_ZTT] + d * jf2 * (wsr * sr[S_ZTT] - wsl * sl[S_ZTT])
            out[K_Z12] = ws_l * fsl * sl[S_ZNT] + ws_r * fsr * sr[S_ZNT] + d * jf2 * (wsr * sr[S_ZNT] - wsl * sl[S_ZNT])
            out[K_Z33] = ws_l * fsl * sl[S_Z33] + ws_r * fsr * sr[S_Z33] + d * jf2 * (wsr * sr[S_Z33] - wsl * sl[S_Z33])
            trl = tangential_trace(sl[S_ZNN], sl[S_ZTT], sl[S_ZNT], c1[C_ZN], c1[C_ZT])
            trr = tangential_trace(sr[S_ZNN], sr[S_ZTT], sr[S_ZNT], c2[C_ZN], c2[C_ZT])
            fl = tension_factor(hl, nul, cl, sl[S_E], trl, p)
            fr = tension_factor(hr, nur, cr, sr[S_E], trr, p)
            out[K_TN] = real(0.5) * (z_tension_flux(jl, hl, nul, sl[S_ZNN], fl, p)
                                     + z_tension_flux(jr, hr, nur, sr[S_ZNN], fr, p))
            out[K_TT] = real(0.5) * (z_tension_flux(jl, hl, nul, sl[S_ZNT], fl, p)
                                     + z_tension_flux(jr, hr, nur, sr[S_ZNT], fr, p))
            out[K_SPH] = real(0.5) * (spherical_tension(hl, nul, trl, fl, p) + spherical_tension(hr, nur, trr, fr, p))
            if qsl + qsr > real(0.0):
                out[K_UN] = (qsl * sl[S_VSN] + qsr * sr[S_VSN]) / (qsl + qsr)
                out[K_UT] = (qsl * sl[S_VST] + qsr * sr[S_VST]) / (qsl + qsr)
            out[K_REL] = real(0.5) * (qfl * (sl[S_VSN] - sl[S_VFN]) + qfr * (sr[S_VSN] - sr[S_VFN]))
        return out

    @wp.func(module=module)
    def impermeable(out: vecF) -> vecF:
        """Zero the mass and tracer fluxes of a wall face (momentum fluxes and moments stay)."""
        out[K_MS] = real(0.0)
        out[K_MF] = real(0.0)
        if wp.static(pore):
            out[K_E] = real(0.0)
        if wp.static(hypo):
            out[K_Z11] = real(0.0)
            out[K_Z22] = real(0.0)
            out[K_Z12] = real(0.0)
            out[K_Z33] = real(0.0)
            out[K_REL] = real(0.0)
        return out

    @wp.func(module=module)
    def outflow_only(out: vecF, inflow_sign: real) -> vecF:
        """An open boundary face passes no phase mass inwards (single_phase.outflow_only, EXT-5):
        a phase whose mass flux points into the domain loses it with its advective momentum and
        the tracers it carries (Z with the solid, e with the fluid)."""
        if out[K_MS] * inflow_sign > real(0.0):
            out[K_MS] = real(0.0)
            out[K_SN] = real(0.0)
            out[K_ST] = real(0.0)
            if wp.static(hypo):
                out[K_Z11] = real(0.0)
                out[K_Z22] = real(0.0)
                out[K_Z12] = real(0.0)
                out[K_Z33] = real(0.0)
        if out[K_MF] * inflow_sign > real(0.0):
            out[K_MF] = real(0.0)
            out[K_FN] = real(0.0)
            out[K_FT] = real(0.0)
            if wp.static(pore):
                out[K_E] = real(0.0)
        return out

    @wp.func(module=module)
    def store_cell_primitives(cell: vecC, row: int, col: int, p: Params, prim: wp.array3d(dtype=real)):
        """The stored components of primitives ``cell`` (`load_cell`) and its Riemann invariant."""
        for k in range(NSTORED):
            prim[k, row, col] = cell[STORED[k]]
        prim[P_RIEMANN, row, col] = riemann_speed(cell, p)

    @wp.func(module=module)
    def store_primitives(state: wp.array3d(dtype=real), zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
                         row: int, col: int, p: Params, prim: wp.array3d(dtype=real)):
        """The primitives (`load_cell`) and Riemann invariant of one cell, from its stored state,
        into ``prim``: computed once per cell and stage instead of in each of the eight face
        stencils (four along the normal, four tangential neighbours for the viscous stress) and
        five update neighbours that read them (a pure function of the cell's state, so all
        readers see the same value). Each state buffer has its own ``prim``, written by whatever
        writes the buffer (the update, the ghost fills, `primitives` after a host write)."""
        store_cell_primitives(load_cell(state, zx, zy, row, col, p), row, col, p, prim)

    @cell_kernel
    def primitives(state: wp.array3d(dtype=real), zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
                   p: Params, prim: wp.array3d(dtype=real), row0: int, col0: int, ncols: int):
        """`store_primitives` of the padded rows and columns from ``row0``, ``col0`` (the whole
        padded grid after the state was set from the host)."""
        j, i = wp.tid()
        row = j + row0
        for col in range(i + col0, columns_end(i + col0, col0, ncols)):
            store_primitives(state, zx, zy, row, col, p, prim)

    @wp.func(module=module)
    def read_cell(prim: wp.array3d(dtype=real), row: int, col: int) -> vecC:
        """The primitives `primitives` stored for one cell (Cartesian orientation)."""
        out = vecC()
        for k in range(NSTORED):
            out[STORED[k]] = prim[k, row, col]
        return out

    def make_face_kernel(normal_x: bool):
        """x faces (normal_x) or y faces: the same code, the components swapped by ``orient``."""
        DR = 0 if normal_x else 1  # stencil step along the normal, (row, column)
        DC = 1 if normal_x else 0
        orient = orient_x if normal_x else orient_y

        def face(state: wp.array3d(dtype=real), prim: wp.array3d(dtype=real), static_flags: wp.array2d(dtype=wp.int32),
                 zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
                 d_minus: wp.array2d(dtype=real), d_plus: wp.array2d(dtype=real),
                 p: Params, faces: wp.array3d(dtype=real), row0: int, col0: int, ncols: int):
            """Faces between cells k-1 and k along the normal (k = 0..n) of one interior line."""
            j, i_tid = wp.tid()
            j += row0
            for i in range(i_tid + col0, columns_end(i_tid + col0, col0, ncols)):
                row = j + G - 2 * DR
                col = i + G - 2 * DC
                inv_dn = p.inv_dx
                inv_dt = p.inv_dy
                if wp.static(not normal_x):
                    inv_dn = p.inv_dy
                    inv_dt = p.inv_dx
                if prim[P_H, row + DR, col + DC] <= p.dry_depth and prim[P_H, row + 2 * DR, col + 2 * DC] <= p.dry_depth:
                    # both cells dry (side_state's test): no face depths on either side, so every
                    # flux, moment and face value is exactly zero (the effective beds only ever
                    # multiply those depths); most faces of a box around a flow are such faces
                    for k in range(NFACE):
                        faces[k, j, i] = real(0.0)
                    continue
                cell0 = orient(read_cell(prim, row, col))
                cell1 = orient(read_cell(prim, row + DR, col + DC))
                cell2 = orient(read_cell(prim, row + 2 * DR, col + 2 * DC))
                cell3 = orient(read_cell(prim, row + 3 * DR, col + 3 * DC))
                dm = vec4(d_minus[row, col], d_minus[row + DR, col + DC], d_minus[row + 2 * DR, col + 2 * DC],
                          d_minus[row + 3 * DR, col + 3 * DC])
                dp = vec4(d_plus[row, col], d_plus[row + DR, col + DC], d_plus[row + 2 * DR, col + 2 * DC],
                          d_plus[row + 3 * DR, col + 3 * DC])
                # fluid velocities of the tangential neighbours of cells 1 and 2 (viscous stress)
                r1 = row + DR
                k1 = col + DC
                r2 = row + 2 * DR
                k2 = col + 2 * DC
                u1p = orient(read_cell(prim, r1 + DC, k1 + DR))
                u1m = orient(read_cell(prim, r1 - DC, k1 - DR))
                u2p = orient(read_cell(prim, r2 + DC, k2 + DR))
                u2m = orient(read_cell(prim, r2 - DC, k2 - DR))
                vis_n = vec4(u1p[C_VFN], u1m[C_VFN], u2p[C_VFN], u2m[C_VFN])
                vis_t = vec4(u1p[C_VFT], u1m[C_VFT], u2p[C_VFT], u2m[C_VFT])
                out = face_from_stencil(cell0, cell1, cell2, cell3, dm, dp, vis_n, vis_t,
                                        static_flags[r1, k1] * static_flags[r2, k2], inv_dn, inv_dt, p)
                if wp.static(normal_x):
                    wall = (i == 0 and p.walls[0] == 1) or (i == p.nx and p.walls[1] == 1)
                else:
                    wall = (j == 0 and p.walls[2] == 1) or (j == p.ny and p.walls[3] == 1)
                if wall:
                    # a wall is impermeable: no phase mass and no tracer crosses it, even where the
                    # linearly extrapolated ghost bed makes the mirrored states differ slightly
                    out = impermeable(out)
                inflow = real(0.0)
                if wp.static(normal_x):
                    if i == 0 and p.walls[0] == 0:
                        inflow = real(1.0)
                    if i == p.nx and p.walls[1] == 0:
                        inflow = real(-1.0)
                else:
                    if j == 0 and p.walls[2] == 0:
                        inflow = real(1.0)
                    if j == p.ny and p.walls[3] == 0:
                        inflow = real(-1.0)
                out = outflow_only(out, inflow)
                for k in range(NFACE):
                    faces[k, j, i] = out[k]

        return cell_kernel(face, name="face_x" if normal_x else "face_y")

    face_x = make_face_kernel(True)
    face_y = make_face_kernel(False)

    # ================================================================ positivity

    @cell_kernel
    def drain(state: wp.array3d(dtype=real), fx: wp.array3d(dtype=real), fy: wp.array3d(dtype=real),
              dt_arr: wp.array(dtype=wp.float64), p: Params, theta: wp.array3d(dtype=real),
              row0: int, col0: int, ncols: int):
        """Draining factors per phase (Bollermann, Chen, Kurganov & Noelle 2013): the share of each
        outgoing phase-mass flux a cell can pay this sub-step, so no phase mass turns negative."""
        j, i_tid = wp.tid()
        j += row0
        for i in range(i_tid + col0, columns_end(i_tid + col0, col0, ncols)):
            dt = real(dt_arr[0]) * p.inv_time_scale
            for phase in range(2):
                k = K_MS + phase
                out = (wp.max(fx[k, j, i + 1], real(0.0)) + wp.max(-fx[k, j, i], real(0.0))) * p.inv_dx
                out += (wp.max(fy[k, j + 1, i], real(0.0)) + wp.max(-fy[k, j, i], real(0.0))) * p.inv_dy
                demand = dt * out
                available = state[F_QS + phase, j + G, i + G]
                factor = real(1.0)
                if demand > available:
                    factor = available / demand
                theta[phase, j + G, i + G] = factor

    @wp.func(module=module)
    def drained(flux: real, mass_flux: real, theta_minus_side: real, theta_plus_side: real) -> real:
        """A face flux scaled by the draining factor of the cell its phase's mass comes from (the
        upwind side of the phase mass flux, or of the flux itself where no mass crosses), so no
        momentum or tracer enters a cell without the mass that carries it."""
        direction = mass_flux
        if direction == real(0.0):
            direction = flux
        if direction > real(0.0):
            return flux * theta_minus_side
        return flux * theta_plus_side

    @wp.func(module=module)
    def flux_divergence(fx: wp.array3d(dtype=real), fy: wp.array3d(dtype=real), kx: int, ky: int,
                        theta: wp.array3d(dtype=real), phase: int, jj: int, ii: int, p: Params) -> real:
        """(H_E - H_W)/dx + (H_N - H_S)/dy of drained fluxes, x-face component kx, y-face ky, of
        phase ``phase`` (0 solid, 1 fluid)."""
        j = jj + G
        i = ii + G
        km = K_MS + phase
        t0 = theta[phase, j, i]
        out = (drained(fx[kx, jj, ii + 1], fx[km, jj, ii + 1], t0, theta[phase, j, i + 1])
               - drained(fx[kx, jj, ii], fx[km, jj, ii], theta[phase, j, i - 1], t0)) * p.inv_dx
        out += (drained(fy[ky, jj + 1, ii], fy[km, jj + 1, ii], t0, theta[phase, j + 1, i])
                - drained(fy[ky, jj, ii], fy[km, jj, ii], theta[phase, j - 1, i], t0)) * p.inv_dy
        return out

    @wp.func(module=module)
    def face_difference(fx: wp.array3d(dtype=real), fy: wp.array3d(dtype=real), kx: int, ky: int,
                        jj: int, ii: int, p: Params):
        """((q_E - q_W)/dx, (q_N - q_S)/dy) of face values (differences of face averages, §9 f. 17)."""
        return ((fx[kx, jj, ii + 1] - fx[kx, jj, ii]) * p.inv_dx,
                (fy[ky, jj + 1, ii] - fy[ky, jj, ii]) * p.inv_dy)

    # ================================================================ cell update

    @wp.func(module=module)
    def cell_speed(h: real, vsx: real, vsy: real, vfx: real, vfy: real, e: real, zx: real, zy: real,
                   p: Params) -> real:
        """max(a_xi / dx, a_eta / dy), a = max_phase |v| + sqrt(A_nn (c h + Eu e^+)) (MODEL §5.3, §9 f. 8)."""
        c = normal_c(zx, zy)
        a11 = c * c * (real(1.0) + zy * zy)
        a22 = c * c * (real(1.0) + zx * zx)
        ax = wp.max(wp.abs(vsx), wp.abs(vfx)) + wave_speed(h, c, a11, e, p)
        ay = wp.max(wp.abs(vsy), wp.abs(vfy)) + wave_speed(h, c, a22, e, p)
        rate = wp.max(ax * p.inv_dx, ay * p.inv_dy)
        if h > p.dry_depth:
            # gravity's own time scale (single_phase.cell_speed, EXT-6), scaled units (g = 1)
            rate = wp.max(rate, wp.sqrt(wp.sqrt(zx * zx + zy * zy) * c * wp.max(p.inv_dx, p.inv_dy)))
        return rate

    @wp.func(module=module)
    def riemann_speed(cell: vecC, p: Params) -> real:
        """max over the phases of |v| (3-D, along the bed) + 2 sqrt(c h + Eu e^+): the fastest a
        dry-bed rarefaction from this cell can run (single_phase.riemann_speed, scaled units)."""
        gx = cell[C_ZN]
        gy = cell[C_ZT]
        vsz = gx * cell[C_VSN] + gy * cell[C_VST]
        vfz = gx * cell[C_VFN] + gy * cell[C_VFT]
        vs = wp.sqrt(cell[C_VSN] * cell[C_VSN] + cell[C_VST] * cell[C_VST] + vsz * vsz)
        vf = wp.sqrt(cell[C_VFN] * cell[C_VFN] + cell[C_VFT] * cell[C_VFT] + vfz * vfz)
        return wp.max(vs, vf) + real(2.0) * wave_speed(cell[C_H], cell[C_C], real(1.0), cell[C_E], p)

    @wp.func(module=module)
    def blocked_component(m: real, blocked_plus: bool, blocked_minus: bool) -> real:
        """A momentum component towards an obstructed face is removed (update)."""
        if (m > real(0.0) and blocked_plus) or (m < real(0.0) and blocked_minus):
            return real(0.0)
        return m

    @wp.func(module=module)
    def empty_cell(state: wp.array3d(dtype=real), row: int, col: int) -> bool:
        """No mass of either phase (masses are never negative)."""
        return state[F_QS, row, col] + state[F_QF, row, col] == real(0.0)

    @wp.func(module=module)
    def record_maxima(
        state: wp.array3d(dtype=real), zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real), p: Params,
        time: wp.float64, arrival_depth: real, max_depth: wp.array2d(dtype=real), max_speed: wp.array2d(dtype=real),
        arrival_time: wp.array2d(dtype=wp.float64), j: int, i: int, jj: int, ii: int,
    ):
        """The hazard maxima of padded cell (j, i) (map cell (jj, ii)): depth, 3-D speed of the
        mixture (mass-weighted mean of the phase velocities), and the first time the depth
        exceeded ``arrival_depth``. The last stage's update calls it for the cells it writes (one
        pass less per step), accumulate_maxima for a whole state."""
        record_cell_maxima(load_cell(state, zx, zy, j, i, p), p, time, arrival_depth, max_depth, max_speed,
                           arrival_time, jj, ii)

    @wp.func(module=module)
    def record_cell_maxima(
        cell: vecC, p: Params, time: wp.float64, arrival_depth: real, max_depth: wp.array2d(dtype=real),
        max_speed: wp.array2d(dtype=real), arrival_time: wp.array2d(dtype=wp.float64), jj: int, ii: int,
    ):
        """`record_maxima` of a cell whose primitives ``cell`` (`load_cell`) are at hand."""
        nus = cell[C_NU]
        ws = p.r * nus
        wf = real(1.0) - nus
        vx = (ws * cell[C_VSN] + wf * cell[C_VFN]) / (ws + wf)
        vy = (ws * cell[C_VST] + wf * cell[C_VFT]) / (ws + wf)
        store_maxima(cell[C_H], vx, vy, cell[C_ZN], cell[C_ZT], time, arrival_depth, max_depth, max_speed,
                     arrival_time, jj, ii)

    @cell_kernel
    def update(
        state_in: wp.array3d(dtype=real), prim: wp.array3d(dtype=real), static_in: wp.array2d(dtype=wp.int32),
        state_base: wp.array3d(dtype=real),
        fx: wp.array3d(dtype=real), fy: wp.array3d(dtype=real), theta: wp.array3d(dtype=real),
        zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
        zxx: wp.array2d(dtype=real), zxy: wp.array2d(dtype=real), zyy: wp.array2d(dtype=real),
        d_west: wp.array2d(dtype=real), d_east: wp.array2d(dtype=real),
        d_south: wp.array2d(dtype=real), d_north: wp.array2d(dtype=real),
        dt_arr: wp.array(dtype=wp.float64), base_weight: real, stage_weight: real, p: Params,
        state_out: wp.array3d(dtype=real), static_out: wp.array2d(dtype=wp.int32),
        speed_max: wp.array(dtype=real), last_stage: int,
        negative_count: wp.array(dtype=wp.int32), negative_mass: wp.array(dtype=wp.float64),
        max_solid_fraction: wp.array(dtype=real),
        time_arr: wp.array(dtype=wp.float64), arrival_depth: real, max_depth: wp.array2d(dtype=real),
        max_speed: wp.array2d(dtype=real), arrival_time: wp.array2d(dtype=wp.float64), with_maxima: int,
        prim_out: wp.array3d(dtype=real), row0: int, col0: int, ncols: int, slot: int,
    ):
        """One Euler sub-step U* = U_in + dt L(U_in) with the implicit and clipped terms, then
        U_out = base_weight U_base + stage_weight U* (SSP Runge-Kutta, MODEL §5.4, §5.7).

        Reductions go to element ``slot`` of their arrays (one per band of rows, as single_phase).
        ``with_maxima`` (the last stage, maxima tracked): the hazard maxima of the cells written
        (record_maxima, from the values stored; an empty cell changes none). ``prim_out``: the
        primitives of the cells written (`store_primitives`, from the values stored), which the
        next stage's stencils read."""
        jj, ii_tid = wp.tid()
        jj += row0
        for ii in range(ii_tid + col0, columns_end(ii_tid + col0, col0, ncols)):
            j = jj + G
            i = ii + G
            dt = real(dt_arr[0]) * p.inv_time_scale
            if dt == real(0.0):
                # a step after the target time was reached (CUDA graph chunks): exactly nothing
                for f in range(NFIELDS):
                    state_out[f, j, i] = state_in[f, j, i]
                static_out[j, i] = static_in[j, i]
                store_primitives(state_out, zx, zy, j, i, p, prim_out)
                if with_maxima == 1:
                    record_maxima(state_out, zx, zy, p, time_arr[0], arrival_depth, max_depth, max_speed, arrival_time,
                                  j, i, jj, ii)
                continue
            if (p.dry_depth > real(0.0) and empty_cell(state_in, j, i) and empty_cell(state_base, j, i)
                    and empty_cell(state_in, j, i - 1) and empty_cell(state_in, j, i + 1)
                    and empty_cell(state_in, j - 1, i) and empty_cell(state_in, j + 1, i)):
                # an empty cell among empty cells: all its faces are dry (zero fluxes and face
                # values), so it stays empty, at rest and static, exactly as the update below leaves it
                for f in range(NFIELDS):
                    state_out[f, j, i] = real(0.0)
                static_out[j, i] = 1
                store_primitives(state_out, zx, zy, j, i, p, prim_out)
                continue
            zx0 = zx[j, i]
            zy0 = zy[j, i]
            c0 = normal_c(zx0, zy0)
            jac0 = real(1.0) / c0
            cell = read_cell(prim, j, i)
            h0 = cell[C_H]
            nus = cell[C_NU]
            qs_in = state_in[F_QS, j, i]
            qf_in = state_in[F_QF, j, i]
            nuf = real(0.0)
            if qs_in + qf_in > real(0.0):
                nuf = qf_in / (qs_in + qf_in)
            vsx = cell[C_VSN]
            vsy = cell[C_VST]
            vfx = cell[C_VFN]
            vfy = cell[C_VFT]
            e0 = cell[C_E]
            rho = p.r * nus + nuf

            # ---- fluxes (each phase drained by its own factor)
            rhs_qs = -flux_divergence(fx, fy, K_MS, K_MS, theta, 0, jj, ii, p)
            rhs_qf = -flux_divergence(fx, fy, K_MF, K_MF, theta, 1, jj, ii, p)
            rhs_msx = -flux_divergence(fx, fy, K_SN, K_ST, theta, 0, jj, ii, p)
            rhs_msy = -flux_divergence(fx, fy, K_ST, K_SN, theta, 0, jj, ii, p)
            rhs_mfx = -flux_divergence(fx, fy, K_FN, K_FT, theta, 1, jj, ii, p)
            rhs_mfy = -flux_divergence(fx, fy, K_FT, K_FN, theta, 1, jj, ii, p)

            # ---- mixture hydrostatic pressure + gravity, cell-own metric (single_phase.update):
            # [(S_+ - S_-)/(2 c) + hbar (b_+ - b_-)] / Delta, the cell being the left side of its
            # plus face and the right side of its minus face
            half_inv_c = real(0.5) / c0
            pg_x = (fx[K_S, jj, ii + 1] - fx[K_SR, jj, ii]) * half_inv_c
            pg_x += real(0.5) * (fx[K_HL, jj, ii + 1] + fx[K_HR, jj, ii]) * (fx[K_BL, jj, ii + 1] - fx[K_BR, jj, ii])
            pg_y = (fy[K_S, jj + 1, ii] - fy[K_SR, jj, ii]) * half_inv_c
            pg_y += real(0.5) * (fy[K_HL, jj + 1, ii] + fy[K_HR, jj, ii]) * (fy[K_BL, jj + 1, ii] - fy[K_BR, jj, ii])
            pg_x = pg_x * p.inv_dx
            pg_y = pg_y * p.inv_dy
            ja11 = c0 * (real(1.0) + zy0 * zy0)
            ja12 = -c0 * zx0 * zy0
            ja22 = c0 * (real(1.0) + zx0 * zx0)
            force_x = -(ja11 * pg_x + ja12 * pg_y)
            force_y = -(ja12 * pg_x + ja22 * pg_y)
            share_s = nus
            share_f = nuf
            if qs_in + qf_in <= real(0.0):
                # an empty cell being wetted: the phases share the force as the mass arriving
                arriving = rhs_qs + rhs_qf
                if arriving > real(0.0):
                    share_s = rhs_qs / arriving
                    share_f = rhs_qf / arriving
            rhs_msx += share_s * force_x
            rhs_msy += share_s * force_y
            rhs_mfx += share_f * force_x
            rhs_mfy += share_f * force_y

            # ---- viscous stress of the fluid (a conservative flux, MODEL §4.3)
            vdx, vdy = face_difference(fx, fy, K_VN, K_VT, jj, ii, p)
            rhs_mfx += vdx + vdy
            vdx, vdy = face_difference(fx, fy, K_VT, K_VN, jj, ii, p)
            rhs_mfy += vdx + vdy

            wet = h0 > p.dry_depth
            kappa_s = real(0.0)
            kappa_f = real(0.0)
            z_normal = real(0.0)
            if wp.static(use_curvature):
                kappa_s = bounded_curvature(curvature_kappa(vsx, vsy, zxx[j, i], zxy[j, i], zyy[j, i], c0), c0, p)
                kappa_f = bounded_curvature(curvature_kappa(vfx, vfy, zxx[j, i], zxy[j, i], zyy[j, i], c0), c0, p)
            if wet:
                if wp.static(conservative_pressure):
                    # paper's pressure: + J A (h^2/2) grad c beyond the potential form (single_phase.py)
                    # grad c MC-limited (single_phase.metric_gradient, EXT-2)
                    dcx = metric_gradient(normal_c(zx[j, i - 1], zy[j, i - 1]), c0, normal_c(zx[j, i + 1], zy[j, i + 1])) * p.inv_dx
                    dcy = metric_gradient(normal_c(zx[j - 1, i], zy[j - 1, i]), c0, normal_c(zx[j + 1, i], zy[j + 1, i])) * p.inv_dy
                    coef = real(0.5) * h0 * h0
                    gcx = coef * (ja11 * dcx + ja12 * dcy)
                    gcy = coef * (ja12 * dcx + ja22 * dcy)
                    rhs_msx += nus * gcx
                    rhs_msy += nus * gcy
                    rhs_mfx += nuf * gcx
                    rhs_mfy += nuf * gcy
                if wp.static(use_curvature):
                    # centrifugal part of J h nu_a (c - kappa_a)^+ n_i, n = (-zx, -zy, 1) c (§9 f. 16)
                    cfs = jac0 * h0 * nus * kappa_s * c0
                    cff = jac0 * h0 * nuf * kappa_f * c0
                    rhs_msx += cfs * zx0
                    rhs_msy += cfs * zy0
                    rhs_mfx += cff * zx0
                    rhs_mfy += cff * zy0
                # gradient of the mixture density: buoyancy + extra buoyancy + own pressures (MODEL §4.2-4.3)
                dnx, dny = face_difference(fx, fy, K_NU, K_NU, jj, ii, p)
                gnx = real(0.5) * c0 * h0 * h0 * (ja11 * dnx + ja12 * dny)
                gny = real(0.5) * c0 * h0 * h0 * (ja12 * dnx + ja22 * dny)
                coef_s, coef_f = buoyancy_nu_term(nuf, rho, p)
                rhs_msx += coef_s * gnx
                rhs_msy += coef_s * gny
                rhs_mfx += coef_f * gnx
                rhs_mfy += coef_f * gny
                if wp.static(pore):
                    # extra pore pressure in the phase pressures: p^s -= Eu alpha nu_s h e, p^f += Eu nu_f h e
                    dex, dey = face_difference(fx, fy, K_ES, K_ES, jj, ii, p)
                    rhs_msx += p.euler * p.alpha * (ja11 * dex + ja12 * dey)
                    rhs_msy += p.euler * p.alpha * (ja12 * dex + ja22 * dey)
                    dex, dey = face_difference(fx, fy, K_EF, K_EF, jj, ii, p)
                    rhs_mfx -= p.euler * (ja11 * dex + ja12 * dey)
                    rhs_mfy -= p.euler * (ja12 * dex + ja22 * dey)

            # ---- hypoplastic tension on the solid (MODEL §4.2, §9 findings 3, 4, 9, 12)
            z11 = real(0.0)
            z22 = real(0.0)
            z12 = real(0.0)
            z33 = real(0.0)
            if wp.static(hypo):
                z11 = cell[C_ZNN]
                z22 = cell[C_ZTT]
                z12 = cell[C_ZNT]
                z33 = cell[C_Z33]
                tdx, tdy = face_difference(fx, fy, K_TN, K_TT, jj, ii, p)
                rhs_msx += tdx + tdy
                tdx, tdy = face_difference(fx, fy, K_TT, K_TN, jj, ii, p)
                rhs_msy += tdx + tdy
                sdx, sdy = face_difference(fx, fy, K_SPH, K_SPH, jj, ii, p)
                rhs_msx += ja11 * sdx + ja12 * sdy
                rhs_msy += ja12 * sdx + ja22 * sdy
                if wp.static(z_normal_fix):
                    if wet:
                        factor = tension_factor(h0, nus, c0, e0, tangential_trace(z11, z22, z12, zx0, zy0), p)
                        z_normal = z_normal_curvature(h0, nus, z11, z22, z12, zxx[j, i], zxy[j, i], zyy[j, i], factor, p)
                        # -(.) n_i with n_i = -z_i c
                        rhs_msx += z_normal * c0 * zx0
                        rhs_msy += z_normal * c0 * zy0

            # ---- explicit sub-step
            qs_star = qs_in + dt * rhs_qs
            qf_star = qf_in + dt * rhs_qf
            msx_star = state_in[F_MSX, j, i] + dt * rhs_msx
            msy_star = state_in[F_MSY, j, i] + dt * rhs_msy
            mfx_star = state_in[F_MFX, j, i] + dt * rhs_mfx
            mfy_star = state_in[F_MFY, j, i] + dt * rhs_mfy

            bracket = coulomb_bracket(c0, kappa_s, kappa_f, e0, p)
            n_eff = coulomb_normal_stress(h0, nus, bracket, z_normal * c0)

            qe_star = real(0.0)
            if wp.static(pore):
                rhs_qe = -flux_divergence(fx, fy, K_E, K_E, theta, 1, jj, ii, p)
                if wet:
                    sigma_b = p.r * n_eff
                    vsz = zx0 * vsx + zy0 * vsy
                    shear = shear_rate(wp.sqrt(vsx * vsx + vsy * vsy + vsz * vsz), h0, p)
                    hx, hy = face_difference(fx, fy, K_HNU, K_HNU, jj, ii, p)
                    loading = rhs_qs + jac0 * (vfx * hx + vfy * hy)
                    rhs_qe += nuf * (compression_source(h0, c0, loading, p) + dilatancy(h0, jac0, nus, shear, sigma_b, p))
                qe_star = state_in[F_QE, j, i] + dt * rhs_qe

            zs11 = real(0.0)
            zs22 = real(0.0)
            zs12 = real(0.0)
            zs33 = real(0.0)
            omega = real(0.0)
            if wp.static(hypo):
                rz11 = -flux_divergence(fx, fy, K_Z11, K_Z22, theta, 0, jj, ii, p)
                rz22 = -flux_divergence(fx, fy, K_Z22, K_Z11, theta, 0, jj, ii, p)
                rz12 = -flux_divergence(fx, fy, K_Z12, K_Z12, theta, 0, jj, ii, p)
                rz33 = -flux_divergence(fx, fy, K_Z33, K_Z33, theta, 0, jj, ii, p)
                if wet:
                    g1, g2, nrm, gu1, gu2 = surface_frame(zx0, zy0)
                    # d_alpha v of the 3-D tangent velocity from face averages (v_Z = zx v_X + zy v_Y)
                    dvxx, dvxy = face_difference(fx, fy, K_UN, K_UT, jj, ii, p)
                    dvyx, dvyy = face_difference(fx, fy, K_UT, K_UN, jj, ii, p)
                    dv1 = vec3(dvxx, dvyx, zx0 * dvxx + zy0 * dvyx + zxx[j, i] * vsx + zxy[j, i] * vsy)
                    dv2 = vec3(dvxy, dvyy, zx0 * dvxy + zy0 * dvyy + zxy[j, i] * vsx + zyy[j, i] * vsy)
                    strain, omega = strain_rate_and_spin(dv1, dv2, gu1, gu2, nrm)
                    tensor = stress_tensor(z11, z22, z12, z33, g1, g2, nrm)
                    s11, s22, s12, s33 = contravariant(hypoplastic_source(tensor, strain, nus, p), gu1, gu2, nrm)
                    rdx, rdy = face_difference(fx, fy, K_REL, K_REL, jj, ii, p)
                    relative = nus * (p.r - real(1.0)) / rho * (rdx + rdy)
                    w = nus * jac0 * h0
                    rz11 += w * s11 + nus * relative * z11
                    rz22 += w * s22 + nus * relative * z22
                    rz12 += w * s12 + nus * relative * z12
                    rz33 += w * s33 + nus * relative * z33
                zs11 = state_in[F_Z11, j, i] + dt * rz11
                zs22 = state_in[F_Z22, j, i] + dt * rz22
                zs12 = state_in[F_Z12, j, i] + dt * rz12
                zs33 = state_in[F_Z33, j, i] + dt * rz33

            # ---- Runge-Kutta combination of the explicit part
            # phase masses in increment form (single_phase.update: unbiased in float32 RK3)
            qs_new = qs_star
            qf_new = qf_star
            if base_weight != real(0.0):
                qs_new = state_base[F_QS, j, i] + stage_weight * (qs_star - state_base[F_QS, j, i])
                qf_new = state_base[F_QF, j, i] + stage_weight * (qf_star - state_base[F_QF, j, i])
            msx_new = base_weight * state_base[F_MSX, j, i] + stage_weight * msx_star
            msy_new = base_weight * state_base[F_MSY, j, i] + stage_weight * msy_star
            mfx_new = base_weight * state_base[F_MFX, j, i] + stage_weight * mfx_star
            mfy_new = base_weight * state_base[F_MFY, j, i] + stage_weight * mfy_star

            # ---- stiff terms on the stage output with the stage's share of the step, w dt: drag and
            # Navier friction implicitly, then Coulomb friction by clipping (MODEL §5.4, §5.5, §9 f. 14).
            # The first stage is the Euler sub-step itself; applying them after the averaging makes the
            # exchange L-stable (a stiff drag locks the phases within a step, whatever c_D dt is).
            dt_stiff = stage_weight * dt
            held = int(0)
            coefficients = vec4()
            if wet:
                coefficients = drag_coefficients(nus, nuf, h0, dt_stiff, p)
            friction = jac0 * p.tan_basal * n_eff
            msx_new, msy_new, mfx_new, mfy_new, clip = exchange_and_friction(
                msx_new, msy_new, mfx_new, mfy_new, coefficients, zx0, zy0, friction, dt_stiff)
            if clip == real(0.0) and friction > real(0.0):
                held = 1

            # ---- positivity, dry cells
            qs_new = clip_negative(qs_new, real(0.01) * p.dry_depth * jac0, slot, negative_mass, negative_count)
            qf_new = clip_negative(qf_new, real(0.01) * p.dry_depth * jac0, slot, negative_mass, negative_count)
            dry_mass = p.dry_depth * jac0
            thin_mass = p.desing_depth * jac0
            if wet:
                # a lake margin (single_phase.update, BUG-7): a face depth beyond twice the cell's own
                # depth exists only under the flat-surface exemption of a partially wet cell; both
                # phases are kept at rest along that direction (too stiff for the explicit step)
                # and a trapped cell (both faces of a direction out of reach) keeps no velocity there
                east = fx[K_HL, jj, ii + 1]
                west = fx[K_HR, jj, ii]
                north = fy[K_HL, jj + 1, ii]
                south = fy[K_HR, jj, ii]
                if wp.max(east, west) > real(2.01) * h0 or (east == real(0.0) and west == real(0.0)):
                    msx_new = real(0.0)
                    mfx_new = real(0.0)
                if wp.max(north, south) > real(2.01) * h0 or (north == real(0.0) and south == real(0.0)):
                    msy_new = real(0.0)
                    mfy_new = real(0.0)
                if wp.static(blocked_rule):
                    # a blocked face: the face a phase moves towards is out of reach (a dry neighbour
                    # whose surface stands above the cell's face level), so the motion meets an
                    # obstacle that passes no mass and, at zero face depth, no pressure either; the
                    # impact is inelastic (Colima: a 0.3 m solid cell in a one-cell gully kept
                    # 187 m/s against its blocked west face for seconds and set dt to 5 ms; BUG-10)
                    # (obstructed: not a face the cell's own reconstruction left dry, the tip of a
                    # front under a compressive limiter: the chute's MC run lost half its volume's
                    # front; docs/ACCURACY.md, fourth session)
                    blocked_e = obstructed(east, fx[K_BL, jj, ii + 1], d_east[j, i], d_west[j, i + 1], prim[P_H, j, i + 1], p.dry_depth)
                    blocked_w = obstructed(west, fx[K_BR, jj, ii], d_west[j, i], d_east[j, i - 1], prim[P_H, j, i - 1], p.dry_depth)
                    blocked_n = obstructed(north, fy[K_BL, jj + 1, ii], d_north[j, i], d_south[j + 1, i], prim[P_H, j + 1, i], p.dry_depth)
                    blocked_s = obstructed(south, fy[K_BR, jj, ii], d_south[j, i], d_north[j - 1, i], prim[P_H, j - 1, i], p.dry_depth)
                    msx_new = blocked_component(msx_new, blocked_e, blocked_w)
                    mfx_new = blocked_component(mfx_new, blocked_e, blocked_w)
                    msy_new = blocked_component(msy_new, blocked_n, blocked_s)
                    mfy_new = blocked_component(mfy_new, blocked_n, blocked_s)
            if qs_new < dry_mass:
                msx_new = real(0.0)
                msy_new = real(0.0)
            elif qs_new < thin_mass:
                # thin layer: store the desingularised momentum m = q v(q, m) (single_phase.update)
                msx_new = qs_new * desingularised_ratio(qs_new * c0, msx_new * c0, p)
                msy_new = qs_new * desingularised_ratio(qs_new * c0, msy_new * c0, p)
            if qf_new < dry_mass:
                mfx_new = real(0.0)
                mfy_new = real(0.0)
            elif qf_new < thin_mass:
                mfx_new = qf_new * desingularised_ratio(qf_new * c0, mfx_new * c0, p)
                mfy_new = qf_new * desingularised_ratio(qf_new * c0, mfy_new * c0, p)
            if qs_new + qf_new <= real(0.0):
                # an empty cell is static; a film below h_dry is not (it may still spread, as the
                # single-phase fluid's does), a friction-held solid is (§9 finding 5)
                held = 1
            is_static = int(0)
            if held == 1 and msx_new == real(0.0) and msy_new == real(0.0) and mfx_new == real(0.0) and mfy_new == real(0.0):
                is_static = 1

            if qs_new + qf_new >= dry_mass:
                # max principle for the Riemann invariant (single_phase.update; EXT-7): no phase of a
                # cell outruns the largest invariant of its stencil plus gravity's pull in dt, so a
                # film drained by its neighbours cannot run away (ghost cells left out)
                bound = prim[P_RIEMANN, j, i]
                if ii > 0:
                    bound = wp.max(bound, prim[P_RIEMANN, j, i - 1])
                if i + 1 < state_in.shape[2] - G:
                    bound = wp.max(bound, prim[P_RIEMANN, j, i + 1])
                if jj > 0:
                    bound = wp.max(bound, prim[P_RIEMANN, j - 1, i])
                if j + 1 < state_in.shape[1] - G:
                    bound = wp.max(bound, prim[P_RIEMANN, j + 1, i])
                bound = bound + dt * wp.sqrt(zx0 * zx0 + zy0 * zy0) * c0
                e_bound = real(0.0)
                if wp.static(pore):
                    e_bound = e0
                bound = wp.max(real(0.0), bound - real(2.0) * wave_speed((qs_new + qf_new) * c0, c0, real(1.0),
                                                                          e_bound, p))
                if qs_new > real(0.0):
                    msx_new, msy_new = capped_momentum(qs_new, msx_new, msy_new, zx0, zy0, bound)
                if qf_new > real(0.0):
                    mfx_new, mfy_new = capped_momentum(qf_new, mfx_new, mfy_new, zx0, zy0, bound)
            q_new = qs_new + qf_new
            if wp.static(pore):
                qe_new = base_weight * state_base[F_QE, j, i] + stage_weight * qe_star
                if wet:
                    qe_new = qe_new * pore_pressure_diffusion(pore_pressure_diffusivity(nus, p.r * n_eff, p), h0, dt_stiff)
                if wp.static(clamp_e):
                    low, high = pore_pressure_bounds(c0, bracket + p.euler_basal * p.alpha * e0, p)
                    qe_new = wp.clamp(qe_new, low * qf_new, high * qf_new)
                if qf_new < dry_mass:
                    qe_new = real(0.0)  # no fluid, no pore-pressure content (as Z without solid)
                elif qf_new < thin_mass:
                    if wp.static(thin_reset):
                        # thin layer: store the desingularised content q e(q, qe), as the momentum (BUG-9)
                        qe_new = qf_new * desingularised_ratio(qf_new * c0, qe_new * c0, p)
                state_out[F_QE, j, i] = qe_new
            if wp.static(hypo):
                zn11 = base_weight * state_base[F_Z11, j, i] + stage_weight * zs11
                zn22 = base_weight * state_base[F_Z22, j, i] + stage_weight * zs22
                zn12 = base_weight * state_base[F_Z12, j, i] + stage_weight * zs12
                zn33 = base_weight * state_base[F_Z33, j, i] + stage_weight * zs33
                if last_stage == 1 and omega != real(0.0):
                    # Jaumann spin over the whole step, as an exact rotation (objective, invariants kept)
                    g1, g2, nrm, gu1, gu2 = surface_frame(zx0, zy0)
                    rotated = jaumann_rotation(stress_tensor(zn11, zn22, zn12, zn33, g1, g2, nrm), nrm,
                                               omega * real(dt_arr[0]) * p.inv_time_scale)
                    zn11, zn22, zn12, zn33 = contravariant(rotated, gu1, gu2, nrm)
                if wp.static(admissible):
                    zn11, zn22, zn12, zn33 = admissible_stress(zn11, zn22, zn12, zn33, zx0, zy0)
                if qs_new < dry_mass:
                    # a cell without solid holds no intergranular stress: its Z content would be
                    # advanced by the source on desingularised ratios and grew without bound where
                    # the solid had left (Colima, 294 s: 1e34, then NaN in 1471 cells)
                    zn11 = real(0.0)
                    zn22 = real(0.0)
                    zn12 = real(0.0)
                    zn33 = real(0.0)
                elif qs_new < thin_mass:
                    if wp.static(thin_reset):
                        # thin layer: store the desingularised content q Z(q, qZ), as the momentum.
                        # Faces carry the desingularised Z, below the content's own ratio in a thin
                        # cell, so without this a draining cell kept its content and each drain-refill
                        # cycle multiplied its ratio (Colima: 1e12 in 1-3 mm cells, carried into the
                        # deposit as Z = -6e10, then NaN; BUG-9)
                        hs_new = qs_new * c0
                        zn11 = qs_new * desingularised_ratio(hs_new, zn11 * c0, p)
                        zn22 = qs_new * desingularised_ratio(hs_new, zn22 * c0, p)
                        zn12 = qs_new * desingularised_ratio(hs_new, zn12 * c0, p)
                        zn33 = qs_new * desingularised_ratio(hs_new, zn33 * c0, p)
                state_out[F_Z11, j, i] = zn11
                state_out[F_Z22, j, i] = zn22
                state_out[F_Z12, j, i] = zn12
                state_out[F_Z33, j, i] = zn33
            state_out[F_QS, j, i] = qs_new
            state_out[F_QF, j, i] = qf_new
            state_out[F_MSX, j, i] = msx_new
            state_out[F_MSY, j, i] = msy_new
            state_out[F_MFX, j, i] = mfx_new
            state_out[F_MFY, j, i] = mfy_new
            static_out[j, i] = is_static
            # the primitives of the values stored (the next stage's stencils read them), once for
            # the clock's speed and the maxima too: the velocities and e are the desingularised
            # ratios of the stored contents, h = q c
            new_cell = load_cell(state_out, zx, zy, j, i, p)
            store_cell_primitives(new_cell, j, i, p, prim_out)
            if last_stage == 1:
                speed = cell_speed(new_cell[C_H], new_cell[C_VSN], new_cell[C_VST], new_cell[C_VFN], new_cell[C_VFT],
                                   new_cell[C_E], zx0, zy0, p)
                wp.atomic_max(speed_max, slot, speed)
                if q_new > dry_mass:
                    wp.atomic_max(max_solid_fraction, slot, qs_new / q_new)
            if with_maxima == 1:
                record_cell_maxima(new_cell, p, time_arr[0], arrival_depth, max_depth, max_speed, arrival_time, jj, ii)

    # ================================================================ utilities

    @wp.kernel(module=module)
    def initial_speed(state: wp.array3d(dtype=real), zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
                      p: Params, speed_max: wp.array(dtype=real)):
        jj, ii = wp.tid()
        j = jj + G
        i = ii + G
        cell = load_cell(state, zx, zy, j, i, p)
        wp.atomic_max(speed_max, 0, cell_speed(cell[C_H], cell[C_VSN], cell[C_VST], cell[C_VFN], cell[C_VFT],
                                               cell[C_E], zx[j, i], zy[j, i], p))

    @cell_kernel
    def accumulate_maxima(
        state: wp.array3d(dtype=real), zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real), p: Params,
        time: wp.array(dtype=wp.float64), arrival_depth: real,
        max_depth: wp.array2d(dtype=real), max_speed: wp.array2d(dtype=real),
        arrival_time: wp.array2d(dtype=wp.float64), row0: int, col0: int, ncols: int,
    ):
        """Hazard maxima after every step: depth, 3-D speed of the mixture (mass-weighted mean of
        the phase velocities), and the first time the depth exceeded ``arrival_depth``."""
        jj, ii_tid = wp.tid()
        jj += row0
        j = jj + G
        for ii in range(ii_tid + col0, columns_end(ii_tid + col0, col0, ncols)):
            record_maxima(state, zx, zy, p, time[0], arrival_depth, max_depth, max_speed, arrival_time, j, ii + G, jj, ii)

    @wp.kernel(module=module)
    def wet_bounds(state: wp.array3d(dtype=real), bounds: wp.array(dtype=wp.int32)):
        """Row and column bounds (min row, max row, min col, max col) of cells with mass."""
        jj, ii = wp.tid()
        if state[F_QS, jj + G, ii + G] + state[F_QF, jj + G, ii + G] > real(0.0):
            wp.atomic_min(bounds, 0, jj)
            wp.atomic_max(bounds, 1, jj)
            wp.atomic_min(bounds, 2, ii)
            wp.atomic_max(bounds, 3, ii)

    @wp.func(module=module)
    def wall_sign(f: int, normal_x: int) -> real:
        """-1 for the components a wall of normal x (or y) mirrors: normal momenta and Z^12."""
        if normal_x == 1:
            if f == F_MSX or f == F_MFX:
                return real(-1.0)
        else:
            if f == F_MSY or f == F_MFY:
                return real(-1.0)
        if wp.static(hypo):
            if f == F_Z12:
                return real(-1.0)
        return real(1.0)

    @wp.func(module=module)
    def ghost_ratio(state: wp.array3d(dtype=real), zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
                    js: int, i_s: int, jg: int, ig: int, wall: int, rise: real) -> real:
        """Ghost mass over source mass: the same depth (open side) or the mirrored free surface
        c_g h_g = c_s h_s - rise (wall)."""
        cs = normal_c(zx[js, i_s], zy[js, i_s])
        cg = normal_c(zx[jg, ig], zy[jg, ig])
        if wall == 0:
            return cs / cg
        q = state[F_QS, js, i_s] + state[F_QF, js, i_s]
        if q <= real(0.0):
            return real(0.0)
        vertical = wp.max(real(0.0), q * cs * cs - rise)  # c_g h_g, with c_s h_s = q c_s^2
        return vertical / (cg * cg * q)

    @wp.kernel(module=module)
    def fill_ghosts_x(state: wp.array3d(dtype=real), static_flags: wp.array2d(dtype=wp.int32),
                      zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real), rise: wp.array2d(dtype=real),
                      nx: int, wall_west: int, wall_east: int, p: Params, prim: wp.array3d(dtype=real), row0: int):
        """West/east ghost columns: zero-gradient in the primitives ("open") or mirrored walls.

        A wall mirrors the free surface w = zc + c h, not the depth (``rise`` = ghost bed minus
        mirror-cell bed), so a lake at rest against a wall on a slope stays at rest; velocities
        are mirrored, fractions, e and Z copied; their primitives go to ``prim``."""
        j, k = wp.tid()
        j += row0  # padded rows from row0
        side = k / G
        layer = k - side * G
        wall = wall_west
        ig = G - 1 - layer
        isrc = G
        if side == 1:
            wall = wall_east
            ig = G + nx + layer
            isrc = G + nx - 1
        if wall == 1:
            if side == 0:
                isrc = G + layer
            else:
                isrc = G + nx - 1 - layer
        ratio = ghost_ratio(state, zx, zy, j, isrc, j, ig, wall, rise[j, ig])
        for f in range(NFIELDS):
            sign = real(1.0)
            if wall == 1:
                sign = wall_sign(f, 1)
            state[f, j, ig] = sign * state[f, j, isrc] * ratio
        if wall == 0:
            # open = outflow (single_phase.fill_ghosts_x): the ghost never pushes mass inwards
            for f in range(2):
                m = F_MSX
                if f == 1:
                    m = F_MFX
                if side == 0:
                    state[m, j, ig] = wp.min(state[m, j, ig], real(0.0))
                else:
                    state[m, j, ig] = wp.max(state[m, j, ig], real(0.0))
        static_flags[j, ig] = static_flags[j, isrc]
        store_primitives(state, zx, zy, j, ig, p, prim)

    @wp.kernel(module=module)
    def fill_ghosts_y(state: wp.array3d(dtype=real), static_flags: wp.array2d(dtype=wp.int32),
                      zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real), rise: wp.array2d(dtype=real),
                      ny: int, wall_south: int, wall_north: int, p: Params, prim: wp.array3d(dtype=real), k0: int):
        """South/north ghost rows (whole padded width, so corners are filled too), layers from
        ``k0`` (0..G-1 south, G..2G-1 north)."""
        k, i = wp.tid()
        k += k0
        side = k / G
        layer = k - side * G
        wall = wall_south
        jg = G - 1 - layer
        jsrc = G
        if side == 1:
            wall = wall_north
            jg = G + ny + layer
            jsrc = G + ny - 1
        if wall == 1:
            if side == 0:
                jsrc = G + layer
            else:
                jsrc = G + ny - 1 - layer
        ratio = ghost_ratio(state, zx, zy, jsrc, i, jg, i, wall, rise[jg, i])
        for f in range(NFIELDS):
            sign = real(1.0)
            if wall == 1:
                sign = wall_sign(f, 0)
            state[f, jg, i] = sign * state[f, jsrc, i] * ratio
        if wall == 0:
            for f in range(2):
                m = F_MSY
                if f == 1:
                    m = F_MFY
                if side == 0:
                    state[m, jg, i] = wp.min(state[m, jg, i], real(0.0))
                else:
                    state[m, jg, i] = wp.max(state[m, jg, i], real(0.0))
        static_flags[jg, i] = static_flags[jsrc, i]
        store_primitives(state, zx, zy, jg, i, p, prim)

    probe_hypoplastic = None
    if hypo:
        @wp.kernel(module=module)
        def probe_hypoplastic(z: wp.array2d(dtype=real), grad: wp.array2d(dtype=real),
                              slope: wp.array2d(dtype=real), nu: wp.array(dtype=real), p: Params,
                              out: wp.array2d(dtype=real)):
            """Test probe of the hypoplastic terms for given (Z^11, Z^22, Z^12, Z^33), velocity
            gradients (d_X v_X, d_X v_Y, d_Y v_X, d_Y v_Y) and bed slopes (z_X, z_Y) (flat
            curvature): out = (s^11, s^22, s^12, s^33, omega, tr T, |D|, f_s, f_D)."""
            k = wp.tid()
            g1, g2, nrm, gu1, gu2 = surface_frame(slope[k, 0], slope[k, 1])
            gx = slope[k, 0]
            gy = slope[k, 1]
            dv1 = vec3(grad[k, 0], grad[k, 1], gx * grad[k, 0] + gy * grad[k, 1])
            dv2 = vec3(grad[k, 2], grad[k, 3], gx * grad[k, 2] + gy * grad[k, 3])
            strain, omega = strain_rate_and_spin(dv1, dv2, gu1, gu2, nrm)
            tensor = stress_tensor(z[k, 0], z[k, 1], z[k, 2], z[k, 3], g1, g2, nrm)
            s11, s22, s12, s33 = contravariant(hypoplastic_source(tensor, strain, nu[k], p), gu1, gu2, nrm)
            f_s, f_d = hypoplastic_material(nu[k], wp.trace(tensor), p)
            out[k, 0] = s11
            out[k, 1] = s22
            out[k, 2] = s12
            out[k, 3] = s33
            out[k, 4] = omega
            out[k, 5] = wp.trace(tensor)
            out[k, 6] = wp.sqrt(wp.ddot(strain, strain))
            out[k, 7] = f_s
            out[k, 8] = f_d

    cell_kernel.resolve()  # the per-cell kernels' closure variables, now all defined
    return _Kernels(real=real, Params=Params, fields=fields, face_names=faces, primitive_components=NPRIM,
                    row_loop=row_loop, primitives=primitives, face_x=face_x, face_y=face_y, drain=drain, update=update,
                    initial_speed=initial_speed,
                    accumulate_maxima=accumulate_maxima, wet_bounds=wet_bounds, fill_ghosts_x=fill_ghosts_x, fill_ghosts_y=fill_ghosts_y,
                    probe_hypoplastic=probe_hypoplastic)


@dataclass(frozen=True)
class _Kernels:
    real: object
    Params: object
    fields: tuple
    face_names: tuple
    primitive_components: int
    row_loop: bool  # per-cell kernels launched with a thread per row (build_two_phase)
    primitives: object
    face_x: object
    face_y: object
    drain: object
    update: object
    initial_speed: object
    accumulate_maxima: object
    wet_bounds: object
    fill_ghosts_x: object
    fill_ghosts_y: object
    probe_hypoplastic: object


def hypoplastic_a(stiffness: float, internal_friction_deg: float) -> float:
    """a_Z = a_Z^0 sqrt(3) (3 - sin phi) / (2 sqrt(2) sin phi) (MODEL §4.5, von Wolffersdorff)."""
    s = math.sin(math.radians(internal_friction_deg))
    return stiffness * math.sqrt(3.0) * (3.0 - s) / (2.0 * math.sqrt(2.0) * s)
