"""The speed/accuracy trade (issue #7): error against cost on three reference problems.

* ``mangeney``: the granular dam break on a 35 deg incline (Mangeney et al. 2000; delta = 20 deg,
  h0 = 1 m, t = 2 s) against its analytic solution, measured as scripts/mangeney_convergence.py
  does (1-D strip, L1 over the window the west boundary cannot reach).
* ``order``: the smooth problem of tests/test_core_order.py (a 5 cm Gaussian hump on a 1 m lake
  over a bed bump, fluid, walls, t = 1.5 s) against a run 4 x finer than the finest level
  (minmod, RK3, CFL 0.2, float64), averaged onto each grid.
* ``chute``: the paper's curved chute (warpflow/scenes/chute.toml) with physics.model = "full"
  and active pore pressure and hypoplasticity (Eu_b = 0.05, Eu = Eu_b / 100, N_Z = 0.5, the
  values of scripts/two_phase_trends.py level_costs), at t = 14 scaled, against a run 4 x finer
  than the paper's grid (641 x 289, paper numerics, float64), averaged onto each grid.

Around a base point, the paper's numerics (minmod, RK2, CFL 0.1) in warpflow's default float32,
one axis varies at a time: precision, limiter, integrator, CFL and, for the chute, the physics
level (error always against the full-physics reference); every setting runs at every resolution
level. CFL values above the scene's limit 0.25 are probed at one level only (``beyond`` rows,
never candidates for the front). Errors: L1 of the depth, front position, a volume error; cost:
the CPU time of the time stepping (this process's, so other load on the machine inflates it less than
the wall time, also recorded) and the cell-updates (cells x RK steps; x stages as well).

Writes ``accuracy.csv``, ``accuracy.png`` and the generated part of ``ACCURACY.md`` into
``--out`` (default docs/). Reference runs are cached under ``--cache`` (keyed by the kernel and
solver sources, so an edited kernel recomputes them).

    python scripts/tradeoff.py                  # the full study (about 25 CPU minutes, 2 cores)
    python scripts/tradeoff.py --quick          # smoke run: tiny grids, five settings
    python scripts/tradeoff.py --problems chute --axes preset   # a part; the CSV keeps the other rows
    python scripts/tradeoff.py --from-csv docs/accuracy.csv   # re-plot and rewrite the doc only
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import hashlib
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import mangeney_convergence as mangeney_study  # noqa: E402

from warpflow import analytic, dem  # noqa: E402
from warpflow.presets import PRESETS  # noqa: E402
from warpflow.scene import Scene, embedded_scene, parse_scene  # noqa: E402
from warpflow.simulation import Simulation, SimulationError  # noqa: E402

DOC_BEGIN = "<!-- BEGIN GENERATED: scripts/tradeoff.py -->"
DOC_END = "<!-- END GENERATED -->"

# The paper's numerics (Heß, Tai & Wang 2019, MODEL §5) in warpflow's default precision.
BASE = ("numerics.limiter=minmod", "numerics.integrator=rk2", "numerics.cfl=0.1", "numerics.precision=float32")
STAGES = {"rk2": 2, "rk3": 3}


@dataclasses.dataclass(frozen=True)
class Setting:
    """One point of an axis: scene overrides on top of BASE."""

    axis: str
    label: str
    overrides: tuple[str, ...] = ()
    beyond_cfl: float | None = None  # a CFL the scene refuses (> 0.25): forced past validation, a probe only


NUMERICS_SETTINGS = (
    Setting("base", "paper"),
    Setting("precision", "float64", ("numerics.precision=float64",)),
    Setting("limiter", "first_order", ("numerics.limiter=first_order",)),
    Setting("limiter", "generalized_minmod", ("numerics.limiter=generalized_minmod", "numerics.theta=1.5")),
    Setting("limiter", "mc", ("numerics.limiter=mc",)),
    Setting("integrator", "rk3", ("numerics.integrator=rk3",)),
    Setting("cfl", "cfl=0.05", ("numerics.cfl=0.05",)),
    Setting("cfl", "cfl=0.2", ("numerics.cfl=0.2",)),
    Setting("cfl", "cfl=0.25", ("numerics.cfl=0.25",)),
)
PHYSICS_SETTINGS = (
    Setting("physics", "granular", ("physics.model=granular",)),
    Setting("physics", "two_phase", ("physics.model=two_phase",)),
    Setting("physics", "two_phase+pore_pressure", ("physics.model=two_phase", "physics.pore_pressure=true")),
    Setting("physics", "two_phase+hypoplasticity", ("physics.model=two_phase", "physics.hypoplasticity=true")),
)
PRESET_SETTINGS = tuple(Setting("preset", p.name, p.overrides) for p in PRESETS.values())
BEYOND_SETTINGS = tuple(Setting("beyond", f"cfl={c:g}", (), c) for c in (0.3, 0.4, 0.5, 0.75, 1.0))
QUICK_SETTINGS = (NUMERICS_SETTINGS[0], NUMERICS_SETTINGS[1], NUMERICS_SETTINGS[5], NUMERICS_SETTINGS[8],
                  BEYOND_SETTINGS[2])  # paper, float64, rk3, CFL 0.25, CFL 0.5


def forced_cfl(scene: Scene, cfl: float) -> Scene:
    """The scene with numerics.cfl set past its validated range (probing where the scheme breaks)."""
    object.__setattr__(scene.numerics, "cfl", float(cfl))
    return scene


def run_simulation(sim: Simulation) -> dict:
    """Run to the scene's end time; the cost and how it ended."""
    cpu0 = time.process_time()
    try:
        stats = sim.run()
        status = "ok" if stats.stop_reason == "end_time" else f"stopped ({stats.stop_reason}: dt collapsed)"
        steps, wall = stats.steps, stats.wall_time
    except SimulationError as err:
        status, steps, wall = f"non-finite ({str(err).split(';')[0]})", sim.step, sim.wall_time
    negative = sim.solver.negative_depth_events()[0]
    return {"status": status, "steps": steps, "wall_time": wall, "cpu_time": time.process_time() - cpu0,
            "negative_depth_events": negative}


