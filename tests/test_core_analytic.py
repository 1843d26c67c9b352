"""The solver against exact solutions: L1 errors under grid refinement and observed rates.

All runs: minmod, rk2, CFL 0.2, dry tolerance 1e-6 and desingularisation depth 1e-5 of the depth
scale (1 m), curvature on (zero on these planes), float64, 1-D strips of 5 rows with walls on
the south and north sides. Errors are L1 norms over the grid's horizontal coordinate against the
exact cell averages; rates are log2 of successive error ratios (grids refined by 2).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from warpflow import analytic

from conftest import (ANALYTIC_NUMERICS, WALLS_ALL, cell_average, cell_centres, make_solver,
                      observed_rates, record, run_until, strip, strip_row)

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "mangeney_convergence.py"


def load_script():
    spec = importlib.util.spec_from_file_location("mangeney_convergence", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ----------------------------------------------------------------------------- fluid dam breaks

DAM_DOMAIN = (-10.0, 15.0)  # h_l = 1 m: at t = 1.2 s the rear is at -3.8 m, the fronts below 7.6 m
DAM_TIME = 1.2
DAM_RESOLUTIONS = (100, 200, 400)


def dam_break_errors(h_right: float):
    """L1 errors of h and of h u against Stoker's solution (Ritter's for h_right = 0)."""
    errors_h, errors_q = [], []
    for cells in DAM_RESOLUTIONS:
        x, dx = cell_centres(*DAM_DOMAIN, cells)
        solver = make_solver(strip(np.zeros(cells)), dx, boundaries=WALLS_ALL, **ANALYTIC_NUMERICS)
        solver.set_state(strip(np.where(x < 0.0, 1.0, h_right)))
        run_until(solver, DAM_TIME)
        h = strip_row(solver.depth())
        q = h * strip_row(solver.velocity()[0])
        assert h[0] == pytest.approx(1.0, abs=1e-12) and h[-1] == pytest.approx(h_right, abs=1e-12), \
            "a wave reached a wall: the domain is too short for the exact solution"
        exact_h = cell_average(lambda p: analytic.stoker(p, DAM_TIME, 1.0, h_right)[0], x, dx)
        exact_q = cell_average(lambda p: np.prod(analytic.stoker(p, DAM_TIME, 1.0, h_right), axis=0), x, dx)
        errors_h.append(float(np.abs(h - exact_h).sum() * dx))
        errors_q.append(float(np.abs(q - exact_q).sum() * dx))
    return errors_h, errors_q


def test_ritter_dry_bed_dam_break_converges():
    errors_h, errors_q = dam_break_errors(0.0)
    rates_h, rates_q = observed_rates(errors_h), observed_rates(errors_q)
    record("ritter", cells=DAM_RESOLUTIONS, l1_h=errors_h, l1_q=errors_q, rate_h=rates_h, rate_q=rates_q)
    assert errors_h[-1] < 0.05, f"L1(h) = {errors_h}"
    assert min(rates_h) >= 0.7 and min(rates_q) >= 0.7, f"rates L1(h) {rates_h}, L1(hu) {rates_q} (errors {errors_h})"


def test_stoker_wet_bed_dam_break_converges():
    errors_h, errors_q = dam_break_errors(0.1)
    rates_h, rates_q = observed_rates(errors_h), observed_rates(errors_q)
    record("stoker", cells=DAM_RESOLUTIONS, l1_h=errors_h, l1_q=errors_q, rate_h=rates_h, rate_q=rates_q)
    assert errors_h[-1] < 0.05, f"L1(h) = {errors_h}"
    assert all(0.8 <= r <= 1.4 for r in rates_h + rates_q), (
        f"shock-limited rates should be about 1: L1(h) {rates_h}, L1(hu) {rates_q} (errors {errors_h})")


# ----------------------------------------------------------------------------- granular on an incline


def test_mangeney_granular_dam_break_converges():
    """theta = 35 deg, delta = 20 deg, h0 = 1 m, t = 2 s (the study of scripts/mangeney_convergence.py)."""
    rows = load_script().convergence_table((120, 240, 480), 2.0)
    errors = [r["l1_depth"] for r in rows]
    fronts = [r["front_error"] for r in rows]
    rates = observed_rates(errors)
    record("mangeney", cells=[r["cells"] for r in rows], l1_h=errors, rate_h=rates, front_error=fronts)
    assert errors[-1] < 0.08, f"L1(h) = {errors}"
    assert min(rates) >= 0.8, f"L1(h) rates {rates} (errors {errors})"
    assert abs(fronts[2]) < abs(fronts[1]) < abs(fronts[0]) < 2.5, f"front position errors {fronts} m"


def test_mangeney_script_quick(capsys):
    rows = load_script().main(["--quick"])
    table = capsys.readouterr().out
    errors = [r["l1_depth"] for r in rows]
    record("mangeney_script_quick", l1_h=errors)
    assert [r["cells"] for r in rows] == [36, 72, 144] and f"{errors[-1]:12.4e}" in table
    assert errors[0] > errors[1] > errors[2], f"quick-grid L1(h) must fall under refinement: {errors}"


CAP = dict(h_c0=1.0, half_length0=10.0, theta_deg=35.0, delta_deg=20.0)  # tan35 - tan20 = 0.336 >= 2 h/L = 0.2
CAP_TIME = 2.0
CAP_RESOLUTIONS = (50, 100, 200, 400)


def test_savage_hutter_cap_converges():
    """Parabolic cap released at rest at s = 0; at t = 2 s it spans s = 2.5 .. 18.4 m (X = 2 .. 15)."""
    theta = CAP["theta_deg"]

    def exact(x, t):
        return analytic.savage_hutter_cap(analytic.grid_to_slope(x, theta), t, **CAP)[0]

    errors, volume_changes, row_spreads = [], [], []
    for cells in CAP_RESOLUTIONS:
        x, dx = cell_centres(-12.0, 20.0, cells)
        solver = make_solver(strip(-x * math.tan(math.radians(theta))), dx, model="granular",
                             basal_friction_deg=CAP["delta_deg"], boundaries=WALLS_ALL, **ANALYTIC_NUMERICS)
        solver.set_state(strip(cell_average(lambda p: exact(p, 0.0), x, dx)))
        volume0 = solver.volume()
        run_until(solver, CAP_TIME)
        depth = solver.depth()
        row_spreads.append(float(np.abs(depth - depth[2]).max()))
        h = strip_row(depth)
        errors.append(float(np.abs(h - cell_average(lambda p: exact(p, CAP_TIME), x, dx)).sum() * dx))
        volume_changes.append(abs(solver.volume() / volume0 - 1.0))
    rates = observed_rates(errors)
    record("savage_hutter_cap", cells=CAP_RESOLUTIONS, l1_h=errors, rate_h=rates, volume_change=volume_changes,
           row_spread=row_spreads)
    assert max(volume_changes) < 1e-12, f"relative volume changes {volume_changes}"
    assert errors[-1] < 0.01, f"L1(h) = {errors}"
    assert min(rates) >= 1.2, f"L1(h) rates {rates} (errors {errors})"
