"""Cell-updates per second of one full time step, against grid size.

    python scripts/bench_kernels.py [--device cpu|cuda] [--sizes 128 256 512 1024]
        [--precision float32 float64] [--models granular fluid] [--threads 1 2] [--quick]
        [--csv out.csv] [--plot out.png]

A cell update is one cell advanced by one full Runge-Kutta step (all stages). The scene is a
collapsing paraboloid pile covering the whole grid (so the active region is the full domain)
on a gentle inclined plane. Each configuration is timed over several repeats of a batch of
steps after a warm-up (compile, first launch); the median is reported. On CUDA the batch runs
as one captured graph and the achieved memory bandwidth is estimated from the bytes the
kernels must move (each array read once and written once per kernel) and compared with a
measured device-to-device copy.
"""

from __future__ import annotations

import argparse
import csv
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warpflow import dem  # noqa: E402
from warpflow.kernels.single_phase import SinglePhaseOptions  # noqa: E402
from warpflow.solver import Boundaries, SinglePhaseParameters, SinglePhaseSolver  # noqa: E402


def bytes_per_cell_step(precision: str, stages: int = 2) -> int:
    """Minimal device-memory traffic of one step per cell: every array element a kernel touches,
    read (or written) once per kernel, however often its stencil reads it.

    Per stage: primitives reads the state (3), zx, zy, c, J and writes v_x, v_y and the Riemann
    invariant; face_x and face_y each read q, v_x, v_y, the static flag, c, J, A_nn and the two
    bed offsets and write 9 face components; drain reads q and one mass component per direction
    and writes theta; update reads the state (3), static, base (3), 9 + 9 face components, theta,
    7 geometry arrays (zx, zy, zxx, zxy, zyy, c, J) and the 3 primitives, and writes 3 + static.
    """
    r = 8 if precision == "float64" else 4
    i = 4
    primitives = (3 + 4 + 3) * r
    face = 2 * ((3 + 5 + 9) * r + i)
    drain = (1 + 2 + 1) * r
    update = (3 + 3 + 18 + 1 + 7 + 3 + 3) * r + 2 * i
    return stages * (primitives + face + drain + update)


def two_phase_bytes_per_cell_step(precision: str, fields: int, faces: int, primitives: int,
                                  stages: int = 2) -> int:
    """The same count for the two-phase kernels (``fields`` state components, ``faces`` components
    per face, ``primitives`` stored per cell): face_x/face_y read the primitives, the static flag
    and 2 bed offsets and write their faces; drain reads both phase masses and one mass component
    per phase and direction and writes 2 factors; update reads state, primitives, static, base
    state, both face arrays, 2 factors and 5 geometry arrays and writes the state, the static flag
    and the primitives of the new state (since the eighth session; before, a primitives kernel
    read the state and zx, zy again to write them, (fields + 2) * r more per stage)."""
    r = 8 if precision == "float64" else 4
    i = 4
    prim = primitives * r
    face = 2 * ((primitives + 2 + faces) * r + i)
    drain = (2 + 4 + 2) * r
    update = (2 * fields + primitives + 2 * faces + 2 + 5 + fields) * r + 2 * i
    return stages * (prim + face + drain + update)


def make_full_solver(n: int, precision: str, device: str, threads: int = 1):
    """The full model (two-phase + pore pressure + hypoplasticity) on the same pile and plane."""
    from warpflow.scene import parse_scene
    from warpflow.simulation import Simulation

    dx = 1.0
    terrain = dem.inclined_plane(n, n, dx, slope_deg=5.0)
    X, Y = terrain.grid.meshgrid()
    c = (n - 1) * dx / 2
    h = 2.0 * np.maximum(0.0, 1.0 - ((X - c) ** 2 + (Y - c) ** 2) / (0.45 * n * dx) ** 2) + 0.01
    scene = parse_scene({
        "terrain": {"kind": "flat", "nx": 3, "ny": 3, "dx": 1.0}, "release": {"kind": "none"},
        "physics": {"model": "full", "basal_friction_angle": 20.0, "length_scale": 1.0},
        "numerics": {"precision": precision, "cfl": 0.2, "dry_tolerance": 1e-4, "active_region": False,
                     "cpu_threads": threads,
                     "boundary_west": "wall", "boundary_east": "wall", "boundary_south": "wall",
                     "boundary_north": "wall"},
        "run": {"end_time": 1e30}, "output": {"times": [], "snapshots": False},
    })
    return Simulation(scene, device=device, terrain=terrain, release_depth=h).solver


def make_solver(n: int, model: str, precision: str, device: str, threads: int):
    dx = 1.0
    terrain = dem.inclined_plane(n, n, dx, slope_deg=5.0)
    options = SinglePhaseOptions(precision=precision, model=model, curvature=model == "granular")
    params = SinglePhaseParameters(basal_friction_deg=20.0, cfl=0.2, dry_depth=1e-4, desingularisation_depth=1e-3)
    s = SinglePhaseSolver(terrain.z, dx, dx, options, params, Boundaries(True, True, True, True),
                          device=device, threads=threads, active_region=False)
    X, Y = terrain.grid.meshgrid()
    c = (n - 1) * dx / 2
    h = 2.0 * np.maximum(0.0, 1.0 - ((X - c) ** 2 + (Y - c) ** 2) / (0.45 * n * dx) ** 2) + 0.01
    s.set_state(h)
    return s


def time_steps(s: SinglePhaseSolver, steps: int, repeats: int) -> float:
    """Median wall seconds per step."""
    wp = s.wp
    s.advance(1e30, max_steps=steps)  # warm-up: compile, capture
    wp.synchronize_device(s.device)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        s.advance(1e30, max_steps=steps)
        wp.synchronize_device(s.device)
        samples.append((time.perf_counter() - t0) / steps)
    return statistics.median(samples)


