"""The ``warpflow`` command line.

    warpflow run SCENE.toml -o OUTDIR [--device cpu|cuda] [--precision float32|float64] [--set k=v ...]
    warpflow demo -o OUTDIR          the paper's curved chute (embedded scene), no input files
    warpflow info [SCENE.toml]       versions, devices, kernel cache; a scene's derived numbers

User errors (bad scene, bad input file, unwritable output, unavailable device) exit with status 2
and a one-paragraph message, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap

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

    run = sub.add_parser("run", help="run a scene file")
    run.add_argument("scene", help="scene TOML file")
    common(run)
    demo = sub.add_parser("demo", help="run the embedded default scene (curved chute, paper §3.2)")
    common(demo)
    info = sub.add_parser("info", help="versions, devices, kernel cache; with a scene, its derived numbers")
    info.add_argument("scene", nargs="?", help="optional scene TOML file")
    info.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE")
    return p


def _fail(message: str) -> int:
    print("warpflow: error: " + textwrap.fill(" ".join(str(message).split()), width=100,
                                               subsequent_indent="  "), file=sys.stderr)
    return USER_ERROR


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
    from .outputs import OutputError
    from .scene import SceneError
    from .simulation import SimulationError

    errors = [SceneError, OutputError, SimulationError, _UserError, FileNotFoundError]
    try:
        from .dem.raster import RasterError

        errors.append(RasterError)
    except ImportError:
        pass
    return tuple(errors)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    user_errors = _user_errors()
    try:
        if args.command == "info":
            return _info(args)
        from .outputs import run_to_directory
        from .scene import default_scene, load_scene

        scene = default_scene() if args.command == "demo" else load_scene(args.scene)
        if args.overrides:
            from .scene import parse_scene

            scene = parse_scene(scene.to_dict(), overrides=args.overrides, source=str(scene.source))
        _check_device(args.device)
        summary = run_to_directory(scene, args.output, device=args.device, precision=args.precision,
                                   progress=args.progress)
    except user_errors as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        return _fail("interrupted")
    s = summary
    print(f"warpflow: {s['steps']} steps to t = {s['simulated_time']:.6g} s in {s['wall_time']:.3g} s "
          f"({s['cell_updates_per_second']:.3g} cell-updates/s, {s['device']}, {s['precision']}); "
          f"mass change {s['relative_mass_change']:.2e}; outputs in {args.output}")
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