def sources_hash() -> str:
    """Hash of the kernel and solver sources: a cached reference is valid only for the same code."""
    h = hashlib.sha1()
    for path in sorted([*(ROOT / "kernels").glob("*.py"), ROOT / "warpflow" / "solver.py",
                        ROOT / "warpflow" / "two_phase_solver.py", ROOT / "warpflow" / "simulation.py"]):
        h.update(path.read_bytes())
    return h.hexdigest()[:12]


SOURCES = sources_hash()  # the version this process imports (the kernels are read once, at first use)


def block_average(fine: np.ndarray, factor: int) -> np.ndarray:
    """Average of ``factor`` consecutive cells (cell-centred grids sharing their outer faces)."""
    return fine.reshape(-1, factor).mean(axis=1)


def node_restriction(n_fine: int, factor: int) -> np.ndarray:
    """(n_coarse, n_fine) weights averaging a node-centred fine grid onto a coarse one whose cell
    [x - D/2, x + D/2] covers ``factor`` fine cells: full weight inside, half at the two ends
    (cells cut by the coarse face); renormalised where the coarse cell reaches past the domain."""
    n_coarse = (n_fine - 1) // factor + 1
    w = np.zeros((n_coarse, n_fine))
    half = factor // 2
    for i in range(n_coarse):
        for k in range(factor * i - half, factor * i + half + 1):
            if 0 <= k < n_fine:
                w[i, k] = 0.5 if abs(k - factor * i) == half else 1.0
    return w / w.sum(axis=1, keepdims=True)


# ----------------------------------------------------------------------------------------------
# The three problems
# ----------------------------------------------------------------------------------------------


class Problem:
    """A reference problem: scenes per resolution level, a reference, and the error measures."""

    name = ""
    title = ""
    l1_unit = ""
    level_name = ""
    physics_settings: tuple[Setting, ...] = ()

    def __init__(self, quick: bool, cache: Path):
        self.quick = quick
        self.cache = cache

    def scene(self, level, overrides) -> Scene:
        raise NotImplementedError

    def simulation(self, scene: Scene, level) -> Simulation:
        return Simulation(scene, device="cpu")

    def measure(self, sim: Simulation, level) -> dict:
        raise NotImplementedError

    def expected_steps(self, level, cfl: float) -> float:
        raise NotImplementedError

    def grid_of(self, level) -> tuple[int, int, float]:
        raise NotImplementedError

    def settings(self) -> tuple[Setting, ...]:
        if self.quick:
            return QUICK_SETTINGS
        return NUMERICS_SETTINGS + self.physics_settings + PRESET_SETTINGS + BEYOND_SETTINGS

    def cached_reference(self, key: str, compute) -> dict[str, np.ndarray]:
        path = self.cache / f"{self.name}_{key}_{SOURCES}.npz"
        if path.exists():
            return dict(np.load(path))
        t0 = time.perf_counter()
        arrays = compute()
        print(f"  reference {self.name} {key}: {time.perf_counter() - t0:.1f} s wall", flush=True)
        self.cache.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **arrays)
        return arrays


