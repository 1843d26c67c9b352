"""Time to solution for named scenes (docs/PERFORMANCE.md).

    python scripts/bench_scenes.py [--device cpu|cuda] [--scenes chute frank colima hsiaolin]
        [--precision float32] [--data DIR] [--quick]

Scenes:
- chute:    the paper's curved chute (§3.2, Table 1) to t = 14 scaled (1.413 s), embedded scene
- frank:    Frank Slide, dry Coulomb (delta = 12 deg), 100 s simulated, 20 m cells, the pile of
            ../shared/data/frankslide (vertical thickness converted to normal)
- colima:   Colima 5 m DEM (900 x 900), paraboloid pile 30 m high, radius 55 m at (644956, 2157970),
            dry Coulomb (bed friction 27 deg), 300 s simulated
- hsiaolin: a 3.7 km x 2.2 km crop of Colima resampled to 10 m (371 x 222), a release of about
            2.4e7 m3, 182 s simulated

Rasters are read with numpy (ESRI ASCII) or from a .npy cache so the script also runs where
rasterio is absent (the GPU machine): `--data` points at a folder holding frankslide/*.asc and
colima/colima_5m_epsg32613.npy (+ .json with the grid), made by `--prepare` where rasterio exists.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warpflow import dem  # noqa: E402
from warpflow.scene import default_scene, parse_scene  # noqa: E402
from warpflow.simulation import Simulation  # noqa: E402

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def read_ascii_grid(path) -> tuple[np.ndarray, dict]:
    """ESRI ASCII grid -> (z south-up float64, header); NaN where nodata."""
    header = {}
    with open(path) as f:
        for _ in range(6):
            key, value = f.readline().split()
            header[key.lower()] = float(value)
        z = np.loadtxt(f)
    z = np.where(z == header.get("nodata_value", -9999.0), np.nan, z)[::-1].copy()
    return z, header


def colima(data: Path):
    npy = data / "colima" / "colima_5m_epsg32613.npy"
    if npy.exists():
        meta = json.loads(npy.with_suffix(".json").read_text())
        return np.load(npy).astype(np.float64), meta
    from warpflow.dem.raster import read_dem

    t = read_dem(data / "colima" / "colima_5m_epsg32613.tif")
    g = t.grid
    return np.asarray(t.z), {"dx": g.dx, "x0": g.x0, "y0": g.y0}


def frank_inputs(data: Path):
    """Frank Slide terrain and release (vertical thickness converted to normal depth), read
    with numpy from the ESRI ASCII grids (no rasterio needed)."""
    folder = data / "frankslide"
    z, hd = read_ascii_grid(folder / "Frankslide_topography.asc")
    pile, _ = read_ascii_grid(folder / "Frankslide_pile.asc")
    g = dem.Grid(z.shape[1], z.shape[0], hd["cellsize"], hd["cellsize"],
                 hd["xllcorner"] + hd["cellsize"] / 2, hd["yllcorner"] + hd["cellsize"] / 2)
    terrain = dem.Terrain(np.nan_to_num(z, nan=np.nanmax(z)), g)
    m = dem.terrain_metrics(terrain.z, g.dx, g.dy)
    return terrain, np.nan_to_num(pile, nan=0.0).clip(min=0) * m.c  # vertical -> normal


def hsiaolin_inputs(data: Path):
    """The Hsiaolin-size scene: terrain (a 3.7 km x 2.2 km crop of Colima at 10 m) and release."""
    z, meta = colima(data)
    dx = meta["dx"]
    g = dem.Grid(z.shape[1], z.shape[0], dx, dx, meta["x0"], meta["y0"])
    # 3.7 km x 2.2 km: the Colima tile is 4.5 km square; take 742 x 444 cells at 5 m
    # (rows 456-899, columns 158-899: the northern part, with the summit inside it, not
    # on its edge) and average 2 x 2 blocks to 10 m (371 x 222)
    z10 = z[456:900, 158:900].reshape(222, 2, 371, 2).mean(axis=(1, 3))
    g10 = dem.Grid(371, 222, 10.0, 10.0, g.x0 + 158 * dx + 2.5, g.y0 + 456 * dx + 2.5)
    terrain = dem.Terrain(z10, g10)
    m = dem.terrain_metrics(z10, 10.0, 10.0)
    # release: the highest 57e4 m2 (5700 cells) region's neighbourhood, a cap of 2.4e7 m3
    jc, ic = np.unravel_index(np.argmax(z10), z10.shape)
    xc, yc = g10.x[ic], g10.y[jc]
    depth = dem.paraboloid_cap(g10, xc, yc, 426.0, 426.0, 1.0)
    depth *= 2.4e7 / ((depth * m.jacobian).sum() * 100.0)
    return terrain, depth


def scene_for(kind: str, **numerics):
    base = {
        "terrain": {"kind": "flat", "nx": 3, "ny": 3, "dx": 1.0},
        "release": {"kind": "none"},
        "physics": {"model": "granular", "basal_friction_angle": 12.0, "curvature": True},
        "numerics": {"cfl": 0.2, "dry_tolerance": 1e-3, **numerics},
        "run": {"end_time": 100.0},
        "output": {"times": [], "snapshots": False},
    }
    return base


def run_case(name, terrain, depth, end_time, friction, device, precision, cfl=0.2, model="granular",
             physics=None, active_region=True, maps=None, snapshots=None):
    """One timed run; ``maps`` (a folder) receives ``NAME.npz`` with the final depth, the maxima
    and the solid fraction, for `scripts/colima.py --maps-from` to write GeoTIFFs and the render
    where rasterio and PyVista exist (the GPU machine has neither)."""
    data = scene_for(name)
    data["physics"].update({"basal_friction_angle": friction, "model": model, **(physics or {})})
    data["numerics"].update({"cfl": cfl, "precision": precision, "active_region": active_region})
    data["run"]["end_time"] = end_time
    scene = parse_scene(data)
    t0 = time.perf_counter()
    sim = Simulation(scene, device=device, terrain=terrain, release_depth=depth)
    if maps:
        sim.solver.track_maxima(0.1)
    writer = None
    if snapshots:  # (folder, interval [s], background): snapshots.h5 as run_to_directory writes it
        from warpflow.outputs import SNAPSHOT_STATE_FIELDS
        from warpflow.schedule import EveryInterval
        from warpflow.snapshots import SnapshotWriter

        folder, interval, background = snapshots
        Path(folder).mkdir(parents=True, exist_ok=True)
        writer = SnapshotWriter(Path(folder) / f"{name}_{'background' if background else 'foreground'}.h5",
                                terrain.grid, fields=SNAPSHOT_STATE_FIELDS, background=background)
        sim.add_callback(lambda s: writer.write(s.time, s.step, s.fields(SNAPSHOT_STATE_FIELDS)),
                         EveryInterval(interval), name="snapshots")
    setup = time.perf_counter() - t0
    stats = sim.run()
    finish = 0.0
    if writer is not None:
        t1 = time.perf_counter()
        count = writer.count  # waits for the snapshots still being written: part of the run
        writer.close()
        finish = time.perf_counter() - t1
    h = sim.field("depth")
    row = {
        "scene": name, "model": model, "active_region": active_region, "device": device,
        "precision": precision, "cells": terrain.grid.nx * terrain.grid.ny, "simulated_s": sim.time,
        "steps": stats.steps, "wall_s": stats.wall_time + finish, "setup_s": setup,
        "cell_updates_per_s": stats.cell_updates_per_second,
        "mass_change": sim.volume() / sim.released_volume - 1, "max_depth": float(h.max()),
        "released_m3": sim.released_volume,
    }
    if writer is not None:
        row.update(snapshots=count, snapshot_background=snapshots[2], snapshot_finish_s=finish)
    if getattr(sim.solver, "options", None) is not None and getattr(sim.solver.options, "hypoplasticity", False):
        # the hypoplastic stress stays bounded (BUG-9 in docs/VERIFICATION.md watches it)
        row["max_abs_stress"] = float(max(np.nanmax(np.abs(v)) for v in sim.solver.stress().values()))
    if maps:
        Path(maps).mkdir(parents=True, exist_ok=True)
        arrays = {"deposit_depth": h, **sim.solver.maxima(), "solid_fraction": sim.field("solid_fraction")}
        np.savez_compressed(Path(maps) / f"{name}.npz", **{k: np.asarray(v, np.float32) for k, v in arrays.items()},
                            **{f"meta_{k}": np.asarray(v) for k, v in row.items() if isinstance(v, (int, float))})
    return _report(row), sim


def compare_active_region(name, terrain, depth, end_time, friction, device, precision, model, physics):
    """The early phase with and without active-region launches: wall times and the largest depth
    difference (the two must agree bitwise)."""
    on, sim_on = run_case(name, terrain, depth, end_time, friction, device, precision, model=model,
                          physics=physics, active_region=True)
    off, sim_off = run_case(name, terrain, depth, end_time, friction, device, precision, model=model,
                            physics=physics, active_region=False)
    diff = float(np.abs(sim_on.field("depth") - sim_off.field("depth")).max())
    # cells launched per step, averaged (the steps of a chunk share its region; the last chunk
    # may stop early, so this slightly overcounts)
    region = sim_on.solver.region_cell_chunks / max(on["steps"], 1)
    return _report({"scene": f"{name}_active_region", "model": model, "device": device, "simulated_s": end_time,
                    "wall_active_s": on["wall_s"], "wall_full_s": off["wall_s"], "mean_region_cells": round(region),
                    "speedup": off["wall_s"] / on["wall_s"], "max_depth_difference": diff,
                    "steps": [on["steps"], off["steps"]]})


def compare_snapshot_writing(name, terrain, depth, end_time, friction, device, precision, model, physics,
                             folder, interval):
    """The same run with a snapshot every ``interval`` s written in the foreground (the run waits
    for each) and in the background (`SnapshotWriter(background=True)`, as run_to_directory writes
    them: compressed in a worker thread while the run goes on), and without snapshots: the wall
    times and their ratio."""
    rows = [run_case(name, terrain, depth, end_time, friction, device, precision, model=model, physics=physics,
                     snapshots=(folder, interval, background))[0] for background in (False, True)]
    bare = run_case(name, terrain, depth, end_time, friction, device, precision, model=model, physics=physics)[0]
    return _report({"scene": f"{name}_snapshots", "model": model, "device": device, "simulated_s": end_time,
                    "interval_s": interval, "snapshots": rows[1]["snapshots"], "wall_foreground_s": rows[0]["wall_s"],
                    "wall_background_s": rows[1]["wall_s"], "wall_without_snapshots_s": bare["wall_s"],
                    "speedup": rows[0]["wall_s"] / rows[1]["wall_s"]})


def _report(row: dict) -> dict:
    print(json.dumps(row), flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--scenes", nargs="+", default=["chute", "frank", "hsiaolin", "colima"])
    ap.add_argument("--precision", default="float32")
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--quick", action="store_true", help="a few simulated seconds only")
    ap.add_argument("--prepare", default=None, help="write the .npy cache of Colima into this folder")
    ap.add_argument("--json", default=None)
    ap.add_argument("--model", choices=("auto", "granular", "full"), default="auto",
                    help="auto: the issue's models (chute, hsiaolin, colima full; frank dry Coulomb)")
    ap.add_argument("--active-region-check", type=float, default=0.0, metavar="SECONDS",
                    help="also time colima's first SECONDS with and without active-region launches")
    ap.add_argument("--maps", default=None, help="folder for NAME.npz map arrays (colima, hsiaolin)")
    ap.add_argument("--snapshot-check", type=float, default=0.0, metavar="INTERVAL",
                    help="also run colima / hsiaolin with a snapshot every INTERVAL simulated seconds, written "
                         "in the foreground and in the background (into --snapshot-dir)")
    ap.add_argument("--snapshot-dir", default="bench_snapshots", help="folder for the --snapshot-check files")
    args = ap.parse_args(argv)

    def model_for(name):
        if args.model != "auto":
            return args.model
        return "granular" if name == "frank" else "full"
    data = Path(args.data)
    if args.prepare:
        z, meta = colima(data)
        out = Path(args.prepare) / "colima"
        out.mkdir(parents=True, exist_ok=True)
        np.save(out / "colima_5m_epsg32613.npy", z.astype(np.float32))
        (out / "colima_5m_epsg32613.json").write_text(json.dumps(meta))
        return []
    scale = 0.05 if args.quick else 1.0
    results = []
    for name in args.scenes:
        if name == "chute":
            sc = default_scene()
            if args.quick:
                sc = sc.replace(**{"run.end_time": 0.1, "output.times": [0.1]})
            sc = sc.replace(**{"numerics.precision": args.precision, "output.snapshots": False,
                               "physics.model": model_for("chute")})
            sim = Simulation(sc, device=args.device)
            st = sim.run()
            results.append(_report({"scene": "chute", "model": model_for("chute"), "device": args.device,
                                    "precision": args.precision, "simulated_s": sim.time,
                            "cells": st.cells, "steps": st.steps, "wall_s": st.wall_time,
                            "cell_updates_per_s": st.cell_updates_per_second,
                            "mass_change": sim.volume() / sim.released_volume - 1}))
            continue
        if name == "frank":
            folder = data / "frankslide"
            if not folder.exists():
                print(f"skip frank: {folder} not found")
                continue
            terrain, depth = frank_inputs(data)
            results.append(run_case("frank", terrain, depth, 100.0 * scale, 12.0, args.device, args.precision,
                                    model=model_for("frank"))[0])
        if name in ("colima", "hsiaolin"):
            if not (data / "colima").exists():
                print(f"skip {name}: {data / 'colima'} not found")
                continue
            if name == "colima":
                z, meta = colima(data)
                dx = meta["dx"]
                g = dem.Grid(z.shape[1], z.shape[0], dx, dx, meta["x0"], meta["y0"])
                terrain = dem.Terrain(z, g)
                m = dem.terrain_metrics(z, dx, dx)
                # the pile of scripts/colima.py: 30 m high vertically, converted to normal depth
                depth = dem.paraboloid_cap(g, 644956.0, 2157970.0, 55.0, 55.0, 30.0) * m.c
                physics = {"internal_friction_angle": 37.0, "length_scale": 30.0}
                if args.active_region_check > 0:
                    results.append(compare_active_region("colima", terrain, depth, args.active_region_check, 27.0,
                                                         args.device, args.precision, model_for(name), physics))
                if args.snapshot_check > 0:
                    results.append(compare_snapshot_writing("colima", terrain, depth, 300.0 * scale, 27.0, args.device,
                                                            args.precision, model_for(name), physics,
                                                            args.snapshot_dir, args.snapshot_check))
                results.append(run_case("colima", terrain, depth, 300.0 * scale, 27.0, args.device, args.precision,
                                        model=model_for(name), physics=physics, maps=args.maps)[0])
            else:
                terrain, depth = hsiaolin_inputs(data)
                if args.snapshot_check > 0:
                    results.append(compare_snapshot_writing("hsiaolin", terrain, depth, 182.0 * scale, 16.0,
                                                            args.device, args.precision, model_for(name),
                                                            {"length_scale": float(depth.max())},
                                                            args.snapshot_dir, args.snapshot_check))
                row, sim = run_case("hsiaolin", terrain, depth, 182.0 * scale, 16.0, args.device, args.precision,
                                    model=model_for(name), physics={"length_scale": float(depth.max())},
                                    maps=args.maps)
                results.append(row)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return results


if __name__ == "__main__":
    main()
