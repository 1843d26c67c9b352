"""Slope limiters for the piecewise-linear reconstruction (MODEL.md §5.2), and the two small
rules both kernels (single_phase, two_phase) share: the limited metric gradient and the
obstructed-face test.

Every limiter has one signature, ``limited_difference(backward, forward) -> real``: it takes the
backward and forward differences of a cell value and returns the limited difference across the
cell, so a face value is ``u +- 0.5 * limited_difference(u - u_left, u_right - u)``. They are
interchangeable at kernel-build time; the choice never becomes a per-cell branch.
"""


import warp as wp

LIMITERS = ("first_order", "minmod", "generalized_minmod", "mc")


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
