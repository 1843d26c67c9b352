"""Slope limiters for the piecewise-linear reconstruction (MODEL.md §5.2), and what both
kernels (single_phase, two_phase) share: the limited metric gradient, the obstructed-face test,
the counted clip of negative masses, the Riemann-invariant speed cap, the hazard-maxima store,
and the per-cell kernels' columns (a row per CPU thread, a cell per CUDA thread).

Every limiter has one signature, ``limited_difference(backward, forward) -> real``: it takes the
backward and forward differences of a cell value and returns the limited difference across the
cell, so a face value is ``u +- 0.5 * limited_difference(u - u_left, u_right - u)``. They are
interchangeable at kernel-build time; the choice never becomes a per-cell branch.
"""


import hashlib
import inspect
import json
import linecache
import os
import re
import sys
import textwrap

import warp as wp

LIMITERS = ("first_order", "minmod", "generalized_minmod", "mc")

# Warp module options for the CUDA compile of the solver kernels, as JSON, for sweeps by the
# benchmark scripts (results may differ in the last bits with "fast_math"), e.g.
# WARPFLOW_CUDA_OPTIONS='{"cuda_max_registers": 64}' or '{"fast_math": true}'
CUDA_OPTIONS_ENV = "WARPFLOW_CUDA_OPTIONS"
_CUDA_OPTION_NAMES = ("fast_math", "cuda_max_registers", "launch_bounds", "optimization_level")


def cuda_options() -> str:
    """The WARPFLOW_CUDA_OPTIONS now set (part of the builders' cache keys, so a script may
    compare settings in one process)."""
    return os.environ.get(CUDA_OPTIONS_ENV) or ""


# CUDA builds of the solvers compile with fast math unless told otherwise (scene setting
# numerics.cuda_fast_math): approximate float32 division, square root, exp, log, pow, sin and cos
# (a few ulp) and denormals flushed to zero. On an H200 the full model ran 1.45x faster
# (Hsiaolin-size run 1.37 against 1.98 s, 1 step of 7546 fewer, mass change equal to 4 digits;
# docs/PERFORMANCE.md, seventh session). The CPU builds never use it.
CUDA_FAST_MATH = True


def new_module(prefix: str, key, fast_math: bool = False) -> str:
    """A Warp module (one compile, cached on disk) for the kernels of one specialisation ``key``:
    forward only (no adjoint code: a cold compile takes half the time or less), CUDA code with
    ``fast_math`` or not, and the options of WARPFLOW_CUDA_OPTIONS if set (they win)."""
    extra = json.loads(cuda_options() or "{}")
    unknown = sorted(set(extra) - set(_CUDA_OPTION_NAMES))
    if unknown:
        raise ValueError(f"{CUDA_OPTIONS_ENV}: unknown option(s) {', '.join(unknown)}; "
                         f"allowed: {', '.join(_CUDA_OPTION_NAMES)}")
    name = prefix + hashlib.sha1(repr((key, bool(fast_math), sorted(extra.items()))).encode()).hexdigest()[:12]
    options = wp.get_module(name).options
    options["enable_backward"] = False
    options["fast_math"] = bool(fast_math)
    options.update(extra)
    return name


def make_limiter(real, kind: str, theta: float = 1.5, module=None):
    """Return the ``@wp.func`` limiter ``kind`` for floating type ``real``.

    - ``first_order``: zero slope (piecewise-constant, first-order scheme).
    - ``minmod``: the paper's choice, minmod(a, b) (most diffusive TVD limiter).
    - ``generalized_minmod``: minmod(theta a, (a + b)/2, theta b), theta in [1, 2]
      (theta = 1 is minmod, theta = 2 is MC); Kurganov & Tadmor (2000).
    - ``mc``: monotonised central, minmod(2a, (a + b)/2, 2b) (van Leer 1977).
    """
    if kind not in LIMITERS:
        raise ValueError(f"limiter {kind!r} is not one of {', '.join(LIMITERS)}")
    theta_r = real(theta if kind == "generalized_minmod" else 2.0)

    @wp.func(module=module)
    def first_order(backward: real, forward: real) -> real:
        return real(0.0)

    @wp.func(module=module)
    def minmod(backward: real, forward: real) -> real:
        if backward * forward <= real(0.0):
            return real(0.0)
        if wp.abs(backward) < wp.abs(forward):
            return backward
        return forward

    @wp.func(module=module)
    def three_point(backward: real, forward: real) -> real:
        # minmod(theta*a, (a+b)/2, theta*b)
        if backward * forward <= real(0.0):
            return real(0.0)
        central = real(0.5) * (backward + forward)
        mag = wp.min(wp.min(theta_r * wp.abs(backward), theta_r * wp.abs(forward)), wp.abs(central))
        if central > real(0.0):
            return mag
        return -mag

    if kind == "first_order":
        return first_order
    if kind == "minmod":
        return minmod
    return three_point


