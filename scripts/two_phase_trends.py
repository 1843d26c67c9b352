"""The paper's parameter studies with the two-phase model (MODEL §6.1, §6.2, §6.4): curved chute
(Fig. 6 pore pressure, Fig. 7 hypoplasticity) and the dam break (Fig. 9/10).

    python scripts/two_phase_trends.py [--refine 1] [--device cpu|cuda] [--precision float64]

``--refine 1`` is the paper's grid (chute 161 x 73, dam break 161 points along X); 0.5 halves
the resolution (the tests use it). Prints one line per run: the centre-line front, heights,
solid concentration and front steepness, all in scaled units (MODEL §1), and the cost.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from warpflow.scene import embedded_scene
from warpflow.simulation import Simulation

CHUTE_TIMES = (10.0, 14.0)  # scaled (MODEL A31)
DAM_TIMES = (1.98, 3.96)  # 0.2 s and 0.4 s at L = 0.1 m
FRONT_DEPTH = 1e-3  # scaled: the front is the last cell with h > 1e-3 (MODEL §6.4)
BODY_DEPTH_FRACTION = 0.5  # the "body" of peak_solid_fraction: h >= 0.5 max h


def chute(euler_basal=0.0, hypoplastic_number=0.0, refine=1.0, device="cpu", precision="float64",
          overrides=(), times=CHUTE_TIMES, keep_fields=False):
    """Curved chute (MODEL §6.1, Table A) with model = "full", Eu = Eu|_b / 100 (A25).

    ``keep_fields`` also returns the scaled depth and the solid fraction at each time (under
    ``"depth"``, ``"solid_fraction"``) and the scaled cell-centre coordinates ``"x"``, ``"y"``,
    for the figures of scripts/paper_figures.py."""
    nx, ny = int(round(160 * refine)) + 1, int(round(72 * refine)) + 1
    scene = embedded_scene("chute", [
        "physics.model=full", f"terrain.nx={nx}", f"terrain.ny={ny}", f"terrain.dx={8.0 / (nx - 1)}",
        f"physics.euler_basal={euler_basal}", f"physics.euler={euler_basal / 100}",
        f"physics.hypoplastic_number={hypoplastic_number}", f"numerics.precision={precision}",
        "output.times=[]", "output.maps=[]", *overrides])
    sim = Simulation(scene, device=device)
    s = sim.solver
    L, T = s.length_scale, s.time_scale
    X = sim.grid.x / L
    centre = int(np.argmin(np.abs(sim.grid.y / L - 18.0)))
    out = {"nx": nx, "ny": ny, "centre": centre}
    if keep_fields:
        out["x"], out["y"] = X, sim.grid.y / L
    wall = 0.0
    for t in times:
        t0 = time.perf_counter()
        sim.run(end_time=t * T)
        wall += time.perf_counter() - t0
        h = sim.field("depth") / L
        nu = sim.field("solid_fraction")
        line = h[centre]
        wet = np.flatnonzero(line > FRONT_DEPTH)
        body = h > 0.1 * h.max()
        k = int(line.argmax())
        slope = -np.diff(line) / (X[1] - X[0])
        key = f"t{t:g}"
        out[key] = {
            "front": float(X[wet.max()]) if wet.size else float("nan"),
            "h_max": float(line.max()), "x_h_max": float(X[k]),
            "solid_height_max": float((h * nu).max()),
            "nu_max_body": float(nu[body].max()),
            "front_slope": float(slope[k:].max()) if k < len(slope) else 0.0,
            "e_max": float(s.pore_pressure()[h > FRONT_DEPTH].max()),
            "nu_peak": peak_solid_fraction(h, nu),
        }
        if keep_fields:
            out[key].update(depth=h, solid_fraction=nu)
    out["steps"] = sim.step
    out["wall"] = wall
    out["cell_updates_per_s"] = nx * ny * sim.step / wall
    out["mass_change"] = [(a - b) / b for a, b in zip(s.phase_volumes(), _released_phases(sim))]
    out["negative_events"] = s.negative_depth_events()[0]
    return out


def peak_solid_fraction(h, nu, body=BODY_DEPTH_FRACTION):
    """Largest nu_s where h >= ``body`` * max h. The plain maximum of nu_s is ~1 in every run, in
    thin cells the fluid has drained from (MODEL §6.1's packing warning); this is the peak
    concentration of the body."""
    return float(nu[h >= body * h.max()].max())


def _released_phases(sim):
    r = sim.scene.release
    return (sim.released_volume * r.solid_fraction, sim.released_volume * (1.0 - r.solid_fraction))


def dam_break(with_fields=True, refine=1.0, ny=4, device="cpu", precision="float64", block_length=3.0,
              overrides=(), times=DAM_TIMES, keep_fields=False):
    """Dam break (MODEL §6.2, Table B): flat [0, 8] x [0, 2] scaled, block [0, block_length] x h = 1,
    nu_s = 0.6, wall at X = 0 and on the sides, open at X = 8; (Eu, Eu|_b, N_Z) =
    (0.00125, 0.125, 1.5) with the fields or (0, 0, 0) without. Uniform in Y, so a strip of ``ny``
    rows between the side walls carries the 2-D solution (``ny = 41`` is the paper's 161 x 41 grid
    on [0, 2] across and gives the same profiles). ``keep_fields`` also returns the scaled
    centre-row profiles of h and h nu_s (``"depth"``, ``"solid_height"``) and ``"x"``."""
    L = 0.1
    nx = int(round(160 * refine)) + 1
    dx = 0.8 / (nx - 1)
    eu, eub, nz = (0.00125, 0.125, 1.5) if with_fields else (0.0, 0.0, 0.0)
    scene = embedded_scene("chute", [
        "terrain.kind=flat", f"terrain.nx={nx}", f"terrain.ny={ny}", f"terrain.dx={dx}",
        "physics.model=full", f"physics.density_ratio={1 / 2.4}",  # flat: kappa = 0
        "physics.basal_friction_angle=36", "physics.navier_number=40", "physics.drag_coefficient=12",
        "physics.viscous_number=300", f"physics.euler={eu}", f"physics.euler_basal={eub}",
        f"physics.hypoplastic_number={nz}", "release.solid_fraction=0.6", "release.pore_pressure=0.001",
        "release.stress=0.1", "numerics.boundary_west=wall", "numerics.boundary_south=wall",
        "numerics.boundary_north=wall", "numerics.boundary_east=open", f"numerics.precision={precision}",
        "output.times=[]", "output.maps=[]", *overrides])
    x = (np.arange(nx) * dx) / L
    depth = np.repeat(np.where(x <= block_length + 1e-9, L, 0.0)[None], ny, 0)
    sim = Simulation(scene, device=device, release_depth=depth)
    s = sim.solver
    out = {"nx": nx, "ny": ny}
    if keep_fields:
        out["x"] = x
    wall = 0.0
    for t in times:
        t0 = time.perf_counter()
        sim.run(end_time=t * s.time_scale)
        wall += time.perf_counter() - t0
        h = sim.field("depth")[ny // 2] / L
        nu = sim.field("solid_fraction")[ny // 2]
        hs = h * nu
        wet = np.flatnonzero(h > FRONT_DEPTH)
        solid = np.flatnonzero(hs > FRONT_DEPTH)
        out[f"t{t:g}"] = {
            "h_at": {X: float(np.interp(X, x, h)) for X in (0.0, 1.0, 2.0, 3.0, 3.5)},
            "front": float(x[wet.max()]), "solid_front": float(x[solid.max()]),
            "max_slope": float(np.abs(np.diff(h)).max() / (x[1] - x[0])),
            "rear_height": float(h[: max(1, int(1.0 / (x[1] - x[0])))].mean()),
            "nu_peak": peak_solid_fraction(h, nu),
            "solid_height_max": float(hs.max()),
        }
        if keep_fields:
            out[f"t{t:g}"].update(depth=h, solid_height=hs)
    out["steps"] = sim.step
    out["wall"] = wall
    out["cell_updates_per_s"] = nx * ny * sim.step / wall
    return out


def level_costs(refine=1.0, device="cpu", precision="float32", steps=200, warmup=20, threads=1):
    """Cell updates per second of each model level on the chute (the same scene and state, every
    cell updated: no active region): single-phase granular, two_phase, two_phase + pore pressure,
    two_phase + hypoplasticity, full."""
    nx, ny = int(round(160 * refine)) + 1, int(round(72 * refine)) + 1
    base = [f"terrain.nx={nx}", f"terrain.ny={ny}", f"terrain.dx={8.0 / (nx - 1)}", f"numerics.precision={precision}",
            "output.times=[]", "output.maps=[]", "physics.euler_basal=0.05", "physics.euler=0.0005",
            "physics.hypoplastic_number=0.5", "numerics.active_region=false", f"numerics.cpu_threads={threads}"]
    levels = {
        "granular": ["physics.model=granular"],
        "two_phase": ["physics.model=two_phase"],
        "pore_pressure": ["physics.model=two_phase", "physics.pore_pressure=true"],
        "hypoplasticity": ["physics.model=two_phase", "physics.hypoplasticity=true"],
        "full": ["physics.model=full"],
    }
    out = {}
    for name, extra in levels.items():
        sim = Simulation(embedded_scene("chute", base + extra), device=device)
        sim.solver.advance(1e30, max_steps=warmup)
        sim.solver.time  # synchronise
        t0 = time.perf_counter()
        n = sim.solver.advance(1e30, max_steps=steps)
        sim.solver.time
        out[name] = nx * ny * n / (time.perf_counter() - t0)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--refine", type=float, default=1.0)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--precision", default="float64")
    ap.add_argument("--only", choices=("chute", "dam", "cost"), default=None)
    a = ap.parse_args(argv)
    if a.only == "cost":
        for name, rate in level_costs(a.refine, a.device, a.precision).items():
            print(f"cost {name:<15} {rate / 1e6:8.2f} M cell-updates/s ({a.device}, {a.precision})", flush=True)
        return
    if a.only in (None, "chute"):
        for eub, nz in ((0.0, 0.0), (0.05, 0.0), (0.1, 0.0), (0.0, 0.5), (0.0, 0.8), (0.1, 0.5), (0.05, 0.1)):
            r = chute(eub, nz, a.refine, a.device, a.precision)
            print(f"chute Eu_b={eub:<5} N_Z={nz:<4} {r}", flush=True)
        r = chute(0.0, 0.8, a.refine, a.device, a.precision, overrides=["physics.tension_cap=false"])
        print(f"chute Eu_b=0.0   N_Z=0.8  tension_cap=false {r}", flush=True)
    if a.only in (None, "dam"):
        for fields in (False, True):
            r = dam_break(fields, a.refine, device=a.device, precision=a.precision)
            print(f"dam_break fields={fields} {r}", flush=True)
        r = dam_break(True, a.refine, device=a.device, precision=a.precision, overrides=["physics.tension_cap=false"])
        print(f"dam_break fields=True tension_cap=false {r}", flush=True)


if __name__ == "__main__":
    main()
