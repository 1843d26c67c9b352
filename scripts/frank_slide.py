"""Frank Slide (Turtle Mountain, Alberta, 1903): dry Coulomb runs for a range of basal friction angles.

    python scripts/frank_slide.py [--quick] [--angles 10 12 15 20 25] [-o OUTDIR] [--data DIR]
        [--device cpu|cuda] [--precision float32|float64] [--accuracy fast|balanced|reference]

Data: ``frankslide/Frankslide_topography.asc`` and ``Frankslide_pile.asc`` from the shared data
folder (default ``../shared/data`` beside the repository, or ``--data``): 201 x 201 ESRI ASCII
grids at 20 m without a CRS (read as local metres, `dem.raster.read_dem`); the pile is the
released rock mass as a VERTICAL thickness (about 3.6e7 m3), converted to the model's
bed-normal depth by `dem.raster.read_release_raster(thickness_direction="vertical")`.

Each angle delta is one run of the granular (Savage-Hutter, Coulomb) model, 100 s simulated
(``--quick``: 2 s), open boundaries, CFL 0.2 and dry tolerance 1 mm (as scripts/bench_scenes.py),
written by `warpflow.outputs.run_to_directory` into ``OUTDIR/delta_XX/``: the hazard maps
(GeoTIFF), ``deposit.png``, ``scene.toml`` and ``summary.json`` (no snapshots). Published
back-analyses with thin-layer models put delta near 11-12 degrees.

Prints, per angle: time to solution (the whole run: reading, kernels, stepping, maps and render),
the stepping wall time and cell-updates/s, runout length, affected area and deposit volume.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
DEFAULT_ANGLES = (10.0, 12.0, 15.0, 20.0, 25.0)
END_TIME, QUICK_END_TIME = 100.0, 2.0  # s
TOPOGRAPHY, PILE = "Frankslide_topography.asc", "Frankslide_pile.asc"
DRY_TOLERANCE = "numerics.dry_tolerance=0.001"
NUMERICS = ("numerics.cfl=0.2", DRY_TOLERANCE)


def data_files(data: Path) -> tuple[Path, Path]:
    """(topography, pile) in ``data/frankslide``; FileNotFoundError naming what is missing."""
    folder = Path(data) / "frankslide"
    files = folder / TOPOGRAPHY, folder / PILE
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise FileNotFoundError(f"Frank Slide data not found: {', '.join(missing)} (give the shared data folder "
                                "with --data)")
    return files


def angle_dir(outdir: Path, angle: float) -> Path:
    """OUTDIR/delta_12 (delta_12.5 for a fractional angle)."""
    return Path(outdir) / f"delta_{angle:02g}"


def frank_scene(topography: Path, pile: Path, angle: float, end_time: float, precision: str,
                accuracy: str | None = None):
    """The scene of one angle; ``accuracy``: a preset of warpflow/presets.py instead of CFL 0.2
    (its precision then yields to ``precision``)."""
    from warpflow.presets import preset_overrides
    from warpflow.quick_scene import scene_from_dem

    numerics = list(NUMERICS) if accuracy is None else [*preset_overrides(accuracy), DRY_TOLERANCE]
    return scene_from_dem(topography, pile, "granular", [
        *numerics, f"physics.basal_friction_angle={angle}", f"run.end_time={end_time}",
        f"numerics.precision={precision}", "output.snapshots=false", "run.progress=never",
    ])


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_END_TIME:g} s simulated instead of {END_TIME:g} s")
    ap.add_argument("--angles", type=float, nargs="+", default=list(DEFAULT_ANGLES),
                    help="basal friction angles [degrees] (default: 10 12 15 20 25)")
    ap.add_argument("-o", "--output", default="frank_slide_out", help="output folder (one delta_XX/ per angle)")
    ap.add_argument("--data", default=str(DEFAULT_DATA), help="shared data folder holding frankslide/")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--precision", choices=("float32", "float64"), default="float32")
    ap.add_argument("--accuracy", choices=("fast", "balanced", "reference"), default=None,
                    help="numerics preset (docs/ACCURACY.md) instead of CFL 0.2 with minmod")
    args = ap.parse_args(argv)

    from warpflow.dem.raster import RasterWarning, read_dem, read_release_raster
    from warpflow.dem.metrics import terrain_metrics
    from warpflow.maps import footprint_text
    from warpflow.outputs import run_to_directory

    topography, pile = data_files(Path(args.data))
    end_time = QUICK_END_TIME if args.quick else END_TIME
    with warnings.catch_warnings():  # no CRS: local metres (said once, here)
        warnings.simplefilter("ignore", RasterWarning)
        terrain = read_dem(topography)
        h0 = read_release_raster(pile, terrain, thickness_direction="vertical")
    g = terrain.grid
    volume = float((h0 * terrain_metrics(terrain.z, g.dx, g.dy).cell_area_surface).sum())
    print(f"Frank Slide: {g.nx} x {g.ny} cells at {g.dx:g} m (no CRS: local metres), pile {int((h0 > 0).sum())} "
          f"cells, {volume:.4g} m3 (vertical thickness converted to normal); dry Coulomb, {end_time:g} s simulated, "
          f"{args.device}, {args.precision}", flush=True)

    rows = []
    for angle in args.angles:
        out = angle_dir(Path(args.output), angle)
        scene = frank_scene(topography, pile, angle, end_time, args.precision, args.accuracy)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RasterWarning)
            summary = run_to_directory(scene, out, device=args.device, progress="never",
                                       log=print)
        total = time.perf_counter() - t0
        fp = summary["extra"]["footprint"]
        row = {
            "angle_deg": angle, "output": str(out), "time_to_solution_s": total, "stepping_wall_s": summary["wall_time"],
            "steps": summary["steps"], "simulated_s": summary["simulated_time"],
            "cell_updates_per_s": summary["cell_updates_per_second"],
            "runout_length_m": fp["runout_length"], "affected_area_m2": fp["affected_area"],
            "deposit_volume_m3": fp["deposit_volume"], "released_volume_m3": summary["released_volume"],
            "relative_mass_change": summary["relative_mass_change"], "travel_angle_deg": fp["travel_angle_deg"],
            "bounding_box": fp["bounding_box"],
            "deposit_png": str(out / "deposit.png") if "deposit.png" in summary["extra"]["outputs"] else None,
        }
        rows.append(row)
        print(f"delta = {angle:g} deg: time to solution {total:.3g} s (stepping {summary['wall_time']:.3g} s, "
              f"{summary['steps']} steps, {summary['cell_updates_per_second'] / 1e6:.3g} M cell-updates/s); "
              f"{footprint_text(fp)}; mass change {summary['relative_mass_change']:.2e}; -> {out}", flush=True)
    Path(args.output).mkdir(parents=True, exist_ok=True)
    (Path(args.output) / "frank_slide.json").write_text(json.dumps(rows, indent=2) + "\n")
    return rows


if __name__ == "__main__":
    main()
