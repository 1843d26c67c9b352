"""Device-side clock: the CFL step size and the simulated time, without a host round trip.

``choose_dt`` reads the largest signal speed of the last step (``max a/Delta`` over cells,
MODEL §5.4), picks ``dt = cfl / speed`` (capped by ``max_dt`` when > 0), shortens it to land
exactly on ``target``, advances ``time`` and the step counter (steps with dt > 0), and resets the speed accumulator for the next step.
"""

from typing import Any

import warp as wp


@wp.kernel
def choose_dt(
    speed_max: wp.array(dtype=Any),
    time: wp.array(dtype=wp.float64),
    target: wp.array(dtype=wp.float64),
    cfl: wp.float64,
    max_dt: wp.float64,
    dt: wp.array(dtype=wp.float64),
    steps: wp.array(dtype=wp.int64),
):
    speed = wp.float64(0.0)
    for k in range(speed_max.shape[0]):  # one slot per band of rows
        speed = wp.max(speed, wp.float64(speed_max[k]))
        speed_max[k] = speed_max.dtype(0.0)
    step = wp.float64(1.0e300)
    if speed > wp.float64(0.0):
        step = cfl / speed
    if max_dt > wp.float64(0.0):
        step = wp.min(step, max_dt)
    remaining = target[0] - time[0]
    if remaining <= wp.float64(0.0):
        step = wp.float64(0.0)
        remaining = wp.float64(0.0)
    if step >= remaining:
        dt[0] = remaining
        time[0] = target[0]
    else:
        dt[0] = step
        time[0] = time[0] + step
    if dt[0] > wp.float64(0.0):
        steps[0] = steps[0] + wp.int64(1)
