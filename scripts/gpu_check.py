"""GPU correctness check: the same scene on CUDA and on the CPU (float64 reference).

    python scripts/gpu_check.py [--models granular full] [--cuda-options '' '{"fast_math": false}'] [--out FILE]

Runs the embedded chute scene to t = 14 (scaled) on the CPU in float64 and on cuda:0 in float64
and float32, with and without the active region, and prints the relative L1 difference of the
final depth against the CPU reference, the mass change and the wall time. ``full`` is the chute
with the full two-phase model, pore pressure and hypoplasticity active (the values of
scripts/tradeoff.py). Each ``--cuda-options`` entry (WARPFLOW_CUDA_OPTIONS, JSON; '' for the
scene's settings: CUDA fast math on) repeats the CUDA runs compiled with those options, e.g.
'{"fast_math": false}' for IEEE arithmetic.

The CUDA-only Warp of the GPU machine has no CPU compiler, so the CPU reference is computed
here and carried: ``--write-reference .carry/gpu_check_reference.npz`` (no CUDA runs), then on the
GPU machine ``--reference .carry/gpu_check_reference.npz``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warpflow.kernels.limiters import CUDA_OPTIONS_ENV  # noqa: E402
from warpflow.scene import default_scene  # noqa: E402
from warpflow.simulation import Simulation  # noqa: E402

MODELS = {
    "granular": {},
    "full": {"physics.model": "full", "physics.euler_basal": 0.05, "physics.euler": 0.0005,
             "physics.hypoplastic_number": 0.5},
}


def run(device, precision, active, model="granular"):
    sc = default_scene().replace(**{"numerics.precision": precision, "numerics.active_region": active,
                                    "output.snapshots": False, **MODELS[model]})
    sim = Simulation(sc, device=device)
    t0 = time.perf_counter()
    st = sim.run()
    return sim.field("depth"), st, sim.volume() / sim.released_volume - 1, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", nargs="+", default=["granular"], choices=sorted(MODELS))
    ap.add_argument("--cuda-options", nargs="+", default=[""], metavar="JSON",
                    help=f"{CUDA_OPTIONS_ENV} values to compare ('' = the scene's settings)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--write-reference", default=None, metavar="NPZ",
                    help="only run the CPU float64 references and save them (for --reference elsewhere)")
    ap.add_argument("--reference", default=None, metavar="NPZ",
                    help="the CPU float64 references saved by --write-reference (no CPU runs here)")
    args = ap.parse_args(argv)
    rows = []
    saved = dict(np.load(args.reference)) if args.reference else {}
    references = {}
    for model in args.models:
        if args.reference:
            if f"{model}_depth" not in saved:
                raise SystemExit(f"{args.reference} has no reference for model {model!r}; "
                                 f"it has {sorted(k[:-6] for k in saved if k.endswith('_depth'))}")
            ref = saved[f"{model}_depth"]
            steps, dm, wall = (saved[f"{model}_{k}"].item() for k in ("steps", "mass_change", "wall_s"))
        else:
            ref, st, dm, wall = run("cpu", "float64", True, model)
            steps = st.steps
        references.update({f"{model}_depth": ref, f"{model}_steps": steps, f"{model}_mass_change": dm,
                           f"{model}_wall_s": wall})
        rows.append(dict(model=model, device="cpu", precision="float64", active=True, cuda_options="",
                         steps=int(steps), wall_s=float(wall), mass_change=float(dm), rel_l1_vs_cpu64=0.0,
                         reference=args.reference or "computed here"))
        print(json.dumps(rows[-1]), flush=True)
        if args.write_reference:
            continue
        for cuda_options in args.cuda_options:
            os.environ[CUDA_OPTIONS_ENV] = cuda_options
            for precision in ("float64", "float32"):
                for active in (False, True):
                    h, st, dm, wall = run("cuda:0", precision, active, model)
                    rows.append(dict(model=model, device="cuda:0", precision=precision, active=active,
                                     cuda_options=cuda_options, steps=st.steps, wall_s=wall, mass_change=dm,
                                     rel_l1_vs_cpu64=float(np.abs(h - ref).sum() / np.abs(ref).sum())))
                    print(json.dumps(rows[-1]), flush=True)
        os.environ.pop(CUDA_OPTIONS_ENV, None)
    if args.write_reference:
        np.savez_compressed(args.write_reference, **references)
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
