"""A complete run with its outputs: snapshots, summary.json, hazard maps, deposit picture.

``run_to_directory(scene, outdir)`` is what ``warpflow run`` and ``warpflow demo`` do. The
files it writes (names reserved in README "Outputs"):

* ``snapshots.h5``   fields at the output times (HDF5, `warpflow.snapshots`)
* ``summary.json``   volumes, mass change, steps, wall time, cell-updates/s, device, precision
* ``deposit_depth.tif``, ``max_depth.tif``, ``max_speed.tif``, ``arrival_time.tif``  (GeoTIFF)
* ``deposit.png``    off-screen render of the deposit on the terrain

``summary.json`` is written last and atomically: an output directory without it holds an
unfinished run.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from . import __version__
from .progress import ProgressBar
from .scene import Scene
from .schedule import AtEnd, AtTimes, Any, EveryInterval, EveryNSteps
from .simulation import Simulation

SNAPSHOT_STATE_FIELDS = ("depth", "velocity_x", "velocity_y")


class OutputError(RuntimeError):
    """The output directory cannot be written."""


def prepare_output_dir(outdir: str | os.PathLike) -> Path:
    out = Path(outdir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".warpflow-write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"output directory '{out}' is not writable ({exc.strerror or exc}); "
                          "choose another directory with -o") from None
    stale = out / "summary.json"
    if stale.exists():
        stale.unlink()  # an old summary must not make this (unfinished) run look complete
    return out


def output_schedule(scene: Scene):
    o = scene.output
    parts = [AtTimes([0.0, *o.times])] if o.times else [AtTimes([0.0])]
    if o.interval:
        parts.append(EveryInterval(o.interval))
    parts.append(AtEnd())
    return Any(*parts)


def run_to_directory(scene: Scene, outdir, *, device: str = "cpu", precision: str | None = None,
                     progress: str | None = None, log=print) -> dict:
    """Run ``scene`` and write all outputs into ``outdir``; returns the summary dict."""
    from .snapshots import SnapshotWriter
    from .summary import RunSummary

    out = prepare_output_dir(outdir)
    sim = Simulation(scene, device=device, precision=precision)
    sim.solver.track_maxima(scene.output.arrival_threshold)
    terrain = sim.terrain
    fields = tuple(dict.fromkeys([*SNAPSHOT_STATE_FIELDS, *map(str, scene.output.fields)]))
    fields = tuple(f for f in fields if f in ("depth", "velocity_x", "velocity_y", "speed", "momentum_x",
                                              "momentum_y", "free_surface"))
    writer = None
    if scene.output.snapshots:
        writer = SnapshotWriter(out / "snapshots.h5", sim.grid, scene_text=scene.to_toml(), crs=terrain.crs,
                                transform=terrain.metadata.get("transform"), fields=fields,
                                compression=scene.output.compression,
                                extra_attrs={"model": str(scene.physics.model), "precision": sim.precision,
                                             "device": device})
        writer.write_static("elevation", terrain.z)

        def write_snapshot(s: Simulation):
            writer.write(s.time, s.step, s.fields(fields))

        sim.add_callback(write_snapshot, output_schedule(scene), name="snapshots")

    bar = ProgressBar(scene.run.end_time, enabled=str(progress or scene.run.progress))
    sim.add_callback(lambda s: bar.update(s.time, s.step), EveryNSteps(1), name="progress")
    try:
        stats = sim.run()
    finally:
        bar.close()
        if writer is not None:
            writer.close()

    final_depth = sim.field("depth")
    maxima = sim.solver.maxima()
    maps_written = write_maps(out, scene, sim, final_depth, maxima, log=log)
    summary = RunSummary(
        released_volume=sim.released_volume,
        final_volume=sim.volume(),
        relative_mass_change=(sim.volume() - sim.released_volume) / sim.released_volume
        if sim.released_volume > 0 else 0.0,
        simulated_time=sim.time,
        steps=stats.steps,
        wall_time=stats.wall_time,
        cell_updates_per_second=stats.cell_updates_per_second,
        cells=stats.cells,
        device=device,
        precision=sim.precision,
        model=str(scene.physics.model),
        warpflow_version=__version__,
        extra={
            "stop_reason": stats.stop_reason,
            "max_depth": float(final_depth.max(initial=0.0)),
            "negative_depth_clips": sim.solver.negative_depth_events()[0],
            "outputs": ["snapshots.h5"] * bool(writer) + maps_written,
            "grid": {"nx": sim.grid.nx, "ny": sim.grid.ny, "dx": sim.grid.dx, "dy": sim.grid.dy},
        },
    )
    summary.write(out / "summary.json")
    return summary.to_dict()


def write_maps(out: Path, scene: Scene, sim: Simulation, final_depth, maxima, log=print) -> list[str]:
    """GeoTIFF hazard maps and the deposit render; returns the file names written."""
    written = []
    wanted = {str(m) for m in scene.output.maps}
    try:
        from .dem.raster import write_map
    except ImportError as exc:  # rasterio missing (e.g. the GPU machine)
        log(f"warpflow: maps skipped, rasterio unavailable ({exc})", file=sys.stderr)
        return written
    arrays = {
        "deposit_depth": (final_depth, "final depth, normal to the bed", "m"),
        "max_depth": (maxima["max_depth"], "maximum depth over the run, normal to the bed", "m"),
        "max_speed": (maxima["max_speed"], "maximum speed along the bed", "m/s"),
        "arrival_time": (maxima["arrival_time"], f"first time depth > {scene.output.arrival_threshold} m", "s"),
    }
    for name, (array, description, units) in arrays.items():
        if name in wanted:
            write_map(out / f"{name}.tif", np.asarray(array, dtype=np.float64), sim.terrain,
                      description=description, units=units, tags={"depth_direction": "normal"})
            written.append(f"{name}.tif")
    if "deposit_png" in wanted:
        try:
            from .render import render_deposit, rendering_available

            ok, reason = rendering_available()
            if ok:
                render_deposit(out / "deposit.png", sim.terrain, final_depth, title=f"deposit at t = {sim.time:.3g} s")
                written.append("deposit.png")
            else:
                log(f"warpflow: deposit.png skipped: {reason}", file=sys.stderr)
        except ImportError as exc:
            log(f"warpflow: deposit.png skipped, pyvista unavailable ({exc})", file=sys.stderr)
    return written
