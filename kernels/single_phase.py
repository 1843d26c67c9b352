"""Single-phase kernels: dry granular (Savage-Hutter + Coulomb) and fluid (shallow water) on a DEM.

MODEL.md §10, with the geometry of §3.3 (graph parameterisation xi = X, eta = Y), the central
scheme of §5 and the corrections of §9 (findings 1, 5, 6, 14, 15, 16).

State per cell (conservative, per unit d xi d eta): ``q = J h`` (h normal depth),
``mx = J h v_X`` and ``my = J h v_Y`` (horizontal components of the bed-tangent velocity).
All arrays are padded by ``GHOST`` cells on every side and indexed ``[j, i]`` (row = Y).

Discretisation in one sentence per term (derivations in docs/NUMERICS.md):

* The free-surface-like variable ``w = zc + c h`` is reconstructed (the bed is the bilinear
  interpolant of the DEM nodes: corner beds are means of four nodes, a face bed is the mean of
  its two corners and ``zc`` the mean of the four corners, so the two face beds of a direction
  average to ``zc``), so a state with ``w`` constant gives identical states on both sides of
  every face: no numerical diffusion at rest (Kurganov & Petrova 2007, MODEL §9 finding 6 (ii)).
* Mass and advective momentum fluxes use each side's own geometry and are single-valued, so mass
  is conserved to round-off.  The mass diffusion acts on jumps of ``w`` (KP 2007).
* Pressure and gravity are discretised per cell with the cell's own metric
  ``J A`` and ``c``:  ``-J A_{alpha i} [ (P_+ - P_-) + g hbar (z_+ - z_-) ] / Delta_alpha``, with
  face pressures ``P = K g (c h)^2 / (2 c_j)`` from both sides of the face.  For ``w`` constant
  and ``K = 1`` the bracket vanishes identically on any terrain (the exact well-balanced state of
  the energy-consistent "potential" form, MODEL §9 finding 6 (iv)).  The paper's conservative
  pressure differs from it by ``+K g J A (h^2/2) grad c``, added as a source when
  ``pressure_form == "conservative"`` (then exact at rest wherever c is constant, e.g. planes;
  grad c MC-limited, so a jump of the metric is not handed to the flat cell beside it, EXT-2).
* At a face the inner side cannot reach (``w`` below the face bed) the depth is zero and the
  gravity source uses the water level instead of the bed there, so shorelines stay at rest.
* A cell at or below the dry depth is dry throughout: no velocity, no sources, no face depths
  of its own; next to it a wet cell's face state is clipped to what lies above the dry cell's
  surface (bed plus film), so a shoreline cell holding a film is as much at rest as an empty one.
* Every expression is grouped so that x -> -x and x <-> y map its floating-point evaluation onto
  itself (pairs in a fixed order, ties broken symmetrically): the switches (flatness, dry depth,
  draining, clips, bounds) then decide identically in a mirrored or transposed run.
* Coulomb friction is applied by clipping the Euler sub-step momentum (MODEL §5.5, §9 finding 14);
  a face between two cells that friction holds (or that are dry) gets no numerical diffusion
  (static-face rule, §9 finding 5); the edge of a held layer next to a dry cell feels the
  dry-bed pressure where that push alone exceeds the Coulomb limit (EXT-1, docs/EXTREMES.md); a
  face between a moving and a held wet cell, or one whose reconstructed surface step opposes that
  of the cell averages, passes donor-cell advection only (EXT-3, docs/EXTREMES.md); the latter
  also in the fluid model across a jump of the metric (c ratio > 3) where a side reconstructed
  its thickness (EXT-2).
* Velocities are desingularised with a fixed depth, not a power of the grid spacing (§9 finding 1),
  except in a wet layer thinner than that depth, which keeps v = m / q, bounded by the
  Riemann-invariant max principle of the update (EXT-6, docs/EXTREMES.md).
"""


import math
from dataclasses import dataclass

import warp as wp

from .limiters import (cuda_options, make_capped_momentum, make_cell_kernel, make_columns_end, make_limiter,
                       make_metric_gradient, make_negative_clip, make_obstructed, make_store_maxima, new_module)

GHOST = 2
FACE_COMPONENTS = 9
# kinds of face under the static-face rule (granular; FACE_UPHILL also fluid; face_from_stencil, face_flux)
FACE_HELD = wp.constant(1)  # two held (or dry) cells
FACE_AGAINST_HELD = wp.constant(2)  # a moving wet cell against a held wet one
FACE_UPHILL = wp.constant(3)  # a face whose surface step opposes that of the cell averages


@dataclass(frozen=True)
class SinglePhaseOptions:
    """Everything that changes the generated code. One compiled module per distinct value."""

    precision: str = "float32"  # "float32" | "float64"
    model: str = "granular"  # "granular" | "fluid"
    limiter: str = "minmod"
    theta: float = 1.5
    flux: str = "kt"  # "kt" | "central_upwind"
    curvature: bool = True
    pressure_form: str = "conservative"  # "conservative" | "potential"
    earth_pressure: str = "hydrostatic"  # "hydrostatic" | "savage_hutter"
    fluid_friction: str = "none"  # "none" | "manning" | "navier"
    static_face_rule: bool = True
    # members stacked along the rows, each with its own Params, dt and time (warpflow/batched.py):
    # kernels take a `Batch` and a 3-D launch (member, row, column); False builds the one-grid code
    batched: bool = False


_CACHE: dict[tuple[SinglePhaseOptions, bool, bool, str], object] = {}


def build_single_phase(options: SinglePhaseOptions, row_loop: bool = False, fast_math: bool = False):
    """Return (and cache per process) the kernels specialised for ``options``.

    ``row_loop`` (CPU): the per-cell kernels (primitives, faces, drain, update) are launched
    with one thread per row (of each member, batched), which loops over the ``ncols`` columns;
    otherwise (CUDA) one thread per cell. On the CPU a thread is a call of the kernel function
    that copies its array arguments and divides the thread index into row and column: per cell,
    that cost more than a wet cell's arithmetic (a granular step at 256^2: 27.7 ms a thread per
    cell, 16.0 ms a thread per row). The results are the same. ``fast_math``: the CUDA code
    compiles with fast math (limiters.CUDA_FAST_MATH)."""
    row_loop = bool(row_loop)
    key = (options, row_loop, bool(fast_math), cuda_options())
    if key not in _CACHE:
        _CACHE[key] = _build(options, row_loop, bool(fast_math))
    return _CACHE[key]


