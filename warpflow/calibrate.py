"""Scoring the members of an ensemble against an observed event (``warpflow calibrate``).

    warpflow calibrate OUTDIR --observed deposit.tif [--threshold 0.5] [--score csi] [--tolerance 0.05]
    warpflow calibrate OUTDIR --observed outline.geojson

The observation is rasterised onto the grid of the members' maps (the DEM's grid) with
`dem.raster.read_release_raster` (a depth raster, >= 0, in metres, compared as given with the
members' maps, which hold depth normal to the bed) or `dem.raster.read_release_polygon` (an
outline: GeoJSON or shapefile). Per complete member:

* ``csi``, the critical success index of the affected area, hits / (hits + misses + false
  alarms), over the cells of the grid: modelled affected = the member's ``footprint`` map
  (max_depth by default, or deposit_depth) > ``threshold``; observed affected = observed depth
  > ``threshold``, or inside the polygon. ``threshold`` defaults to the members' footprint
  threshold (``output.arrival_threshold``, as in summary.json);
* ``runout_difference`` = modelled minus observed runout [m], both as in
  `warpflow.maps.footprint_metrics`: the largest horizontal distance from the member's release
  centroid (summary.json) to an affected cell centre, measured on the same grid;
* ``depth_rmse`` [m]: the root-mean-square difference between the member's deposit_depth map and
  the observed depths over the cells where the observed raster has data (none for a polygon).

``--score`` sorts by csi (higher is better), runout (|runout difference|) or depth_rmse (lower is
better). Members within ``--tolerance`` of the best score are reported with the range of their
parameters: csi >= best - tolerance (default 0.05); |runout difference| <= best + tolerance
(default 5% of the observed runout); depth_rmse <= best + tolerance (default 10% of the best).
Output: ``OUTDIR/calibration/`` calibration.csv (best first), calibration.json and a picture of
the score against each varied parameter.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .aggregate import MapRaster, completed_members, parameter_axis, read_map
from .ensemble import EnsembleError

SCORES = ("csi", "runout", "depth_rmse")
FOOTPRINTS = ("max_depth", "deposit_depth")
POLYGON_SUFFIXES = (".geojson", ".json", ".shp")
CALIBRATION_DIR = "calibration"
DEFAULT_CSI_TOLERANCE = 0.05
DEFAULT_RUNOUT_TOLERANCE_FRACTION = 0.05
DEFAULT_RMSE_TOLERANCE_FRACTION = 0.10


def critical_success_index(modelled, observed) -> dict:
    """CSI = hits / (hits + misses + false alarms) of two boolean maps (NaN if both are empty)."""
    modelled = np.asarray(modelled, dtype=bool)
    observed = np.asarray(observed, dtype=bool)
    if modelled.shape != observed.shape:
        raise ValueError(f"critical_success_index shapes {modelled.shape} and {observed.shape} differ")
    hits = int(np.count_nonzero(modelled & observed))
    misses = int(np.count_nonzero(~modelled & observed))
    false_alarms = int(np.count_nonzero(modelled & ~observed))
    union = hits + misses + false_alarms
    return {"csi": hits / union if union else math.nan, "hits": hits, "misses": misses, "false_alarms": false_alarms}


def runout_from(affected, grid, centroid) -> float | None:
    """The largest horizontal distance from ``centroid`` (x, y) to the centre of an affected cell
    (the runout length of `warpflow.maps.footprint_metrics`); None if nothing is affected."""
    affected = np.asarray(affected, dtype=bool)
    if centroid is None or not affected.any():
        return None
    X, Y = grid.meshgrid()
    return float(np.hypot(X[affected] - centroid[0], Y[affected] - centroid[1]).max())


@dataclass
class Observation:
    """An observed event on the grid of the members' maps."""

    source: str
    kind: str  # "raster" or "polygon"
    affected: np.ndarray  # bool
    depth: np.ndarray | None  # observed depth, NaN where the raster has no data; None for a polygon
    threshold: float


def read_observed(path, reference: MapRaster, threshold: float) -> Observation:
    """The observed affected area (and depths) on the grid of ``reference`` (RasterError, naming
    --observed, for a bad file)."""
    from .dem.raster import RasterError, _read_raster, _sample, read_release_polygon, read_release_raster

    path = str(path)
    terrain = reference.terrain
    try:
        if Path(path).suffix.lower() in POLYGON_SUFFIXES:
            inside = read_release_polygon(path, terrain, thickness=1.0) > 0.0
            return Observation(path, "polygon", inside, None, threshold)
        depth = read_release_raster(path, terrain, thickness_direction="normal")
        raster = _read_raster(path, "observed raster")
    except RasterError as exc:  # the readers speak of a release; here the file is the observation
        text = str(exc).replace("release raster", "observed raster").replace("release polygon", "observed polygon")
        raise RasterError(f"--observed: {text}") from None
    grid = terrain.grid
    has_data = (~raster.declared_nodata & np.isfinite(raster.values)).astype(np.float64)
    same_grid = raster.grid.shape == grid.shape and all(
        abs(a - b) <= 1e-9 * grid.dx for a, b in ((raster.grid.x0, grid.x0), (raster.grid.y0, grid.y0),
                                                    (raster.grid.dx, grid.dx), (raster.grid.dy, grid.dy)))
    if same_grid:
        covered = has_data > 0.5
    else:  # the data mask by the nearest observed cell (a raster in another CRS: its box, approximately)
        X, Y = grid.meshgrid()
        covered = _sample(has_data, raster.grid, X, Y, outside=0.0, method="nearest") > 0.5
    return Observation(path, "raster", depth > threshold, np.where(covered, depth, np.nan), threshold)


