"""The ``warpflow`` command line.

    warpflow run SCENE.toml -o OUTDIR [--device cpu|cuda] [--precision float32|float64] [--set k=v ...] [--resume]
    warpflow run --dem DEM --release RELEASE [--model granular|fluid] -o OUTDIR [...]   no scene file
    warpflow demo -o OUTDIR [--resume]   the paper's curved chute (embedded scene), no input files
    warpflow info [SCENE.toml]       versions, devices, kernel cache; a scene's derived numbers

Exit status (README "When things go wrong"): 0 the run is complete (summary.json written);
2 a user error (bad scene, bad input file, unwritable output or disk full, unavailable device,
nothing to resume, a non-finite state), with a one-paragraph message and never a traceback;
130 / 143 stopped by SIGINT / SIGTERM after a step, with a checkpoint to ``--resume`` from.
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
    from .outputs import OutputError
    from .scene import SceneError
    from .simulation import SimulationError

    errors = [SceneError, OutputError, SimulationError, CheckpointError, _UserError, FileNotFoundError]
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
        from .outputs import run_to_directory
        from .scene import default_scene, load_scene

        from .quick_scene import describe, scene_for_run_args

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


if __name__ == "__main__":
    sys.exit(main())
