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


def run_case(name, terrain, depth, end_time, friction, device, precision, cfl=0.2):
    data = scene_for(name)
    data["physics"]["basal_friction_angle"] = friction
    data["numerics"].update({"cfl": cfl, "precision": precision})
    data["run"]["end_time"] = end_time
    scene = parse_scene(data)
    t0 = time.perf_counter()
    sim = Simulation(scene, device=device, terrain=terrain, release_depth=depth)
    setup = time.perf_counter() - t0
    stats = sim.run()
    h = sim.field("depth")
    return _report({
        "scene": name, "device": device, "precision": precision, "cells": terrain.grid.nx * terrain.grid.ny,
        "steps": stats.steps, "wall_s": stats.wall_time, "setup_s": setup,
        "cell_updates_per_s": stats.cell_updates_per_second,
        "mass_change": sim.volume() / sim.released_volume - 1, "max_depth": float(h.max()),
        "released_m3": sim.released_volume,
    })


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
    args = ap.parse_args(argv)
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
            sc = sc.replace(**{"numerics.precision": args.precision, "output.snapshots": False})
            sim = Simulation(sc, device=args.device)
            st = sim.run()
            results.append(_report({"scene": "chute", "device": args.device, "precision": args.precision,
                            "cells": st.cells, "steps": st.steps, "wall_s": st.wall_time,
                            "cell_updates_per_s": st.cell_updates_per_second,
                            "mass_change": sim.volume() / sim.released_volume - 1}))
            continue
        if name == "frank":
            folder = data / "frankslide"
            if not folder.exists():
                print(f"skip frank: {folder} not found")
                continue
            z, hd = read_ascii_grid(folder / "Frankslide_topography.asc")
            pile, _ = read_ascii_grid(folder / "Frankslide_pile.asc")
            g = dem.Grid(z.shape[1], z.shape[0], hd["cellsize"], hd["cellsize"],
                         hd["xllcorner"] + hd["cellsize"] / 2, hd["yllcorner"] + hd["cellsize"] / 2)
            terrain = dem.Terrain(np.nan_to_num(z, nan=np.nanmax(z)), g)
            m = dem.terrain_metrics(terrain.z, g.dx, g.dy)
            depth = np.nan_to_num(pile, nan=0.0).clip(min=0) * m.c  # vertical -> normal
            results.append(run_case("frank", terrain, depth, 100.0 * scale, 12.0, args.device, args.precision))
        if name in ("colima", "hsiaolin"):
            if not (data / "colima").exists():
                print(f"skip {name}: {data / 'colima'} not found")
                continue
            z, meta = colima(data)
            dx = meta["dx"]
            g = dem.Grid(z.shape[1], z.shape[0], dx, dx, meta["x0"], meta["y0"])
            if name == "colima":
                terrain = dem.Terrain(z, g)
                depth = dem.paraboloid_cap(g, 644956.0, 2157970.0, 55.0, 55.0, 30.0)
                results.append(run_case("colima", terrain, depth, 300.0 * scale, 27.0, args.device, args.precision))
            else:
                # 3.7 km x 2.2 km: the Colima tile is 4.5 km square; take 740 x 442 cells at 5 m
                # and average 2 x 2 blocks to 10 m (371 x 222 after trimming)
                z10 = z[:444, :742].reshape(222, 2, 371, 2).mean(axis=(1, 3))
                g10 = dem.Grid(371, 222, 10.0, 10.0, g.x0 + 2.5, g.y0 + 2.5)
                terrain = dem.Terrain(z10, g10)
                m = dem.terrain_metrics(z10, 10.0, 10.0)
                # release: the highest 57e4 m2 (5700 cells) region's neighbourhood, a cap of 2.4e7 m3
                jc, ic = np.unravel_index(np.argmax(z10), z10.shape)
                xc, yc = g10.x[ic], g10.y[jc]
                depth = dem.paraboloid_cap(g10, xc, yc, 426.0, 426.0, 1.0)
                depth *= 2.4e7 / ((depth * m.jacobian).sum() * 100.0)
                results.append(run_case("hsiaolin", terrain, depth, 182.0 * scale, 16.0, args.device, args.precision))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return results


if __name__ == "__main__":
    main()
