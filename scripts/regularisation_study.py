"""Grid refinement with and without the MODEL §9 guards: which results converge (MODEL §9 finding 4).

    python scripts/regularisation_study.py [--only chute|dam_break] [--chute-levels 2] [--dam-levels 3]
        [--settings guards_on,cap_off,guards_off] [--chute-cases combined,nz08] [--out docs] [--tag T] [--quick]

Runs the curved chute with the combined fields of Appendix B, (Eu|_b, N_Z) = (0.1, 0.5), and
Fig. 7's strongest hypoplasticity, (0, 0.8) (and, with ``--chute-cases reference``, without the
fields), to t = 10 and 14, and the dam break with the
fields, (Eu, Eu|_b, N_Z) = (0.00125, 0.125, 1.5), to t = 1.98 and 3.96 (0.2 s and 0.4 s), at
the paper's grid spacing Delta (chute 161 x 73, dam break 161 points along X) and at
Delta / 2, Delta / 4, ... (``--chute-levels``, ``--dam-levels``), in three settings:

* ``guards_on``: the scene defaults, every §9 guard on: the tension cap T_eff = min(T, 0.9 p^s)
  (finding 4), the Z ramp below nu_s = 0.3 (finding 12), the pore-pressure clamp (finding 10),
  the buoyancy-reduced centrifugal term (finding 7) and Eu e in the wave speed (finding 8);
* ``cap_off``: the defaults with only the tension cap off (the pending dam-break default);
* ``guards_off``: all five off (the unregularised model of the 1-D prototypes).

The dam break without the fields, (0, 0, 0), is run as a reference (the guards act only on e and
Z, so it has one setting). The dam break is uniform across the flume, so it runs on a 4-row strip
between the side walls (the paper's 41 rows give the same profiles). Each run prints its key
numbers; the table at the end gives, per setting, the change from Delta to Delta / 2 (and
between the finer levels): front position, front slope (largest |dh/dX|; it doubles per halving
where the front is a grid-bound jump), peak solid fraction (largest nu_s in the body h >= 0.5 max
h), peak solid height h nu_s; on the dam break also the solid front, the end of the rear plateau
h >= 0.9 and the cliff, the largest drop of h over 0.25 (which converges to the jump height
where the slope does not). Writes ``regularisation_study.csv`` (every run) and
``regularisation_changes.csv`` (the table) to ``--out``. Scaled units (MODEL §1).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from two_phase_trends import CHUTE_TIMES, DAM_TIMES, chute, dam_break  # noqa: E402

SETTINGS = {
    "guards_on": (),
    "cap_off": ("physics.tension_cap=false",),
    "guards_off": ("physics.tension_cap=false", "physics.z_ramp_solid_fraction=0",
                   "physics.clamp_pore_pressure=false", "physics.buoyancy_reduced_centrifugal=false",
                   "physics.pore_pressure_in_wave_speed=false"),
}
CHUTE_CASES = {"chute Eu_b=0.1 N_Z=0.5": (0.1, 0.5), "chute Eu_b=0 N_Z=0.8": (0.0, 0.8),
               "chute Eu_b=0 N_Z=0": (0.0, 0.0), "chute Eu_b=0.1 N_Z=0": (0.1, 0.0)}
CHUTE_SHORT = {"combined": "chute Eu_b=0.1 N_Z=0.5", "nz08": "chute Eu_b=0 N_Z=0.8", "reference": "chute Eu_b=0 N_Z=0",
               "eu01": "chute Eu_b=0.1 N_Z=0"}
DEFAULT_CHUTE = ("combined", "nz08")  # the reference (no fields) only on request
DAM_CASES = {"dam (b) fields": True, "dam (a) no fields": False}
ONE_THREAD = ("numerics.cpu_threads=1",)
PLATEAU = 0.9  # the rear "at near initial height": h >= 0.9 (the block is h = 1)
BODY = 0.1  # chute: the body front is the last centre-line cell with h > 0.1 max h (a surge runs ahead)
CLIFF_WIDTH = 0.25  # scaled: the cliff is the largest drop of h over this distance (5 cells at Delta)
METRICS = ("front", "body_front", "solid_front", "front_slope", "cliff_drop", "nu_peak", "solid_height_max", "h_max",
           "rear_height", "plateau_end", "h_at_3.5", "e_max")


def chute_run(case: str, setting: str, refine: float) -> dict:
    eub, nz = CHUTE_CASES[case]
    r = chute(eub, nz, refine, overrides=(*ONE_THREAD, *SETTINGS[setting]), keep_fields=True)
    out = {"steps": r["steps"]}
    for t in CHUTE_TIMES:
        m = r[f"t{t:g}"]
        out[t] = {k: m[k] for k in ("front", "front_slope", "nu_peak", "solid_height_max", "h_max", "e_max")}
        line = m["depth"][r["centre"]]
        out[t]["body_front"] = float(r["x"][np.flatnonzero(line > BODY * line.max()).max()])
    return out


def dam_run(case: str, setting: str, refine: float) -> dict:
    r = dam_break(DAM_CASES[case], refine, ny=4, overrides=(*ONE_THREAD, *SETTINGS[setting]), keep_fields=True)
    out = {"steps": r["steps"]}
    for t in DAM_TIMES:
        m = r[f"t{t:g}"]
        high = np.flatnonzero(m["depth"] >= PLATEAU)
        k = int(round(CLIFF_WIDTH / (r["x"][1] - r["x"][0])))
        out[t] = {"front": m["front"], "solid_front": m["solid_front"], "front_slope": m["max_slope"],
                  "nu_peak": m["nu_peak"], "solid_height_max": m["solid_height_max"], "h_max": float(m["depth"].max()),
                  "cliff_drop": float((m["depth"][:-k] - m["depth"][k:]).max()),
                  "rear_height": m["rear_height"], "h_at_3.5": m["h_at"][3.5],
                  "plateau_end": float(r["x"][high.max()]) if high.size else 0.0}
    return out


def run_all(only, chute_levels: int, dam_levels: int, base: float, settings=tuple(SETTINGS),
            chute_cases=tuple(CHUTE_SHORT[c] for c in DEFAULT_CHUTE)) -> list[dict]:
    """One row per (case, setting, level, time)."""
    rows = []
    jobs = []
    if only in (None, "chute"):
        jobs += [(c, s, chute_run, chute_levels) for c in chute_cases for s in settings]
    if only in (None, "dam_break"):
        jobs += [(c, s, dam_run, dam_levels) for c in DAM_CASES for s in settings
                 if DAM_CASES[c] or s == "guards_on"]
    for case, setting, runner, levels in jobs:
        for level in range(levels):
            refine = base * 2 ** level
            cpu = time.process_time()
            r = runner(case, setting, refine)
            cpu = time.process_time() - cpu
            for t, m in r.items():
                if t == "steps":
                    continue
                rows.append({"case": case, "setting": setting, "refine": refine, "spacing": _spacing(case, refine),
                             "t": t, "steps": r["steps"], "cpu_s": cpu, **m})
            last = rows[-1]
            print(f"{case:<24} {setting:<10} {_level(refine):>4}: front {last['front']:6.2f}  slope "
                  f"{last['front_slope']:6.3f}  nu_peak {last['nu_peak']:.3f}  h nu_s max "
                  f"{last['solid_height_max']:.3f}  ({r['steps']} steps, {cpu:.0f} s CPU)", flush=True)
    return rows


def _level(refine: float) -> str:
    """The grid as a fraction of the paper's spacing: "D", "D/2", "D/4", or "4D" for refine 1/4."""
    return "D" if refine == 1 else (f"D/{refine:g}" if refine > 1 else f"{1 / refine:g}D")


