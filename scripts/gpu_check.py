"""GPU correctness check: the same scene on CUDA and on the CPU (float64 reference).

    python scripts/gpu_check.py [--out DIR]

Runs the embedded chute scene (granular) to t = 14 (scaled) on the CPU in float64 and on
cuda:0 in float64 and float32, with and without the active region, and prints the relative L1
difference of the final depth against the CPU reference, the mass change and the wall time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warpflow.scene import default_scene  # noqa: E402
from warpflow.simulation import Simulation  # noqa: E402


def run(device, precision, active):
    sc = default_scene().replace(**{"numerics.precision": precision, "numerics.active_region": active,
                                    "output.snapshots": False})
    sim = Simulation(sc, device=device)
    t0 = time.perf_counter()
    st = sim.run()
    return sim.field("depth"), st, sim.volume() / sim.released_volume - 1, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    ref, st, dm, wall = run("cpu", "float64", True)
    rows = [dict(device="cpu", precision="float64", active=True, steps=st.steps, wall_s=wall, mass_change=dm,
                 rel_l1_vs_cpu64=0.0)]
    for precision in ("float64", "float32"):
        for active in (False, True):
            h, st, dm, wall = run("cuda:0", precision, active)
            rows.append(dict(device="cuda:0", precision=precision, active=active, steps=st.steps, wall_s=wall,
                             mass_change=dm, rel_l1_vs_cpu64=float(np.abs(h - ref).sum() / np.abs(ref).sum())))
    for r in rows:
        print(json.dumps(r))
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
