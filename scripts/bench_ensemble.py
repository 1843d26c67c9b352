"""Members per hour of an ensemble: members stepped together (batched) against one after another.

    python scripts/bench_ensemble.py [--device cpu|cuda] [--members 8] [--end-time SECONDS]
        [--scenes frank hsiaolin] [--hsiaolin-models granular full] [--precision float32]
        [--cpu-threads 0] [--data DIR] [--quick] [--json out.json] [--csv out.csv]

Scenes (the inputs of scripts/bench_scenes.py, read with numpy: neither rasterio nor PyVista
is needed, so it runs on the GPU machine):

- frank:    Frank Slide, dry Coulomb, 201 x 201 cells of 20 m, the members' basal friction angles
            evenly over 10 ... 25 degrees (the study of scripts/frank_ensemble.py); 100 s simulated
- hsiaolin: the Hsiaolin-size Colima crop, 371 x 222 cells of 10 m, 2.4e7 m3, friction angles
            evenly over 12 ... 20 degrees; 182 s simulated. ``--hsiaolin-models``: granular (dry
            Coulomb, batched and one after another) and/or full (the two-phase model, which is
            not batched: one after another only)

Each member is a scene as an ensemble member's (CFL 0.2, dry tolerance 1 mm, active region on,
no snapshots). "one after another": every member in its own `Simulation` (solver set-up and
stepping, as `warpflow run` minus reading the rasters and writing the maps); "batched": all
members of the scene stepped together by `warpflow.batched.step_members`. Both are timed after
a warm-up that compiles (or loads) the kernels. members per hour = members / wall * 3600, at the
scene's simulated end time; speed-up = one-after-another wall / batched wall. The batched
members' final states must equal the one-after-another ones bitwise: the largest difference of
the conserved depth q = J h is reported (0 expected).

``--quick``: 2 members, 0.5 s (frank) / 0.2 s (hsiaolin) simulated: a check that it runs.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import bench_scenes  # noqa: E402  (the scenes' inputs, read without rasterio)

from warpflow.batched import step_members  # noqa: E402
from warpflow.scene import parse_scene  # noqa: E402
from warpflow.simulation import Simulation  # noqa: E402

SCENES = {  # name: (end time [s], friction angles lo, hi [deg], quick end time [s])
    "frank": (100.0, (10.0, 25.0), 0.5),
    "hsiaolin": (182.0, (12.0, 20.0), 0.2),
}
FIELDS = ("scene", "model", "mode", "device", "precision", "members", "end_time_s", "cells", "cpu_threads",
          "wall_s", "members_per_hour", "speedup", "steps_min", "steps_max", "batch_steps", "max_q_difference")


def member_scenes(name: str, model: str, members: int, end_time: float, precision: str, threads: int,
                  physics: dict):
    lo, hi = SCENES[name][1]
    scenes = []
    for angle in np.linspace(lo, hi, members):
        data = bench_scenes.scene_for(name)
        data["physics"].update({"model": model, "basal_friction_angle": float(angle), **physics})
        data["numerics"].update({"precision": precision, "cpu_threads": threads, "active_region": True})
        data["run"]["end_time"] = end_time
        scenes.append(parse_scene(data))
    return scenes


def one_after_another(scenes, terrain, depth, device):
    """Every member in its own Simulation; (wall, [solver checkpoints], [steps])."""
    t0 = time.perf_counter()
    states, steps = [], []
    for scene in scenes:
        sim = Simulation(scene, device=device, terrain=terrain, release_depth=depth)
        sim.solver.track_maxima(scene.output.arrival_threshold)
        sim.run()
        states.append(sim.solver.checkpoint())
        steps.append(sim.step)
    return time.perf_counter() - t0, states, steps


def batched(scenes, terrain, depth, device):
    """All members stepped together; (wall, [member checkpoints], [steps], batch steps)."""
    t0 = time.perf_counter()
    outcomes = step_members(scenes, device=device, terrain=terrain, release_depths=[depth] * len(scenes))
    wall = time.perf_counter() - t0
    if any(o is None for o in outcomes):
        raise RuntimeError("a batched member failed (non-finite state)")
    return wall, [o.state for o in outcomes], [o.steps for o in outcomes], outcomes[0].summary_extra["batch"][
        "batch_steps"]


def bench_scene(name, model, terrain, depth, args, members, end_time, physics):
    scenes = member_scenes(name, model, members, end_time, args.precision, args.cpu_threads, physics)
    warm = [s.replace(**{"run.max_steps": 2}) for s in scenes[:2]]
    one_after_another(warm, terrain, depth, args.device)  # compile / load the kernels
    if model == "granular":
        batched(warm, terrain, depth, args.device)
    base = {"scene": name, "model": model, "device": args.device, "precision": args.precision, "members": members,
            "end_time_s": end_time, "cells": terrain.grid.nx * terrain.grid.ny, "cpu_threads": args.cpu_threads}
    wall, alone, steps = one_after_another(scenes, terrain, depth, args.device)
    rows = [_report({**base, "mode": "one_after_another", "wall_s": wall, "members_per_hour": members / wall * 3600,
                     "steps_min": min(steps), "steps_max": max(steps)})]
    if model == "granular":
        wall_b, together, steps_b, batch_steps = batched(scenes, terrain, depth, args.device)
        if steps_b != steps:
            raise RuntimeError(f"batched members took {steps_b} steps, alone {steps}")
        difference = max(float(np.abs(a["state_q"].astype(np.float64) - b["state_q"].astype(np.float64)).max())
                         for a, b in zip(together, alone))
        rows.append(_report({**base, "mode": "batched", "wall_s": wall_b, "members_per_hour": members / wall_b * 3600,
                             "speedup": wall / wall_b, "steps_min": min(steps_b), "steps_max": max(steps_b),
                             "batch_steps": batch_steps, "max_q_difference": difference}))
    return rows


def _report(row: dict) -> dict:
    print(json.dumps(row), flush=True)
    return row


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--members", type=int, default=None, help="members per scene (default 8; --quick 2)")
    ap.add_argument("--end-time", type=float, default=None, help="simulated seconds (default: the scene's)")
    ap.add_argument("--scenes", nargs="+", choices=sorted(SCENES), default=["frank", "hsiaolin"])
    ap.add_argument("--hsiaolin-models", nargs="+", choices=("granular", "full"), default=["granular"])
    ap.add_argument("--precision", choices=("float32", "float64"), default="float32")
    ap.add_argument("--cpu-threads", type=int, default=0, help="numerics.cpu_threads of the members (0 = all cores)")
    ap.add_argument("--data", default=str(bench_scenes.DEFAULT_DATA), help="folder holding frankslide/ and colima/")
    ap.add_argument("--quick", action="store_true", help="2 members, a fraction of a second simulated")
    ap.add_argument("--json", default=None)
    ap.add_argument("--csv", default=None)
    args = ap.parse_args(argv)
    members = args.members or (2 if args.quick else 8)
    data = Path(args.data)
    print(f"# {platform.node()} {platform.machine()} python {platform.python_version()}, {args.device}, "
          f"{args.precision}, {members} members", flush=True)
    rows = []
    for name in args.scenes:
        end_default, _, end_quick = SCENES[name]
        end_time = args.end_time or (end_quick if args.quick else end_default)
        if name == "frank":
            if not (data / "frankslide").is_dir():
                print(f"skip frank: {data / 'frankslide'} not found", flush=True)
                continue
            terrain, depth = bench_scenes.frank_inputs(data)
            rows += bench_scene(name, "granular", terrain, depth, args, members, end_time, {})
        else:
            if not (data / "colima").is_dir():
                print(f"skip hsiaolin: {data / 'colima'} not found", flush=True)
                continue
            terrain, depth = bench_scenes.hsiaolin_inputs(data)
            for model in args.hsiaolin_models:
                rows += bench_scene(name, model, terrain, depth, args, members, end_time,
                                    {"length_scale": float(depth.max())} if model == "full" else {})
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=FIELDS)
            writer.writeheader()
            for row in rows:
                writer.writerow({k: row.get(k, "") for k in FIELDS})
    return rows


if __name__ == "__main__":
    main()
