"""Volcan de Colima: a paraboloid pile on the 5 m DEM, the large real-terrain run (Hsiaolin stand-in).

    python scripts/colima.py [--quick] [-o OUTDIR] [--data DIR] [--model auto|full|granular]
        [--end-time SECONDS] [--device cpu|cuda] [--precision float32|float64]

Data: ``colima/colima_5m_epsg32613.tif`` from the shared data folder (default ``../shared/data``
beside the repository, or ``--data``): 900 x 900 cells at 5 m, EPSG:32613. No release is given
with it; as in Titan2D's own example, a paraboloid pile 30 m high (vertical) with radius 55 m
centred at (644956, 2157970), internal friction 37 deg, bed friction 27 deg.

Physics (``--model auto``, the default): the full two-phase model (``physics.model = "full"``:
pore pressure and hypoplastic stress) when this version builds it (`full_model_available`
tries `warpflow.simulation.make_solver`), with ``physics.length_scale`` = 30 m (the pile height
as H) and the scene's Table A numbers for the rest (solid fraction 0.5, density ratio 0.4, Eu =
Eu_b = N_Z = 0, so pore pressure and stress are evolved but do not act back on the flow);
otherwise dry Coulomb (granular, Savage-Hutter), which the output says. 300 s simulated
(``--quick``: 2 s; ``--end-time`` for another time), CFL 0.2, open boundaries, written by `warpflow.outputs.run_to_directory`
into OUTDIR: the hazard maps (GeoTIFF), ``solid_fraction.tif`` (two-phase), ``deposit.png``,
``scene.toml`` and ``summary.json`` (no snapshots).

Prints time to solution (the whole run), the stepping wall time and cell-updates/s, and the
footprint (runout, affected area, deposit volume).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
DEM_FILE = "colima_5m_epsg32613.tif"
END_TIME, QUICK_END_TIME = 300.0, 2.0  # s
PILE = {"kind": "paraboloid", "x": 644956.0, "y": 2157970.0, "radius_x": 55.0, "height": 30.0,
        "thickness_direction": "vertical"}
BED_FRICTION, INTERNAL_FRICTION = 27.0, 37.0  # degrees (Titan2D's example)
NUMERICS = ("numerics.cfl=0.2", "numerics.dry_tolerance=0.001")


def dem_file(data: Path) -> Path:
    path = Path(data) / "colima" / DEM_FILE
    if not path.is_file():
        raise FileNotFoundError(f"Colima DEM not found: {path} (give the shared data folder with --data)")
    return path


def full_model_available(device: str = "cpu", precision: str = "float32") -> tuple[bool, str]:
    """(True, "") if this version builds ``physics.model = "full"``, else (False, why): builds
    the solver on a 5 x 5 flat terrain (the kernels compile once and are cached)."""
    from warpflow import dem
    from warpflow.scene import SceneError, parse_scene
    from warpflow.simulation import SimulationError, make_solver

    try:
        scene = parse_scene({"terrain": {"kind": "flat", "nx": 5, "ny": 5, "dx": 1.0}, "release": {"kind": "none"},
                             "physics": {"model": "full"}, "numerics": {"precision": precision}})
        make_solver(scene, dem.flat(5, 5, 1.0), device, precision)
    except (SceneError, SimulationError, NotImplementedError, ImportError) as exc:
        return False, str(exc)
    return True, ""


def colima_scene(dem: Path, model: str, end_time: float, precision: str):
    from warpflow.quick_scene import scene_from_dem

    physics = [f"physics.basal_friction_angle={BED_FRICTION}", f"physics.internal_friction_angle={INTERNAL_FRICTION}"]
    if model == "full":
        physics += ["physics.model=full", f"physics.length_scale={PILE['height']}"]
    return scene_from_dem(dem, PILE, "granular", [
        *physics, f"run.end_time={end_time}", f"numerics.precision={precision}", *NUMERICS,
        "output.snapshots=false", "run.progress=never",
    ])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_END_TIME:g} s simulated instead of {END_TIME:g} s")
    ap.add_argument("-o", "--output", default="colima_out", help="output folder")
    ap.add_argument("--data", default=str(DEFAULT_DATA), help="shared data folder holding colima/")
    ap.add_argument("--model", choices=("auto", "full", "granular"), default="auto",
                    help="auto: full if available, else dry Coulomb (granular)")
    ap.add_argument("--end-time", type=float, default=None,
                    help=f"simulated seconds (default {END_TIME:g}, --quick {QUICK_END_TIME:g})")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--precision", choices=("float32", "float64"), default="float32")
    ap.add_argument("--maps-from", default=None, metavar="NPZ",
                    help="no run: write the maps and the render of a run made elsewhere, e.g. on a GPU "
                         "machine without rasterio (`scripts/bench_scenes.py --maps DIR` writes colima.npz)")
    args = ap.parse_args(argv)
    if args.maps_from:
        return maps_from(Path(args.maps_from), dem_file(Path(args.data)), Path(args.output))

    from warpflow.maps import footprint_text
    from warpflow.outputs import run_to_directory

    dem = dem_file(Path(args.data))
    end_time = args.end_time or (QUICK_END_TIME if args.quick else END_TIME)
    model, note = args.model, ""
    if model == "auto":
        ok, why = full_model_available(args.device, args.precision)
        model = "full" if ok else "granular"
        if not ok:
            note = f" (the full model is not available in this version: {why})"
    if model == "full":
        physics = (f"full two-phase model (pore pressure + hypoplasticity), length scale {PILE['height']:g} m, "
                   f"bed friction {BED_FRICTION:g} deg, internal {INTERNAL_FRICTION:g} deg, Table A numbers "
                   "(nu_s = 0.5, Eu = Eu_b = N_Z = 0)")
    else:
        physics = f"dry Coulomb (granular), bed friction {BED_FRICTION:g} deg, internal {INTERNAL_FRICTION:g} deg{note}"
    print(f"Colima: {dem.name}, paraboloid pile {PILE['height']:g} m high (vertical), radius {PILE['radius_x']:g} m "
          f"at ({PILE['x']:.0f}, {PILE['y']:.0f}); {physics}; {end_time:g} s simulated, {args.device}, "
          f"{args.precision}", flush=True)

    scene = colima_scene(dem, model, end_time, args.precision)
    out = Path(args.output)
    t0 = time.perf_counter()
    summary = run_to_directory(scene, out, device=args.device, progress="never")
    total = time.perf_counter() - t0
    fp = summary["extra"]["footprint"]
    row = {
        "model": model, "output": str(out), "time_to_solution_s": total, "stepping_wall_s": summary["wall_time"],
        "steps": summary["steps"], "simulated_s": summary["simulated_time"], "cells": summary["cells"],
        "cell_updates_per_s": summary["cell_updates_per_second"], "runout_length_m": fp["runout_length"],
        "affected_area_m2": fp["affected_area"], "deposit_volume_m3": fp["deposit_volume"],
        "released_volume_m3": summary["released_volume"], "relative_mass_change": summary["relative_mass_change"],
        "bounding_box": fp["bounding_box"],
        "deposit_png": str(out / "deposit.png") if "deposit.png" in summary["extra"]["outputs"] else None,
    }
    print(f"Colima ({model}): time to solution {total:.3g} s (stepping {summary['wall_time']:.3g} s, "
          f"{summary['steps']} steps, {summary['cell_updates_per_second'] / 1e6:.3g} M cell-updates/s over "
          f"{summary['cells']} cells); {footprint_text(fp)}; mass change {summary['relative_mass_change']:.2e}; "
          f"-> {out}", flush=True)
    (out / "colima.json").write_text(json.dumps(row, indent=2) + "\n")
    return row


def maps_from(npz: Path, dem_path: Path, out: Path) -> dict:
    """GeoTIFF maps (the DEM's CRS, transform and shape), deposit.png and colima.json from the
    arrays of a run made elsewhere (``bench_scenes.py --maps``: same DEM, same pile)."""
    import numpy as np

    from warpflow import dem as dem_
    from warpflow.dem.raster import read_dem, write_map
    from warpflow.maps import footprint_summary, footprint_text
    from warpflow.render import render_deposit, rendering_available

    arrays = np.load(npz)
    terrain = read_dem(dem_path)
    if arrays["deposit_depth"].shape != terrain.z.shape:
        raise SystemExit(f"{npz}: grid {arrays['deposit_depth'].shape} is not the DEM's {terrain.z.shape}")
    out.mkdir(parents=True, exist_ok=True)
    g = terrain.grid
    m = dem_.terrain_metrics(terrain.z, g.dx, g.dy)
    release = dem_.paraboloid_cap(g, PILE["x"], PILE["y"], PILE["radius_x"], PILE["radius_x"], PILE["height"]) * m.c
    maps = {
        "deposit_depth": ("final depth, normal to the bed", "m"),
        "max_depth": ("maximum depth over the run, normal to the bed", "m"),
        "max_speed": ("maximum speed along the bed", "m/s"),
        "arrival_time": ("first time depth > 0.1 m", "s"),
        "solid_fraction": ("final solid volume fraction", "1"),
    }
    for name, (description, units) in maps.items():
        if name in arrays:
            write_map(out / f"{name}.tif", np.asarray(arrays[name], np.float64), terrain, description=description,
                      units=units, tags={"depth_direction": "normal", "computed_by": str(npz.name)})
    footprint = footprint_summary(arrays["max_depth"], arrays["deposit_depth"], terrain, 0.1, release)
    ok, why = rendering_available()
    if ok:
        render_deposit(out / "deposit.png", terrain, np.asarray(arrays["deposit_depth"], np.float64),
                       title=f"Colima, full model, t = {float(arrays['meta_simulated_s']):g} s")
    meta = {k[5:]: float(arrays[k]) for k in arrays.files if k.startswith("meta_")}
    row = {"maps_from": str(npz), **meta, "footprint": footprint, "deposit_png": str(out / "deposit.png") if ok else why}
    (out / "colima.json").write_text(json.dumps(row, indent=2, default=float) + "\n")
    print(f"Colima maps from {npz}: {footprint_text(footprint)} -> {out}")
    return row


if __name__ == "__main__":
    main()
