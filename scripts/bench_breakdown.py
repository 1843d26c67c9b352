"""Where a step's time goes: the wall time of each kernel of one step, per model and grid size.

    python scripts/bench_breakdown.py [--device cpu|cuda] [--sizes 1024 4096] [--models granular full]
        [--precision float32] [--steps 20] [--csv FILE]

Each launch of a step is timed on its own (the device is synchronised before and after it, so
on CUDA the numbers include no overlap and a few microseconds of synchronisation each; the step
itself runs as a CUDA graph in scripts/bench_kernels.py). Prints, per kernel, the milliseconds
per step, the share of the step and cell-updates/s of that kernel alone; the grids are those of
bench_kernels.py (a pile covering most of a 5 degree plane, every cell active).
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_kernels import make_full_solver, make_solver  # noqa: E402


def breakdown(solver, steps: int, kernels: dict | None = None) -> dict[str, float]:
    """Median seconds per step spent in each kernel (by kernel name), over ``steps`` steps;
    ``kernels`` (a dict) receives the kernel object of each name."""
    kernels = {} if kernels is None else kernels
    wp = solver.wp
    device = solver.device
    solver.use_graphs = False
    solver.advance(1e30, max_steps=2)  # compile and warm up
    per_step: dict[str, list[float]] = defaultdict(list)
    original = solver._launch
    current: dict[str, float] = defaultdict(float)

    def timed(kernel, dim, inputs, stream=None):
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        original(kernel, dim, inputs, stream)
        wp.synchronize_device(device)
        name = kernel.key.split("__")[-1]
        current[name] += time.perf_counter() - t0
        kernels.setdefault(name, kernel)

    solver._launch = timed
    kernels.clear()
    try:
        for _ in range(steps):
            current.clear()
            solver.advance(1e30, max_steps=1)
            for name, seconds in current.items():
                per_step[name].append(seconds)
    finally:
        solver._launch = original
    return {name: statistics.median(v) for name, v in per_step.items()}


def graph_breakdown(solver, steps: int, replays: int = 20) -> dict[str, float]:
    """CUDA: seconds per step of each kernel inside a captured graph, as the solver replays its
    steps (no synchronisation between launches): for each kernel, a graph of ``steps`` steps
    holding only that kernel's launches is timed over ``replays`` replays (median of three
    batches), and "step" is the graph of whole steps. The state is left meaningless (the other
    kernels are left out), so the solver is for timing only; every cell of the benchmark grid
    is wet, so early exits of dry cells do not shorten any kernel."""
    wp = solver.wp
    device = solver.device
    solver.advance(1e30, max_steps=2)  # compile and warm up
    region = solver.full_region()
    original = solver._launch
    names: list[str] = []

    def short(kernel):
        return kernel.key.split("__")[-1]

    def capture(keep):
        def filtered(kernel, dim, inputs, stream=None):
            if short(kernel) not in names:
                names.append(short(kernel))
            if keep(short(kernel)):
                original(kernel, dim, inputs, stream)

        solver._launch = filtered
        try:
            with wp.ScopedCapture(device=device) as cap:
                for _ in range(steps):
                    solver._step_launches(region)
        finally:
            solver._launch = original
        return cap.graph

    def seconds_per_step(graph):
        wp.capture_launch(graph)
        wp.synchronize_device(device)
        samples = []
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(replays):
                wp.capture_launch(graph)
            wp.synchronize_device(device)
            samples.append((time.perf_counter() - t0) / (replays * steps))
        return statistics.median(samples)

    times = {"step": seconds_per_step(capture(lambda name: True))}
    for name in list(names):
        times[name] = seconds_per_step(capture(lambda n, name=name: n == name))
    return times


def cuda_resources(kernel, solver) -> dict:
    """Registers and local (spilled) memory per thread of a compiled CUDA kernel at the solver's
    block size, and the blocks of that size one multiprocessor holds by registers alone (65536
    registers per SM on Hopper; allocated per warp in units of 256)."""
    try:
        props = solver.wp.get_cuda_kernel_properties(kernel, solver.device, block_dim=solver.block_dim)
    except RuntimeError:  # a generic kernel (the clock): Warp reports only concrete overloads
        return {"registers": -1, "local_bytes": -1, "blocks_per_sm_by_registers": -1}
    regs = props["register_count"]
    per_warp = -(-regs * 32 // 256) * 256
    warps = solver.block_dim // 32
    return {"registers": regs, "local_bytes": props["local_memory_size"],
            "blocks_per_sm_by_registers": 65536 // (per_warp * warps) if regs else 0}


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", type=int, nargs="+", default=None)
    ap.add_argument("--models", nargs="+", default=["granular", "full"], choices=("granular", "fluid", "full"))
    ap.add_argument("--precision", default="float32", choices=("float32", "float64"))
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--quick", action="store_true", help="a 32^2 grid and 3 steps (a smoke test)")
    ap.add_argument("--graph", action="store_true",
                    help="CUDA: time each kernel inside captured graphs of --steps steps (graph_breakdown)")
    ap.add_argument("--csv", default=None)
    args = ap.parse_args(argv)
    cuda = args.device.startswith("cuda")
    sizes = args.sizes or ([32] if args.quick else ([1024, 4096] if cuda else [256, 512]))
    steps = 3 if args.quick else args.steps
    rows = []
    for model in args.models:
        for n in sizes:
            if model == "full":
                solver = make_full_solver(n, args.precision, args.device)
            else:
                solver = make_solver(n, model, args.precision, args.device, threads=1)
            used: dict = {}
            times = breakdown(solver, steps, used)
            total = sum(times.values())
            print(f"{model} {args.precision} {n}^2 on {args.device}: {total * 1e3:.3f} ms per step (kernels timed one by one)")
            if cuda and args.graph:
                graph = graph_breakdown(solver, min(steps, 8))
                print(f"    in graphs: a step {graph['step'] * 1e6:.1f} us; each kernel alone, us per step: "
                      + ", ".join(f"{k} {v * 1e6:.1f}" for k, v in graph.items() if k != "step"))
                for name, seconds in graph.items():
                    rows.append({"model": model, "precision": args.precision, "n": n, "device": args.device,
                                 "kernel": f"graph:{name}", "ms_per_step": seconds * 1e3,
                                 "share": seconds / graph["step"], "cell_updates_per_s": n * n / seconds})
            for name, seconds in sorted(times.items(), key=lambda kv: -kv[1]):
                row = {"model": model, "precision": args.precision, "n": n, "device": args.device, "kernel": name,
                       "ms_per_step": seconds * 1e3, "share": seconds / total,
                       "cell_updates_per_s": n * n / seconds}
                extra = ""
                if cuda:
                    row.update(cuda_resources(used[name], solver))
                    extra = (f"  {row['registers']:3d} registers, {row['local_bytes']} B local, "
                             f"{row['blocks_per_sm_by_registers']} blocks of {solver.block_dim} per SM")
                rows.append(row)
                print(f"    {name:>18} {seconds * 1e3:9.3f} ms  {100 * seconds / total:5.1f} %{extra}")
    if args.csv:
        write_csv(rows, args.csv)
    return rows


def write_csv(rows: list[dict], path) -> None:
    """``rows`` as CSV; the header is the union of their keys in order of appearance (on CUDA the
    in-graph rows have no register columns), a missing value an empty field."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for row in rows for k in row)))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