def make_metric_gradient(real, module=None):
    """Return the ``@wp.func`` metric_gradient(c_m, c_0, c_p) for floating type ``real``: the cell
    difference of c (times Delta) for the conservative pressure's (h^2/2) grad c, both kernels.

    The MC-limited centred difference: on a smooth bed the centred value, capped at twice the
    smaller one-sided difference, and zero where they disagree in sign. At a jump of the metric
    (a one-cell cliff, EXT-2 in docs/EXTREMES.md) the centred difference handed the cliff's
    change of c to the flat cell beside it (a deposit at the foot of a 20 m drop was pushed away
    from it by K g c (h^2/2) 0.45 / Delta, 5 m/s^2, more than friction holds, and never stopped);
    there the flat side's difference is 0.
    """

    @wp.func(module=module)
    def metric_gradient(c_m: real, c_0: real, c_p: real) -> real:
        a = c_0 - c_m
        b = c_p - c_0
        if a * b <= real(0.0):
            return real(0.0)
        centred = real(0.5) * (c_p - c_m)
        bound = real(2.0) * wp.min(wp.abs(a), wp.abs(b))
        if wp.abs(centred) > bound:
            return wp.sign(centred) * bound
        return centred

    return metric_gradient


def make_obstructed(real, module=None):
    """Return the ``@wp.func`` obstructed(h_inner, bed_inner, d_own, d_other, h_other, dry_depth)
    for floating type ``real``: a face out of the cell's reach because of what lies beyond it
    (BUG-10): zero inner depth, and either the dry neighbour's surface stood above the cell's
    water at the face (the clip raised the effective bed above the face bed) or the dry
    neighbour's bed stands above the face bed. A face that the cell's own reconstruction left dry
    (the tip of a front) is not obstructed."""

    @wp.func(module=module)
    def obstructed(h_inner: real, bed_inner: real, d_own: real, d_other: real, h_other: real,
                   dry_depth: real) -> bool:
        return h_inner == real(0.0) and (bed_inner > d_own or (h_other <= dry_depth and d_other < real(0.0)))

    return obstructed


def make_columns_end(row_loop: bool, module=None):
    """Return the ``@wp.func`` columns_end(first, col0, ncols): one past the last column of a
    per-cell kernel's thread that starts at column ``first``. Without ``row_loop`` (CUDA) the
    thread computes its own cell; with it (CPU) the kernels are launched with one column and each
    thread loops over the rest of its row, the ``ncols`` columns from ``col0`` (a CPU thread is a
    call of the kernel function: per cell, it cost more than the cell's arithmetic)."""

    @wp.func(module=module)
    def columns_end(first: int, col0: int, ncols: int) -> int:
        if wp.static(row_loop):
            return col0 + ncols
        return first + 1

    return columns_end


_LOOP = re.compile(r"^(\s*)for (\w+) in range\((.+?), columns_end\(.*\)\):\s*$")


def make_cell_kernel(row_loop: bool, module=None):
    """Return the decorator of the per-cell kernels: ``wp.kernel(func, module=module)`` of a
    kernel whose cells are ``for i in range(FIRST, columns_end(...)):``. With ``row_loop`` (CPU)
    that loop runs over the rest of the thread's row. Without it (CUDA) the kernel is built from
    the same source with the loop unrolled by hand: ``i = FIRST`` and its body, each ``continue``
    of the loop a ``return``. That is the code a thread per cell always was; a loop of one trip
    cost 17 % of a granular step on the CPU (33.0 against 28.2 ms at 256^2), and the CUDA
    compiler is the same kind."""

    pending = []  # (namespace, original function) of the unrolled kernels (resolve)

    def cell_kernel(func, name=None):
        if not row_loop:
            # the names the source may use: the defining scopes' locals at this point (the
            # argument annotations are evaluated there, they are not closure variables)
            scopes = {}
            frame = sys._getframe(1)
            while frame is not None and frame.f_code.co_name != "<module>":
                scopes = {**frame.f_locals, **scopes}
                frame = frame.f_back
            original = func
            func = _without_row_loop(func, scopes)
            pending.append((func.__globals__, original))
        return wp.kernel(func, name=name, module=module)

    def resolve():
        """Give the unrolled kernels the closure variables their originals had; call once the
        builder has defined everything (a kernel may call a function defined after it: Warp
        resolves the names only when it compiles the module)."""
        for namespace, original in pending:
            for free, cell in zip(original.__code__.co_freevars, original.__closure__ or ()):
                try:
                    namespace[free] = cell.cell_contents
                except ValueError:  # never assigned (e.g. in_member_region of a one-grid build):
                    pass  # only in branches wp.static removes

    cell_kernel.resolve = resolve
    return cell_kernel


