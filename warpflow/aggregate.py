"""What an ensemble says as a whole: hazard probabilities and statistics per cell, and the
outcomes of its members against their parameters (``OUTDIR/aggregate/``).

Every complete member (summary.json present) counts; failed and unfinished ones are left out
and listed. Maps are read from the members' GeoTIFFs and written with `dem.raster.write_map` on
exactly their grid (CRS, transform, shape and row order of the members' maps, i.e. the DEM's).
With N complete members, per cell:

* ``probability_max_depth_gt_<t>m.tif``: the fraction of members whose maximum depth exceeds t,
  for each threshold t (depths as in the members' maps: normal to the bed);
* ``max_depth_<stat>.tif``, ``max_speed_<stat>.tif``: the mean and the percentiles (default 10,
  50, 90; numpy's linear interpolation) over the N members;
* ``arrival_time_<stat>.tif``: the same over the members that reached the cell (a finite arrival
  time), nodata where none did; ``arrival_probability.tif``: the fraction that reached it.

Nodata stays nodata (the DEM's nodata cells; outside the crop of a cropped DEM).
``outcomes.csv`` lists each member's parameters with its runout length, affected area, deposit
volume and travel angle (summary.json ``extra.footprint``) and its maximum speed (the largest
value of its max_speed map). Pictures (PyVista, skipped with a message where off-screen rendering
is impossible): each probability map, and each outcome against each varied parameter.
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .ensemble import MEMBERS_DIR, EnsembleError, _csv_value, read_design

DEFAULT_THRESHOLDS = (0.1, 1.0)  # m
DEFAULT_PERCENTILES = (10.0, 50.0, 90.0)
AGGREGATE_DIR = "aggregate"
STATISTIC_MAPS = ("max_depth", "max_speed", "arrival_time")
OUTCOMES = {  # column -> (summary footprint key, unit)
    "runout_length": ("runout_length", "m"),
    "affected_area": ("affected_area", "m^2"),
    "deposit_volume": ("deposit_volume", "m^3"),
    "travel_angle_deg": ("travel_angle_deg", "degrees"),
}
MAP_UNITS = {"max_depth": "m", "max_speed": "m/s", "arrival_time": "s", "deposit_depth": "m"}
#: Largest member stack kept in memory; a larger one goes to a temporary .npy memory map.
STACK_MEMORY_BYTES = 1 << 30
BLOCK_BYTES = 1 << 28


@dataclass
class MapRaster:
    """A member map in canonical orientation (rows increase with Y; NaN = nodata) and a Terrain on
    the map file's own grid that `write_map` writes back onto that same grid."""

    values: np.ndarray
    terrain: object
    signature: tuple


def read_map(path) -> MapRaster:
    """A GeoTIFF map written by a run (or any single-band raster) as a `MapRaster`."""
    from .dem.grid import Terrain
    from .dem.raster import _crs_wkt, _read_raster

    raster = _read_raster(path, "map")
    values = np.where(raster.declared_nodata, np.nan, raster.values)
    wkt = _crs_wkt(raster.crs)
    terrain = Terrain(np.zeros(raster.grid.shape), raster.grid, crs=wkt, name=str(path), metadata={
        "input_transform": raster.transform, "input_shape": raster.shape, "input_crs": wkt,
        "north_up": raster.north_up})
    return MapRaster(values, terrain, (tuple(raster.transform), tuple(raster.shape), wkt))


def write_like(path, values, reference: MapRaster, *, description: str, units: str, tags: dict) -> Path:
    """``values`` (canonical) as a GeoTIFF on the grid of ``reference`` (`dem.raster.write_map`)."""
    from .dem.raster import write_map

    return write_map(path, values, reference.terrain, description=description, units=units, tags=tags)