class Mangeney(Problem):
    name = "mangeney"
    title = "Mangeney et al. (2000) granular dam break, 35 deg, analytic"
    l1_unit = "m^2"
    level_name = "cells along X"

    def __init__(self, quick, cache):
        super().__init__(quick, cache)
        self.levels = (36, 72, 144) if quick else (60, 120, 240, 480, 960)
        self.paper_level = self.levels[-2]
        self.end_time = 0.5 if quick else 2.0
        self.reference_text = "analytic (warpflow.analytic.mangeney), exact cell averages"

    def grid_of(self, cells):
        cells = int(cells)
        return cells, mangeney_study.ROWS, (mangeney_study.X_MAX - mangeney_study.X_MIN) / cells

    def scene(self, cells, overrides):
        nx, ny, dx = self.grid_of(cells)
        data = {
            "terrain": {"kind": "inclined_plane", "nx": nx, "ny": ny, "dx": dx, "slope_deg": mangeney_study.THETA_DEG},
            "release": {"kind": "none"},
            "physics": {"model": "granular", "basal_friction_angle": mangeney_study.DELTA_DEG, "curvature": True,
                        "pressure_form": "conservative", "earth_pressure": "hydrostatic", "gravity": 9.81},
            "numerics": {"dry_tolerance": 1e-6 * mangeney_study.H0, "velocity_threshold": 1e-5 * mangeney_study.H0,
                         "boundary_south": "wall", "boundary_north": "wall"},
            "run": {"end_time": self.end_time},
            "output": {"times": [], "maps": [], "snapshots": False},
        }
        return parse_scene(data, overrides=overrides, source=f"<tradeoff mangeney N={cells}>")

    def simulation(self, scene, cells):
        nx, ny, dx = self.grid_of(cells)
        terrain = dem.inclined_plane(nx, ny, dx, slope_deg=mangeney_study.THETA_DEG,
                                     x0=mangeney_study.X_MIN + 0.5 * dx)
        x = terrain.grid.x
        depth = np.repeat(mangeney_study.exact_depth_average(x, dx, 0.0)[None, :], ny, axis=0)
        return Simulation(scene, device="cpu", terrain=terrain, release_depth=depth)

    def expected_steps(self, cells, cfl):
        return 1.6 * cells * self.end_time / 2.0 * (0.2 / cfl)  # 826 steps at N = 480, CFL 0.2, t = 2 s

    def measure(self, sim, cells):
        nx, ny, dx = self.grid_of(cells)
        x = sim.grid.x
        h = sim.field("depth")[ny // 2]
        exact = mangeney_study.exact_depth_average(x, dx, self.end_time)
        window = x - 0.5 * dx >= mangeney_study.window_start(self.end_time)
        wet = np.flatnonzero(h > mangeney_study.FRONT_DEPTH)
        front = float(x[wet.max()] + 0.5 * dx) if wet.size else float("nan")
        front_exact = float(analytic.slope_to_grid(
            analytic.mangeney_front(self.end_time, mangeney_study.H0, mangeney_study.THETA_DEG,
                                    mangeney_study.DELTA_DEG), mangeney_study.THETA_DEG))
        ahead = x - 0.5 * dx >= 0.0  # beyond the dam (a cell face for every level)
        return {"l1_depth": float(np.abs(h - exact)[window].sum() * dx),
                "front_error": front - front_exact,
                "volume_error": float(h[ahead].sum() / exact[ahead].sum() - 1.0)}


class SmoothOrder(Problem):
    name = "order"
    title = "smooth waves over a bump (tests/test_core_order.py), 4x finer reference"
    l1_unit = "m^2 (of J h)"
    level_name = "cells along X"
    DOMAIN = (-15.0, 15.0)
    REFERENCE_NUMERICS = ("numerics.limiter=minmod", "numerics.integrator=rk3", "numerics.cfl=0.2",
                          "numerics.precision=float64")
    HUMP_VOLUME = 0.05 * 3.0 * math.sqrt(math.pi)  # m^2: the released Gaussian hump, the volume errors' scale

    def __init__(self, quick, cache):
        super().__init__(quick, cache)
        self.levels = (25, 50, 100) if quick else (50, 100, 200, 400, 800)
        self.paper_level = self.levels[-2]
        self.end_time = 0.5 if quick else 1.5
        self.reference_cells = 4 * self.levels[-1]
        self.reference_text = (f"N = {self.reference_cells} (4 x the finest level), minmod, RK3, CFL 0.2, float64, "
                               "averaged over blocks of cells")

    @staticmethod
    def bed(x):
        return 0.2 * np.exp(-((x - 3.0) / 3.0) ** 2)

    def grid_of(self, cells):
        cells = int(cells)
        return cells, 5, (self.DOMAIN[1] - self.DOMAIN[0]) / cells

    def scene(self, cells, overrides):
        nx, ny, dx = self.grid_of(cells)
        data = {
            "terrain": {"kind": "flat", "nx": nx, "ny": ny, "dx": dx},
            "release": {"kind": "none"},
            "physics": {"model": "fluid", "pressure_form": "conservative", "curvature": True, "gravity": 9.81},
            "numerics": {"dry_tolerance": 1e-6, "velocity_threshold": 1e-5, "boundary_west": "wall",
                         "boundary_east": "wall", "boundary_south": "wall", "boundary_north": "wall"},
            "run": {"end_time": self.end_time},
            "output": {"times": [], "maps": [], "snapshots": False},
        }
        return parse_scene(data, overrides=overrides, source=f"<tradeoff order N={cells}>")

    def simulation(self, scene, cells):
        nx, ny, dx = self.grid_of(cells)
        grid = dem.Grid(nx=nx, ny=ny, dx=dx, dy=dx, x0=self.DOMAIN[0] + 0.5 * dx)
        terrain = dem.Terrain(z=np.repeat(self.bed(grid.x)[None, :], ny, axis=0), grid=grid, name="bump")
        sim = Simulation(scene, device="cpu", terrain=terrain, release_depth=np.zeros(grid.shape))
        offsets = ((np.arange(16) + 0.5) / 16 - 0.5) * dx
        level = (1.0 + 0.05 * np.exp(-((grid.x[:, None] + offsets[None, :]) / 3.0) ** 2)).mean(axis=1)
        depth = (level - sim.solver.zc[0]) * sim.solver.c[0]  # normal depth of the water column
        sim.solver.set_state(np.repeat(depth[None, :], ny, axis=0))
        sim.released_volume = sim.solver.volume()
        return sim

    def expected_steps(self, cells, cfl):
        return self.end_time * 3.5 * cells / (self.DOMAIN[1] - self.DOMAIN[0]) / cfl

    def reference(self) -> dict[str, np.ndarray]:
        """J h of the reference (``fine``) and of a run half as fine (``half``), which bounds its error."""
        def compute():
            out = {}
            for key, cells in (("fine", self.reference_cells), ("half", self.reference_cells // 2)):
                sim = self.simulation(self.scene(cells, [*self.REFERENCE_NUMERICS, "numerics.cpu_threads=1"]), cells)
                sim.run()
                out[key] = sim.solver.interior("q")[2]
            return out

        return self.cached_reference(f"N{self.reference_cells}_t{self.end_time:g}", compute)

    def measure(self, sim, cells):
        nx, ny, dx = self.grid_of(cells)
        q = sim.solver.interior("q")[ny // 2]
        ref = block_average(self.reference()["fine"], self.reference_cells // nx)
        east = sim.grid.x > 0.0  # the east-going wave, over the bump
        return {"l1_depth": float(np.abs(q - ref).sum() * dx), "front_error": float("nan"),
                "volume_error": float((q[east] - ref[east]).sum() * dx / self.HUMP_VOLUME)}

    def reference_uncertainty(self) -> float:
        """L1 difference, on the finest level's grid, of the reference and a run half as fine (for a
        second-order scheme about 4 x the reference's own error)."""
        r = self.reference()
        nx, _, dx = self.grid_of(self.levels[-1])
        fine = block_average(r["fine"], self.reference_cells // nx)
        half = block_average(r["half"], self.reference_cells // 2 // nx)
        return float(np.abs(fine - half).sum() * dx)


class Chute(Problem):
    name = "chute"
    title = "curved chute (paper §3.2), full physics, 4x finer reference"
    l1_unit = "m^3"
    level_name = "grid refinement of the paper's 161 x 73"
    FULL = ("physics.model=full", "physics.euler_basal=0.05", "physics.euler=0.0005",
            "physics.hypoplastic_number=0.5")
    RUNOUT_X = 3.4  # m: X = 34 scaled, where the chute's transition ends and the flat runout begins

    physics_settings = PHYSICS_SETTINGS

    def __init__(self, quick, cache):
        super().__init__(quick, cache)
        self.levels = (0.25, 0.5) if quick else (0.25, 0.5, 1.0, 2.0)
        self.paper_level = 0.5 if quick else 1.0
        self.reference_refine = 1.0 if quick else 4.0
        self.end_time = 0.403868 if quick else 1.413493  # t = 4 and 14 scaled
        self.reference_text = (f"{self.grid_of(self.reference_refine)[0]} x {self.grid_of(self.reference_refine)[1]} "
                               f"({self.reference_refine:g} x the paper's grid), minmod, RK2, CFL 0.1, float64, "
                               "full physics, averaged onto each grid")

    def grid_of(self, refine):
        return int(round(160 * refine)) + 1, int(round(72 * refine)) + 1, 0.05 / refine

    def scene(self, refine, overrides):
        nx, ny, dx = self.grid_of(refine)
        return embedded_scene("chute", [*self.FULL, f"terrain.nx={nx}", f"terrain.ny={ny}", f"terrain.dx={dx!r}",
                                        f"run.end_time={self.end_time}", "output.times=[]", "output.maps=[]",
                                        "output.snapshots=false", *overrides])

    def expected_steps(self, refine, cfl):
        return 874 * refine * self.end_time / 1.413493 * (0.1 / cfl)  # paper grid, CFL 0.1: 874 steps

    def reference(self) -> dict[str, np.ndarray]:
        def compute():
            overrides = [*BASE, "numerics.precision=float64", "numerics.cpu_threads=1"]
            sim = self.simulation(self.scene(self.reference_refine, overrides), self.reference_refine)
            result = run_simulation(sim)
            if result["status"] != "ok":
                raise RuntimeError(f"the chute reference run failed: {result['status']}")
            h = sim.field("depth")
            return {"depth": h, "volume_density": h * sim.solver.jacobian, "x": sim.grid.x,
                    "released_volume": np.array(sim.released_volume)}

        return self.cached_reference(f"r{self.reference_refine:g}_t{self.end_time:g}", compute)

    @staticmethod
    def front(x, h_centre, threshold):
        wet = np.flatnonzero(h_centre > threshold)
        return float(x[wet.max()] + 0.5 * (x[1] - x[0])) if wet.size else float("nan")

    def measure(self, sim, refine):
        nx, ny, dx = self.grid_of(refine)
        ref = self.reference()
        factor = int(round(self.reference_refine / refine))
        wy = node_restriction(ref["depth"].shape[0], factor)
        wx = node_restriction(ref["depth"].shape[1], factor)
        ref_h = wy @ ref["depth"] @ wx.T
        ref_v = wy @ ref["volume_density"] @ wx.T
        h = sim.field("depth")
        v = h * sim.solver.jacobian
        threshold = sim.scene.output.arrival_threshold
        front = self.front(sim.grid.x, h[ny // 2], threshold)
        ref_ny = ref["depth"].shape[0]
        front_ref = self.front(ref["x"], ref["depth"][ref_ny // 2], threshold)
        runout = sim.grid.x >= self.RUNOUT_X
        area = dx * dx
        return {"l1_depth": float(np.abs(h - ref_h).sum() * area), "front_error": front - front_ref,
                "volume_error": float((v[:, runout].sum() - ref_v[:, runout].sum()) * area
                                      / float(ref["released_volume"]))}


PROBLEMS = {"mangeney": Mangeney, "order": SmoothOrder, "chute": Chute}


# ----------------------------------------------------------------------------------------------
# The sweep
# ----------------------------------------------------------------------------------------------

COLUMNS = ("problem", "axis", "setting", "selectable", "level", "nx", "ny", "dx", "cells", "physics", "precision",
           "limiter", "integrator", "cfl", "stages", "steps", "cell_updates", "stage_updates", "wall_time",
           "cpu_time", "status", "negative_depth_events", "l1_depth", "front_error", "volume_error",
           "mass_change", "pareto_time", "pareto_updates", "sources")


def physics_label(scene: Scene) -> str:
    p = scene.physics
    label = str(p.model)
    if label == "two_phase":
        label += "".join(f"+{n}" for n in ("pore_pressure", "hypoplasticity") if getattr(p, n))
    return label


def run_case(problem: Problem, setting: Setting, level, warmed: set) -> dict:
    overrides = [*BASE, *setting.overrides, "numerics.cpu_threads=1"]
    scene = problem.scene(level, overrides)
    cfl = setting.beyond_cfl or scene.numerics.cfl
    guard = int(20 * problem.expected_steps(level, cfl)) + 1000
    scene = problem.scene(level, [*overrides, f"run.max_steps={guard}"])
    if setting.beyond_cfl:
        scene = forced_cfl(scene, setting.beyond_cfl)
    sim = problem.simulation(scene, level)
    if sim.solver.options not in warmed:  # compile / load the kernels outside the timed run
        problem.simulation(problem.scene(problem.levels[0], overrides), problem.levels[0]).run(max_steps=2)
        warmed.add(sim.solver.options)
    result = run_simulation(sim)
    nx, ny, dx = problem.grid_of(level)
    nm = scene.numerics
    stages = STAGES[str(nm.integrator)]
    row = {"problem": problem.name, "axis": setting.axis, "setting": setting.label,
           "selectable": setting.beyond_cfl is None, "level": level, "nx": nx, "ny": ny, "dx": dx,
           "cells": nx * ny, "physics": physics_label(scene), "precision": str(nm.precision),
           "limiter": str(nm.limiter), "integrator": str(nm.integrator), "cfl": nm.cfl, "stages": stages,
           **result, "cell_updates": nx * ny * result["steps"], "stage_updates": nx * ny * result["steps"] * stages,
           "mass_change": sim.volume() / sim.released_volume - 1.0, "sources": SOURCES}
    nan = {"l1_depth": float("nan"), "front_error": float("nan"), "volume_error": float("nan")}
    row.update(problem.measure(sim, level) if result["status"] == "ok" else nan)
    return row


AXIS_ORDER = ("base", "precision", "limiter", "integrator", "cfl", "physics", "preset", "beyond")
SETTING_ORDER = tuple(s.label for s in NUMERICS_SETTINGS + PHYSICS_SETTINGS + PRESET_SETTINGS + BEYOND_SETTINGS)


def sort_rows(rows: list[dict]) -> list[dict]:
    """Problem, axis, setting, level: the order of the sweep, whichever runs the rows came from."""
    def key(r):
        return (list(PROBLEMS).index(r["problem"]), AXIS_ORDER.index(r["axis"]),
                SETTING_ORDER.index(r["setting"]) if r["setting"] in SETTING_ORDER else len(SETTING_ORDER),
                float(r["level"]))

    return sorted(rows, key=key)


def pareto_flags(rows: list[dict], cost: str) -> list[bool]:
    """True for the rows no other selectable, finished row beats in both cost and L1 error."""
    pts = [(float(r[cost]), float(r["l1_depth"])) if r["status"] == "ok" and r["selectable"] else None for r in rows]
    flags = []
    for p in pts:
        if p is None or not math.isfinite(p[1]):
            flags.append(False)
            continue
        flags.append(not any(q is not None and q[0] <= p[0] and q[1] <= p[1] and q != p for q in pts))
    return flags


def mark_fronts(rows: list[dict]) -> None:
    for name in PROBLEMS:
        sub = [r for r in rows if r["problem"] == name]
        for cost, column in (("cpu_time", "pareto_time"), ("stage_updates", "pareto_updates")):
            for r, flag in zip(sub, pareto_flags(sub, cost)):
                r[column] = flag


def sweep(problem: Problem, axes: set[str] | None = None) -> list[dict]:
    rows, warmed = [], set()
    for setting in problem.settings():
        if axes is not None and setting.axis not in axes:
            continue
        levels = (problem.paper_level,) if setting.beyond_cfl else problem.levels
        for level in levels:
            row = run_case(problem, setting, level, warmed)
            rows.append(row)
            print(f"{problem.name:9s} {setting.label:26s} {level:>6g} {row['status'][:24]:24s} steps {row['steps']:6d} "
                  f"CPU {row['cpu_time']:8.2f} s  L1 {row['l1_depth']:.4e}  front {row['front_error']:+.3f}  "
                  f"vol {row['volume_error']:+.2e}", flush=True)
    return rows


# ----------------------------------------------------------------------------------------------
# CSV
# ----------------------------------------------------------------------------------------------


def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def read_csv(path: Path) -> list[dict]:
    numbers = {"level", "dx", "cfl", "wall_time", "cpu_time", "l1_depth", "front_error", "volume_error",
               "mass_change"}
    integers = {"nx", "ny", "cells", "stages", "steps", "cell_updates", "stage_updates", "negative_depth_events"}
    flags = {"selectable", "pareto_time", "pareto_updates"}
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            for k in numbers:
                r[k] = float(r[k])
            for k in integers:
                r[k] = int(r[k])
            for k in flags:
                r[k] = r.get(k) == "True"
            rows.append(r)
    return rows


# ----------------------------------------------------------------------------------------------
# Plot (PyVista charts, off-screen)
# ----------------------------------------------------------------------------------------------

COLOURS = {"paper": "black", "float64": "tab:blue", "first_order": "tab:orange", "generalized_minmod": "tab:green",
           "mc": "tab:red", "rk3": "tab:purple", "cfl=0.05": "tab:brown", "cfl=0.2": "tab:pink",
           "cfl=0.25": "tab:olive", "granular": "tab:cyan", "two_phase": "gold",
           "two_phase+pore_pressure": "darkseagreen", "two_phase+hypoplasticity": "slateblue",
           "fast": "lime", "balanced": "magenta", "reference": "navy"}


def _legend_chart(pv, settings: list[str]):
    """A chart that shows only its legend: one entry per setting, drawn outside its axes' range."""
    chart = pv.Chart2D()
    chart.line([10.0, 11.0], [10.0, 11.0], color="lightgrey", width=9, label="Pareto front")
    for setting in settings:
        marker = "s" if setting == "paper" else "d" if setting in PRESETS else "o"
        chart.scatter([10.0], [10.0], color=COLOURS[setting], size=9 if marker == "o" else 13, style=marker,
                      label=f"preset {setting}" if setting in PRESETS else setting)
    chart.x_range = [0.0, 1.0]
    chart.y_range = [0.0, 1.0]
    chart.hide_axes()
    chart.legend_visible = True
    chart.legend.SetHorizontalAlignment(chart.legend.LEFT)
    chart.legend.SetVerticalAlignment(chart.legend.TOP)
    return chart


def plot(path: Path, rows: list[dict], problems: list[Problem]) -> bool:
    """Error against CPU time (top) and against stage-updates (bottom), one column per problem,
    the Pareto front as a thick grey line, the legend in a column of its own. False when off-screen
    rendering is unavailable."""
    from warpflow.render import rendering_available

    ok, why = rendering_available()
    if not ok:
        print(f"no plot: {why}")
        return False
    import pyvista as pv

    columns = len(problems) + 1
    plotter = pv.Plotter(off_screen=True, shape=(2, columns), window_size=(640 * columns, 1200), border=False,
                         col_weights=[1.0] * len(problems) + [0.45])
    shown = [s for s in COLOURS if any(r["setting"] == s for r in rows)]
    for col, problem in enumerate(problems):
        sub = [r for r in rows if r["problem"] == problem.name and r["selectable"] and r["status"] == "ok"]
        for row_index, (cost, flag, label) in enumerate((("cpu_time", "pareto_time", "CPU time of the run [s]"),
                                                        ("stage_updates", "pareto_updates",
                                                         "cell-updates x RK stages"))):
            plotter.subplot(row_index, col)
            chart = pv.Chart2D(x_label=label, y_label=f"L1 error of the depth [{problem.l1_unit}]")
            chart.title = problem.title if row_index == 0 else f"{problem.name}: against work"
            front = sorted((r for r in sub if r[flag]), key=lambda r: r[cost])
            if len(front) > 1:
                chart.line([r[cost] for r in front], [r["l1_depth"] for r in front], color="lightgrey", width=9)
            for setting in shown:
                pts = sorted((r for r in sub if r["setting"] == setting), key=lambda r: r["level"])
                if not pts:
                    continue
                x, y = [r[cost] for r in pts], [r["l1_depth"] for r in pts]
                marker = "s" if setting == "paper" else "d" if setting in PRESETS else "o"
                chart.line(x, y, color=COLOURS[setting], width=1.5 if marker == "o" else 3)
                chart.scatter(x, y, color=COLOURS[setting], size=9 if marker == "o" else 13, style=marker)
            chart.x_axis.log_scale = True
            chart.y_axis.log_scale = True
            chart.legend_visible = False
            plotter.add_chart(chart)
    plotter.subplot(0, columns - 1)
    plotter.add_chart(_legend_chart(pv, shown))
    plotter.screenshot(str(path))
    plotter.close()
    return True


# ----------------------------------------------------------------------------------------------
# The generated part of ACCURACY.md
# ----------------------------------------------------------------------------------------------


def code_version() -> str:
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return commit + (" + working tree" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _g(v, digits=3) -> str:
    if isinstance(v, float) and not math.isfinite(v):
        return "-"
    return f"{v:.{digits}g}"


def _level(problem: Problem, level) -> str:
    nx, ny, dx = problem.grid_of(level)
    return f"{nx} x {ny}" if problem.name == "chute" else f"{nx}"


def doc_block(rows: list[dict], problems: list[Problem], meta: dict) -> str:
    out = [f"Measured {meta['date']}, code {meta['version']} (kernel and solver sources {meta['sources']}), "
           f"{meta['machine']}; the sweep took "
           f"{meta['cpu']} of CPU. Regenerate with `python scripts/tradeoff.py` "
           "(`--from-csv docs/accuracy.csv` rewrites this part and the plot without running).", ""]
    for p in problems:
        sub = [r for r in rows if r["problem"] == p.name]
        out += [f"### {p.name}: {p.title}", "",
                f"Reference: {p.reference_text}. L1 in {p.l1_unit}; levels ({p.level_name}): "
                + ", ".join(_level(p, lv) for lv in p.levels) + f"; the paper's grid for the comparison below: "
                f"{_level(p, p.paper_level)}.", ""]
        if isinstance(p, SmoothOrder):
            out += [f"Reference check: the reference and a run half as fine differ by L1 = "
                    f"{p.reference_uncertainty():.2e} on the finest level's grid (about 4 x the reference's own "
                    "error at second order).", ""]
        out += ["Pareto front on CPU time (no measured setting is both faster and more accurate); "
                "`W` marks the points also on the front in cell-updates x stages:", "",
                "| setting | grid | steps | CPU [s] | cell-updates x stages | L1(h) | front error [m] | volume error "
                "| |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in sorted((r for r in sub if r["pareto_time"]), key=lambda r: r["cpu_time"]):
            out.append(f"| {r['setting']} | {_level(p, r['level'])} | {r['steps']} | {r['cpu_time']:.3g} | "
                       f"{r['stage_updates']:.3g} | {r['l1_depth']:.3e} | {_g(r['front_error'])} | "
                       f"{_g(r['volume_error'])} | {'W' if r['pareto_updates'] else ''} |")
        only_work = [r for r in sub if r["pareto_updates"] and not r["pareto_time"]]
        if only_work:
            out += ["", "On the front in cell-updates x stages only: " + ", ".join(
                f"{r['setting']} at {_level(p, r['level'])} (L1 {r['l1_depth']:.3e})" for r in only_work) + "."]
        out += ["", "The paper's numerics (minmod, RK2, CFL 0.1, float32) at each grid, against the front: the "
                "cheapest measured setting at least as accurate, the cheapest within 5% of its error, and the most "
                "accurate one at most as expensive (CPU time):", "",
                "| grid | paper L1 | paper CPU [s] | cheapest as accurate | paper costs | cheapest within 5% | "
                "paper costs | best within the paper's CPU time | its L1 |", "|---|---|---|---|---|---|---|---|---|"]
        ok = [r for r in sub if r["status"] == "ok" and r["selectable"]]
        for r in sorted((r for r in sub if r["setting"] == "paper"), key=lambda r: r["level"]):
            strict = min((q for q in ok if q["l1_depth"] <= r["l1_depth"]), key=lambda q: q["cpu_time"])
            near = min((q for q in ok if q["l1_depth"] <= 1.05 * r["l1_depth"]), key=lambda q: q["cpu_time"])
            better = min((q for q in ok if q["cpu_time"] <= r["cpu_time"]), key=lambda q: q["l1_depth"])
            out.append(f"| {_level(p, r['level'])} | {r['l1_depth']:.3e} | {r['cpu_time']:.3g} | "
                       f"{strict['setting']} at {_level(p, strict['level'])} | "
                       f"{r['cpu_time'] / strict['cpu_time']:.2f} x | "
                       f"{near['setting']} at {_level(p, near['level'])} | "
                       f"{r['cpu_time'] / near['cpu_time']:.2f} x | {better['setting']} at "
                       f"{_level(p, better['level'])} | {better['l1_depth']:.3e} |")
        out += ["", f"Every setting at the paper's grid ({_level(p, p.paper_level)}), relative to the paper's "
                "numerics:", "",
                "| axis | setting | status | steps | CPU [s] | CPU / paper | L1(h) | L1 / paper | front error [m] | "
                "volume error | mass change |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        at = [r for r in sub if r["level"] == p.paper_level]
        paper = next(r for r in at if r["setting"] == "paper")
        for r in at:
            out.append(f"| {r['axis']} | {r['setting']} | {r['status']} | {r['steps']} | {r['cpu_time']:.3g} | "
                       f"{r['cpu_time'] / paper['cpu_time']:.2f} | {_g(r['l1_depth'], 4)} | "
                       f"{_g(r['l1_depth'] / paper['l1_depth'])} | {_g(r['front_error'])} | "
                       f"{_g(r['volume_error'])} | {_g(r['mass_change'], 2)} |")
        out.append("")
    return "\n".join(out)


def write_doc(path: Path, block: str) -> None:
    """Replace the generated block of ACCURACY.md (or start the file with it)."""
    text = path.read_text(encoding="utf-8") if path.exists() else (
        "# Accuracy against cost\n\n(prose to be written)\n\n" + DOC_BEGIN + "\n" + DOC_END + "\n")
    head, begin, rest = text.partition(DOC_BEGIN)
    _, end, tail = rest.partition(DOC_END)
    if not begin or not end:
        raise SystemExit(f"{path}: markers {DOC_BEGIN!r} ... {DOC_END!r} not found")
    path.write_text(f"{head}{DOC_BEGIN}\n\n{block}\n{DOC_END}{tail}", encoding="utf-8")


def machine() -> str:
    import warp

    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    return f"{platform.processor() or platform.machine()} CPU, {cores} cores, Python {platform.python_version()}, " \
           f"Warp {warp.__version__} CPU backend, one thread per run"


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny grids and five settings (smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs"), help="folder of accuracy.csv, accuracy.png, ACCURACY.md")
    ap.add_argument("--cache", default=str(ROOT / "build" / "tradeoff"), help="folder of cached reference runs")
    ap.add_argument("--problems", default=",".join(PROBLEMS), help="comma-separated subset of "
                    + ", ".join(PROBLEMS) + " (rows of the others are kept from an existing CSV)")
    ap.add_argument("--axes", default=None, help="comma-separated subset of the axes (base, precision, limiter, "
                    "integrator, cfl, physics, preset, beyond); the CSV keeps the other axes' rows")
    ap.add_argument("--from-csv", default=None, help="skip the runs: re-plot and rewrite the doc from this CSV")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "accuracy.csv"
    problems = [PROBLEMS[n](args.quick, Path(args.cache)) for n in PROBLEMS]
    cpu0 = time.process_time()
    if args.from_csv:
        rows = sort_rows(read_csv(Path(args.from_csv)))
        mark_fronts(rows)
    else:
        chosen = [n.strip() for n in args.problems.split(",") if n.strip()]
        unknown = sorted(set(chosen) - set(PROBLEMS))
        if unknown:
            ap.error(f"unknown problem(s) {', '.join(unknown)}; allowed: {', '.join(PROBLEMS)}")
        axes = {a.strip() for a in args.axes.split(",")} if args.axes else None
        existing = read_csv(csv_path) if csv_path.exists() and (axes or len(chosen) < len(PROBLEMS)) else []
        rows = []
        for p in problems:
            old = [r for r in existing if r["problem"] == p.name]
            if p.name not in chosen:
                rows += old
                continue
            rows += [r for r in old if axes is not None and r["axis"] not in axes] + sweep(p, axes)
        rows = sort_rows(rows)
        mark_fronts(rows)
        write_csv(csv_path, rows)
    present = [p for p in problems if any(r["problem"] == p.name for r in rows)]
    cpu = sum(r["cpu_time"] for r in rows)
    meta = {"date": datetime.date.today().isoformat(), "version": code_version(), "machine": machine(),
            "sources": ", ".join(sorted({r.get("sources") or "?" for r in rows})),
            "cpu": f"{cpu / 60:.1f} min (timed runs; references and compilation come on top)"}
    write_doc(out / "ACCURACY.md", doc_block(rows, present, meta))
    plot(out / "accuracy.png", rows, present)
    print(f"wrote {'' if args.from_csv else f'{csv_path}, '}{out / 'accuracy.png'}, {out / 'ACCURACY.md'}; "
          f"CPU of this process {(time.process_time() - cpu0) / 60:.1f} min")
    return rows


if __name__ == "__main__":
    main(sys.argv[1:])
