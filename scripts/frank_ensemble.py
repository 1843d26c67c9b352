"""Frank Slide friction study as an ensemble: basal friction angle 10-25 degrees on a Dask cluster.

    python scripts/frank_ensemble.py [--members 16] [--end-time 100] [--workers 2] [-o OUTDIR] [--data DIR]
        [--device cpu|cuda] [--gpus 0,1] [--precision float32|float64] [--batch-size N] [--no-batched]

The full study (16 members, delta = 10, 11, ..., 25 degrees, 100 s simulated, 2 local Dask workers):

    python scripts/frank_ensemble.py -o frank_ensemble_out

Data and scene: as scripts/frank_slide.py (Frankslide_topography.asc and Frankslide_pile.asc in
``../shared/data/frankslide``, 201 x 201 cells at 20 m, no CRS: local metres; dry Coulomb, CFL 0.2,
dry tolerance 1 mm). The design is ``physics.basal_friction_angle=10:25:N`` (a grid), run by
`warpflow.ensemble.run_ensemble` on a `distributed.LocalCluster` of ``--workers`` processes
(``--workers 0``: serially in this process), each worker stepping its batch of members together
(docs/ENSEMBLES.md "Batched members"; ``--no-batched``: one after another), then aggregated
(`warpflow.aggregate`: probability of maximum depth above 1, 5 and 10 m, mean and percentiles)
into ``OUTDIR/aggregate/``.

Calibration stand-in: the data holds no mapped deposit of the 1903 event, so this is a twin
experiment. The deposit_depth map of the member closest to delta = 15 degrees is copied to
``OUTDIR/observed_stand_in_deposit.tif`` and every member is scored against it
(`warpflow.calibrate`, ``footprint="deposit_depth"``): that member must rank first with
CSI = 1, no runout difference and zero deposit RMSE, and the table shows how fast the scores
fall off with delta. Replace ``--observed`` by a mapped deposit (raster or polygon) for a real
calibration: ``warpflow calibrate OUTDIR --observed deposit.geojson``.

Rerunning the same command skips the complete members (summary.json present).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import frank_slide  # noqa: E402  (data files and the scene of scripts/frank_slide.py)

DEFAULT_MEMBERS = 16
ANGLE_RANGE = (10.0, 25.0)  # degrees
STAND_IN_ANGLE = 15.0  # degrees
THRESHOLDS = (1.0, 5.0, 10.0)  # m


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--members", type=int, default=DEFAULT_MEMBERS,
                    help=f"members, evenly spaced over delta = {ANGLE_RANGE[0]:g}..{ANGLE_RANGE[1]:g} deg "
                         f"(default {DEFAULT_MEMBERS})")
    ap.add_argument("--end-time", type=float, default=frank_slide.END_TIME, help="simulated seconds (default 100)")
    ap.add_argument("--workers", type=int, default=2, help="local Dask workers (default 2; 0 = serially)")
    ap.add_argument("--gpus", default=None, help="pin worker k to cuda:GPUS[k], e.g. 0,1 (with --device cuda)")
    ap.add_argument("-o", "--output", default="frank_ensemble_out", help="ensemble directory")
    ap.add_argument("--data", default=str(frank_slide.DEFAULT_DATA), help="shared data folder holding frankslide/")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--precision", choices=("float32", "float64"), default="float32")
    ap.add_argument("--batch-size", type=int, default=None,
                    help="members per Dask task (default: the members split evenly over the workers)")
    ap.add_argument("--no-batched", dest="batched", action="store_false",
                    help="run the members of a task one after another instead of stepping them together")
    ap.add_argument("--no-png", dest="png", action="store_false", help="no PNG pictures")
    args = ap.parse_args(argv)

    from warpflow.aggregate import aggregate
    from warpflow.calibrate import calibrate, calibration_text
    from warpflow.dem.raster import RasterWarning
    from warpflow.ensemble import (build_members, make_design, parse_vary, prepare_ensemble_dir, result_line,
                                   run_ensemble, write_report)

    try:
        topography, pile = frank_slide.data_files(Path(args.data))
    except FileNotFoundError as exc:
        print(f"frank_ensemble: skipped: {exc}", file=sys.stderr)
        return {"skipped": str(exc)}
    out = Path(args.output)
    base = frank_slide.frank_scene(topography, pile, STAND_IN_ANGLE, args.end_time, args.precision)
    lo, hi = ANGLE_RANGE
    factors = [parse_vary(f"physics.basal_friction_angle={lo:g}:{hi:g}:{args.members}", base)]
    design = make_design(factors, "grid")
    members = build_members(base, design, out)
    prepare_ensemble_dir(out, design, members)
    gpus = [int(g) for g in args.gpus.split(",")] if args.gpus else None
    workers = args.workers or None
    print(f"Frank Slide ensemble: {len(members)} members, delta = "
          f"{', '.join(f'{m.parameters[factors[0].key]:g}' for m in members)} deg, {args.end_time:g} s simulated, "
          f"{'%d Dask workers' % workers if workers else 'serially'}, {args.device}, {args.precision} -> {out}",
          flush=True)

    t0 = time.perf_counter()
    with warnings.catch_warnings():  # no CRS: local metres (said in the docstring)
        warnings.simplefilter("ignore", RasterWarning)
        results = run_ensemble(members, workers=workers, gpus=gpus, device=args.device, batch_size=args.batch_size,
                               batched=args.batched, on_result=lambda r: print("  " + result_line(r), flush=True))
    run_s = time.perf_counter() - t0
    report = write_report(out, results, {"design": design.kind, "script": "scripts/frank_ensemble.py"})
    t1 = time.perf_counter()
    agg = aggregate(out, thresholds=THRESHOLDS, png=args.png)
    aggregate_s = time.perf_counter() - t1

    done = [m for m in members if (m.outdir / "summary.json").is_file()]
    calibration = None
    if done:
        stand_in = min(done, key=lambda m: abs(m.parameters[factors[0].key] - STAND_IN_ANGLE))
        observed = out / "observed_stand_in_deposit.tif"
        shutil.copyfile(stand_in.outdir / "deposit_depth.tif", observed)
        calibration = calibrate(out, observed, footprint="deposit_depth", png=args.png)
        print(f"calibration stand-in: the deposit of {stand_in.name} (delta = "
              f"{stand_in.parameters[factors[0].key]:g} deg), copied to {observed}")
        print(calibration_text(calibration))
    total_s = time.perf_counter() - t0
    print(f"members: {report['done']} run, {report['skipped']} complete before, {report['failed']} failed; "
          f"running {run_s:.3g} s, aggregation {aggregate_s:.3g} s, total {total_s:.3g} s; "
          f"aggregate in {out / 'aggregate'}, calibration in {out / 'calibration'}")
    summary = {"members": len(members), "end_time_s": args.end_time, "workers": workers, "device": args.device,
               "batched": args.batched, "batch_size": args.batch_size,
               "run_s": run_s, "aggregate_s": aggregate_s, "total_s": total_s, "report": report,
               "aggregate_files": agg["files"],
               "best": calibration["best"][0]["member"] if calibration and calibration["best"] else None}
    (out / "frank_ensemble.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return summary


if __name__ == "__main__":
    main()