def completed_members(outdir) -> tuple[dict, list[dict], list[dict]]:
    """(design.json, the complete members, the others), members as design.json lists them with
    ``dir`` and ``summary`` (or ``status`` "failed" / "missing") added."""
    out = Path(outdir)
    design = read_design(out)
    complete, others = [], []
    for entry in design["members"]:
        directory = out / MEMBERS_DIR / entry["name"]
        member = {**entry, "dir": directory}
        summary_path = directory / "summary.json"
        if summary_path.is_file():
            try:
                member["summary"] = json.loads(summary_path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                others.append({**member, "status": f"unreadable summary.json ({exc})"})
                continue
            complete.append(member)
        else:
            others.append({**member, "status": "failed" if (directory / "error.txt").is_file() else "missing"})
    return design, complete, others


class _Stack:
    """The maps of N members, (N, ny, nx) float32, in memory or in a temporary memory map."""

    def __init__(self, count: int, shape: tuple[int, int], scratch: Path):
        nbytes = count * shape[0] * shape[1] * 4
        self.path = None
        if nbytes > STACK_MEMORY_BYTES:
            self.path = scratch / f".stack-{count}x{shape[0]}x{shape[1]}.npy"
            self.data = np.lib.format.open_memmap(self.path, mode="w+", dtype=np.float32, shape=(count, *shape))
        else:
            self.data = np.empty((count, *shape), dtype=np.float32)

    def row_blocks(self):
        count, ny, nx = self.data.shape
        rows = max(1, min(ny, BLOCK_BYTES // max(1, count * nx * 8)))
        for j0 in range(0, ny, rows):
            yield slice(j0, min(ny, j0 + rows))

    def close(self):
        if self.path is not None:
            del self.data
            self.path.unlink(missing_ok=True)


def _threshold_text(t: float) -> str:
    return f"{t:g}"


def _stat_name(q: float) -> str:
    return f"p{q:g}"


def aggregate(outdir, *, thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
              percentiles: Sequence[float] = DEFAULT_PERCENTILES, png: bool = True, log=print) -> dict:
    """Write OUTDIR/aggregate/ (module docstring); returns what was written and from how many
    members (also in aggregate/aggregate.json)."""
    from .summary import write_json_atomic

    thresholds = [float(t) for t in thresholds]
    percentiles = [float(q) for q in percentiles]
    bad = [t for t in thresholds if not (math.isfinite(t) and t >= 0)]
    if bad or not thresholds:
        raise EnsembleError(f"--thresholds {','.join(map(str, thresholds))}; allowed: one or more depths >= 0 m")
    bad = [q for q in percentiles if not 0 <= q <= 100]
    if bad:
        raise EnsembleError(f"--percentiles {','.join(map(str, percentiles))}; allowed: numbers in [0, 100]")
    out = Path(outdir)
    design, complete, others = completed_members(out)
    agg = out / AGGREGATE_DIR
    agg.mkdir(parents=True, exist_ok=True)
    keys = [f["key"] for f in design["factors"]]
    written: list[str] = []
    result = {"members": len(design["members"]), "complete": [m["name"] for m in complete],
              "left_out": {m["name"]: m["status"] for m in others}, "thresholds_m": thresholds,
              "percentiles": percentiles, "files": written}
    if not complete:
        log(f"warpflow: aggregate: no complete member in '{out}': nothing to aggregate")
        write_json_atomic(agg / "aggregate.json", result)
        return result

    reference, domain = None, None
    per_member_max_speed: dict[str, float] = {}
    probability_maps: dict[float, np.ndarray] = {}
    for name in STATISTIC_MAPS:
        paths = [m["dir"] / f"{name}.tif" for m in complete]
        missing = [p for p in paths if not p.is_file()]
        if missing:
            log(f"warpflow: aggregate: {name} statistics skipped: {len(missing)} of {len(paths)} complete members "
                f"have no {name}.tif (e.g. '{missing[0]}'; add {name} to --maps)")
            continue
        first = read_map(paths[0])
        reference = first if reference is None else reference
        stack = _Stack(len(paths), first.values.shape, agg)
        try:
            for k, path in enumerate(paths):
                raster = first if k == 0 else read_map(path)
                if raster.signature != reference.signature:
                    break
                stack.data[k] = raster.values
                if name == "max_speed":
                    finite = raster.values[np.isfinite(raster.values)]
                    per_member_max_speed[complete[k]["name"]] = float(finite.max()) if finite.size else math.nan
            else:
                if name == "max_depth":
                    domain = np.isfinite(first.values)
                written += _write_statistics(agg, name, stack, reference, percentiles, thresholds, len(paths),
                                             probability_maps if name == "max_depth" else None, domain)
                continue
        finally:
            stack.close()
        log(f"warpflow: aggregate: map statistics skipped from {name} on: '{path}' is on another grid than "
            "the first member's maps (members with different [terrain] grids); outcomes.csv is still written")
        break

    outcome_rows = _outcome_rows(design, complete, others, per_member_max_speed)
    _write_outcomes(agg / "outcomes.csv", keys, outcome_rows)
    written.append("outcomes.csv")
    if png:
        written += _pictures(agg, reference, probability_maps, keys, outcome_rows, log)
    result["files"] = written
    write_json_atomic(agg / "aggregate.json", result)
    return result


def _write_statistics(agg: Path, name: str, stack: _Stack, reference: MapRaster, percentiles, thresholds,
                      count: int, probability_maps: dict | None, domain: np.ndarray | None) -> list[str]:
    ny, nx = stack.data.shape[1:]
    units = MAP_UNITS[name]
    stats = {"mean": np.full((ny, nx), np.nan)}
    stats.update({_stat_name(q): np.full((ny, nx), np.nan) for q in percentiles})
    probabilities = {t: np.full((ny, nx), np.nan) for t in thresholds} if name == "max_depth" else {}
    reached = np.full((ny, nx), np.nan) if name == "arrival_time" else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN cells: nodata, as intended
        for rows in stack.row_blocks():
            block = stack.data[:, rows, :].astype(np.float64)
            finite = np.isfinite(block)
            counted = finite.sum(axis=0)
            has = counted > 0
            stats["mean"][rows] = np.where(has, np.nanmean(block, axis=0), np.nan)
            if percentiles:
                values = np.nanpercentile(block, percentiles, axis=0)
                for q, v in zip(percentiles, values):
                    stats[_stat_name(q)][rows] = np.where(has, v, np.nan)
            for t in probabilities:
                exceed = (np.where(finite, block, -np.inf) > t).sum(axis=0)
                probabilities[t][rows] = np.where(has, exceed / np.maximum(counted, 1), np.nan)
            if reached is not None:
                reached[rows] = counted / count
    written = []
    what = {"max_depth": "maximum depth (normal to the bed)", "max_speed": "maximum speed",
            "arrival_time": "arrival time"}[name]
    over = "members that reached the cell" if name == "arrival_time" else "members"
    for stat, values in stats.items():
        label = "mean" if stat == "mean" else f"{stat[1:]}th percentile"
        file = f"{name}_{stat}.tif"
        write_like(agg / file, values, reference, description=f"ensemble {label} of the {what} over the {over}",
                   units=units, tags={"members": count, "statistic": stat, "map": name})
        written.append(file)
    for t, values in probabilities.items():
        file = f"probability_max_depth_gt_{_threshold_text(t)}m.tif"
        write_like(agg / file, values, reference, description=f"fraction of members with maximum depth > {t:g} m",
                   units="1", tags={"members": count, "threshold_m": repr(t), "map": name})
        written.append(file)
        if probability_maps is not None:
            probability_maps[t] = values
    if reached is not None:
        if domain is not None:  # nodata where the members' max_depth maps have none (DEM nodata)
            reached = np.where(domain, reached, np.nan)
        write_like(agg / "arrival_probability.tif", reached, reference,
                   description="fraction of members that reached the cell (finite arrival time)", units="1",
                   tags={"members": count, "map": name})
        written.append("arrival_probability.tif")
    return written


def _number(value):
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) else None


def _outcome_rows(design: dict, complete: list[dict], others: list[dict], max_speed: dict) -> list[dict]:
    rows = []
    status = {m["name"]: m["status"] for m in others}
    by_name = {m["name"]: m for m in complete}
    for entry in design["members"]:
        row = {"member": entry["name"], "status": "complete" if entry["name"] in by_name else status[entry["name"]],
               "parameters": entry["parameters"]}
        member = by_name.get(entry["name"])
        if member is not None:
            summary = member["summary"]
            footprint = summary.get("extra", {}).get("footprint") or {}
            for column, (key, _) in OUTCOMES.items():
                row[column] = _number(footprint.get(key))
            row["max_speed"] = _number(max_speed.get(entry["name"]))
            row["released_volume"] = _number(summary.get("released_volume"))
            row["relative_mass_change"] = _number(summary.get("relative_mass_change"))
            row["wall_time_s"] = _number(summary.get("wall_time"))
        rows.append(row)
    return rows


#: outcomes.csv columns: (row key, header with its unit)
OUTCOME_COLUMNS = (("runout_length", "runout_length_m"), ("affected_area", "affected_area_m2"),
                   ("deposit_volume", "deposit_volume_m3"), ("max_speed", "max_speed_m_per_s"),
                   ("travel_angle_deg", "travel_angle_deg"), ("released_volume", "released_volume_m3"),
                   ("relative_mass_change", "relative_mass_change"), ("wall_time_s", "wall_time_s"))
OUTCOME_UNITS = {"runout_length": "m", "affected_area": "m^2", "deposit_volume": "m^3", "max_speed": "m/s"}


def _cell(value) -> str:
    """A CSV cell as the design table writes it (`ensemble._csv_value`); a missing value is empty."""
    return "" if value is None else _csv_value(value)


def _write_outcomes(path: Path, keys: list[str], rows: list[dict]) -> None:
    from .summary import write_atomic

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["member", "status", *keys, *(header for _, header in OUTCOME_COLUMNS)])
    for row in rows:
        writer.writerow([row["member"], row["status"], *[_cell(row["parameters"].get(k)) for k in keys],
                         *[_cell(row.get(c)) for c, _ in OUTCOME_COLUMNS]])
    data = buffer.getvalue().encode("utf-8")
    write_atomic(path, lambda f: f.write(data))


def parameter_axis(values: list) -> tuple[np.ndarray, list[str] | None]:
    """Numbers to plot a parameter on: its values, or the indices of its distinct values (names
    returned) when they are not numbers."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=np.float64), None
    names = sorted({json.dumps(v) if isinstance(v, (list, dict)) else str(v) for v in values})
    index = {n: k for k, n in enumerate(names)}
    return np.asarray([index[json.dumps(v) if isinstance(v, (list, dict)) else str(v)] for v in values],
                      dtype=np.float64), names


def _pictures(agg: Path, reference: MapRaster | None, probability_maps: dict, keys: list[str], rows: list[dict],
              log) -> list[str]:
    from .charts import charts_available, map_png, scatter_png

    ok, reason = charts_available()
    if not ok:
        log(f"warpflow: aggregate: PNG pictures skipped: {reason}")
        return []
    written = []
    count = sum(r["status"] == "complete" for r in rows)
    for t, values in probability_maps.items():
        shown = np.where(values > 0, values, np.nan)  # never reached: grey
        file = f"probability_max_depth_gt_{_threshold_text(t)}m.png"
        map_png(agg / file, shown, reference.terrain.grid, title=f"P(max depth > {t:g} m), {count} members",
                bar_title="probability", clim=(0.0, 1.0))
        written.append(file)
    complete = [r for r in rows if r["status"] == "complete"]
    for key in keys:
        x, categories = parameter_axis([r["parameters"].get(key) for r in complete])
        for column in ("runout_length", "affected_area", "deposit_volume", "max_speed"):
            y = np.asarray([np.nan if r.get(column) is None else r[column] for r in complete], dtype=np.float64)
            if not np.isfinite(y).any():
                continue
            file = f"outcome_{column}_vs_{key}.png"
            scatter_png(agg / file, x, y, x_label=key, y_label=f"{column} [{OUTCOME_UNITS[column]}]",
                        title=f"{column} against {key} ({count} members)", categories=categories)
            written.append(file)
    return written
