"""Observed order of accuracy on a smooth problem, by successive refinement.

A Gaussian hump of water (amplitude 5 cm, width 3 m) on a 1 m deep lake over a smooth bed bump,
1-D strip of 30 m with walls, t = 1.5 s: the hump splits into two waves that stay smooth (they
would steepen into bores only after about 10 s) and do not reach the walls. With q_N the
conserved J h on N cells and R the average of pairs of fine cells onto the coarse grid,
e_N = ||R q_2N - q_N||_1 and the order is log2(e_N / e_2N). Minmod and MC clip the slope only
at the two crests, so their L1 order approaches 2; first order approaches 1.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import WALLS_ALL, cell_average, cell_centres, make_solver, observed_rates, record, run_until, strip

RESOLUTIONS = (50, 100, 200, 400, 800)
DOMAIN = (-15.0, 15.0)
T_END = 1.5


def bed(x):
    return 0.2 * np.exp(-((x - 3.0) / 3.0) ** 2)


def conserved_depth(cells: int, limiter: str) -> np.ndarray:
    x, dx = cell_centres(*DOMAIN, cells)
    solver = make_solver(strip(bed(x)), dx, limiter=limiter, boundaries=WALLS_ALL, cfl=0.2,
                         dry_depth=1e-6, desingularisation_depth=1e-5)
    level = cell_average(lambda p: 1.0 + 0.05 * np.exp(-(p / 3.0) ** 2), x, dx)
    solver.set_state(strip((level - solver.zc[0]) * solver.c[0]))  # normal depth of the water column
    run_until(solver, T_END)
    q = solver.interior("q")
    assert np.abs(q - q[2]).max() < 1e-12
    assert abs(q[2, 0] - 1.0) < 1e-4 and abs(q[2, -1] - 1.0) < 1e-4, "a wave reached a wall"
    return q[2]


def self_convergence(limiter: str):
    q = [conserved_depth(n, limiter) for n in RESOLUTIONS]
    dx = [(DOMAIN[1] - DOMAIN[0]) / n for n in RESOLUTIONS]
    errors = [float(np.abs(0.5 * (fine[0::2] + fine[1::2]) - coarse).sum() * h)
              for coarse, fine, h in zip(q, q[1:], dx)]
    return errors, observed_rates(errors)


@pytest.mark.parametrize("limiter", ["minmod", "mc"])
def test_second_order_limiters_reach_order_two_on_smooth_flow(limiter):
    errors, orders = self_convergence(limiter)
    record(f"order[{limiter}]", cells=RESOLUTIONS[:-1], l1_differences=errors, orders=orders)
    assert orders[-1] > 1.6, f"{limiter}: observed L1 orders {orders} (successive differences {errors})"
    assert orders[-1] < 2.3, f"{limiter}: order {orders[-1]:.2f} above 2: the test no longer measures the scheme"


def test_first_order_scheme_is_first_order():
    errors, orders = self_convergence("first_order")
    record("order[first_order]", cells=RESOLUTIONS[:-1], l1_differences=errors, orders=orders)
    assert 0.8 < orders[-1] < 1.2, f"first order: observed L1 orders {orders} (successive differences {errors})"
    assert orders[-1] > orders[0], f"first order: orders {orders} should approach 1 from below"