def copy_bandwidth(device: str, nbytes: int = 1 << 30) -> float:
    """Measured device-to-device copy, bytes read + written per second."""
    import warp as wp

    n = nbytes // 4
    a = wp.zeros(n, dtype=wp.float32, device=device)
    b = wp.empty(n, dtype=wp.float32, device=device)
    wp.copy(b, a)
    wp.synchronize_device(device)
    samples = []
    for _ in range(10):
        t0 = time.perf_counter()
        wp.copy(b, a)
        wp.synchronize_device(device)
        samples.append(time.perf_counter() - t0)
    return 2 * n * 4 / statistics.median(samples)


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", type=int, nargs="+", default=None)
    ap.add_argument("--precision", nargs="+", default=["float32", "float64"])
    ap.add_argument("--models", nargs="+", default=["granular", "fluid", "full"],
                    help="granular (dry Coulomb), fluid, full (two-phase + pore pressure + hypoplasticity)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--quick", action="store_true", help="tiny grids and few steps (a smoke test)")
    ap.add_argument("--csv", default=None)
    ap.add_argument("--plot", default=None, help="PNG of cell-updates/s against cells (PyVista, off-screen)")
    ap.add_argument("--plot-from", nargs="+", default=None, metavar="CSV",
                    help="only plot these CSVs (e.g. a CPU and a GPU run) into --plot")
    args = ap.parse_args(argv)
    if args.plot_from:
        rows = []
        for path in args.plot_from:
            with open(path, newline="") as f:
                rows += [{**r, "cells": int(r["cells"]), "threads": int(r["threads"]),
                          "cell_updates_per_second": float(r["cell_updates_per_second"])} for r in csv.DictReader(f)]
        plot(rows, args.plot)
        return rows
    cuda = args.device.startswith("cuda")
    sizes = args.sizes or ([32, 64] if args.quick else ([128, 256, 512, 1024, 2048, 4096] if cuda
                                                        else [128, 256, 512, 1024]))
    threads = [1] if cuda else args.threads
    rows = []
    bandwidth = copy_bandwidth(args.device) if cuda else float("nan")
    if cuda:
        print(f"device-to-device copy: {bandwidth / 1e12:.2f} TB/s (read + write)")
    print(f"{'model':>9} {'prec':>8} {'n':>5} {'thr':>3} {'s/step':>10} {'Mcell-upd/s':>12} {'GB/s':>8} {'of copy':>7}")
    for model in args.models:
        for precision in args.precision:
            for n in sizes:
                for thr in threads:
                    if model == "full":
                        s = make_full_solver(n, precision, args.device, thr)
                        per_cell = two_phase_bytes_per_cell_step(precision, len(s.FIELDS), s.faces_x.shape[0],
                                                                     s.kernels.primitive_components)
                    else:
                        s = make_solver(n, model, precision, args.device, thr)
                        per_cell = bytes_per_cell_step(precision)
                    steps = 3 if args.quick else max(5, min(200, int(2e8 / (n * n * 50))))
                    per_step = time_steps(s, steps, 2 if args.quick else 5)
                    rate = n * n / per_step
                    traffic = per_cell * n * n / per_step
                    row = dict(device=args.device, model=model, precision=precision, n=n, cells=n * n,
                               threads=thr, seconds_per_step=per_step, cell_updates_per_second=rate,
                               bytes_per_second=traffic, fraction_of_copy=traffic / bandwidth if cuda else None)
                    rows.append(row)
                    frac = f"{traffic / bandwidth:7.1%}" if cuda else "      -"
                    print(f"{model:>9} {precision:>8} {n:5d} {thr:3d} {per_step:10.3e} {rate / 1e6:12.2f} "
                          f"{traffic / 1e9:8.1f} {frac}")
                    del s
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if args.plot:
        plot(rows, args.plot)
    print(f"# {platform.node()} {platform.processor() or platform.machine()} python {platform.python_version()}")
    return rows


def plot(rows, path):
    """Cell-updates per second against cells, log-log, one line per device/model/precision/threads
    (PyVista's 2-D chart, off-screen; skipped with a message where it cannot render)."""
    from warpflow.render import rendering_available

    ok, why = rendering_available()
    if not ok:
        print(f"no plot: {why}", file=sys.stderr)
        return
    import pyvista as pv

    chart = pv.Chart2D(x_label="log10 cells", y_label="log10 cell-updates per second")
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
               "tab:gray", "tab:olive", "tab:cyan"]
    keys = sorted({(r["device"], r["model"], r["precision"], r["threads"]) for r in rows})
    for k, key in enumerate(keys):
        sel = sorted((r for r in rows if (r["device"], r["model"], r["precision"], r["threads"]) == key),
                     key=lambda r: r["cells"])
        x = np.log10([r["cells"] for r in sel])
        y = np.log10([r["cell_updates_per_second"] for r in sel])
        label = f"{key[0]} {key[1]} {key[2]}" + (f" x{key[3]}" if not str(key[0]).startswith("cuda") else "")
        chart.line(x, y, color=colours[k % len(colours)], width=2.0, label=label)
        chart.scatter(x, y, color=colours[k % len(colours)], size=6)
    legend = chart.legend  # bottom right: the large grids' points stay visible at the top right
    legend.SetHorizontalAlignment(legend.RIGHT)
    legend.SetVerticalAlignment(legend.BOTTOM)
    plotter = pv.Plotter(off_screen=True, window_size=(1000, 650))
    plotter.add_chart(chart)
    plotter.screenshot(path)
    plotter.close()
    print(f"plot -> {path}")


if __name__ == "__main__":
    main()