def _spacing(case: str, refine: float) -> float:
    return (0.5 if case.startswith("chute") else 0.05) / refine


def changes(rows: list[dict]) -> list[dict]:
    """Per (case, setting, t) and pair of successive levels: the change of each metric."""
    out = []
    keys = sorted({(r["case"], r["setting"], r["t"]) for r in rows}, key=lambda k: (k[0], list(SETTINGS).index(k[1]), k[2]))
    for case, setting, t in keys:
        levels = sorted((r for r in rows if (r["case"], r["setting"], r["t"]) == (case, setting, t)),
                        key=lambda r: r["refine"])
        for coarse, fine in zip(levels, levels[1:]):
            row = {"case": case, "setting": setting, "t": t, "from": _level(coarse["refine"]),
                   "to": _level(fine["refine"]), "spacing": coarse["spacing"]}
            for k in METRICS:
                if k in coarse and k in fine:
                    row[f"{k}_coarse"], row[f"{k}_fine"] = coarse[k], fine[k]
                    row[f"d_{k}"] = fine[k] - coarse[k]
            row["slope_ratio"] = fine["front_slope"] / coarse["front_slope"]
            row["d_front_cells"] = row["d_front"] / coarse["spacing"]
            out.append(row)
    return out


def write_csv(path: Path, rows: list[dict]) -> Path:
    names = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=names)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return path


