"""Hazard maps accumulated during a run, and the footprint numbers of a deposit (numpy only).

`HazardMaps` is fed the host copies of the fields at output times (it is a callback's
helper, not part of the loop) and keeps, per cell: the maximum depth, the maximum speed and
dynamic pressure where the flow is deeper than ``threshold``, and the arrival time (the
first update time with depth > threshold; NaN where the flow never arrived). Depths are the
model's normal depth h; maps can be written as vertical depth h / c.

`footprint_metrics` turns a depth map into the numbers a hazard report quotes (area,
volume, bounding box, runout length, travel angle); the definitions are in its docstring.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .dem.grid import Grid, Terrain
from .dem.metrics import terrain_metrics

MAP_NAMES = ("deposit_depth", "max_depth", "max_speed", "max_pressure", "arrival_time")
DEFAULT_MAPS = ("deposit_depth", "max_depth", "max_speed", "arrival_time")
MAP_UNITS = {"deposit_depth": "m", "max_depth": "m", "max_speed": "m/s", "max_pressure": "Pa", "arrival_time": "s"}
MAP_DESCRIPTIONS = {
    "deposit_depth": "final deposit depth",
    "max_depth": "maximum flow depth over the run",
    "max_speed": "maximum flow speed where depth > threshold",
    "max_pressure": "maximum dynamic pressure rho v^2 where depth > threshold",
    "arrival_time": "first time with depth > threshold (nodata: never reached)",
}


class HazardMaps:
    """Running maxima and arrival time on a grid of shape ``(ny, nx)``.

    ``threshold`` [m] is the depth above which a cell counts as reached by the flow.
    ``density`` [kg/m^3], if given, makes `update` compute the dynamic pressure rho v^2 when
    no ``pressure`` is passed.
    """

    def __init__(self, grid_shape, threshold: float, *, density: float | None = None):
        shape = tuple(int(n) for n in grid_shape)
        if len(shape) != 2 or min(shape) < 1:
            raise ValueError(f"HazardMaps grid_shape = {grid_shape!r}: must be (ny, nx) with positive sizes")
        if not (math.isfinite(threshold) and threshold >= 0.0):
            raise ValueError(f"HazardMaps threshold = {threshold!r}: must be a finite depth >= 0 [m]")
        if density is not None and not (math.isfinite(density) and density > 0.0):
            raise ValueError(f"HazardMaps density = {density!r}: must be a finite number > 0 [kg/m^3], or None")
        self.shape = shape
        self.threshold = float(threshold)
        self.density = None if density is None else float(density)
        self.max_depth = np.zeros(shape)
        self.max_speed = np.zeros(shape)
        self.max_pressure = None  # allocated on the first update that has a pressure
        self.arrival_time = np.full(shape, np.nan)
        self.updates = 0
        self.last_time = None

    def _field(self, name, value) -> np.ndarray:
        array = np.asarray(value, dtype=np.float64)
        if array.shape != self.shape:
            raise ValueError(f"HazardMaps.update {name} has shape {array.shape}: must be {self.shape}")
        return np.where(np.isfinite(array), array, 0.0)

    def update(self, t: float, depth, speed, pressure=None) -> None:
        """Fold in the fields at time ``t`` [s]; times must not decrease."""
        t = float(t)
        if self.last_time is not None and t < self.last_time:
            raise ValueError(f"HazardMaps.update t = {t!r}: must be >= the previous time {self.last_time!r}")
        depth = self._field("depth", depth)
        speed = self._field("speed", speed)
        wet = depth > self.threshold
        np.maximum(self.max_depth, depth, out=self.max_depth)
        np.maximum(self.max_speed, np.where(wet, speed, 0.0), out=self.max_speed)
        if pressure is None and self.density is not None:
            pressure = self.density * speed * speed
        if pressure is not None:
            pressure = self._field("pressure", pressure)
            if self.max_pressure is None:
                self.max_pressure = np.zeros(self.shape)
            np.maximum(self.max_pressure, np.where(wet, pressure, 0.0), out=self.max_pressure)
        arrived = wet & np.isnan(self.arrival_time)
        self.arrival_time[arrived] = t
        self.updates += 1
        self.last_time = t

    def write(self, outdir, terrain: Terrain, final_depth, *, c=None, maps=DEFAULT_MAPS, mask=None) -> dict[str, Path]:
        """Write the requested ``maps`` as ``<name>.tif`` in ``outdir`` with `dem.raster.write_map`.

        ``final_depth`` is the normal depth at the end of the run. Depth maps are written as
        normal depth, tagged ``depth_direction=normal``; with ``c`` (= n_Z, e.g.
        ``terrain_metrics(...).c``) they are the vertical depth h / c, tagged ``vertical``.
        Returns {name: path}.
        """
        from .dem.raster import write_map

        unknown = [m for m in maps if m not in MAP_NAMES]
        if unknown:
            raise ValueError(f"HazardMaps.write maps {unknown}: allowed are {', '.join(MAP_NAMES)}")
        if "max_pressure" in maps and self.max_pressure is None:
            raise ValueError("HazardMaps.write max_pressure was asked for but no pressure was given: pass density= or pressure=")
        final_depth = np.asarray(final_depth, dtype=np.float64)
        if final_depth.shape != self.shape:
            raise ValueError(f"HazardMaps.write final_depth has shape {final_depth.shape}: must be {self.shape}")
        if c is None:
            to_depth, direction = (lambda h: h), "normal"
        else:
            c = np.asarray(c, dtype=np.float64)
            to_depth, direction = (lambda h: h / c), "vertical"
        fields = {
            "deposit_depth": lambda: to_depth(final_depth),
            "max_depth": lambda: to_depth(self.max_depth),
            "max_speed": lambda: self.max_speed,
            "max_pressure": lambda: self.max_pressure,
            "arrival_time": lambda: self.arrival_time,
        }
        outdir = Path(outdir)
        written = {}
        for name in maps:
            tags = {"threshold_m": repr(self.threshold), "updates": str(self.updates)}
            description = MAP_DESCRIPTIONS[name]
            if name in ("deposit_depth", "max_depth"):
                tags["depth_direction"] = direction
                description += f" ({direction} to the bed)" if direction == "normal" else " (vertical)"
            if name == "max_pressure" and self.density is not None:
                tags["density_kg_m3"] = repr(self.density)
            written[name] = write_map(
                outdir / f"{name}.tif", fields[name](), terrain, description=description,
                units=MAP_UNITS[name], tags=tags, mask=mask,
            )
        return written


def footprint_metrics(depth, terrain_or_grid, threshold: float, release_depth=None) -> dict:
    """Footprint numbers of a (normal) depth map, e.g. the maximum depth or the final deposit.

    Definitions (cells are "affected" where depth > threshold):

    * ``affected_area``: sum of the surface areas J dx dy of affected cells [m^2] (the map
      area dx dy per cell for a bare `Grid`); ``affected_map_area``: cells x dx dy;
    * ``volume``: sum of h J dx dy over all cells with h > 0 [m^3]; ``affected_volume`` the
      same over affected cells;
    * ``bounding_box``: (xmin, ymin, xmax, ymax) of the affected cells' edges, None if none;
    * with ``release_depth`` (h0 > 0 marks the release): ``release_centroid`` is the map-area
      centroid of the release cells; ``runout_length`` [m] the largest horizontal distance from
      it to an affected cell centre, ``runout_point`` that cell's (x, y);
    * with a `Terrain` as well: ``drop_height`` H = bed elevation of the highest release cell
      minus that of the runout point, ``travel_length`` L = horizontal distance between the
      two, ``travel_ratio`` H/L and ``travel_angle_deg`` atan(H/L) (the Fahrböschung).

    Missing numbers are None.
    """
    if isinstance(terrain_or_grid, Terrain):
        terrain, grid = terrain_or_grid, terrain_or_grid.grid
        cell_surface = terrain_metrics(terrain.z, grid.dx, grid.dy).cell_area_surface
    elif isinstance(terrain_or_grid, Grid):
        terrain, grid = None, terrain_or_grid
        cell_surface = np.full(grid.shape, grid.cell_area)
    else:
        raise ValueError(f"footprint_metrics terrain_or_grid = {terrain_or_grid!r}: must be a Terrain or a Grid")
    depth = np.asarray(depth, dtype=np.float64)
    if depth.shape != grid.shape:
        raise ValueError(f"footprint_metrics depth has shape {depth.shape}: must be {grid.shape}")
    if not (math.isfinite(threshold) and threshold >= 0.0):
        raise ValueError(f"footprint_metrics threshold = {threshold!r}: must be a finite depth >= 0 [m]")
    depth = np.where(np.isfinite(depth), depth, 0.0)
    affected = depth > threshold
    X, Y = grid.meshgrid()

    result = {
        "threshold": float(threshold),
        "affected_cells": int(affected.sum()),
        "affected_area": float(cell_surface[affected].sum()),
        "affected_map_area": float(affected.sum() * grid.cell_area),
        "volume": float(np.sum(np.where(depth > 0.0, depth, 0.0) * cell_surface)),
        "affected_volume": float(np.sum(depth[affected] * cell_surface[affected])),
        "bounding_box": None,
        "release_centroid": None,
        "runout_length": None,
        "runout_point": None,
        "drop_height": None,
        "travel_length": None,
        "travel_ratio": None,
        "travel_angle_deg": None,
    }
    if affected.any():
        xs, ys = X[affected], Y[affected]
        result["bounding_box"] = (
            float(xs.min() - 0.5 * grid.dx), float(ys.min() - 0.5 * grid.dy),
            float(xs.max() + 0.5 * grid.dx), float(ys.max() + 0.5 * grid.dy),
        )
    if release_depth is None:
        return result
    release_depth = np.asarray(release_depth, dtype=np.float64)
    if release_depth.shape != grid.shape:
        raise ValueError(f"footprint_metrics release_depth has shape {release_depth.shape}: must be {grid.shape}")
    released = np.isfinite(release_depth) & (release_depth > 0.0)
    if not released.any() or not affected.any():
        return result
    centroid = (float(X[released].mean()), float(Y[released].mean()))
    distance = np.hypot(X - centroid[0], Y - centroid[1])
    distance[~affected] = -1.0
    k = np.unravel_index(int(np.argmax(distance)), grid.shape)
    result["release_centroid"] = centroid
    result["runout_length"] = float(distance[k])
    result["runout_point"] = (float(X[k]), float(Y[k]))
    if terrain is not None:
        z_release = np.where(released, terrain.z, -np.inf)
        top = np.unravel_index(int(np.argmax(z_release)), grid.shape)
        drop = float(terrain.z[top] - terrain.z[k])
        length = float(math.hypot(X[k] - X[top], Y[k] - Y[top]))
        result["drop_height"] = drop
        result["travel_length"] = length
        if length > 0.0:
            result["travel_ratio"] = drop / length
            result["travel_angle_deg"] = math.degrees(math.atan2(drop, length))
    return result


#: The footprint numbers `footprint_summary` puts into summary.json (extra["footprint"]).
FOOTPRINT_UNITS = {
    "threshold": "m", "runout_length": "m", "affected_area": "m^2", "affected_map_area": "m^2",
    "bounding_box": "m (xmin, ymin, xmax, ymax in the terrain CRS)", "deposit_volume": "m^3",
    "deposit_area": "m^2", "travel_angle_deg": "degrees", "drop_height": "m", "travel_length": "m",
}


def footprint_summary(max_depth, final_depth, terrain_or_grid, threshold: float, release_depth) -> dict:
    """The footprint numbers of a run for its summary, from `footprint_metrics`:

    * of the maximum depth over the run (the area the flow reached, depth > ``threshold``):
      ``runout_length`` (from the release centroid), ``runout_point``, ``release_centroid``,
      ``affected_area`` (surface), ``affected_map_area``, ``bounding_box`` (of the affected
      area), ``drop_height``, ``travel_length``, ``travel_angle_deg``;
    * of the final depth: ``deposit_volume`` (sum of h J dx dy over all cells) and
      ``deposit_area`` (surface area where the final depth > ``threshold``).

    Depths are normal to the bed; coordinates are in the terrain's CRS; ``units`` lists the units.
    """
    reached = footprint_metrics(max_depth, terrain_or_grid, threshold, release_depth=release_depth)
    deposit = footprint_metrics(final_depth, terrain_or_grid, threshold)
    out = {key: reached[key] for key in ("threshold", "runout_length", "runout_point", "release_centroid",
                                         "affected_area", "affected_map_area", "bounding_box", "drop_height",
                                         "travel_length", "travel_angle_deg")}
    out["deposit_volume"] = deposit["volume"]
    out["deposit_area"] = deposit["affected_area"]
    out["units"] = dict(FOOTPRINT_UNITS)
    return out


def write_solid_fraction_map(outdir, sim) -> list[str]:
    """``solid_fraction.tif``: the final solid volume fraction of a two-phase run (nodata where dry).

    Written only where the solver carries a solid fraction (``physics.model`` two_phase or full);
    returns the file names written ([] otherwise)."""
    if not hasattr(sim.solver, "solid_fraction"):
        return []
    try:
        nu = np.asarray(sim.field("solid_fraction"), dtype=np.float64)
    except (KeyError, AttributeError, NotImplementedError):
        return []
    from .dem.raster import write_map

    wet = np.asarray(sim.field("depth")) > 0.0
    write_map(Path(outdir) / "solid_fraction.tif", np.where(wet, nu, np.nan), sim.terrain,
              description="final solid volume fraction nu_s (nodata where dry)", units="1")
    return ["solid_fraction.tif"]


def footprint_text(footprint: dict) -> str:
    """One line of the numbers of `footprint_summary` (missing ones as "n/a")."""
    def number(key, scale=1.0, fmt=".4g", unit=""):
        value = footprint.get(key)
        return "n/a" if value is None else f"{value * scale:{fmt}}{unit}"

    box = footprint.get("bounding_box")
    box_text = "n/a" if box is None else "(" + ", ".join(f"{v:.6g}" for v in box) + ")"
    return (f"runout {number('runout_length', fmt='.5g', unit=' m')}, affected area "
            f"{number('affected_area', 1e-6, '.4g', ' km^2')}, deposit volume "
            f"{number('deposit_volume', 1e-6, '.5g', ' Mm^3')}, travel angle "
            f"{number('travel_angle_deg', fmt='.3g', unit=' deg')}, affected box {box_text} "
            f"(depth > {footprint.get('threshold', float('nan')):g} m)")
