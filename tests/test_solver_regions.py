"""Active-region launches and CPU row bands change where and how the kernels run, never what
they compute (issue #6): bitwise the same state as one full-domain, one-thread run."""

from __future__ import annotations

import numpy as np
import pytest

from warpflow import dem
from warpflow.kernels.single_phase import SinglePhaseOptions
from warpflow.solver import Boundaries, SinglePhaseParameters, SinglePhaseSolver

from conftest import options

STEPS = 60


def _granular_run(active_region: bool, threads: int):
    terrain = dem.rugged(64, 48, 2.0, amplitude=1.0, base_slope_deg=20.0, seed=3)
    g = terrain.grid
    s = SinglePhaseSolver(terrain.z, g.dx, g.dy, options("granular", precision="float64"),
                          SinglePhaseParameters(basal_friction_deg=15.0, cfl=0.2, dry_depth=1e-4,
                                                desingularisation_depth=1e-3),
                          Boundaries(False, False, False, False), threads=threads,
                          active_region=active_region)
    pile = dem.paraboloid_cap(g, g.x0 + 40.0, g.y0 + 48.0, 12.0, 12.0, 3.0)
    s.set_state(pile)
    for _ in range(STEPS):
        s.step(1e30)
    return s


@pytest.mark.parametrize("active_region, threads", [(True, 1), (False, 2), (True, 2)])
def test_regions_and_bands_change_nothing(active_region, threads):
    """A granular pile collapsing over rugged terrain (open sides, float64), 60 steps: the active
    region (the wet cells' bounding box plus a halo) and two row bands in worker threads give the
    bitwise same depth, velocity and time as the full domain on one thread."""
    reference = _granular_run(False, 1)
    other = _granular_run(active_region, threads)
    assert other.time == reference.time
    assert np.array_equal(other.depth(), reference.depth())
    for a, b in zip(other.velocity(), reference.velocity()):
        assert np.array_equal(a, b)
    # the flow covered only part of the grid, so the active region really was smaller
    assert (reference.depth() > 0).mean() < 0.8
