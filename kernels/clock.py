"""Device-side clock: the CFL step size and the simulated time, without a host round trip.

``choose_dt`` reads the largest signal speed of the last step (``max a/Delta`` over cells, in
the first ``slots`` elements of ``speed_max``: one per band of rows, SLOT_STRIDE apart,
MODEL §5.4), picks ``dt = cfl / speed`` (capped by ``max_dt`` when > 0), shortens it to land
exactly on ``target``, advances ``time`` and the step counter (steps with dt > 0), and resets the
speed accumulator for the next step (only after a step with dt > 0: a zero step changes nothing,
so the speed it read still holds). ``choose_dt_members`` does the same for each member of a batch
(warpflow/batched.py), each with its own slots, time, target and dt.
"""

from typing import Any

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward only: no adjoint code to compile


@wp.func
def clock_step(
    speed_max: wp.array(dtype=Any),
    first: int,
    count: int,
    time: wp.array(dtype=wp.float64),
    target: wp.array(dtype=wp.float64),
    cfl: wp.float64,
    max_dt: wp.float64,
    dt: wp.array(dtype=wp.float64),
    steps: wp.array(dtype=wp.int64),
    m: int,
):
    """The clock of element ``m`` from its speed slots ``first .. first + count - 1``."""
    speed = wp.float64(0.0)
    for k in range(first, first + count):  # one slot per band of rows
        speed = wp.max(speed, wp.float64(speed_max[k]))
    step = wp.float64(1.0e300)
    if speed > wp.float64(0.0):
        step = cfl / speed
    if max_dt > wp.float64(0.0):
        step = wp.min(step, max_dt)
    remaining = target[m] - time[m]
    if remaining <= wp.float64(0.0):
        step = wp.float64(0.0)
        remaining = wp.float64(0.0)
    if step >= remaining:
        dt[m] = remaining
        time[m] = target[m]
    else:
        dt[m] = step
        time[m] = time[m] + step
    if dt[m] > wp.float64(0.0):
        steps[m] = steps[m] + wp.int64(1)
        # a zero step leaves the state and so its speed as they are: the slots keep it for the
        # next step (a CUDA graph chunk running past its target, a batch member at its target)
        for k in range(first, first + count):
            speed_max[k] = speed_max.dtype(0.0)


@wp.kernel
def choose_dt(
    speed_max: wp.array(dtype=Any),
    slots: int,
    time: wp.array(dtype=wp.float64),
    target: wp.array(dtype=wp.float64),
    cfl: wp.float64,
    max_dt: wp.float64,
    dt: wp.array(dtype=wp.float64),
    steps: wp.array(dtype=wp.int64),
):
    clock_step(speed_max, 0, slots, time, target, cfl, max_dt, dt, steps, 0)


@wp.kernel
def choose_dt_members(
    speed_max: wp.array(dtype=Any),
    slots: int,
    time: wp.array(dtype=wp.float64),
    target: wp.array(dtype=wp.float64),
    cfl: wp.float64,
    max_dt: wp.float64,
    dt: wp.array(dtype=wp.float64),
    steps: wp.array(dtype=wp.int64),
):
    """One clock per batch member m (launch dim = members): its own dt, time, target and step
    count from the first ``slots`` of its own ``speed_max.shape[0] / members`` speed slots."""
    m = wp.tid()
    clock_step(speed_max, m * (speed_max.shape[0] / time.shape[0]), slots, time, target, cfl, max_dt, dt, steps, m)
