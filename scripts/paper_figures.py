"""The paper's figures (Heß, Tai & Wang 2019) as PNGs, with their key numbers in a CSV.

    python scripts/paper_figures.py [--only chute_eu|chute_nz|chute_combined|dam_break]
                                    [--out docs/figures] [--quick]

* ``chute_eu``: Fig. 6, extra pore-fluid pressure, Eu|_b = 0, 0.05, 0.1 (N_Z = 0);
* ``chute_nz``: Fig. 7, hypoplasticity, N_Z = 0, 0.5, 0.8 (Eu|_b = 0);
* ``chute_combined``: Fig. 14 (Appendix B), (Eu|_b, N_Z) = (0, 0), (0.1, 0.5), (0.05, 0.1);
* ``dam_break``: Fig. 9 and the front zoom of Fig. 10, (Eu, Eu|_b, N_Z) = (0, 0, 0) and
  (0.00125, 0.125, 1.5), the latter with the tension cap (scene default) and without.

The curved chute runs on the paper's 161 x 73 grid (Table 1) and the dam break on 161 x 41 over
[0, 8] x [0, 2] (Table 2), both with model = "full" in float64 (scripts/two_phase_trends.py
builds the scenes and measures the numbers). Everything is in the paper's scaled units
(MODEL §1.1, L = H = 0.1 m): chute times t = 10 and 14, dam-break times 0.2 s and 0.4 s, i.e.
t = 0.2 / sqrt(0.1 / 9.81) = 1.98 and 3.96 (MODEL A31).

Each chute study gives three PNGs: centre-line (Y = 18) profiles of h and h nu_s at t = 10 and
14 for all three cases (panel a), height contours (panel b) and solid-height contours (panel c)
for the first two cases, black and grey as in the paper. The contour increments are the
captions' multiples of h_st = 0.0125, read in metres (H = 0.1 m): a scaled increment of
10 k h_st. The paper's "volume fraction" contours are read as contours of the solid height
h nu_s (a plot of nu_s itself at 0.05 h_st steps would have hundreds of lines). ``--quick``
runs a quarter of the paper's resolution, for the test suite.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from two_phase_trends import CHUTE_TIMES, DAM_TIMES, FRONT_DEPTH, chute, dam_break  # noqa: E402

H_ST = 0.0125  # the paper's contour unit h_st, in metres; scaled increments are 10 k h_st (H = 0.1 m)
DAM_SECONDS = (0.2, 0.4)  # the experiment's photo times; DAM_TIMES in scaled units
STYLES = ("--", "-", ":")  # the paper's line order: dashed (reference), solid, dotted
CAP_OFF = ("physics.tension_cap=false",)
ONE_THREAD = ("numerics.cpu_threads=1",)

# study: (title, cases (Eu|_b, N_Z) in the paper's line order, h and h nu_s contour increments
# in h_st at t = 10 and t = 14 from the caption). The contour plots show the first two cases.
STUDIES = {
    "chute_eu": ("Fig. 6: extra pore-fluid pressure", ((0.0, 0.0), (0.05, 0.0), (0.1, 0.0)),
                 (0.25, 0.1), (0.1, 0.05)),
    "chute_nz": ("Fig. 7: hypoplasticity", ((0.0, 0.0), (0.0, 0.5), (0.0, 0.8)),
                 (0.25, 0.14), (0.1, 0.1)),
    "chute_combined": ("Fig. 14: pore pressure and hypoplasticity", ((0.0, 0.0), (0.1, 0.5), (0.05, 0.1)),
                       (0.25, 0.14), (0.1, 0.075)),
}
CONTOUR_CASES = {"chute_eu": ((0.0, 0.0), (0.1, 0.0)), "chute_nz": ((0.0, 0.0), (0.0, 0.8)),
                 "chute_combined": ((0.0, 0.0), (0.1, 0.5))}
# dam break: label, with the fields, extra scene overrides, line colour, line style
DAM_CASES = (
    ("(a) Eu_b = 0, N_Z = 0", False, (), "black", ":"),
    ("(b) Eu_b = 0.125, N_Z = 1.5", True, (), "black", "-"),
    ("(b) tension cap off", True, CAP_OFF, "blue", "-."),
)
CSV_COLUMNS = ("study", "case", "t", "t_seconds", "nx", "ny", "front", "solid_front", "front_slope",
               "h_max", "x_h_max", "rear_height", "peak_solid_height", "peak_solid_fraction", "e_max")


def case_label(eub: float, nz: float) -> str:
    return f"Eu_b = {eub:g}, N_Z = {nz:g}"


def run_chute_cases(cases, refine: float, cache: dict) -> dict:
    """The chute for each (Eu|_b, N_Z), with fields at t = 10 and 14; runs shared by studies once."""
    for eub, nz in cases:
        if (eub, nz) not in cache:
            t0 = time.process_time()
            cache[eub, nz] = chute(eub, nz, refine, overrides=ONE_THREAD, keep_fields=True)
            print(f"  chute {case_label(eub, nz)}: {cache[eub, nz]['steps']} steps, "
                  f"{time.process_time() - t0:.1f} s CPU", flush=True)
    return {c: cache[c] for c in cases}


def run_dam_cases(refine: float, ny: int) -> list[dict]:
    runs = []
    for label, fields, overrides, _, _ in DAM_CASES:
        t0 = time.process_time()
        runs.append(dam_break(fields, refine, ny=ny, overrides=(*ONE_THREAD, *overrides), keep_fields=True))
        print(f"  dam break {label}: {runs[-1]['steps']} steps, {time.process_time() - t0:.1f} s CPU", flush=True)
    return runs


# -- pictures (PyVista off-screen; no matplotlib) -------------------------------------------------

def _plotter(columns: int, size):
    from warpflow.render import _prefer_egl_without_display

    _prefer_egl_without_display()
    import pyvista as pv

    p = pv.Plotter(off_screen=True, window_size=(size[0] * columns, size[1]), shape=(1, columns), border=False)
    p.set_background("white")
    return pv, p


def line_charts(path: Path, panels, size=(760, 520), legend="left") -> Path:
    """One pyvista.Chart2D per panel, side by side. A panel is (title, x label, y label, x range,
    y range, series); a series is (x, y, colour, style, label). The legend sits in the upper
    ``legend`` ("left" or "right") corner."""
    pv, p = _plotter(len(panels), size)
    for col, (title, xlabel, ylabel, xrange, yrange, series) in enumerate(panels):
        p.subplot(0, col)
        chart = pv.Chart2D(x_label=xlabel, y_label=ylabel)
        for x, y, colour, style, label in series:
            chart.line(x, y, color=colour, width=3.0 if style == ":" else 2.0, style=style, label=label)
        chart.title = title
        chart.x_range, chart.y_range = list(xrange), list(yrange)
        chart.legend_visible = True
        box = chart.legend
        box.SetHorizontalAlignment(box.LEFT if legend == "left" else box.RIGHT)
        box.SetVerticalAlignment(box.TOP)
        box.SetLabelSize(11)
        p.add_chart(chart)
    p.screenshot(str(path))
    p.close()
    return path


def contour_maps(path: Path, panels, bounds, size=(760, 560)) -> Path:
    """Contour lines of 2-D fields seen from above, one panel per entry. A panel is (title,
    layers); a layer is (field (ny, nx), cell spacing, levels, colour, label). ``bounds`` =
    (x0, x1, y0, y1) is the window; the transition X = 24 and X = 34 is drawn in light grey."""
    pv, p = _plotter(len(panels), size)
    window = (*bounds, 0.0, 0.0)
    for col, (title, layers) in enumerate(panels):
        p.subplot(0, col)
        for row, (field, spacing, levels, colour, label) in enumerate(layers):
            ny, nx = field.shape
            image = pv.ImageData(dimensions=(nx, ny, 1), spacing=(spacing, spacing, 1.0))
            image.point_data["f"] = np.ascontiguousarray(field, dtype=np.float64).ravel()  # x fastest
            lines = image.contour(isosurfaces=list(levels), scalars="f").clip_box(window, invert=False)
            if lines.n_points:
                p.add_mesh(lines, color=colour, line_width=2)
            p.add_text(f"{colour}: {label}", position=(0.03, 0.89 - 0.045 * row), viewport=True, font_size=9,
                       color=colour)
        for x in (24.0, 34.0):
            if bounds[0] < x < bounds[1]:
                p.add_mesh(pv.Line((x, bounds[2], 0.0), (x, bounds[3], 0.0)), color="lightgray", line_width=1)
        p.show_bounds(bounds=window, xtitle="X", ytitle="Y", show_zaxis=False, show_zlabels=False,
                      color="black", location="outer", font_size=11, fmt="%.0f", ticks="outside",
                      n_xlabels=int(round((bounds[1] - bounds[0]) / 5)) + 1,
                      n_ylabels=int(round((bounds[3] - bounds[2]) / 5)) + 1)
        p.add_text(title, position=(0.03, 0.94), viewport=True, font_size=10, color="black")
        p.view_xy()
        p.enable_parallel_projection()
        # fit the window (and its tick labels) below the title lines
        width, height = bounds[1] - bounds[0], bounds[3] - bounds[2]
        p.reset_camera(bounds=window)
        fx, fy, fz = p.camera.focal_point
        px, py, pz = p.camera.position
        shift = 0.08 * height
        p.camera.focal_point, p.camera.position = (fx, fy + shift, fz), (px, py + shift, pz)
        p.camera.parallel_scale = 0.74 * max(height, width * size[1] / size[0])
    p.screenshot(str(path))
    p.close()
    return path


def contour_levels(field: np.ndarray, increment: float) -> np.ndarray:
    return np.arange(increment, float(field.max()), increment)


def _window(runs, times, margin=2.0):
    """X, Y window around every wet cell (h > FRONT_DEPTH) of ``runs`` at ``times``."""
    lo, hi = np.array([np.inf, np.inf]), np.array([-np.inf, -np.inf])
    for run in runs:
        for t in times:
            j, i = np.nonzero(run[f"t{t:g}"]["depth"] > FRONT_DEPTH)
            pts = np.array([run["x"][i], run["y"][j]])
            lo, hi = np.minimum(lo, pts.min(axis=1)), np.maximum(hi, pts.max(axis=1))
    x0, y0 = (np.floor(np.maximum(0.0, lo - margin) / 5.0) * 5.0).tolist()  # ticks every 5
    x1, y1 = (np.ceil(np.minimum((80.0, 36.0), hi + margin) / 5.0) * 5.0).tolist()
    return x0, x1, y0, y1


def chute_figures(study: str, runs: dict, out: Path) -> list[Path]:
    title, cases, h_steps, hs_steps = STUDIES[study]
    first = runs[cases[0]]
    centre, x = first["centre"], first["x"]
    x0, x1, _, _ = _window(runs.values(), CHUTE_TIMES)
    profiles = []
    for t in CHUTE_TIMES:
        series = []
        top = 0.0
        for (eub, nz), style in zip(cases, STYLES):
            snap = runs[eub, nz][f"t{t:g}"]
            h = snap["depth"][centre]
            hs = h * snap["solid_fraction"][centre]
            top = max(top, float(h.max()))
            series.append((x, h, "black", style, f"h, {case_label(eub, nz)}"))
            series.append((x, hs, "red", style, f"h*nu_s, {case_label(eub, nz)}"))
        profiles.append((f"{title}: centre line Y = 18, t = {t:g}", "X (scaled)", "h, h*nu_s (scaled)",
                         (x0, x1), (0.0, 1.1 * top), series))
    paths = [line_charts(out / f"{study}_profiles.png", profiles)]

    window = _window([runs[c] for c in CONTOUR_CASES[study]], CHUTE_TIMES)
    spacing = float(x[1] - x[0])
    for kind, steps, name in (("depth", h_steps, "height"), ("solid_height", hs_steps, "solid height h*nu_s")):
        panels = []
        for t, k in zip(CHUTE_TIMES, steps):
            layers = []
            for case, colour in zip(CONTOUR_CASES[study], ("black", "gray")):
                snap = runs[case][f"t{t:g}"]
                field = snap["depth"] if kind == "depth" else snap["depth"] * snap["solid_fraction"]
                increment = 10.0 * k * H_ST  # scaled; k h_st in metres
                layers.append((field, spacing, contour_levels(field, increment), colour, case_label(*case)))
            panels.append((f"{name}, t = {t:g}: increments {k:g} h_st", layers))
        paths.append(contour_maps(out / f"{study}_{'height' if kind == 'depth' else 'solid'}_contours.png",
                                  panels, window))
    return paths


def dam_figures(runs, out: Path) -> list[Path]:
    x = runs[0]["x"]
    block = (np.array([0.0, 3.0, 3.0, x[-1]]), np.array([1.0, 1.0, 0.0, 0.0]))  # MODEL A28 placeholder
    panels = []
    for t, seconds in zip(DAM_TIMES, DAM_SECONDS):
        series = [(*block, "gray", "--", "initial block")]
        for run, (label, _, _, colour, style) in zip(runs, DAM_CASES):
            series.append((x, run[f"t{t:g}"]["depth"], colour, style, label))
        panels.append((f"Fig. 9: dam break, t = {seconds:g} s (scaled {t:g})", "X (scaled)", "h (scaled)",
                       (0.0, 7.0), (0.0, 1.15), series))
    paths = [line_charts(out / "dam_break_profiles.png", panels, legend="right")]
    t = DAM_TIMES[1]
    series = []
    for run, (label, _, _, colour, style) in zip(runs, DAM_CASES):
        series.append((x, run[f"t{t:g}"]["depth"], "black" if colour == "black" else colour, style, f"h, {label}"))
        series.append((x, run[f"t{t:g}"]["solid_height"], "red" if colour == "black" else "magenta", style,
                       f"h*nu_s, {label}"))
    zoom = [(f"Fig. 10: front at t = {DAM_SECONDS[1]:g} s (scaled {t:g}), mixture and solid height",
             "X (scaled)", "h, h*nu_s (scaled)", (2.0, 6.5), (0.0, 1.1), series)]
    paths.append(line_charts(out / "dam_break_front_zoom.png", zoom, size=(1100, 560), legend="right"))
    return paths


# -- key numbers ---------------------------------------------------------------------------------

def chute_rows(study: str, runs: dict) -> list[dict]:
    rows = []
    for eub, nz in STUDIES[study][1]:
        run = runs[eub, nz]
        for t in CHUTE_TIMES:
            m = run[f"t{t:g}"]
            rows.append({"study": study, "case": case_label(eub, nz), "t": t, "t_seconds": t * 0.1 ** 0.5 / 9.81 ** 0.5,
                         "nx": run["nx"], "ny": run["ny"], "front": m["front"], "front_slope": m["front_slope"],
                         "h_max": m["h_max"], "x_h_max": m["x_h_max"], "peak_solid_height": m["solid_height_max"],
                         "peak_solid_fraction": m["nu_peak"], "e_max": m["e_max"]})
    return rows


def dam_rows(runs) -> list[dict]:
    rows = []
    for run, (label, *_) in zip(runs, DAM_CASES):
        for t, seconds in zip(DAM_TIMES, DAM_SECONDS):
            m = run[f"t{t:g}"]
            h = m["depth"]
            rows.append({"study": "dam_break", "case": label, "t": t, "t_seconds": seconds, "nx": run["nx"],
                         "ny": run["ny"], "front": m["front"], "solid_front": m["solid_front"],
                         "front_slope": m["max_slope"], "h_max": float(h.max()), "rear_height": m["rear_height"],
                         "peak_solid_height": m["solid_height_max"], "peak_solid_fraction": m["nu_peak"]})
    return rows


def write_rows(path: Path, rows: list[dict]) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
        w.writeheader()
        for row in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return path


def print_rows(rows: list[dict]) -> None:
    print(f"{'study':<15} {'case':<28} {'t':>5} {'front':>6} {'s.front':>7} {'slope':>6} {'h_max':>6} "
          f"{'rear':>6} {'max hnu':>7} {'nu_peak':>7}")
    for r in rows:
        def f(k, fmt="6.3f"):
            return format(r[k], fmt) if k in r else " " * int(fmt.split(".")[0])
        print(f"{r['study']:<15} {r['case']:<28} {r['t']:5.2f} {f('front', '6.2f')} {f('solid_front', '7.2f')} "
              f"{f('front_slope')} {f('h_max')} {f('rear_height')} {f('peak_solid_height', '7.3f')} "
              f"{f('peak_solid_fraction', '7.3f')}")


def main(argv=None) -> list[Path]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=(*STUDIES, "dam_break"), default=None)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "figures")
    ap.add_argument("--quick", action="store_true", help="a quarter of the paper's resolution (tests)")
    a = ap.parse_args(argv)
    refine = 0.25 if a.quick else 1.0
    a.out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    cpu0 = time.process_time()
    paths, rows, cache = [], [], {}
    for study in STUDIES:
        if a.only in (None, study):
            print(f"{study}: {STUDIES[study][0]}", flush=True)
            runs = run_chute_cases(STUDIES[study][1], refine, cache)
            paths += chute_figures(study, runs, a.out)
            rows += chute_rows(study, runs)
    if a.only in (None, "dam_break"):
        print("dam_break: Fig. 9, 10", flush=True)
        runs = run_dam_cases(refine, ny=4 if a.quick else 41)
        paths += dam_figures(runs, a.out)
        rows += dam_rows(runs)
    name = "paper_figures.csv" if a.only is None else f"paper_figures_{a.only}.csv"
    paths.append(write_rows(a.out / name, rows))
    print_rows(rows)
    for p in paths:
        print(f"wrote {p} ({p.stat().st_size / 1024:.0f} kB)")
    print(f"CPU time {time.process_time() - cpu0:.0f} s")
    return paths


if __name__ == "__main__":
    main()