def _score_of(row: dict, score: str):
    value = {"csi": row["csi"], "runout": None if row["runout_difference"] is None else abs(row["runout_difference"]),
             "depth_rmse": row["depth_rmse"]}[score]
    return None if value is None or not math.isfinite(value) else value


def calibrate(outdir, observed, *, threshold: float | None = None, score: str = "csi",
              tolerance: float | None = None, footprint: str = "max_depth", top: int = 5, png: bool = True,
              log=print) -> dict:
    """Score every complete member of the ensemble in ``outdir`` against ``observed`` (module
    docstring); writes OUTDIR/calibration/ and returns its calibration.json content."""
    from .summary import write_atomic, write_json_atomic

    if score not in SCORES:
        raise EnsembleError(f"--score {score!r}; allowed: {', '.join(SCORES)}")
    if footprint not in FOOTPRINTS:
        raise EnsembleError(f"--footprint {footprint!r}; allowed: {', '.join(FOOTPRINTS)}")
    if tolerance is not None and not (math.isfinite(tolerance) and tolerance >= 0):
        raise EnsembleError(f"--tolerance {tolerance!r}; allowed: a number >= 0 (in the units of --score)")
    out = Path(outdir)
    design, complete, others = completed_members(out)
    if not complete:
        raise EnsembleError(f"'{out}' has no complete member (summary.json) to calibrate; allowed: an ensemble "
                            "directory after warpflow ensemble has run")
    keys = [f["key"] for f in design["factors"]]
    first_map = complete[0]["dir"] / f"{footprint}.tif"
    if not first_map.is_file():
        raise EnsembleError(f"'{first_map}' not found: calibration with --footprint {footprint} needs that map of "
                            f"every member; allowed: an ensemble run with {footprint} in --maps")
    reference = read_map(first_map)
    if threshold is None:
        threshold = float((complete[0]["summary"].get("extra", {}).get("footprint") or {}).get("threshold", 0.0))
    if not (math.isfinite(threshold) and threshold >= 0):
        raise EnsembleError(f"--threshold {threshold!r}; allowed: a depth >= 0 m")
    obs = read_observed(observed, reference, threshold)
    grid = reference.terrain.grid
    observed_area_cells = int(obs.affected.sum())

    rows = []
    observed_runouts = []
    for member in complete:
        row = {"member": member["name"], "parameters": member["parameters"]}
        path = member["dir"] / f"{footprint}.tif"
        raster = read_map(path) if path != first_map else reference
        if raster.signature != reference.signature:
            raise EnsembleError(f"'{path}' is on another grid than '{first_map}'; allowed: members on one grid")
        modelled = np.isfinite(raster.values) & (np.nan_to_num(raster.values, nan=0.0) > threshold)
        row.update(critical_success_index(modelled, obs.affected))
        centroid = (member["summary"].get("extra", {}).get("footprint") or {}).get("release_centroid")
        row["runout"] = runout_from(modelled, grid, centroid)
        row["observed_runout"] = runout_from(obs.affected, grid, centroid)
        observed_runouts.append(row["observed_runout"])
        row["runout_difference"] = (None if row["runout"] is None or row["observed_runout"] is None
                                    else row["runout"] - row["observed_runout"])
        row["depth_rmse"] = None
        deposit = member["dir"] / "deposit_depth.tif"
        if obs.depth is not None and deposit.is_file():
            d = read_map(deposit).values
            both = np.isfinite(d) & np.isfinite(obs.depth)
            if both.any():
                row["depth_rmse"] = float(np.sqrt(np.mean((d[both] - obs.depth[both]) ** 2)))
        row["score"] = _score_of(row, score)
        rows.append(row)

    better_high = score == "csi"
    rows.sort(key=lambda r: (r["score"] is None, -(r["score"] or 0.0) if better_high else (r["score"] or 0.0),
                             r["member"]))
    scored = [r for r in rows if r["score"] is not None]
    best = scored[0]["score"] if scored else None
    if tolerance is None and best is not None:
        if score == "csi":
            tolerance = DEFAULT_CSI_TOLERANCE
        elif score == "runout":
            reference_runout = next((r for r in observed_runouts if r is not None), None) or 0.0
            tolerance = DEFAULT_RUNOUT_TOLERANCE_FRACTION * reference_runout
        else:
            tolerance = DEFAULT_RMSE_TOLERANCE_FRACTION * best
    for r in rows:
        r["within_tolerance"] = bool(best is not None and r["score"] is not None and (
            r["score"] >= best - tolerance - 1e-12 if better_high else r["score"] <= best + tolerance + 1e-12))
    within = [r for r in rows if r["within_tolerance"]]
    ranges = {}
    for key in keys:
        values = [r["parameters"].get(key) for r in within]
        if values and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            ranges[key] = {"min": min(values), "max": max(values)}
        elif values:
            ranges[key] = {"values": sorted({json.dumps(v) if isinstance(v, (list, dict)) else str(v) for v in values})}

    cal = out / CALIBRATION_DIR
    cal.mkdir(parents=True, exist_ok=True)
    columns = ["rank", "member", *keys, "score", "within_tolerance", "csi", "hits", "misses", "false_alarms",
               "runout_m", "observed_runout_m", "runout_difference_m", "depth_rmse_m"]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for rank, r in enumerate(rows, 1):
        cells = [rank, r["member"], *[r["parameters"].get(k) for k in keys], r["score"],
                 "true" if r["within_tolerance"] else "false", r["csi"], r["hits"], r["misses"], r["false_alarms"],
                 r["runout"], r["observed_runout"], r["runout_difference"], r["depth_rmse"]]
        writer.writerow(["" if c is None or (isinstance(c, float) and not math.isfinite(c))
                         else repr(c) if isinstance(c, float) else c for c in cells])
    data = buffer.getvalue().encode("utf-8")
    write_atomic(cal / "calibration.csv", lambda f: f.write(data))

    report = {
        "observed": obs.source, "observed_kind": obs.kind, "threshold_m": threshold, "footprint": footprint,
        "observed_affected_cells": observed_area_cells,
        "observed_affected_map_area_m2": observed_area_cells * grid.cell_area,
        "score": score, "best_score": best, "tolerance": tolerance, "members_scored": len(rows),
        "left_out": {m["name"]: m["status"] for m in others},
        "best": rows[:max(0, int(top))], "within_tolerance": [r["member"] for r in within],
        "parameter_ranges_within_tolerance": ranges, "files": ["calibration.csv", "calibration.json"],
    }
    if png:
        report["files"] += _pictures(cal, rows, keys, score, log)
    write_json_atomic(cal / "calibration.json", report)
    return report