def _build(opt: SinglePhaseOptions, row_loop: bool, fast_math: bool):
    real = wp.float64 if opt.precision == "float64" else wp.float32
    granular = opt.model == "granular"
    use_curvature = opt.curvature
    conservative_pressure = opt.pressure_form == "conservative"
    savage_hutter = opt.earth_pressure == "savage_hutter"
    central_upwind = opt.flux == "central_upwind"
    manning = opt.fluid_friction == "manning" and not granular
    navier = opt.fluid_friction == "navier" and not granular
    static_rule = opt.static_face_rule and granular
    # faces with a spurious surface step pass donor-cell advection only (FACE_UPHILL): granular
    # under the static-face rule at every such face, fluid across a metric jump (EXT-2)
    uphill_rule = static_rule or not granular
    G = GHOST
    module = new_module("warpflow_single_phase_", (opt, row_loop), fast_math)  # one compile per specialisation
    limited = make_limiter(real, opt.limiter, opt.theta, module=module)
    metric_gradient = make_metric_gradient(real, module=module)  # conservative pressure's grad c (EXT-2)
    obstructed = make_obstructed(real, module=module)  # blocked faces of the update (BUG-10)
    clip_negative = make_negative_clip(real, module=module)  # the update's negative masses, counted
    capped_momentum = make_capped_momentum(real, module=module)  # the Riemann-invariant bound
    store_maxima = make_store_maxima(real, module=module)  # the hazard maxima of a cell
    columns_end = make_columns_end(row_loop, module=module)  # per-cell threads' columns (row_loop)
    cell_kernel = make_cell_kernel(row_loop, module=module)  # their kernels: a row or a cell per thread
    vec4 = wp.types.vector(length=4, dtype=real)

    class Params:
        inv_dx: real
        inv_dy: real
        gravity: real
        earth_pressure: real  # K for hydrostatic / fluid (1)
        k_active: real
        k_passive: real
        k_speed: real  # the largest K, used in the wave-speed bound
        tan_basal: real  # tan(delta_b)
        dry_depth: real  # below this depth a cell is dry: no velocity, no sources
        desing_depth: real  # velocities are desingularised below this depth (MODEL §9 finding 1)
        desing_depth4: real  # (desingularisation depth)^4
        manning_g_n2: real  # g n_M^2
        navier_k: real
        curvature_cap: real  # concave curvature bounded at -cap c (0 = none)
        open_sides: wp.types.vector(length=4, dtype=wp.int32)  # west, east, south, north: 1 = open

    Params = wp.struct(Params, module=module)
    batched = opt.batched

    class Batch:
        """What a batched launch needs beyond a member's Params: members are stacked along the
        rows, each ``rows`` padded rows (its own ghosts) and ``slots`` reduction slots long."""
        members: wp.array(dtype=Params)
        dt: wp.array(dtype=wp.float64)  # each member's step; 0 = at its target (cells are copied)
        regions: wp.array(dtype=wp.int32)  # each member's cells to compute: rows r0, r1, columns c0, c1
        rows: int
        slots: int

    Batch = wp.struct(Batch, module=module) if batched else None
    ParamsArg = Batch if batched else Params  # the type of the kernels' ``params`` argument

    if batched:
        @wp.func(module=module)
        def in_member_region(b: Batch, member: int, row: int, col: int, extra_row: int, extra_col: int) -> bool:
            """Row and column (within the member; faces: ``extra`` more) inside the member's own
            region: its active region, or none once it has reached its target."""
            k = 4 * member
            return (row >= b.regions[k] and row < b.regions[k + 1] + extra_row
                    and col >= b.regions[k + 2] and col < b.regions[k + 3] + extra_col)

    # ---------------------------------------------------------------- point functions

    @wp.func(module=module)
    def normal_c(zx: real, zy: real) -> real:
        """c = n_Z = 1/J (MODEL §3.3)."""
        return real(1.0) / wp.sqrt(real(1.0) + (zx * zx + zy * zy))

    @wp.func(module=module)
    def normal_c_inv(zx: real, zy: real) -> real:
        """J = 1/c = sqrt(1 + zx^2 + zy^2)."""
        return wp.sqrt(real(1.0) + (zx * zx + zy * zy))

    @wp.func(module=module)
    def desingularised_velocity(h: real, hv: real, p: Params) -> real:
        """v = sqrt(2) h (hv) / sqrt(h^4 + max(h^4, eps^4)), eps a fixed depth (MODEL §5.4, §9 finding 1),
        except in a wet layer below eps (dry depth < h < eps), which keeps v = hv / h (EXT-6).

        There every stored momentum comes from ``update``, whose Riemann-invariant max principle
        already bounds |m| / q, and the stored m = q v is then loaded back unchanged: the thin-layer
        reset is idempotent. With the factor f = v_des / v < 1 the reset m := q v_des followed by
        this load damped such a layer by f every stage (a friction (1 - f) / dt that grows without
        bound as dt -> 0), freezing the rear of a draining film at eps / 2; storing the inverse of
        the factor instead keeps the same velocities but a raw m / q of v / f (930-1545 m/s on the
        film of EXT-6). Below the dry depth (m = 0 after every update) the formula still applies.
        h >= eps keeps the formula, which equals hv / h there (bitwise as before)."""
        h4 = h * h * h * h
        if h > p.dry_depth and h < p.desing_depth:
            return hv / h
        return real(1.4142135623730951) * h * hv / wp.sqrt(h4 + wp.max(h4, p.desing_depth4))

    @wp.func(module=module)
    def earth_pressure_coefficient(divergence: real, p: Params) -> real:
        """Savage-Hutter K: active where the flow spreads (div v > 0), passive where it converges."""
        if wp.static(savage_hutter):
            if divergence > real(0.0):
                return p.k_active
            return p.k_passive
        return p.earth_pressure

    @wp.func(module=module)
    def curvature_kappa(vx: real, vy: real, zxx: real, zxy: real, zyy: real, c: real) -> real:
        """kappa(v) = -c (z_XX v_X^2 + 2 z_XY v_X v_Y + z_YY v_Y^2) (MODEL §3.3, A5)."""
        # grouped so that x <-> y and x -> -x give bitwise the same value
        return -c * ((zxx * vx * vx + zyy * vy * vy) + real(2.0) * zxy * (vx * vy))

    @wp.func(module=module)
    def reconstruct(
        h_m: real, h_0: real, h_p: real,
        c_m: real, c_0: real, c_p: real,
        dplus_m: real, dminus_0: real, dplus_0: real, dminus_p: real,
        vn_m: real, vn_0: real, vn_p: real,
        vt_m: real, vt_0: real, vt_p: real, p: Params,
    ):
        """Face states of the centre cell on its minus and plus faces along one direction.

        Reconstructs w = zc + c h relative to the centre cell's bed zc_0 (the bed offsets d are
        face bed minus cell bed, so zc_p - zc_0 = dplus_0 - dminus_p), and the velocity
        components.  Returns (h_minus, h_plus, bed_minus, bed_plus, vn_minus, vn_plus,
        vt_minus, vt_plus, thin): depths with the centre cell's c, the bed offsets the gravity
        source uses (the water level where the face is out of reach), and 1 where the layer's
        thickness c h was reconstructed instead of w (a layer thinner than the bed's rise).
        """
        w0 = c_0 * h_0
        wm = (dminus_0 - dplus_m) + c_m * h_m
        wp_ = (dplus_0 - dminus_p) + c_p * h_p
        slope = limited(w0 - wm, wp_ - w0)
        w_minus = w0 - real(0.5) * slope
        w_plus = w0 + real(0.5) * slope
        # a flat surface (a lake, at rest or not) keeps its reconstruction; anything else gets
        # the positivity correction. The tolerance is relative to the terms whose cancellation
        # makes an exact lake flat (bed offsets, surface height), i.e. it absorbs their round-off
        # (summed in mirror-symmetric pairs, so a mirrored DEM makes the same decision)
        scale = (wp.abs(dminus_0) + wp.abs(dplus_0)) + (wp.abs(dplus_m) + wp.abs(dminus_p)) + wp.abs(w0)
        flat = wp.abs(slope) <= real(1.0e-5) * (scale + p.desing_depth)
        # a layer thinner than the bed's rise across the cell reconstructs its thickness c h
        # instead of w: from w, its face depths would be the difference of two limited slopes
        # (surface and bed) metres apart, i.e. set by the DEM's curvature rather than by h, and a
        # thin layer on a steep groove could put its mass on the uphill face and keep it there
        # while its velocity grows (Colima: 0.1 m cells at 100-500 m/s).  Thickness slopes keep
        # both face depths in [0, 2h] by themselves (the limiters' bound), so no correction
        relief = wp.abs(dplus_0 - dminus_0)
        thin = (not flat) and w0 < relief
        thin_flag = int(0)
        if thin:
            thin_flag = 1
            thick = limited(w0 - c_m * h_m, c_p * h_p - w0)
            w_minus = dminus_0 + (w0 - real(0.5) * thick)
            w_plus = dplus_0 + (w0 + real(0.5) * thick)
        elif not flat:
            # KP 2007 positivity correction: keep the mean (the bed offsets of the two faces sum
            # to zero, corner-based bed) and move the surface to the bed where it dips below it,
            # so both face depths lie in [0, 2h].  A lake keeps its flat surface and is exact at
            # the shoreline, where the dry-neighbour clip applies instead.
            if w_minus < dminus_0:
                w_minus = dminus_0
                w_plus = real(2.0) * w0 - dminus_0
            elif w_plus < dplus_0:
                w_plus = dplus_0
                w_minus = real(2.0) * w0 - dplus_0
        h_minus = (w_minus - dminus_0) / c_0
        h_plus = (w_plus - dplus_0) / c_0
        bed_minus = dminus_0
        bed_plus = dplus_0
        if h_0 <= p.dry_depth:
            # a dry cell (a film at most) has no face depths of its own, as its neighbours'
            # dry_neighbour_clip assumes: a film at a lake's shoreline must not extend the lake
            # surface to its faces while the lake side sees it as dry (BUG-6)
            h_minus = real(0.0)
            h_plus = real(0.0)
        if h_minus <= real(0.0):
            h_minus = real(0.0)
            bed_minus = wp.min(w_minus, dminus_0)
        if h_plus <= real(0.0):
            h_plus = real(0.0)
            bed_plus = wp.min(w_plus, dplus_0)
        svn = limited(vn_0 - vn_m, vn_p - vn_0)
        svt = limited(vt_0 - vt_m, vt_p - vt_0)
        vn_minus = vn_0 - real(0.5) * svn
        vn_plus = vn_0 + real(0.5) * svn
        vt_minus = vt_0 - real(0.5) * svt
        vt_plus = vt_0 + real(0.5) * svt
        if h_minus == real(0.0):
            vn_minus = real(0.0)
            vt_minus = real(0.0)
        if h_plus == real(0.0):
            vn_plus = real(0.0)
            vt_plus = real(0.0)
        return h_minus, h_plus, bed_minus, bed_plus, vn_minus, vn_plus, vt_minus, vt_plus, thin_flag

    @wp.func(module=module)
    def dry_neighbour_clip(h_face: real, bed_face: real, c_own: real, d_own: real, d_other: real,
                           h_other: real, c_other: real, p: Params):
        """Depth and effective bed offset of a face state next to a dry cell.

        ``d_own``/``d_other`` are the face bed minus each cell's bed, so the dry neighbour's bed
        lies ``d_own - d_other`` above the own cell bed, i.e. ``-d_other`` above the face bed.
        A dry cell may hold a film (depth up to the dry depth, no velocity, no face depths of
        its own): the obstacle is its surface, so a lake whose shoreline cell holds a film is
        as exactly at rest as one whose shoreline cell is empty.
        """
        if h_other > p.dry_depth:
            return h_face, bed_face
        rise = wp.max(real(0.0), c_other * h_other - d_other)  # dry cell surface above the face bed
        level = c_own * h_face  # water surface above the face bed
        if level > rise:
            return (level - rise) / c_own, bed_face + rise
        return real(0.0), bed_face + level

    @wp.func(module=module)
    def face_flux(
        hL: real, vnL: real, vtL: real, cL: real, jL: real, annL: real,
        hR: real, vnR: real, vtR: real, cR: real, jR: real, annR: real,
        face_kind: int, p: Params,
    ):
        """Numerical flux through one face, normal direction n, tangential t (x written once).

        Returns (mass, normal momentum, tangential momentum, pressure moment S) where the
        pressure each neighbour applies is K g S / (2 c_cell), S a weighted mean of (c h)^2.
        KT: H = (F_L + F_R)/2 - a/2 (U_R - U_L); central-upwind (Kurganov-Noelle-Petrova 2001):
        H = (a+ F_L - a- F_R)/(a+ - a-) + a+ a-/(a+ - a-) (U_R - U_L).  The mass jump is taken
        in w (times J_f^2 = J_f / c_f) so that a lake at rest has no numerical diffusion.
        ``face_kind`` (set by face_from_stencil; granular static-face rule, FACE_UPHILL also
        fluid): 0 the plain flux, FACE_HELD no diffusion, FACE_AGAINST_HELD and FACE_UPHILL the
        donor-cell (upwind) advective flux without diffusion.
        """
        qL = jL * hL
        qR = jR * hR
        xL = (cL * hL) * (cL * hL)
        xR = (cR * hR) * (cR * hR)
        jf = real(0.5) * (jL + jR)
        dw = (cR * hR - cL * hL) * jf * jf
        fL0 = qL * vnL
        fR0 = qR * vnR
        fL1 = fL0 * vnL
        fR1 = fR0 * vnR
        fL2 = fL0 * vtL
        fR2 = fR0 * vtR
        if wp.static(uphill_rule):
            if face_kind == FACE_AGAINST_HELD or face_kind == FACE_UPHILL:
                # advection only, from the side(s) whose flow enters the face (donor cell): no
                # diffusion at either side's wave speed. Against a held cell that diffusion moved
                # mass out of a body at rest and cancelled the moving cell's advection into it; at
                # a spurious surface step (FACE_UPHILL) it pumped mass back up the step (EXT-3)
                u0 = wp.max(fL0, real(0.0)) + wp.min(fR0, real(0.0))
                u1 = real(0.0)
                u2 = real(0.0)
                if fL0 > real(0.0):
                    u1 = u1 + fL1
                    u2 = u2 + fL2
                if fR0 < real(0.0):
                    u1 = u1 + fR1
                    u2 = u2 + fR2
                return u0, u1, u2, real(0.5) * (xL + xR)
        # the sides' gravity-wave speeds, only where a flux uses them (square roots on the
        # longest chain of the face: not for donor-cell faces, nor between two held cells)
        if wp.static(central_upwind):
            sL = wp.sqrt(p.k_speed * p.gravity * annL * cL * hL)
            sR = wp.sqrt(p.k_speed * p.gravity * annR * cR * hR)
            ap = wp.max(wp.max(vnL + sL, vnR + sR), real(0.0))
            am = wp.min(wp.min(vnL - sL, vnR - sR), real(0.0))
            if wp.static(static_rule):
                if face_kind == FACE_HELD:
                    ap = real(0.0)
                    am = real(0.0)
            span = ap - am
            if span <= real(1.0e-12):
                return (real(0.5) * (fL0 + fR0), real(0.5) * (fL1 + fR1), real(0.5) * (fL2 + fR2),
                        real(0.5) * (xL + xR))
            wl = ap / span
            wr = -am / span
            d = ap * am / span
            return (wl * fL0 + wr * fR0 + d * dw,
                    wl * fL1 + wr * fR1 + d * (qR * vnR - qL * vnL),
                    wl * fL2 + wr * fR2 + d * (qR * vtR - qL * vtL),
                    wl * xL + wr * xR)
        a = real(0.0)
        if face_kind != FACE_HELD or not wp.static(static_rule):
            a = wp.max(wp.abs(vnL) + wp.sqrt(p.k_speed * p.gravity * annL * cL * hL),
                       wp.abs(vnR) + wp.sqrt(p.k_speed * p.gravity * annR * cR * hR))
        half_a = real(0.5) * a
        return (real(0.5) * (fL0 + fR0) - half_a * dw,
                real(0.5) * (fL1 + fR1) - half_a * (qR * vnR - qL * vnL),
                real(0.5) * (fL2 + fR2) - half_a * (qR * vtR - qL * vtL),
                real(0.5) * (xL + xR))

    @wp.func(module=module)
    def cell_speed(h: real, vx: real, vy: real, zx: real, zy: real, p: Params) -> real:
        """max(a_xi / dx, a_eta / dy) with a = |v| + sqrt(K g A_nn c h) (MODEL §5.3)."""
        c = normal_c(zx, zy)
        return cell_speed_of(h, vx, vy, zx, zy, c, wp.sqrt(zx * zx + zy * zy) * c, p)

    @wp.func(module=module)
    def cell_speed_of(h: real, vx: real, vy: real, zx: real, zy: real, c: real, sine: real, p: Params) -> real:
        """`cell_speed` with the cell's c = normal_c(zx, zy) and sine = |grad z| c known (the
        update has both: two square roots and a division fewer at the end of its chain)."""
        a11 = c * c * (real(1.0) + zy * zy)
        a22 = c * c * (real(1.0) + zx * zx)
        ax = wp.abs(vx) + wp.sqrt(p.k_speed * p.gravity * a11 * c * h)
        ay = wp.abs(vy) + wp.sqrt(p.k_speed * p.gravity * a22 * c * h)
        rate = wp.max(ax * p.inv_dx, ay * p.inv_dy)
        if h > p.dry_depth:
            # the source's own scale (EXT-6): a film at rest has almost no wave speed, but gravity
            # g sin(theta) moves it a cell in sqrt(2 dx / (g sin theta)); dt <= CFL sqrt(dx / (g sin))
            rate = wp.max(rate, wp.sqrt(p.gravity * sine * wp.max(p.inv_dx, p.inv_dy)))
        return rate

    # ---------------------------------------------------------------- one direction

    @wp.func(module=module)
    def face_from_stencil(
        h: vec4, c: vec4, jac: vec4, ann: vec4, dminus: vec4, dplus: vec4, vn: vec4, vt: vec4,
        static_left: int, static_right: int, inv_delta: real, p: Params,
    ):
        """Everything about the face between stencil cells 1 (left) and 2 (right) of 0..3
        (``inv_delta``: 1 / the cell spacing along the normal).

        Returns (mass flux, normal-momentum flux, tangential-momentum flux, pressure moment S
        for the left cell, left inner depth, left effective bed, right inner depth, right
        effective bed, pressure moment S for the right cell); the depths and beds are the ones
        each cell's own pressure-gravity term uses.
        """
        hm1, hp1, bm1, bp1, vnm1, vnp1, vtm1, vtp1, thin_left = reconstruct(
            h[0], h[1], h[2], c[0], c[1], c[2], dplus[0], dminus[1], dplus[1], dminus[2],
            vn[0], vn[1], vn[2], vt[0], vt[1], vt[2], p)
        hm2, hp2, bm2, bp2, vnm2, vnp2, vtm2, vtp2, thin_right = reconstruct(
            h[1], h[2], h[3], c[1], c[2], c[3], dplus[1], dminus[2], dplus[2], dminus[3],
            vn[1], vn[2], vn[3], vt[1], vt[2], vt[3], p)
        # hydrostatic clipping against a dry neighbour (Audusse et al. 2004 in KP form): water may
        # cross a face into a dry cell only above that cell's bed; the gravity term then sees the
        # effective bed, so a lake whose shoreline lies between a wet and a dry cell stays at rest
        hL, bL = dry_neighbour_clip(hp1, bp1, c[1], dplus[1], dminus[2], h[2], c[2], p)
        hR, bR = dry_neighbour_clip(hm2, bm2, c[2], dminus[2], dplus[1], h[1], c[1], p)
        if hL == real(0.0):
            vnp1 = real(0.0)
            vtp1 = real(0.0)
        if hR == real(0.0):
            vnm2 = real(0.0)
            vtm2 = real(0.0)
        both_static = static_left * static_right
        face_kind = int(0)
        if wp.static(uphill_rule):
            # the jump of w = z + c h between the cell centres (zc_R - zc_L = dplus_L - dminus_R)
            # against the jump at the face: where they disagree the two reconstructions meeting
            # there (a thin rim on a wall, reconstructed in c h, below a thicker cell whose face
            # surface stands above the rim's) make a surface step the cell averages do not have.
            # Its Riemann problem is spurious: its mass diffusion pumped mass back up the wall as
            # fast as the rim's advection brought it down (a rim that moves forever without
            # moving mass, EXT-3; the column on a one-cell cliff, EXT-2), and its pressure pushed
            # the thin side with the thick side's load. Such a face (FACE_UPHILL) passes advection
            # only (donor cell), each side feeling its own pressure
            cell_jump = (dplus[1] - dminus[2]) + (c[2] * h[2] - c[1] * h[1])
            spurious = (c[2] * hR - c[1] * hL) * cell_jump < real(0.0)
            if wp.static(static_rule):
                if both_static == 1:
                    face_kind = FACE_HELD
                elif spurious and thin_left + thin_right > 0:
                    # only where a side reconstructed its thickness (the thin rim of the comment
                    # above): a compressive limiter (MC, generalized minmod) reverses the face step
                    # of smooth profiles by itself, and donor-cell faces there cost the Mangeney
                    # dam break 29x its L1 error with MC (docs/ACCURACY.md, fourth session)
                    # also where one side is held: the mean there pushed a held heap at the foot
                    # of a cliff towards the film on the cliff cell, whose surface stands above
                    # the heap's (uphill), and the heap fed the film it drained (EXT-2)
                    face_kind = FACE_UPHILL
                elif static_left != static_right and h[1] > p.dry_depth and h[2] > p.dry_depth:
                    # a moving cell against a friction-held one (EXT-3): the held cell is a body
                    # at rest, not a wave-carrying state, until its own yield test in `update`
                    # lets it go. It sends nothing and receives what the moving side advects into
                    # it; the moving side meets it as a wall (its own pressure), the held side
                    # feels the mean
                    face_kind = FACE_AGAINST_HELD
            else:
                # fluid: only across a jump of the metric (one side's c more than 3 times the
                # other's: a grid-scale cliff, 0 against 71 deg or 30 against 73 deg) where a side
                # reconstructed its thickness (a layer thinner than its bed's rise), the origin of
                # such a step. At the foot of a one-cell cliff the KT diffusion of the face between
                # the cliff's film and the pool below pumped the pool back up the cliff and the mean
                # pressure pushed the film with the pool's load: a 4-12 m vertical column stood on
                # the 84 deg face (EXT-2). Smooth beds (planes, the pit, the order study) never
                # meet the test; without the metric jump it fired at the smooth crests of flows on
                # steep planes, where the thickness is reconstructed everywhere
                jump_c = wp.abs(c[2] - c[1]) > real(0.5) * (c[2] + c[1])
                if spurious and jump_c and thin_left + thin_right > 0:
                    face_kind = FACE_UPHILL
        f0, f1, f2, moment = face_flux(hL, vnp1, vtp1, c[1], jac[1], ann[1],
                                       hR, vnm2, vtm2, c[2], jac[2], ann[2], face_kind, p)
        moment_left = moment
        moment_right = moment
        if wp.static(static_rule):
            if both_static == 1:
                # between two held cells each feels its own hydrostatic pressure only: the mean
                # of both sides would push a thin rim cell with half its thick neighbour's load
                # (an O(dx) artefact of the central average) beyond what friction holds
                own_left = (c[1] * hL) * (c[1] * hL)
                own_right = (c[2] * hR) * (c[2] * hR)
                moment_left = own_left
                moment_right = own_right
                # the edge of a held layer next to a dry cell (EXT-1): the dry-bed pressure there
                # (the central mean, half the rim's own load) leaves the rim a push of
                # K g (c h_f)^2 / (4 Delta) per unit area. Where that push alone exceeds the
                # Coulomb limit tan(delta) g h of the rim, the edge is steeper than any sub-grid
                # ramp friction could hold (a tall face, not a thin layer's grid-scale margin):
                # the rim feels it and friction in `update` decides. The face still gets no
                # diffusion, so nothing moves unless the rim's momentum does. (Added to the gravity
                # of a rim on a bed just below delta, any push tips a held thin layer: two rim
                # cells of the Frank Slide layer at 34.75 and 34.87 deg, then the whole layer)
                k_rim = earth_pressure_coefficient(real(1.0), p)
                limit = real(4.0) * p.tan_basal
                if h[1] > p.dry_depth and h[2] <= p.dry_depth:
                    if k_rim * own_left * inv_delta > limit * h[1]:
                        moment_left = moment
                if h[2] > p.dry_depth and h[1] <= p.dry_depth:
                    if k_rim * own_right * inv_delta > limit * h[2]:
                        moment_right = moment
            if face_kind == FACE_AGAINST_HELD:
                if static_left == 0:
                    moment_left = (c[1] * hL) * (c[1] * hL)
                if static_right == 0:
                    moment_right = (c[2] * hR) * (c[2] * hR)
        if wp.static(uphill_rule):
            if face_kind == FACE_UPHILL:
                moment_left = (c[1] * hL) * (c[1] * hL)
                moment_right = (c[2] * hR) * (c[2] * hR)
        return f0, f1, f2, moment_left, hL, bL, hR, bR, moment_right

    @wp.func(module=module)
    def riemann_speed(h: real, vx: real, vy: real, zx: real, zy: real, c: real, p: Params) -> real:
        """|v| + 2 sqrt(K g c h): the largest speed a dry-bed rarefaction from this cell can
        reach (the Riemann invariant of the local shallow-water system)."""
        vz = zx * vx + zy * vy
        return wp.sqrt(vx * vx + vy * vy + vz * vz) + real(2.0) * wp.sqrt(p.k_speed * p.gravity * c * h)

    # ---------------------------------------------------------------- kernels
    # One stage = primitives (velocities, Riemann invariants), face_x, face_y (fluxes, each face
    # once), drain (positivity), update (cells).
    # Face arrays are (FACE_COMPONENTS, rows, columns) holding, in order: the flux of mass, of
    # normal and of tangential momentum, the pressure moment S the left cell feels, the left
    # cell's inner depth and effective bed, the right cell's, and the moment S the right cell
    # feels (the two moments differ only between two friction-held cells).

    @wp.func(module=module)
    def outflow_only(f0: real, f1: real, f2: real, k: int, n: int, open_minus: int, open_plus: int):
        """Face ``k`` of ``n`` cells along the normal: if it is an open boundary face (k = 0 with
        the minus side open, k = n with the plus side open) it passes no mass inwards. The
        zero-gradient ghost would otherwise feed the central average half the boundary cell's
        own flux whenever that cell moves into the domain (EXT-5, docs/EXTREMES.md); the
        advective momentum goes with the mass."""
        inflow = real(0.0)
        if k == 0 and open_minus == 1:
            inflow = real(1.0)
        if k == n and open_plus == 1:
            inflow = real(-1.0)
        if f0 * inflow > real(0.0):
            return real(0.0), real(0.0), real(0.0)
        return f0, f1, f2

    @wp.func(module=module)
    def dry_face(q_left: real, jac_left: real, q_right: real, jac_right: real, p: Params) -> bool:
        """Both cells of a face dry (the reconstruction's test): no face depths on either side,
        so every flux and moment of the face is exactly zero (most faces of a box around a
        flow that has not spread over all of it)."""
        return q_left / jac_left <= p.dry_depth and q_right / jac_right <= p.dry_depth

    @wp.func(module=module)
    def write_dry_face(faces: wp.array3d(dtype=real), j: int, i: int):
        """The face arrays of a dry face: zero fluxes, moments and inner depths (the effective
        beds only ever multiply those depths)."""
        for k in range(FACE_COMPONENTS):
            faces[k, j, i] = real(0.0)

    @wp.kernel(module=module)
    def cell_metrics(
        zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
        cc: wp.array2d(dtype=real), jc: wp.array2d(dtype=real),
        ann_x: wp.array2d(dtype=real), ann_y: wp.array2d(dtype=real),
    ):
        """The metric of every padded cell, once per run: c = 1/J, J, and A_nn = c^2 (1 + z_t^2)
        along x and y (what the face kernels used to recompute for each stencil load)."""
        j, i = wp.tid()
        gx = zx[j, i]
        gy = zy[j, i]
        ck = normal_c(gx, gy)
        cc[j, i] = ck
        jc[j, i] = real(1.0) / ck
        ann_x[j, i] = ck * ck * (real(1.0) + gy * gy)
        ann_y[j, i] = ck * ck * (real(1.0) + gx * gx)

    @cell_kernel
    def primitives(
        q: wp.array2d(dtype=real), mx: wp.array2d(dtype=real), my: wp.array2d(dtype=real),
        zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
        cc: wp.array2d(dtype=real), jc: wp.array2d(dtype=real), params: ParamsArg,
        vx: wp.array2d(dtype=real), vy: wp.array2d(dtype=real), rs: wp.array2d(dtype=real),
        row0: int, col0: int, ncols: int,
    ):
        """Per stage, every cell the stage's stencils read (padded rows and columns from
        ``row0``, ``col0``): the desingularised velocities and the Riemann invariant
        |v| + 2 sqrt(K g c h), computed once instead of in each of the four face stencils and
        five update neighbours that read them (a pure function of the cell, so all readers see
        the same value)."""
        if wp.static(batched):
            member, j, i_tid = wp.tid()
            p = params.members[member]
            j += member * params.rows
        else:
            j, i_tid = wp.tid()
            p = params
        j += row0
        for i in range(i_tid + col0, columns_end(i_tid + col0, col0, ncols)):
            if q[j, i] == real(0.0):
                vx[j, i] = real(0.0)
                vy[j, i] = real(0.0)
                rs[j, i] = real(0.0)
                continue
            jk = jc[j, i]
            hk = q[j, i] / jk
            u = desingularised_velocity(hk, mx[j, i] / jk, p)
            w = desingularised_velocity(hk, my[j, i] / jk, p)
            vx[j, i] = u
            vy[j, i] = w
            rs[j, i] = riemann_speed(hk, u, w, zx[j, i], zy[j, i], cc[j, i], p)

    def make_face_kernel(normal_x: bool):
        """face_x (normal_x: faces between columns i-1 and i, i = 0..nx, of interior row j) or
        face_y (between rows j-1 and j, j = 0..ny, of interior column i): the same code, the
        stencil stepping along the normal and the velocity components swapped."""
        DR = 0 if normal_x else 1  # a step along the normal, (rows, columns)
        DC = 1 if normal_x else 0

        def face(
            q: wp.array2d(dtype=real), vx: wp.array2d(dtype=real), vy: wp.array2d(dtype=real),
            static_flags: wp.array2d(dtype=wp.int32),
            cc: wp.array2d(dtype=real), jc: wp.array2d(dtype=real), ann_n: wp.array2d(dtype=real),
            d_minus: wp.array2d(dtype=real), d_plus: wp.array2d(dtype=real),
            params: ParamsArg, faces: wp.array3d(dtype=real), row0: int, col0: int, ncols: int,
        ):
            """Faces of interior line j (``ann_n``: A_nn along the normal; ``d_minus``/``d_plus``:
            the bed offsets of the west/east or south/north faces)."""
            if wp.static(batched):
                member, j, i_tid = wp.tid()
                member_row = j + row0  # within the member (in_member_region, per column below)
                if params.dt[member] == wp.float64(0.0):
                    return
                p = params.members[member]
                base = member * params.rows  # the member's first padded row
                rows = params.rows
                j += base
            else:
                j, i_tid = wp.tid()
                p = params
                base = int(0)
                rows = q.shape[0]
            j += row0
            for i in range(i_tid + col0, columns_end(i_tid + col0, col0, ncols)):
                if wp.static(batched):
                    if not in_member_region(params, member, member_row, i, DR, DC):
                        continue
                # the cell on the face's minus side (padded indices); the plus side is a step on
                r1 = j + G - DR
                c1 = i + G - DC
                if dry_face(q[r1, c1], jc[r1, c1], q[r1 + DR, c1 + DC], jc[r1 + DR, c1 + DC], p):
                    write_dry_face(faces, j, i)
                    continue
                h = vec4()
                c = vec4()
                jac = vec4()
                ann = vec4()
                dm = vec4()
                dp = vec4()
                vn = vec4()
                vt = vec4()
                for k in range(4):
                    row = r1 + (k - 1) * DR
                    col = c1 + (k - 1) * DC
                    jk = jc[row, col]
                    c[k] = cc[row, col]
                    jac[k] = jk
                    ann[k] = ann_n[row, col]
                    h[k] = q[row, col] / jk
                    if wp.static(normal_x):
                        vn[k] = vx[row, col]
                        vt[k] = vy[row, col]
                    else:
                        vn[k] = vy[row, col]
                        vt[k] = vx[row, col]
                    dm[k] = d_minus[row, col]
                    dp[k] = d_plus[row, col]
                inv_dn = p.inv_dx
                if wp.static(not normal_x):
                    inv_dn = p.inv_dy
                f0, f1, f2, moment, hl, bl, hr, br, moment_r = face_from_stencil(
                    h, c, jac, ann, dm, dp, vn, vt,
                    static_flags[r1, c1], static_flags[r1 + DR, c1 + DC], inv_dn, p)
                if wp.static(normal_x):
                    f0, f1, f2 = outflow_only(f0, f1, f2, i, q.shape[1] - 2 * G, p.open_sides[0], p.open_sides[1])
                else:
                    f0, f1, f2 = outflow_only(f0, f1, f2, j - base, rows - 2 * G, p.open_sides[2], p.open_sides[3])
                faces[0, j, i] = f0
                faces[1, j, i] = f1
                faces[2, j, i] = f2
                faces[3, j, i] = moment
                faces[4, j, i] = hl
                faces[5, j, i] = bl
                faces[6, j, i] = hr
                faces[7, j, i] = br
                faces[8, j, i] = moment_r

        return cell_kernel(face, name="face_x" if normal_x else "face_y")

    face_x = make_face_kernel(True)
    face_y = make_face_kernel(False)

    @cell_kernel
    def drain(
        q: wp.array2d(dtype=real), fx: wp.array3d(dtype=real), fy: wp.array3d(dtype=real),
        dt_arr: wp.array(dtype=wp.float64), params: ParamsArg, theta: wp.array2d(dtype=real), row0: int, col0: int, ncols: int,
    ):
        """Draining factor (Bollermann, Chen, Kurganov & Noelle 2013): the share of each
        outgoing mass flux a cell can pay this sub-step, so depths never become negative."""
        if wp.static(batched):
            member, j, i_tid = wp.tid()
            member_row = j + row0  # within the member (in_member_region, per column below)
            if params.dt[member] == wp.float64(0.0):
                return
            p = params.members[member]
            j += member * params.rows
        else:
            j, i_tid = wp.tid()
            member = int(0)
            p = params
        j += row0
        for i in range(i_tid + col0, columns_end(i_tid + col0, col0, ncols)):
            if wp.static(batched):
                if not in_member_region(params, member, member_row, i, 0, 0):
                    continue
            dt = real(dt_arr[member])
            out = (wp.max(fx[0, j, i + 1], real(0.0)) + wp.max(-fx[0, j, i], real(0.0))) * p.inv_dx
            out += (wp.max(fy[0, j + 1, i], real(0.0)) + wp.max(-fy[0, j, i], real(0.0))) * p.inv_dy
            demand = dt * out
            available = q[j + G, i + G]
            factor = real(1.0)
            if demand > available:
                factor = available / demand
            theta[j + G, i + G] = factor

    @wp.func(module=module)
    def drain_share(mass_flux: real, theta_minus_side: real, theta_plus_side: real) -> real:
        """Draining factor of a face: that of the cell its mass flux leaves.  With no mass
        crossing (walls: exactly zero) neither cell pays; the smaller factor is taken, which
        does not depend on the face's orientation (a mirrored run decides identically)."""
        if mass_flux > real(0.0):
            return theta_minus_side
        if mass_flux < real(0.0):
            return theta_plus_side
        return wp.min(theta_minus_side, theta_plus_side)

    @wp.func(module=module)
    def record_maxima(
        q: wp.array2d(dtype=real), mx: wp.array2d(dtype=real), my: wp.array2d(dtype=real),
        zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real), p: Params, time: wp.float64, arrival_depth: real,
        max_depth: wp.array2d(dtype=real), max_speed: wp.array2d(dtype=real),
        arrival_time: wp.array2d(dtype=wp.float64), j: int, i: int, jj: int, ii: int,
    ):
        """The hazard maxima of padded cell (j, i) (map cell (jj, ii)) after a step: max depth,
        max 3-D speed, and the first time the depth exceeded ``arrival_depth`` (negative while
        never reached). The last stage's update calls it for the cells it writes (one pass less
        per step), accumulate_maxima for a whole state."""
        if q[j, i] == real(0.0):
            return  # depth and speed 0: no maximum changes (they start at 0), no arrival
        gx = zx[j, i]
        gy = zy[j, i]
        jac = normal_c_inv(gx, gy)
        h = q[j, i] / jac
        vx = desingularised_velocity(h, mx[j, i] / jac, p)
        vy = desingularised_velocity(h, my[j, i] / jac, p)
        store_maxima(h, vx, vy, gx, gy, time, arrival_depth, max_depth, max_speed, arrival_time, jj, ii)

    @cell_kernel
    def update(
        q_in: wp.array2d(dtype=real), mx_in: wp.array2d(dtype=real), my_in: wp.array2d(dtype=real),
        static_in: wp.array2d(dtype=wp.int32), q_base: wp.array2d(dtype=real), mx_base: wp.array2d(dtype=real), my_base: wp.array2d(dtype=real),
        fx: wp.array3d(dtype=real), fy: wp.array3d(dtype=real), theta: wp.array2d(dtype=real),
        zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
        zxx: wp.array2d(dtype=real), zxy: wp.array2d(dtype=real), zyy: wp.array2d(dtype=real),
        d_west: wp.array2d(dtype=real), d_east: wp.array2d(dtype=real),
        d_south: wp.array2d(dtype=real), d_north: wp.array2d(dtype=real),
        cc: wp.array2d(dtype=real), jc: wp.array2d(dtype=real),
        vx: wp.array2d(dtype=real), vy: wp.array2d(dtype=real), rs: wp.array2d(dtype=real),
        dt_arr: wp.array(dtype=wp.float64), base_weight: real, stage_weight: real, params: ParamsArg,
        q_out: wp.array2d(dtype=real), mx_out: wp.array2d(dtype=real), my_out: wp.array2d(dtype=real),
        static_out: wp.array2d(dtype=wp.int32),
        speed_max: wp.array(dtype=real), with_speed: int,
        negative_count: wp.array(dtype=wp.int32), negative_mass: wp.array(dtype=wp.float64),
        time_arr: wp.array(dtype=wp.float64), arrival_depth: real, max_depth: wp.array2d(dtype=real),
        max_speed: wp.array2d(dtype=real), arrival_time: wp.array2d(dtype=wp.float64), with_maxima: int,
        row0: int, col0: int, ncols: int, slot: int,
    ):
        """One Euler sub-step U* = U_in + dt L(U_in), friction-clipped, then
        U_out = base_weight U_base + stage_weight U* (SSP Runge-Kutta, MODEL §5.4).

        Reductions go to element ``slot`` of their arrays: one slot per band of rows launched
        from its own CPU thread (Warp's CPU atomics are not atomic across threads).
        ``with_maxima`` (the last stage, maxima tracked): the hazard maxima of the cells written
        (record_maxima, from the values stored)."""
        if wp.static(batched):
            member, jj, ii_tid = wp.tid()
            member_row = jj + row0  # within the member (in_member_region, per column below)
            p = params.members[member]
            base = member * params.rows  # the member's first padded row
            end = base + params.rows - G  # one past its last interior row
            jj += base
            slot += member * params.slots
        else:
            jj, ii_tid = wp.tid()
            member = int(0)
            p = params
            base = int(0)
            end = q_in.shape[0] - G
        jj += row0
        for ii in range(ii_tid + col0, columns_end(ii_tid + col0, col0, ncols)):
            if wp.static(batched):
                if not in_member_region(params, member, member_row, ii, 0, 0):
                    continue
            j = jj + G
            i = ii + G
            dt = real(dt_arr[member])
            if dt == real(0.0):
                # a step after the target time was reached (CUDA graph chunks): exactly nothing
                q_out[j, i] = q_in[j, i]
                mx_out[j, i] = mx_in[j, i]
                my_out[j, i] = my_in[j, i]
                static_out[j, i] = static_in[j, i]
                if with_maxima == 1:
                    record_maxima(q_out, mx_out, my_out, zx, zy, p, time_arr[member], arrival_depth, max_depth,
                                  max_speed, arrival_time, j, i, jj, ii)
                continue
            if (p.dry_depth > real(0.0) and q_in[j, i] == real(0.0) and q_base[j, i] == real(0.0) and q_in[j, i - 1] == real(0.0)
                    and q_in[j, i + 1] == real(0.0) and q_in[j - 1, i] == real(0.0) and q_in[j + 1, i] == real(0.0)):
                # an empty cell among empty cells: all its faces are dry (zero fluxes and moments),
                # so it stays empty, at rest and held, exactly as the full update below leaves it
                q_out[j, i] = real(0.0)
                mx_out[j, i] = real(0.0)
                my_out[j, i] = real(0.0)
                static_out[j, i] = 1
                continue
            zx0 = zx[j, i]
            zy0 = zy[j, i]
            c0 = cc[j, i]
            jac0 = jc[j, i]
            h0 = q_in[j, i] / jac0
            vx0 = vx[j, i]
            vy0 = vy[j, i]

            t0 = theta[j, i]
            tw = theta[j, i - 1]
            te = theta[j, i + 1]
            ts = theta[j - 1, i]
            tn = theta[j + 1, i]
            # fluxes through the west (ii), east (ii + 1), south (jj), north (jj + 1) faces, each
            # scaled by the draining factor of the cell its MASS flux leaves (momentum rides along)
            th_w = drain_share(fx[0, jj, ii], tw, t0)
            th_e = drain_share(fx[0, jj, ii + 1], t0, te)
            th_s = drain_share(fy[0, jj, ii], ts, t0)
            th_n = drain_share(fy[0, jj + 1, ii], t0, tn)
            mass = (th_e * fx[0, jj, ii + 1] - th_w * fx[0, jj, ii]) * p.inv_dx
            mass += (th_n * fy[0, jj + 1, ii] - th_s * fy[0, jj, ii]) * p.inv_dy
            adv_x = (th_e * fx[1, jj, ii + 1] - th_w * fx[1, jj, ii]) * p.inv_dx
            adv_x += (th_n * fy[2, jj + 1, ii] - th_s * fy[2, jj, ii]) * p.inv_dy
            adv_y = (th_e * fx[2, jj, ii + 1] - th_w * fx[2, jj, ii]) * p.inv_dx
            adv_y += (th_n * fy[1, jj + 1, ii] - th_s * fy[1, jj, ii]) * p.inv_dy

            k_cell = p.earth_pressure
            if wp.static(savage_hutter):
                divergence = real(0.5) * ((vx[j, i + 1] - vx[j, i - 1]) * p.inv_dx + (vy[j + 1, i] - vy[j - 1, i]) * p.inv_dy)
                k_cell = earth_pressure_coefficient(divergence, p)

            # pressure + gravity with the cell's own metric (well-balanced, module docstring):
            # [K g (S_+ - S_-) / (2 c) + g hbar (b_+ - b_-)] / Delta, the cell being the left side
            # of its plus face (components 4, 5) and the right side of its minus face (6, 7)
            half_inv_c = real(0.5) * jac0  # = 0.5 / c0 exactly (jac0 = 1 / c0 rounded; halving is exact)
            pg_x = k_cell * p.gravity * (fx[3, jj, ii + 1] - fx[8, jj, ii]) * half_inv_c
            pg_x += p.gravity * real(0.5) * (fx[4, jj, ii + 1] + fx[6, jj, ii]) * (fx[5, jj, ii + 1] - fx[7, jj, ii])
            pg_y = k_cell * p.gravity * (fy[3, jj + 1, ii] - fy[8, jj, ii]) * half_inv_c
            pg_y += p.gravity * real(0.5) * (fy[4, jj + 1, ii] + fy[6, jj, ii]) * (fy[5, jj + 1, ii] - fy[7, jj, ii])
            pg_x = pg_x * p.inv_dx
            pg_y = pg_y * p.inv_dy

            # J A (A = g^-1, MODEL §3.3): J A = c [[1 + zy^2, -zx zy], [-zx zy, 1 + zx^2]]
            ja11 = c0 * (real(1.0) + zy0 * zy0)
            ja12 = -c0 * (zx0 * zy0)  # zx zy first: bitwise even under x <-> y
            ja22 = c0 * (real(1.0) + zx0 * zx0)

            rhs_q = -mass
            rhs_mx = -adv_x - (ja11 * pg_x + ja12 * pg_y)
            rhs_my = -adv_y - (ja12 * pg_x + ja22 * pg_y)

            wet = h0 > p.dry_depth
            normal_load = c0  # (c - kappa)^+ per unit g, MODEL §3.3 / §9 finding 16
            if wet:
                if wp.static(conservative_pressure):
                    # paper's pressure: + K g J A (h^2/2) grad c beyond the potential form
                    dcx = metric_gradient(cc[j, i - 1], c0, cc[j, i + 1]) * p.inv_dx
                    dcy = metric_gradient(cc[j - 1, i], c0, cc[j + 1, i]) * p.inv_dy
                    coef = k_cell * p.gravity * real(0.5) * h0 * h0
                    rhs_mx += coef * (ja11 * dcx + ja12 * dcy)
                    rhs_my += coef * (ja12 * dcx + ja22 * dcy)
                if wp.static(use_curvature):
                    kappa = curvature_kappa(vx0, vy0, zxx[j, i], zxy[j, i], zyy[j, i], c0) / p.gravity
                    kappa_eff = wp.min(kappa, c0)
                    if p.curvature_cap > real(0.0):
                        kappa_eff = wp.max(kappa_eff, -p.curvature_cap * c0)
                    normal_load = c0 - kappa_eff
                    # centrifugal part of J h g (c - kappa)^+ n_i; n = (-zx, -zy, 1) c
                    cf = p.gravity * jac0 * h0 * kappa_eff * c0
                    rhs_mx += cf * zx0
                    rhs_my += cf * zy0

            q_star = q_in[j, i] + dt * rhs_q
            mx_star = mx_in[j, i] + dt * rhs_mx
            my_star = my_in[j, i] + dt * rhs_my

            held = int(0)
            if wp.static(granular):
                # Coulomb friction by clipping (MODEL §5.5): stops, never reverses
                friction = jac0 * p.tan_basal * p.gravity * h0 * wp.max(normal_load, real(0.0))
                vz = zx0 * mx_star + zy0 * my_star
                m2 = mx_star * mx_star + my_star * my_star + vz * vz
                stop = dt * friction
                factor = real(0.0)
                if m2 > real(0.0) and stop * stop <= real(1.001) * m2:
                    # (beyond that, friction certainly stops the cell: factor 0 without the square
                    # root and division, the same result)
                    mag = wp.sqrt(m2)
                    factor = wp.max(real(0.0), real(1.0) - stop / mag)
                if factor == real(0.0):
                    held = 1
                mx_star = mx_star * factor
                my_star = my_star * factor
            if wp.static(manning):
                # point-implicit -J g n^2 |v| v / h^(1/3) (MODEL §10)
                if wet:
                    vz0 = zx0 * vx0 + zy0 * vy0
                    speed = wp.sqrt(vx0 * vx0 + vy0 * vy0 + vz0 * vz0)
                    damp = real(1.0) + dt * p.manning_g_n2 * speed / wp.pow(h0, real(4.0 / 3.0))
                    mx_star = mx_star / damp
                    my_star = my_star / damp
            if wp.static(navier):
                if wet:
                    damp = real(1.0) + dt * p.navier_k / h0
                    mx_star = mx_star / damp
                    my_star = my_star / damp

            # mass as base + w (star - base): with the weights' products rounded, RK3's 1/3, 2/3 in
            # float32 made or lost about 3e-8 of the mass per step; the increment form is unbiased
            q_new = q_star
            if base_weight != real(0.0):
                q_new = q_base[j, i] + stage_weight * (q_star - q_base[j, i])
            mx_new = base_weight * mx_base[j, i] + stage_weight * mx_star
            my_new = base_weight * my_base[j, i] + stage_weight * my_star
            if wp.static(static_rule):
                if held == 1 and static_in[j, i] == 1:
                    # friction stopped the cell in this stage and in the one before (its input is
                    # static): it is at rest, not at base_weight times its momentum of the step's
                    # start, which the SSP average would keep and halve every step (RK2) without ever
                    # reaching zero (1e-204 m/s after 700 steps in the pit of EXT-3), so the cell and
                    # its faces never counted as held again
                    mx_new = real(0.0)
                    my_new = real(0.0)

            q_new = clip_negative(q_new, real(0.01) * p.dry_depth * jac0, slot, negative_mass, negative_count)
            if q_new >= p.dry_depth * jac0:
                # max principle for the Riemann invariant |v| + 2 sqrt(K g c h): no cell exceeds the
                # largest value of its stencil plus what gravity can add in dt, so a film drained by its
                # neighbours cannot run away (smooth flows and fronts never reach the bound)
                # (ghost cells are left out: their extrapolated geometry would feed the bound back)
                bound = rs[j, i]
                if ii > 0:
                    bound = wp.max(bound, rs[j, i - 1])
                if i + 1 < q_in.shape[1] - G:
                    bound = wp.max(bound, rs[j, i + 1])
                if jj > base:
                    bound = wp.max(bound, rs[j - 1, i])
                if j + 1 < end:
                    bound = wp.max(bound, rs[j + 1, i])
                # the cell's own invariant |v| + 2 sqrt(K g c h) may not exceed the stencil's largest
                # gravity's along-bed pull is g sin(theta) = g |grad z| / J; pressure and the normal
                # (curvature) force are inside the invariant or do no work
                bound = bound + dt * p.gravity * wp.sqrt(zx0 * zx0 + zy0 * zy0) * c0
                bound = wp.max(real(0.0), bound - real(2.0) * wp.sqrt(p.k_speed * p.gravity * c0 * q_new / jac0))
                mx_new, my_new = capped_momentum(q_new, mx_new, my_new, zx0, zy0, bound)
            if wet:
                # a lake margin (BUG-7): only the flat-surface exemption of the reconstruction gives
                # a cell a face depth beyond twice its own depth (otherwise the two face depths of a
                # direction average to h), and there the cell is partially wet: its surface is the
                # lake's, to the flatness tolerance, so it is at rest along that direction.  Its
                # pressure-gravity force acts through the face depth on a much smaller mass, a
                # mode far stiffer than the CFL step resolves, so its velocity along that direction
                # is kept at zero instead of being integrated (the lake's own cells carry the motion)
                # A trapped cell (both faces of a direction out of reach: a puddle in a pit or a
                # groove of the DEM) cannot move its mass along that direction either; a velocity
                # it kept there would be driven by the curvature term alone, which acts on h, not on
                # the face depths, and grows without bound while the cell stays put (Colima: 0.1 m
                # puddles reaching 125 m/s in 38 s at constant depth)
                east = fx[4, jj, ii + 1]
                west = fx[6, jj, ii]
                north = fy[4, jj + 1, ii]
                south = fy[6, jj, ii]
                margin_x = wp.max(east, west) > real(2.01) * h0
                margin_y = wp.max(north, south) > real(2.01) * h0
                if margin_x or (east == real(0.0) and west == real(0.0)):
                    mx_new = real(0.0)
                if margin_y or (north == real(0.0) and south == real(0.0)):
                    my_new = real(0.0)
                # a blocked face (one face of a direction out of reach, e.g. a dry neighbour whose
                # surface stands above the cell's face level) passes no mass and, at zero face depth,
                # no pressure: a velocity towards it would be kept, and driven, while the cell stays
                # put; the impact is inelastic (BUG-10, found in the two-phase kernel on Colima)
                # (obstructed: not a face that the cell's own reconstruction left dry, as at the tip of
                # a front under a compressive limiter, where the rule stopped the Mangeney front:
                # L1 29x the paper's with MC; docs/ACCURACY.md, fourth session)
                # (only the face the velocity points to is tested: its neighbour's depth costs a division)
                if mx_new > real(0.0):
                    if obstructed(east, fx[5, jj, ii + 1], d_east[j, i], d_west[j, i + 1], q_in[j, i + 1] / jc[j, i + 1], p.dry_depth):
                        mx_new = real(0.0)
                elif mx_new < real(0.0):
                    if obstructed(west, fx[7, jj, ii], d_west[j, i], d_east[j, i - 1], q_in[j, i - 1] / jc[j, i - 1], p.dry_depth):
                        mx_new = real(0.0)
                if my_new > real(0.0):
                    if obstructed(north, fy[5, jj + 1, ii], d_north[j, i], d_south[j + 1, i], q_in[j + 1, i] / jc[j + 1, i], p.dry_depth):
                        my_new = real(0.0)
                elif my_new < real(0.0):
                    if obstructed(south, fy[7, jj, ii], d_south[j, i], d_north[j - 1, i], q_in[j - 1, i] / jc[j - 1, i], p.dry_depth):
                        my_new = real(0.0)
            if q_new < p.dry_depth * jac0:
                mx_new = real(0.0)
                my_new = real(0.0)
                held = 1
            # a thin layer (dry depth <= h < desingularisation depth) stores m = q v as computed: its
            # speed is bounded above by the Riemann-invariant max principle, and desingularised_velocity
            # loads it back as v = m / q, so the reset m := q v_des (MODEL §5.4) is the identity here
            # instead of damping the layer by v_des / v every stage (EXT-6; the film cannot hoard a
            # momentum its fluxes never see: they see exactly m / q)
            is_static = int(0)
            if held == 1 and mx_new == real(0.0) and my_new == real(0.0):
                is_static = 1
            q_out[j, i] = q_new
            mx_out[j, i] = mx_new
            my_out[j, i] = my_new
            static_out[j, i] = is_static
            if with_speed == 1:
                h_new = q_new / jac0
                vxn = desingularised_velocity(h_new, mx_new / jac0, p)
                vyn = desingularised_velocity(h_new, my_new / jac0, p)
                wp.atomic_max(speed_max, slot, cell_speed_of(h_new, vxn, vyn, zx0, zy0, c0, wp.sqrt(zx0 * zx0 + zy0 * zy0) * c0, p))
            if with_maxima == 1:
                record_maxima(q_out, mx_out, my_out, zx, zy, p, time_arr[member], arrival_depth, max_depth,
                              max_speed, arrival_time, j, i, jj, ii)

    @wp.kernel(module=module)
    def initial_speed(
        q: wp.array2d(dtype=real), mx: wp.array2d(dtype=real), my: wp.array2d(dtype=real),
        zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real), params: ParamsArg,
        speed_max: wp.array(dtype=real),
    ):
        if wp.static(batched):
            member, jj, ii = wp.tid()
            p = params.members[member]
            slot = member * params.slots
            jj += member * params.rows
        else:
            jj, ii = wp.tid()
            p = params
            slot = int(0)
        j = jj + G
        i = ii + G
        c = normal_c(zx[j, i], zy[j, i])
        jac = real(1.0) / c
        h = q[j, i] / jac
        vx = desingularised_velocity(h, mx[j, i] / jac, p)
        vy = desingularised_velocity(h, my[j, i] / jac, p)
        wp.atomic_max(speed_max, slot, cell_speed(h, vx, vy, zx[j, i], zy[j, i], p))

    @cell_kernel
    def accumulate_maxima(
        q: wp.array2d(dtype=real), mx: wp.array2d(dtype=real), my: wp.array2d(dtype=real),
        zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real), params: ParamsArg,
        time: wp.array(dtype=wp.float64), arrival_depth: real,
        max_depth: wp.array2d(dtype=real), max_speed: wp.array2d(dtype=real),
        arrival_time: wp.array2d(dtype=wp.float64), row0: int, col0: int, ncols: int,
    ):
        """Hazard maxima on the device after every step: max depth, max 3-D speed, and the first
        time the depth exceeded ``arrival_depth`` (negative while never reached)."""
        if wp.static(batched):
            member, jj, ii_tid = wp.tid()
            member_row = jj + row0  # within the member (in_member_region, per column below)
            p = params.members[member]
            jj += member * params.rows
        else:
            jj, ii_tid = wp.tid()
            member = int(0)
            p = params
        jj += row0
        j = jj + G
        for ii in range(ii_tid + col0, columns_end(ii_tid + col0, col0, ncols)):
            if wp.static(batched):
                if not in_member_region(params, member, member_row, ii, 0, 0):
                    continue
            record_maxima(q, mx, my, zx, zy, p, time[member], arrival_depth, max_depth, max_speed, arrival_time,
                          j, ii + G, jj, ii)

    @wp.kernel(module=module)
    def wet_bounds(q: wp.array2d(dtype=real), bounds: wp.array(dtype=wp.int32)):
        """Row and column bounds (min row, max row, min col, max col) of cells with mass
        (batched: four per member, rows counted within the member)."""
        if wp.static(batched):
            member, jj, ii = wp.tid()
            row = member * (q.shape[0] / (bounds.shape[0] / 4)) + jj
            slot = 4 * member
        else:
            jj, ii = wp.tid()
            row = jj
            slot = int(0)
        if q[row + G, ii + G] > real(0.0):
            wp.atomic_min(bounds, slot, jj)
            wp.atomic_max(bounds, slot + 1, jj)
            wp.atomic_min(bounds, slot + 2, ii)
            wp.atomic_max(bounds, slot + 3, ii)

    @wp.kernel(module=module)
    def fill_ghosts_x(
        q: wp.array2d(dtype=real), mx: wp.array2d(dtype=real), my: wp.array2d(dtype=real),
        static_flags: wp.array2d(dtype=wp.int32), zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
        nx: int, wall_west: int, wall_east: int, row0: int,
    ):
        """West/east ghost columns of padded rows from ``row0``: "open" = zero-gradient in (h, v)
        with the normal velocity clipped to point out of the domain (outflow only), or mirrored
        walls."""
        j, k = wp.tid()  # k in [0, 2G): first G are west, next G east
        j += row0
        side = k / G
        layer = k - side * G  # 0 = next to the interior
        wall = wall_west
        ig = G - 1 - layer
        isrc = G
        if side == 1:
            wall = wall_east
            ig = G + nx + layer
            isrc = G + nx - 1
        sign = real(1.0)
        if wall == 1:
            sign = real(-1.0)
            if side == 0:
                isrc = G + layer
            else:
                isrc = G + nx - 1 - layer
        ratio = normal_c(zx[j, isrc], zy[j, isrc]) / normal_c(zx[j, ig], zy[j, ig])
        q[j, ig] = q[j, isrc] * ratio
        mx_ghost = sign * mx[j, isrc] * ratio
        if wall == 0:
            # open = outflow: zero gradient, but the ghost never pushes mass into the domain
            if side == 0:
                mx_ghost = wp.min(mx_ghost, real(0.0))
            else:
                mx_ghost = wp.max(mx_ghost, real(0.0))
        mx[j, ig] = mx_ghost
        my[j, ig] = my[j, isrc] * ratio
        static_flags[j, ig] = static_flags[j, isrc]

    @wp.kernel(module=module)
    def fill_ghosts_y(
        q: wp.array2d(dtype=real), mx: wp.array2d(dtype=real), my: wp.array2d(dtype=real),
        static_flags: wp.array2d(dtype=wp.int32), zx: wp.array2d(dtype=real), zy: wp.array2d(dtype=real),
        ny: int, wall_south: int, wall_north: int, k0: int,
    ):
        """South/north ghost rows (whole padded width, so corners are filled too), layers from
        ``k0`` (0..G-1 south, G..2G-1 north); batched: of every member, each ``ny + 2 G`` rows."""
        if wp.static(batched):
            member, k, i = wp.tid()
        else:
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
        sign = real(1.0)
        if wall == 1:
            sign = real(-1.0)
            if side == 0:
                jsrc = G + layer
            else:
                jsrc = G + ny - 1 - layer
        if wp.static(batched):
            jg += member * (ny + 2 * G)
            jsrc += member * (ny + 2 * G)
        ratio = normal_c(zx[jsrc, i], zy[jsrc, i]) / normal_c(zx[jg, i], zy[jg, i])
        q[jg, i] = q[jsrc, i] * ratio
        mx[jg, i] = mx[jsrc, i] * ratio
        my_ghost = sign * my[jsrc, i] * ratio
        if wall == 0:
            if side == 0:
                my_ghost = wp.min(my_ghost, real(0.0))
            else:
                my_ghost = wp.max(my_ghost, real(0.0))
        my[jg, i] = my_ghost
        static_flags[jg, i] = static_flags[jsrc, i]

    cell_kernel.resolve()  # the per-cell kernels' closure variables, now all defined
    return _Kernels(real=real, Params=Params, Batch=Batch, row_loop=row_loop, cell_metrics=cell_metrics, primitives=primitives,
                    face_x=face_x, face_y=face_y, drain=drain, update=update,
                    initial_speed=initial_speed, accumulate_maxima=accumulate_maxima, wet_bounds=wet_bounds,
                    fill_ghosts_x=fill_ghosts_x, fill_ghosts_y=fill_ghosts_y)


@dataclass(frozen=True)
class _Kernels:
    real: object
    Params: object
    Batch: object  # None unless options.batched
    row_loop: bool  # per-cell kernels launched with a thread per row (build_single_phase)
    cell_metrics: object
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


def earth_pressure_coefficients(internal_friction_deg: float, basal_friction_deg: float):
    """Savage-Hutter K_act/pass = 2 sec^2(phi) [1 -+ sqrt(1 - cos^2(phi)/cos^2(delta))] - 1 (MODEL §10)."""
    phi = math.radians(internal_friction_deg)
    delta = math.radians(basal_friction_deg)
    root = math.sqrt(max(0.0, 1.0 - math.cos(phi) ** 2 / math.cos(delta) ** 2))
    sec2 = 1.0 / math.cos(phi) ** 2
    return 2.0 * sec2 * (1.0 - root) - 1.0, 2.0 * sec2 * (1.0 + root) - 1.0