def print_changes(table: list[dict]) -> None:
    """Coarse > fine for each metric; the last column is the peak h nu_s on the chute and, on the
    dam break (whose peak h nu_s is the block's 0.6), the solid front, the end of the plateau
    h >= 0.9 and the cliff (largest drop of h over 0.25)."""
    print(f"\n{'case':<24} {'setting':<10} {'t':>5} {'levels':<9} {'front':>13} {'d front':>7} "
          f"{'front slope':>13} {'ratio':>5} {'nu_peak':>11}  h nu_s max | solid front; h >= 0.9 up to; cliff")
    for r in table:
        if "solid_front_coarse" in r:
            last = (f"{r['solid_front_coarse']:.2f}>{r['solid_front_fine']:.2f}; "
                    f"{r['plateau_end_coarse']:.2f}>{r['plateau_end_fine']:.2f}; "
                    f"{r['cliff_drop_coarse']:.3f}>{r['cliff_drop_fine']:.3f}")
        else:
            last = f"{r['solid_height_max_coarse']:.3f}>{r['solid_height_max_fine']:.3f}"
        print(f"{r['case']:<24} {r['setting']:<10} {r['t']:5.2f} {r['from'] + '>' + r['to']:<9} "
              f"{r['front_coarse']:6.2f}>{r['front_fine']:6.2f} {r['d_front']:+7.2f} "
              f"{r['front_slope_coarse']:6.3f}>{r['front_slope_fine']:6.3f} {r['slope_ratio']:5.2f} "
              f"{r['nu_peak_coarse']:.3f}>{r['nu_peak_fine']:.3f}  {last}")


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("chute", "dam_break"), default=None)
    ap.add_argument("--chute-levels", type=int, default=2, help="grids Delta, Delta/2, ... for the chute")
    ap.add_argument("--dam-levels", type=int, default=3, help="grids Delta, Delta/2, ... for the dam break")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs")
    ap.add_argument("--quick", action="store_true", help="start at a quarter of the paper's resolution (tests)")
    ap.add_argument("--settings", default=",".join(SETTINGS), help=f"comma-separated subset of {', '.join(SETTINGS)}")
    ap.add_argument("--chute-cases", default=",".join(DEFAULT_CHUTE), help=f"comma-separated subset of {', '.join(CHUTE_SHORT)}")
    ap.add_argument("--tag", default="", help="suffix of the CSV names")
    a = ap.parse_args(argv)
    settings = tuple(x for x in a.settings.split(",") if x)
    cases = tuple(CHUTE_SHORT[x] for x in a.chute_cases.split(",") if x)
    unknown = set(settings) - set(SETTINGS)
    if unknown:
        ap.error(f"--settings: unknown {', '.join(sorted(unknown))}; allowed: {', '.join(SETTINGS)}")
    a.out.mkdir(parents=True, exist_ok=True)
    cpu = time.process_time()
    rows = run_all(a.only, a.chute_levels, a.dam_levels, 0.25 if a.quick else 1.0, settings, cases)
    table = changes(rows)
    print_changes(table)
    suffix = a.tag or ("" if a.only is None else f"_{a.only}")
    for p in (write_csv(a.out / f"regularisation_study{suffix}.csv", rows),
              write_csv(a.out / f"regularisation_changes{suffix}.csv", table)):
        print(f"wrote {p}")
    print(f"CPU time {time.process_time() - cpu:.0f} s")
    return table


if __name__ == "__main__":
    main()
