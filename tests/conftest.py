"""Shared helpers of the numerical-core tests (tests/test_core_*.py).

Every distinct ``SinglePhaseOptions`` value compiles one Warp module per process (about 4 s,
cached on disk afterwards), so the core tests draw their options from the small catalogue
``OPTION_SETS`` below and build solvers through :func:`make_solver`. Grids are small: 1-D
problems are ``ny = 5`` strips with walls on the south and north sides.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from warpflow.kernels.single_phase import SinglePhaseOptions
from warpflow.solver import Boundaries, SinglePhaseParameters, SinglePhaseSolver

# Third-party real terrain lives outside the project (../shared/data, see its README).
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

# The only option sets the core tests compile (each costs one Warp module build per process).
OPTION_SETS = {
    # fluid, potential pressure: the exact discrete lake at rest on any terrain
    ("fluid", "potential", "minmod", "float64"): None,
    ("fluid", "potential", "minmod", "float32"): None,
    # fluid, conservative pressure (the paper's form): dam breaks, conservation, lake on a plane
    ("fluid", "conservative", "minmod", "float64"): None,
    ("fluid", "conservative", "minmod", "float32"): None,
    # order study on a smooth problem
    ("fluid", "conservative", "first_order", "float64"): None,
    ("fluid", "conservative", "mc", "float64"): None,
    # dry granular (Savage-Hutter + Coulomb, hydrostatic K = 1)
    ("granular", "conservative", "minmod", "float64"): None,
    ("granular", "conservative", "minmod", "float32"): None,
}

WALLS_ALL = Boundaries(west=True, east=True, south=True, north=True)
WALLS_STRIP = Boundaries(west=False, east=False, south=True, north=True)  # 1-D strips along X


def options(model: str = "fluid", pressure_form: str = "conservative", limiter: str = "minmod",
            precision: str = "float64") -> SinglePhaseOptions:
    """One of the catalogued option sets (curvature on, KT flux, static-face rule on)."""
    key = (model, pressure_form, limiter, precision)
    if key not in OPTION_SETS:
        raise KeyError(f"option set {key} is not in tests/conftest.py OPTION_SETS; add it there "
                       "(each new set costs a Warp module build)")
    return SinglePhaseOptions(precision=precision, model=model, limiter=limiter, curvature=True,
                              pressure_form=pressure_form)


def make_solver(z, dx, *, model="fluid", pressure_form="conservative", limiter="minmod",
                precision="float64", boundaries=WALLS_ALL, integrator="rk2", dy=None,
                **parameters) -> SinglePhaseSolver:
    """A CPU solver on bed ``z`` (shape (ny, nx)); ``parameters`` go to SinglePhaseParameters."""
    return SinglePhaseSolver(np.asarray(z, dtype=np.float64), dx, dx if dy is None else dy,
                             options(model, pressure_form, limiter, precision),
                             SinglePhaseParameters(**parameters), boundaries, integrator, "cpu")


def run_steps(solver: SinglePhaseSolver, steps: int, t_end: float = 1.0e30) -> None:
    """Advance ``steps`` CFL steps (no output time in the way)."""
    for _ in range(steps):
        solver.step(t_end)


def run_until(solver: SinglePhaseSolver, t_end: float, max_steps: int = 1_000_000) -> int:
    """Advance to exactly ``t_end`` (the last step is shortened); returns the number of steps."""
    n = 0
    while solver.time < t_end and n < max_steps:
        solver.step(t_end)
        n += 1
    assert solver.time == pytest.approx(t_end, rel=0, abs=1e-12 * max(1.0, t_end)), \
        f"stopped at t = {solver.time} after {n} steps, before t_end = {t_end}"
    return n


def strip(profile_x: np.ndarray, ny: int = 5) -> np.ndarray:
    """A 1-D profile along X repeated over ``ny`` rows."""
    return np.repeat(np.asarray(profile_x, dtype=np.float64)[None, :], ny, axis=0)


def read_esri_ascii(path: Path) -> tuple[np.ndarray, float, float, float]:
    """ESRI ASCII grid -> (z south-up [j, i], cellsize, x of cell [0, 0] centre, y likewise).

    Six header lines (ncols, nrows, xllcorner, yllcorner, cellsize, NODATA_value), then rows
    north-up; nodata becomes NaN.
    """
    with open(path) as f:
        header = {}
        for _ in range(6):
            key, value = f.readline().split()
            header[key.lower()] = float(value)
        data = np.loadtxt(f, dtype=np.float64)
    ncols, nrows = int(header["ncols"]), int(header["nrows"])
    assert data.shape == (nrows, ncols), f"{path}: data {data.shape} != header ({nrows}, {ncols})"
    data[data == header["nodata_value"]] = np.nan
    cell = header["cellsize"]
    return data[::-1, :].copy(), cell, header["xllcorner"] + 0.5 * cell, header["yllcorner"] + 0.5 * cell


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real-terrain data folder {SHARED_DATA} is absent (it lives outside the project)")
    return SHARED_DATA
