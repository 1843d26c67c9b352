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
    """Minimal device-memory traffic of one step per cell (each array once per kernel).

    Per stage: face_x and face_y read the state (3) + static flag + geometry (4) and write 8
    face components; drain reads q + 2 mass components and writes theta; update reads state
    (3) + static + base (3) + 16 face components + 5 theta + 5 geometry and writes 3 + static.
    """
    r = 8 if precision == "float64" else 4
    i = 4
    face = 2 * ((3 + 4) * r + i + 8 * r)
    drain = (1 + 4) * r + r
    update = (3 + 3 + 16 + 5 + 5) * r + i + 3 * r + i
    return stages * (face + drain + update)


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
    ap.add_argument("--models", nargs="+", default=["granular", "fluid"])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--quick", action="store_true", help="tiny grids and few steps (a smoke test)")
    ap.add_argument("--csv", default=None)
    ap.add_argument("--plot", default=None)
    args = ap.parse_args(argv)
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
                    s = make_solver(n, model, precision, args.device, thr)
                    steps = 3 if args.quick else max(5, min(200, int(2e8 / (n * n * 50))))
                    per_step = time_steps(s, steps, 2 if args.quick else 5)
                    rate = n * n / per_step
                    traffic = bytes_per_cell_step(precision) * n * n / per_step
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
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no plot", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(7, 4.5))
    keys = sorted({(r["device"], r["model"], r["precision"], r["threads"]) for r in rows})
    for key in keys:
        sel = [r for r in rows if (r["device"], r["model"], r["precision"], r["threads"]) == key]
        ax.loglog([r["cells"] for r in sel], [r["cell_updates_per_second"] for r in sel], "o-",
                  label=f"{key[0]} {key[1]} {key[2]} x{key[3]}")
    ax.set_xlabel("cells")
    ax.set_ylabel("cell-updates per second")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
