"""Shared helpers of the numerical-core tests (tests/test_core_*.py).

Every distinct ``SinglePhaseOptions`` value compiles one Warp module per process (about 4 s,
cached on disk afterwards), so the core tests draw their options from the small catalogue
``OPTION_SETS`` and build solvers through :func:`make_solver`. Grids are small: 1-D problems
are ``ny = 5`` strips with walls on the south and north sides.

``KNOWN_BUGS`` names the solver defects the verification found and that the tree still has
(docs/VERIFICATION.md has the reproductions, and the history of those already fixed). A test
that fails because of one is marked ``xfail(strict=True)`` with its id, so it keeps measuring
and turns into a failure (XPASS) the day the defect is fixed: then remove the marker.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from warpflow.kernels.single_phase import SinglePhaseOptions
from warpflow.solver import Boundaries, SinglePhaseParameters, SinglePhaseSolver

# Third-party real terrain lives outside the project (../shared/data, see its README there).
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

# The only option sets the core tests compile: (model, pressure_form, limiter, precision).
# All have curvature on, the KT flux, hydrostatic K and the static-face rule (granular).
OPTION_SETS = frozenset({
    ("fluid", "potential", "minmod", "float64"),  # exact discrete lake at rest on any terrain
    ("fluid", "potential", "minmod", "float32"),
    ("fluid", "conservative", "minmod", "float64"),  # the paper's pressure: dam breaks, lakes on planes
    ("fluid", "conservative", "minmod", "float32"),
    ("fluid", "conservative", "first_order", "float64"),  # order study
    ("fluid", "conservative", "mc", "float64"),
    ("granular", "conservative", "minmod", "float64"),  # Savage-Hutter + Coulomb, K = 1
    ("granular", "conservative", "minmod", "float32"),
})

PRECISIONS = ("float64", "float32")

WALLS_ALL = Boundaries(west=True, east=True, south=True, north=True)

# Numerics of the analytic comparisons: CFL 0.2, dry and desingularisation depths 1e-6 and 1e-5
# of the 1 m depth scale.
ANALYTIC_NUMERICS = dict(cfl=0.2, dry_depth=1e-6, desingularisation_depth=1e-5)

KNOWN_BUGS: dict[str, str] = {}  # none open: BUG-7 fixed (docs/VERIFICATION.md)


def known_bug(*ids: str):
    """``xfail(strict=True)`` for a test that fails because of the named KNOWN_BUGS."""
    return pytest.mark.xfail(strict=True, reason="; ".join(KNOWN_BUGS[i] for i in ids))


def options(model: str = "fluid", pressure_form: str = "conservative", limiter: str = "minmod",
            precision: str = "float64") -> SinglePhaseOptions:
    """One of the catalogued option sets (refuses others: each costs a Warp module build)."""
    key = (model, pressure_form, limiter, precision)
    if key not in OPTION_SETS:
        raise KeyError(f"option set {key} is not in tests/conftest.py OPTION_SETS; add it there")
    return SinglePhaseOptions(precision=precision, model=model, limiter=limiter, curvature=True,
                              pressure_form=pressure_form)


def make_solver(z, dx, *, model="fluid", pressure_form="conservative", limiter="minmod",
                precision="float64", boundaries=WALLS_ALL, integrator="rk2", dy=None,
                **parameters) -> SinglePhaseSolver:
    """A CPU solver on bed ``z`` [(ny, nx)]; ``parameters`` go to SinglePhaseParameters."""
    return SinglePhaseSolver(np.asarray(z, dtype=np.float64), dx, dx if dy is None else dy,
                             options(model, pressure_form, limiter, precision),
                             SinglePhaseParameters(**parameters), boundaries, integrator, "cpu")


def run_steps(solver: SinglePhaseSolver, steps: int) -> None:
    """Advance ``steps`` CFL steps with no output time in the way."""
    for _ in range(steps):
        solver.step(1.0e30)


def run_until(solver: SinglePhaseSolver, t_end: float, max_steps: int = 200_000) -> int:
    """Advance to exactly ``t_end`` (the last step is shortened); returns the number of steps."""
    steps = 0
    while solver.time < t_end and steps < max_steps:
        solver.step(t_end)
        steps += 1
    assert solver.time == t_end, f"stopped at t = {solver.time} after {steps} steps, before {t_end}"
    return steps


def strip(profile_x, ny: int = 5) -> np.ndarray:
    """A 1-D profile along X repeated over ``ny`` rows."""
    return np.repeat(np.asarray(profile_x, dtype=np.float64)[None, :], ny, axis=0)


def strip_row(field: np.ndarray, tolerance: float = 1e-12) -> np.ndarray:
    """The middle row of a strip, after checking that the rows agree to ``tolerance`` (relative)."""
    spread = float(np.abs(field - field[field.shape[0] // 2]).max())
    assert spread <= tolerance * max(1.0, float(np.abs(field).max())), f"strip rows differ by {spread:.3e}"
    return field[field.shape[0] // 2]


def cell_centres(a: float, b: float, n: int) -> tuple[np.ndarray, float]:
    dx = (b - a) / n
    return a + dx * (np.arange(n) + 0.5), dx


def cell_average(f, x: np.ndarray, dx: float, samples: int = 16) -> np.ndarray:
    """Average of the vectorised f over each cell [x - dx/2, x + dx/2] (midpoint rule)."""
    offsets = ((np.arange(samples) + 0.5) / samples - 0.5) * dx
    points = x[:, None] + offsets[None, :]
    return np.asarray(f(points.ravel()), dtype=np.float64).reshape(points.shape).mean(axis=1)


def observed_rates(errors) -> list[float]:
    """log2 of successive error ratios (grids refined by 2)."""
    return [math.log2(errors[k] / errors[k + 1]) for k in range(len(errors) - 1)]


def read_esri_ascii(path: Path) -> tuple[np.ndarray, float, float, float]:
    """ESRI ASCII grid -> (z [j, i] south-up, cellsize, X and Y of the centre of cell [0, 0]).

    Six header lines (ncols, nrows, xllcorner, yllcorner, cellsize, NODATA_value), then rows
    north-up; nodata becomes NaN.
    """
    with open(path) as f:
        header = {}
        for _ in range(6):
            key, value = f.readline().split()
            header[key.lower()] = float(value)
        data = np.loadtxt(f, dtype=np.float64)
    nrows, ncols = int(header["nrows"]), int(header["ncols"])
    assert data.shape == (nrows, ncols), f"{path}: data {data.shape} != header ({nrows}, {ncols})"
    data[data == header["nodata_value"]] = np.nan
    cell = header["cellsize"]
    return data[::-1, :].copy(), cell, header["xllcorner"] + 0.5 * cell, header["yllcorner"] + 0.5 * cell


def record(test: str, **values) -> None:
    """Print measured values; with WARPFLOW_VERIFICATION_LOG=path also append them as one JSON
    line there (how the tables of docs/VERIFICATION.md are regenerated)."""
    print(f"MEASURED {test}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
    path = os.environ.get("WARPFLOW_VERIFICATION_LOG")
    if path:
        with open(path, "a") as f:
            f.write(json.dumps({"test": test, **values}, default=float) + "\n")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real-terrain folder {SHARED_DATA} is absent (third-party data kept outside the project)")
    return SHARED_DATA