def _without_row_loop(func, scopes):
    """``func`` with its row loop (see make_cell_kernel) replaced by its body for one cell, built
    with the names of ``scopes`` (the defining functions' locals) besides its globals."""
    lines = textwrap.dedent(inspect.getsource(func)).splitlines()
    while lines and lines[0].startswith("@"):  # its decorator (cell_kernel): applied by the caller
        lines.pop(0)
    loops = [k for k, line in enumerate(lines) if _LOOP.match(line)]
    if len(loops) != 1:
        raise ValueError(f"{func.__name__}: expected one 'for ... in range(..., columns_end(...)):' loop, "
                         f"found {len(loops)}")
    k = loops[0]
    indent, var, first = _LOOP.match(lines[k]).groups()
    out = lines[:k] + [f"{indent}{var} = {first}"]
    inner = []  # indents of loops nested in the row loop (their continue is their own)
    body_end = len(lines)
    for j in range(k + 1, len(lines)):
        line = lines[j]
        if line.strip() and len(line) - len(line.lstrip()) <= len(indent):
            body_end = j
            break
        depth = len(line) - len(line.lstrip())
        stripped = line.strip()
        if stripped:
            inner = [d for d in inner if d < depth]  # the loops this line is still inside
        if stripped.startswith(("for ", "while ")):
            inner.append(depth)
        if stripped == "continue" or stripped.startswith(("continue ", "continue#")):
            if inner:
                raise ValueError(f"{func.__name__}: a continue inside a loop nested in the row loop")
            line = line.replace("continue", "return", 1)
        out.append(line[4:] if line.startswith(indent + "    ") else line)
    out += lines[body_end:]
    source = "\n".join(out) + "\n"
    namespace = {**func.__globals__, **scopes}  # closure variables: make_cell_kernel's resolve()
    filename = f"<warpflow cell kernel {func.__module__}.{func.__qualname__} {id(func):x}>"
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)  # for inspect.getsource
    exec(compile(source, filename, "exec"), namespace)
    return namespace[func.__name__]


def make_negative_clip(real, module=None):
    """Return the ``@wp.func`` clip_negative(q, limit, slot, negative_mass, negative_count) for
    floating type ``real``: a mass ``q`` below zero (the draining factor leaves only round-off
    there) becomes 0; its amount is summed into ``negative_mass[slot]`` and, beyond ``limit``
    (1 % of the dry tolerance: a real positivity failure), counted in ``negative_count[slot]``,
    never silent."""

    @wp.func(module=module)
    def clip_negative(q: real, limit: real, slot: int, negative_mass: wp.array(dtype=wp.float64),
                      negative_count: wp.array(dtype=wp.int32)) -> real:
        if q < real(0.0):
            wp.atomic_add(negative_mass, slot, wp.float64(-q))
            if -q > limit:
                wp.atomic_add(negative_count, slot, 1)
            return real(0.0)
        return q

    return clip_negative


def make_store_maxima(real, module=None):
    """Return the ``@wp.func`` store_maxima(h, vx, vy, zx, zy, time, arrival_depth, max_depth,
    max_speed, arrival_time, jj, ii) for floating type ``real``: map cell (jj, ii) of the hazard
    maxima takes depth ``h`` and the 3-D speed of the horizontal velocity (vx, vy) on a bed of
    slopes (zx, zy), and the arrival ``time`` where ``h`` first exceeds ``arrival_depth`` (both
    kernels' record_maxima)."""

    @wp.func(module=module)
    def store_maxima(h: real, vx: real, vy: real, zx: real, zy: real, time: wp.float64, arrival_depth: real,
                     max_depth: wp.array2d(dtype=real), max_speed: wp.array2d(dtype=real),
                     arrival_time: wp.array2d(dtype=wp.float64), jj: int, ii: int):
        vz = zx * vx + zy * vy
        speed = wp.sqrt(vx * vx + vy * vy + vz * vz)
        max_depth[jj, ii] = wp.max(max_depth[jj, ii], h)
        max_speed[jj, ii] = wp.max(max_speed[jj, ii], speed)
        if h > arrival_depth and arrival_time[jj, ii] < wp.float64(0.0):
            arrival_time[jj, ii] = time

    return store_maxima


def make_capped_momentum(real, module=None):
    """Return the ``@wp.func`` capped_momentum(q, mx, my, zx, zy, bound) for floating type
    ``real``: the momentum (mx, my) of mass q scaled down to the 3-D speed ``bound`` if it is
    faster (the Riemann-invariant max principle of both updates)."""

    @wp.func(module=module)
    def capped_momentum(q: real, mx: real, my: real, zx: real, zy: real, bound: real):
        mz = zx * mx + zy * my
        m2 = mx * mx + my * my + mz * mz
        limit = bound * q
        if m2 > real(0.999) * limit * limit:
            # near or beyond the bound; elsewhere the speed is clearly below it and the square
            # root and division of the exact test are skipped (the same result; 12 % of the
            # single-phase update: they ended its longest chain of dependent operations)
            speed = wp.sqrt(m2) / q
            if speed > bound:
                return mx * (bound / speed), my * (bound / speed)
        return mx, my

    return capped_momentum
