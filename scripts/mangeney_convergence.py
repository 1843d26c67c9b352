"""Grid convergence of the granular dam break on an incline (Mangeney, Heinrich & Roche 2000).

Dry granular model (Savage-Hutter, K = 1, Coulomb friction delta = 20 deg) on the plane
z = -X tan(35 deg): a reservoir of normal thickness h0 = 1 m fills X < 0 and the bed is dry for
X > 0, in a 1-D strip (5 rows, walls south and north, open ends). The analytic reservoir is
infinite and slides rigidly (h = h0, u = m t); the numerical one ends at the west boundary,
whatever that boundary does can reach only s < s_west + c0 t + m t^2 / 2 (the fastest
characteristic, u + c0), so the error is measured ahead of that point plus a 2 m margin. The
solver's depth is compared with `warpflow.analytic.mangeney` mapped to the grid's horizontal
coordinate (X = s cos(theta)) at t = 2 s.

Prints, per grid: N (cells along X), dx [m], the L1 error of h [m^2] against the exact cell
averages over the measured window, its observed rate, the front position error [m] (front: the
east face of the last cell with h > 1e-3 h0) and the wall time. ``--quick`` runs tiny grids for
0.5 s (the test suite's smoke test).

    python scripts/mangeney_convergence.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from warpflow import analytic
from warpflow.kernels.single_phase import SinglePhaseOptions
from warpflow.solver import Boundaries, SinglePhaseParameters, SinglePhaseSolver

THETA_DEG, DELTA_DEG, H0 = 35.0, 20.0, 1.0
X_MIN, X_MAX = -18.0, 18.0  # the dam X = 0 is a cell face for every even N; at t = 2 s the front is at 13.7 m
ROWS = 5  # a 1-D strip: walls on the south and north sides
FRONT_DEPTH = 1e-3 * H0
OPTIONS = SinglePhaseOptions(precision="float64", model="granular", limiter="minmod", curvature=True,
                             pressure_form="conservative")
PARAMETERS = SinglePhaseParameters(basal_friction_deg=DELTA_DEG, cfl=0.2, dry_depth=1e-6 * H0,
                                   desingularisation_depth=1e-5 * H0)


def exact_depth_average(x: np.ndarray, dx: float, t: float, samples: int = 16) -> np.ndarray:
    """Cell averages over [x - dx/2, x + dx/2] of the exact normal depth (midpoint rule)."""
    points = x[:, None] + ((np.arange(samples) + 0.5) / samples - 0.5)[None, :] * dx
    s = analytic.grid_to_slope(points.ravel(), THETA_DEG)
    h, _ = analytic.mangeney(s, t, H0, THETA_DEG, DELTA_DEG)
    return h.reshape(points.shape).mean(axis=1)


def window_start(t: float, margin: float = 2.0) -> float:
    """Grid X beyond which the west boundary cannot have acted by time t."""
    theta = math.radians(THETA_DEG)
    c0 = math.sqrt(9.81 * math.cos(theta) * H0)
    m = analytic.mangeney_acceleration(THETA_DEG, DELTA_DEG)
    s_west = float(analytic.grid_to_slope(X_MIN, THETA_DEG))
    return float(analytic.slope_to_grid(s_west + c0 * t + 0.5 * m * t * t + margin, THETA_DEG))


def run_case(cells: int, t_end: float) -> dict:
    """One resolution: returns N, dx, L1(h), front error, steps, wall time and the profiles."""
    dx = (X_MAX - X_MIN) / cells
    x = X_MIN + dx * (np.arange(cells) + 0.5)
    z = np.repeat((-x * math.tan(math.radians(THETA_DEG)))[None, :], ROWS, axis=0)
    solver = SinglePhaseSolver(z, dx, dx, OPTIONS, PARAMETERS,
                               Boundaries(west=False, east=False, south=True, north=True), "rk2", "cpu")
    solver.set_state(np.repeat(exact_depth_average(x, dx, 0.0)[None, :], ROWS, axis=0))
    wall0 = time.perf_counter()
    steps = 0
    while solver.time < t_end:
        solver.step(t_end)
        steps += 1
    wall = time.perf_counter() - wall0
    h = solver.depth()[ROWS // 2]
    h_exact = exact_depth_average(x, dx, t_end)
    window = x - 0.5 * dx >= window_start(t_end)
    front = float(x[h > FRONT_DEPTH].max() + 0.5 * dx)
    front_exact = float(analytic.slope_to_grid(analytic.mangeney_front(t_end, H0, THETA_DEG, DELTA_DEG), THETA_DEG))
    return {"cells": cells, "dx": dx, "l1_depth": float(np.abs(h - h_exact)[window].sum() * dx),
            "front_error": front - front_exact, "steps": steps, "wall_time": wall,
            "x": x, "depth": h, "exact_depth": h_exact}


def convergence_table(resolutions, t_end: float) -> list[dict]:
    rows = [run_case(n, t_end) for n in resolutions]
    for coarse, fine in zip(rows, rows[1:]):
        fine["l1_rate"] = math.log(coarse["l1_depth"] / fine["l1_depth"]) / math.log(coarse["dx"] / fine["dx"])
    return rows


def format_table(rows, t_end: float) -> str:
    lines = [f"Mangeney et al. (2000) dam break, theta = {THETA_DEG:g} deg, delta = {DELTA_DEG:g} deg, "
             f"h0 = {H0:g} m, t = {t_end:g} s, L1 over X >= {window_start(t_end):.2f} m (minmod, rk2, CFL 0.2, float64)",
             f"{'N':>6} {'dx [m]':>9} {'L1(h) [m^2]':>12} {'L1 rate':>8} {'front err [m]':>14} "
             f"{'steps':>6} {'wall [s]':>9}"]
    for r in rows:
        rate = f"{r['l1_rate']:8.3f}" if "l1_rate" in r else f"{'-':>8}"
        lines.append(f"{r['cells']:6d} {r['dx']:9.4f} {r['l1_depth']:12.4e} {rate} {r['front_error']:14.3f} "
                     f"{r['steps']:6d} {r['wall_time']:9.2f}")
    return "\n".join(lines)


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny grids, t = 0.5 s (smoke test)")
    args = parser.parse_args(argv)
    resolutions, t_end = ((36, 72, 144), 0.5) if args.quick else ((120, 240, 480), 2.0)
    rows = convergence_table(resolutions, t_end)
    print(format_table(rows, t_end))
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
