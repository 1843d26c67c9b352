"""Thin layers on steep, rugged real terrain keep physical speeds (docs/VERIFICATION.md, BUG-8).

The Colima run (scripts/colima.py) had isolated 0.1 m cells near the summit that kept their depth
while their speed grew by about 6 m/s every second (146 m/s after 40 s), which cut the time step
fivefold. A speed bound that no such cell can meet: a frictionless particle dropping from the
top of the release to the cell, plus the head 2 h_max of a dry-bed rarefaction front
(u = 2 sqrt(g h) from a column h_max deep):  |v| <= sqrt(2 g (z_top - z + 2 h_max)).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from conftest import record

ROOT = Path(__file__).resolve().parents[1]


def test_thin_layers_on_colima_keep_physical_speeds(shared_data):
    """Dry Coulomb (27 deg) on an 800 m x 800 m crop of the Colima 5 m DEM round the scripts'
    paraboloid pile (30 m, radius 55 m; slopes up to 60 deg), 40 s: every cell deeper than 1 cm,
    sampled each second, stays within the bound above (measured: worst ratio 0.93, a 3.7 cm cell at
    68.6 m/s at t = 16 s; before the fix of BUG-8 2.19, a 0.11 m cell at 146 m/s at t = 40 s)."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import colima
    from warpflow.simulation import Simulation

    scene = colima.colima_scene(colima.dem_file(shared_data), "granular", 40.0, "float32")
    x, y = colima.PILE["x"], colima.PILE["y"]
    scene = scene.replace(**{"terrain.crop": (x - 400.0, y - 400.0, x + 400.0, y + 400.0)})
    sim = Simulation(scene, device="cpu")
    z = sim.terrain.z
    vertical = sim.field("vertical_depth")
    top = float((z + vertical).max())
    h_max = float(vertical.max())
    worst, where = 0.0, None
    for t in range(1, 41):
        sim.run(end_time=float(t))
        depth = sim.field("depth")
        speed = sim.field("speed")
        wet = depth > 1e-2
        bound = np.sqrt(2.0 * 9.81 * np.maximum(top - z + 2.0 * h_max, 0.0))
        ratio = np.where(wet, speed / bound, 0.0)
        k = np.unravel_index(np.argmax(ratio), ratio.shape)
        if ratio[k] > worst:
            worst, where = float(ratio[k]), (t, k, float(speed[k]), float(depth[k]))
    record("thin_layers_on_colima", worst_ratio=worst, where=str(where), steps=sim.solver.steps)
    assert worst < 1.0, f"speed beyond the bound: ratio {worst:.2f} at (t, cell, speed, depth) = {where}"
