"""The ``warpflow`` command line.

    warpflow run SCENE.toml -o OUTDIR [--device cpu|cuda] [--precision float32|float64] [--set k=v ...] [--resume]
        [--accuracy fast|balanced|reference]   numerics preset (warpflow/presets.py), before --set; also demo
    warpflow run --dem DEM --release RELEASE [--model granular|fluid] -o OUTDIR [...]   no scene file
    warpflow demo -o OUTDIR [--resume]   the paper's curved chute (embedded scene), no input files
    warpflow info [SCENE.toml]       versions, devices, kernel cache; a scene's derived numbers
    warpflow ensemble SCENE.toml -o OUTDIR --vary KEY=SPEC ... [--design grid|lhs|sobol] [--samples N] [--workers N]
    warpflow calibrate OUTDIR --observed RASTER_OR_POLYGON [--score csi|runout|depth_rmse] [--tolerance T]

Exit status (README "When things go wrong"): 0 the run is complete (summary.json written);
2 a user error (bad scene, bad input file, unwritable output or disk full, unavailable device,
nothing to resume, a non-finite state), with a one-paragraph message and never a traceback;
130 / 143 stopped by SIGINT / SIGTERM after a step, with a checkpoint to ``--resume`` from.
``warpflow ensemble``: 0 every member complete, 3 some members failed (listed; error.txt each).
Warnings (a DEM without CRS, a reprojection) are one ``warpflow: warning:`` line each.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import sys
import textwrap
import warnings

USER_ERROR = 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="warpflow", description="Debris flows on real terrain (NVIDIA Warp).")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp):
        sp.add_argument("-o", "--output", required=True, help="output directory (created if needed)")
        sp.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
        sp.add_argument("--precision", choices=("float32", "float64"), default=None,
                        help="override numerics.precision")
        sp.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override any scene key, e.g. --set physics.basal_friction_angle=20")
        sp.add_argument("--accuracy", default=None, metavar="PRESET",
                        help="numerics preset fast, balanced or reference (docs/ACCURACY.md), applied "
                             "before --set")
        sp.add_argument("--progress", choices=("auto", "always", "never"), default=None)
        sp.add_argument("--resume", action="store_true",
                        help="continue the unfinished run in OUTDIR from its newest checkpoint")

    run = sub.add_parser("run", help="run a scene file, or a DEM and a release with defaults (--dem)")
    run.add_argument("scene", nargs="?", default=None, help="scene TOML file (or give --dem and --release)")
    run.add_argument("--dem", default=None, help="DEM raster: run it without a scene file (warpflow/quick_scene.py)")
    run.add_argument("--release", default=None,
                     help="with --dem: release thickness raster, or polygon file (.geojson, .json, .shp)")
    run.add_argument("--model", choices=("granular", "fluid"), default=None, help="with --dem: physics.model "
                     "(default granular)")
    common(run)
    demo = sub.add_parser("demo", help="run the embedded default scene (curved chute, paper §3.2)")
    common(demo)
    info = sub.add_parser("info", help="versions, devices, kernel cache; with a scene, its derived numbers")
    info.add_argument("scene", nargs="?", help="optional scene TOML file")
    info.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE")
    _ensemble_parsers(sub)
    return p


def _paragraph(message: str) -> str:
    # Paths and key names are never broken across lines (a test or a user may copy them).
    return textwrap.fill(" ".join(str(message).split()), width=100, subsequent_indent="  ",
                         break_long_words=False, break_on_hyphens=False)


def _fail(message: str, status: int = USER_ERROR) -> int:
    print("warpflow: error: " + _paragraph(message), file=sys.stderr)
    return status


def _warnings_as_lines(show_other):
    """A warnings.showwarning: warnings for the user (a DEM without CRS, a reprojection) become
    one 'warpflow: warning:' paragraph each; deprecations go where they went before."""
    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, (DeprecationWarning, PendingDeprecationWarning)):
            return show_other(message, category, filename, lineno, file, line)
        print("warpflow: warning: " + _paragraph(str(message)), file=sys.stderr)

    return show


def _resume_command(argv) -> str:
    words = list(sys.argv[1:] if argv is None else argv)
    if "--resume" not in words:
        words.append("--resume")
    return "warpflow " + shlex.join(words)


def _check_device(device: str):
    """Refuse a device this machine does not have, with the list of those it has."""
    from ._warp import init_warp

    wp = init_warp()
    try:
        wp.get_device(device)
    except Exception:
        names = ", ".join(d.alias for d in wp.get_devices())
        raise _UserError(f"device '{device}' is not available on this machine; available: {names}. "
                         "Use --device cpu to run on the CPU.") from None


class _UserError(Exception):
    pass


def _user_errors():
    from .checkpoint import CheckpointError
    from .ensemble import EnsembleError
    from .outputs import OutputError
    from .scene import SceneError
    from .simulation import SimulationError

    errors = [SceneError, OutputError, SimulationError, CheckpointError, EnsembleError, _UserError, FileNotFoundError]
    try:
        from .dem.raster import RasterError

        errors.append(RasterError)
    except ImportError:
        pass
    return tuple(errors)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("default", UserWarning)
        warnings.showwarning = _warnings_as_lines(warnings.showwarning)
        return _main(args, argv)


def _main(args, argv) -> int:
    user_errors = _user_errors()
    from .outputs import RunInterrupted

    try:
        if args.command == "info":
            return _info(args)
        if args.command in ("ensemble", "calibrate"):
            return _ensemble(args) if args.command == "ensemble" else _calibrate(args)
        from .outputs import run_to_directory
        from .scene import default_scene, load_scene

        from .quick_scene import describe, scene_for_run_args

        if args.accuracy is not None:  # the preset first, so that every --set wins over it
            from .presets import preset_overrides

            args.overrides = [*preset_overrides(args.accuracy), *args.overrides]
        quick = scene_for_run_args(args) if args.command == "run" else None  # --dem DEM --release R
        if quick is not None:
            print(describe(quick, args.output), flush=True)
        scene = quick if quick is not None else default_scene() if args.command == "demo" else load_scene(args.scene)
        if args.overrides and quick is None:
            from .scene import parse_scene

            scene = parse_scene(scene.to_dict(), overrides=args.overrides, source=str(scene.source))
        _check_device(args.device)
        summary = run_to_directory(scene, args.output, device=args.device, precision=args.precision,
                                   progress=args.progress, resume=args.resume, handle_signals=True)
    except user_errors as exc:
        return _fail(str(exc))
    except RunInterrupted as exc:
        print("warpflow: " + _paragraph(f"{exc}. Resume with: {_resume_command(argv)}"), file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        return _fail(f"interrupted by {signal.Signals(signum).name} at once (a second signal, or one outside the "
                     "time stepping): no new checkpoint was written and the run is unfinished. If the output "
                     f"directory holds a checkpoint from earlier, continue with: {_resume_command(argv)}",
                     status=128 + signum)
    s = summary
    resumed = s["extra"].get("resumed_from")
    print(f"warpflow: {s['steps']} steps to t = {s['simulated_time']:.6g} s in {s['wall_time']:.3g} s "
          f"({s['cell_updates_per_second']:.3g} cell-updates/s, {s['device']}, {s['precision']}); "
          f"mass change {s['relative_mass_change']:.2e}; outputs in {args.output}"
          + (f" (resumed at step {resumed['step']})" if resumed else ""))
    if s["extra"].get("footprint"):
        from .maps import footprint_text

        print(f"warpflow: {footprint_text(s['extra']['footprint'])}")
    return 0


def _info(args) -> int:
    import platform

    import numpy

    from . import __version__

    lines = {"warpflow": __version__, "python": platform.python_version(), "numpy": numpy.__version__}
    for mod in ("warp", "rasterio", "h5py", "pyvista"):
        try:
            lines[mod] = __import__(mod).__version__
        except ImportError:
            lines[mod] = "not installed"
    for k, v in lines.items():
        print(f"{k:>10}: {v}")
    try:
        from ._warp import init_warp

        wp = init_warp()
        print(f"{'devices':>10}: " + ", ".join(f"{d.alias} ({d.name})" for d in wp.get_devices()))
        print(f"{'cache':>10}: {wp.config.kernel_cache_dir}")
    except ImportError:
        pass
    if args.scene:
        from .scene import load_scene

        scene = load_scene(args.scene, overrides=args.overrides)
        print(json.dumps(_scene_numbers(scene), indent=2))
    return 0


def _scene_numbers(scene) -> dict:
    """Derived quantities of a scene worth seeing before a run."""
    from .simulation import build_release, build_terrain

    terrain = build_terrain(scene)
    h = build_release(scene, terrain)
    g = terrain.grid
    import numpy as np

    from . import dem

    m = dem.terrain_metrics(terrain.z, g.dx, g.dy)
    return {
        "grid": {"nx": g.nx, "ny": g.ny, "dx": g.dx, "dy": g.dy, "cells": g.nx * g.ny},
        "terrain": {"z_min": float(terrain.z.min()), "z_max": float(terrain.z.max()),
                    "max_slope_deg": float(np.degrees(np.arctan(np.hypot(m.zx, m.zy))).max())},
        "release": {"volume_m3": float((h * m.jacobian).sum() * g.cell_area), "max_depth_m": float(h.max()),
                    "cells": int((h > 0).sum())},
        "model": str(scene.physics.model),
    }


ENSEMBLE_FAILED = 3


def _list_of(kind, what: str):
    """An argparse type: a comma-separated list of ``kind`` (exit 2 naming the option otherwise)."""
    def parse(text: str):
        try:
            items = [kind(item.strip()) for item in text.split(",") if item.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of {what}") from None
        if not items:
            raise argparse.ArgumentTypeError(f"{text!r} is empty; allowed: a comma-separated list of {what}")
        return items

    return parse


def _ensemble_parsers(sub) -> None:
    """``warpflow ensemble`` and ``warpflow calibrate`` (docs/ENSEMBLES.md)."""
    from .aggregate import DEFAULT_PERCENTILES, DEFAULT_THRESHOLDS
    from .calibrate import FOOTPRINTS, SCORES
    from .ensemble import DEFAULT_SEED, DESIGNS

    ens = sub.add_parser("ensemble", help="run a scene over a design of parameter values, then aggregate")
    ens.add_argument("scene", help="base scene TOML file")
    ens.add_argument("-o", "--output", required=True, help="ensemble directory (design, members/, aggregate/)")
    ens.add_argument("--vary", action="append", default=[], required=True, metavar="KEY=SPEC",
                     help="a scene key and its values: a,b,c | lo:hi:n | uniform(lo,hi) | loguniform(lo,hi) | "
                          "normal(mu,sigma[,lo,hi]) (distributions with --design lhs/sobol)")
    ens.add_argument("--design", choices=DESIGNS, default="grid", help="grid (product of levels, default), lhs, sobol")
    ens.add_argument("--samples", type=int, default=None, help="members of an lhs or sobol design")
    ens.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"random seed of lhs/sobol (default {DEFAULT_SEED})")
    ens.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                     help="override a key of the base scene for every member")
    ens.add_argument("--maps", type=_list_of(str, "map names"), default=None,
                     help="maps each member writes (default deposit_depth,max_depth,max_speed,arrival_time)")
    ens.add_argument("--snapshots", action="store_true", help="members also write snapshots.h5 (default: not)")
    ens.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    ens.add_argument("--precision", choices=("float32", "float64"), default=None, help="override numerics.precision")
    ens.add_argument("--workers", type=int, default=None, help="start a local Dask cluster of N worker processes")
    ens.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use a running Dask scheduler")
    ens.add_argument("--gpus", type=_list_of(int, "GPU numbers"), default=None,
                     help="with --workers/--scheduler: worker k runs on cuda:GPUS[k %% len(GPUS)], e.g. 0,1")
    ens.add_argument("--batch-size", type=int, default=None,
                     help="members per task (same grid; default: one task per grid serially, one per worker)")
    ens.add_argument("--no-batched", dest="batched", action="store_false",
                     help="run the members of a task one after another, not stepped together")
    ens.add_argument("--retries", type=int, default=2, help="reruns of a task whose worker died (default 2)")
    ens.add_argument("--thresholds", type=_list_of(float, "depths [m]"), default=list(DEFAULT_THRESHOLDS),
                     help="max-depth thresholds of the probability maps [m] (default "
                          + ",".join(f"{t:g}" for t in DEFAULT_THRESHOLDS) + ")")
    ens.add_argument("--percentiles", type=_list_of(float, "percentiles"), default=list(DEFAULT_PERCENTILES),
                     help="percentiles of the statistics maps (default 10,50,90)")
    ens.add_argument("--no-png", dest="png", action="store_false", help="no PNG pictures")
    ens.add_argument("--design-only", action="store_true", help="write the design and member scenes, run nothing")

    cal = sub.add_parser("calibrate", help="score the members of an ensemble against an observed event")
    cal.add_argument("ensemble", help="ensemble directory (the -o of warpflow ensemble)")
    cal.add_argument("--observed", required=True, help="observed depth raster, or outline polygon (.geojson, .shp)")
    cal.add_argument("--threshold", type=float, default=None,
                     help="depth [m] that counts as affected (default: the members' output.arrival_threshold)")
    cal.add_argument("--score", choices=SCORES, default="csi", help="what ranks the members (default csi)")
    cal.add_argument("--tolerance", type=float, default=None,
                     help="members within this of the best score are reported (csi default 0.05)")
    cal.add_argument("--footprint", choices=FOOTPRINTS, default="max_depth",
                     help="member map whose cells > threshold are its affected area (default max_depth)")
    cal.add_argument("--top", type=int, default=5, help="best members printed (default 5)")
    cal.add_argument("--no-png", dest="png", action="store_false", help="no PNG pictures")


def _ensemble(args) -> int:
    from .aggregate import aggregate
    from .ensemble import (build_members, make_design, member_complete, parse_vary, prepare_ensemble_dir,
                           result_line, run_ensemble, write_report)
    from .scene import load_scene, parse_scene

    base = load_scene(args.scene)
    if args.overrides:
        base = parse_scene(base.to_dict(), overrides=args.overrides, source=str(base.source))
    factors = [parse_vary(item, base) for item in args.vary]
    design = make_design(factors, args.design, args.samples, args.seed)
    members = build_members(base, design, args.output, maps=args.maps, snapshots=args.snapshots)
    if args.workers is None and args.scheduler is None and not args.gpus:
        _check_device(args.device)
    prepare_ensemble_dir(args.output, design, members)
    done_before = sum(member_complete(m) for m in members)
    print(f"warpflow: ensemble of {len(members)} members ({design.kind}, {len(factors)} varied key(s): "
          f"{', '.join(f.key for f in factors)}) in {args.output}; {done_before} complete before"
          + (f"; design and scenes written, nothing run (--design-only)" if args.design_only else ""), flush=True)
    if args.design_only:
        return 0
    where = (f"{args.workers} local Dask worker(s)" if args.workers is not None
             else f"the Dask scheduler {args.scheduler}" if args.scheduler else "this process")
    print(f"warpflow: running {len(members) - done_before} member(s) in {where}", flush=True)
    shown = set()

    def show(result):  # each distinct warning of the members once
        for message in result.get("warnings", ()):
            if message not in shown:
                shown.add(message)
                print("warpflow: warning: " + _paragraph(message), file=sys.stderr)
        print("warpflow: " + result_line(result), flush=True)

    try:
        results = run_ensemble(members, workers=args.workers, scheduler=args.scheduler, gpus=args.gpus,
                               batch_size=args.batch_size, retries=args.retries, device=args.device,
                               precision=args.precision, on_result=show, batched=args.batched)
    except KeyboardInterrupt:
        return _fail("ensemble interrupted: the members complete so far are kept (summary.json each); rerun the "
                     "same command to continue (complete members are skipped)", status=128 + signal.SIGINT)
    report = write_report(args.output, results, {"design": design.kind, "scene": str(args.scene)})
    failed = [r for r in results if r["status"] == "failed"]
    agg = aggregate(args.output, thresholds=args.thresholds, percentiles=args.percentiles, png=args.png)
    print(f"warpflow: ensemble: {report['done']} done, {report['skipped']} complete before, {report['failed']} failed; "
          f"aggregate of {len(agg['complete'])} member(s) in {args.output}/aggregate/ ({len(agg['files'])} files)")
    for r in failed:
        print(f"warpflow: failed: {result_line(r)} (see {r['outdir']}/error.txt)", file=sys.stderr)
    return ENSEMBLE_FAILED if failed else 0


def _calibrate(args) -> int:
    from .calibrate import calibrate, calibration_text

    report = calibrate(args.ensemble, args.observed, threshold=args.threshold, score=args.score,
                       tolerance=args.tolerance, footprint=args.footprint, top=args.top, png=args.png)
    print(calibration_text(report))
    print(f"warpflow: calibration of {report['members_scored']} member(s) in {args.ensemble}/calibration/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