def _pictures(cal: Path, rows: Sequence[dict], keys: Sequence[str], score: str, log) -> list[str]:
    from .charts import charts_available, scatter_png

    ok, reason = charts_available()
    if not ok:
        log(f"warpflow: calibrate: PNG pictures skipped: {reason}")
        return []
    written = []
    label = {"csi": "critical success index", "runout": "|runout difference| [m]", "depth_rmse": "deposit RMSE [m]"}
    for key in keys:
        x, categories = parameter_axis([r["parameters"].get(key) for r in rows])
        y = np.asarray([np.nan if r["score"] is None else r["score"] for r in rows], dtype=np.float64)
        file = f"score_vs_{key}.png"
        scatter_png(cal / file, x, y, x_label=key, y_label=label[score], title=f"{score} against {key}",
                    categories=categories)
        written.append(file)
    return written


def calibration_text(report: dict) -> str:
    """What ``warpflow calibrate`` prints: the best members and the parameter ranges within tolerance."""
    def number(v, fmt=".4g", unit=""):
        return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:{fmt}}{unit}"

    lines = [f"calibration against {report['observed']} ({report['observed_kind']}, "
             f"{report['observed_affected_cells']} affected cells, depth > {report['threshold_m']:g} m, "
             f"footprint {report['footprint']}), score {report['score']}:"]
    for rank, r in enumerate(report["best"], 1):
        params = ", ".join(f"{k} = {v}" for k, v in r["parameters"].items())
        lines.append(f"  {rank}. {r['member']} ({params}): csi {number(r['csi'], '.3f')}, runout "
                     f"{number(r['runout'], '.5g', ' m')} (observed {number(r['observed_runout'], '.5g', ' m')}), "
                     f"deposit RMSE {number(r['depth_rmse'], '.4g', ' m')}")
    within = report["within_tolerance"]
    lines.append(f"  {len(within)} member(s) within tolerance {number(report['tolerance'])} of the best "
                 f"{report['score']} {number(report['best_score'])}:")
    for key, span in report["parameter_ranges_within_tolerance"].items():
        if "min" in span:
            lines.append(f"    {key} in [{span['min']:g}, {span['max']:g}]")
        else:
            lines.append(f"    {key} in {{{', '.join(span['values'])}}}")
    return "\n".join(lines)
