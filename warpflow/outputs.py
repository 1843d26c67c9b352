"""A complete run with its outputs: snapshots, summary.json, hazard maps, deposit picture.

``run_to_directory(scene, outdir)`` is what ``warpflow run`` and ``warpflow demo`` do. The
files it writes (names reserved in README "Outputs"):

* ``snapshots.h5``   fields at the output times (HDF5, `warpflow.snapshots`)
* ``summary.json``   volumes, mass change, steps, wall time, cell-updates/s, device, precision
* ``deposit_depth.tif``, ``max_depth.tif``, ``max_speed.tif``, ``arrival_time.tif``  (GeoTIFF)
* ``deposit.png``    off-screen render of the deposit on the terrain

* ``checkpoints/ckpt_<step>.npz``  restart checkpoints (`warpflow.checkpoint`) while the run is
  unfinished; removed once summary.json is written

``summary.json`` is written last and atomically: an output directory without it holds an
unfinished run (stopped by a signal, an error or a crash), which ``--resume`` continues from its
newest checkpoint.
"""

from __future__ import annotations

import errno
import os
import shutil
import sys
from contextlib import contextmanager, nullcontext
from pathlib import Path

import numpy as np

from . import __version__
from .progress import ProgressBar
from .checkpoint import (Checkpoint, CheckpointError, Checkpointer, CheckpointSchedule, LastGoodState,
                         checkpoint_dir, latest_checkpoint, read_checkpoint, remove_checkpoints, stop_on_signals)
from .scene import Scene, SceneError, parse_scene
from .schedule import AtEnd, AtTimes, Any, EveryInterval, EveryNSteps
from .maps import footprint_summary, write_solid_fraction_map
from .simulation import Simulation, SimulationError, build_release, build_terrain, check_release

SNAPSHOT_STATE_FIELDS = ("depth", "velocity_x", "velocity_y")


class OutputError(RuntimeError):
    """The output directory cannot be written, or holds nothing to resume."""


class RunInterrupted(Exception):
    """The run was stopped by SIGINT/SIGTERM after a step; a checkpoint and the maps so far are
    written, summary.json is not. ``signum``, ``checkpoint`` (path), ``time``, ``step``."""

    def __init__(self, message: str, *, signum: int, checkpoint: Path, time: float, step: int):
        super().__init__(message)
        self.signum, self.checkpoint, self.time, self.step = signum, checkpoint, time, step


def describe_os_error(exc: OSError, path, doing: str) -> str:
    """One paragraph for a failed write: says "disk full" for ENOSPC, and names the file."""
    text = str(exc)
    path = getattr(exc, "filename", None) or path
    if getattr(exc, "errno", None) == errno.ENOSPC or "no space left" in text.lower():
        detail = exc.strerror if exc.strerror and exc.strerror != os.strerror(errno.ENOSPC) else ""
        return (f"disk full (no space left on device{': ' + detail if detail else ''}) while {doing} '{path}'; "
                "free some space or choose another directory with -o, then run again (or continue from the "
                "last checkpoint with --resume)")
    if getattr(exc, "errno", None) == errno.EDQUOT:
        return f"disk quota exceeded while {doing} '{path}'; free some space or choose another directory with -o"
    return f"cannot write '{path}' while {doing} ({exc.strerror or text}); choose another directory with -o"


#: Room kept free beyond a snapshot's own size (HDF5 metadata, the index).
SPACE_MARGIN = 1 << 20


def _require_space(path: Path, nbytes: int) -> None:
    """Refuse a snapshot the disk cannot hold uncompressed: HDF5 does not survive running out of
    space (h5py crashes the process in flush, losing the error message), so the check comes first."""
    need = int(1.1 * nbytes) + SPACE_MARGIN
    try:
        free = shutil.disk_usage(path.parent).free
    except OSError:
        return
    if free < need:
        raise OSError(errno.ENOSPC, f"{free} bytes free, a snapshot needs up to {need}", str(path))


@contextmanager
def _writing(path, doing: str):
    """OSError while writing ``path`` -> OutputError naming it (and "disk full" for ENOSPC)."""
    try:
        yield
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(describe_os_error(exc, path, doing)) from None


def prepare_output_dir(outdir: str | os.PathLike, *, resume: bool = False, log=print) -> Path:
    """Create ``outdir`` and check that it is writable. A fresh run removes an old summary.json
    (it must not make this unfinished run look complete) and old checkpoints; a resumed one
    refuses a directory that holds a complete run."""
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
    if resume:
        if stale.exists():
            raise OutputError(f"'{out}' holds a complete run ({stale} exists): there is nothing to resume; "
                              "run without --resume to start it again, or choose another directory with -o")
        return out
    if stale.exists():
        stale.unlink()
    removed = remove_checkpoints(checkpoint_dir(out))
    if removed:
        log(f"warpflow: removed {removed} checkpoint(s) of an earlier unfinished run in '{checkpoint_dir(out)}' "
            "(use --resume to continue such a run)", file=sys.stderr)
    return out


def output_schedule(scene: Scene):
    o = scene.output
    parts = [AtTimes([0.0, *o.times])] if o.times else [AtTimes([0.0])]
    if o.interval:
        parts.append(EveryInterval(o.interval))
    parts.append(AtEnd())
    return Any(*parts)


def _snapshot_fields(scene: Scene) -> tuple[str, ...]:
    fields = tuple(dict.fromkeys([*SNAPSHOT_STATE_FIELDS, *map(str, scene.output.fields)]))
    return tuple(f for f in fields if f in ("depth", "velocity_x", "velocity_y", "speed", "momentum_x",
                                            "momentum_y", "free_surface"))


def _truncate_snapshots(path: Path, count: int) -> None:
    """Keep the first ``count`` snapshots of a snapshot file (those a checkpoint knows of): later
    ones were written after it and will be written again (layout: `warpflow.snapshots`)."""
    import h5py

    try:
        with h5py.File(path, "a") as f:
            have = min(f["index/time"].shape[0], f["index/step"].shape[0])
            if have < count:
                raise OutputError(f"'{path}' holds {have} complete snapshots but the checkpoint was taken after "
                                  f"{count}: the file was replaced or damaged, so the run cannot be resumed; "
                                  "run without --resume to start again")
            f["index/time"].resize((count,))
            f["index/step"].resize((count,))
            for name in list(f["snapshots"]):
                if int(name) >= count:
                    del f["snapshots"][name]
    except OutputError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise OutputError(f"'{path}' cannot be reopened to resume the run ({exc}); "
                          "run without --resume to start again") from None


def _resume_point(out: Path, scene: Scene, precision: str, device: str, log) -> Checkpoint:
    """The newest readable checkpoint in ``out``, checked against this run's scene, precision
    and device (before any kernel is built)."""
    directory = checkpoint_dir(out)
    ckpt = latest_checkpoint(directory, warn=lambda m: log(f"warpflow: warning: {m}", file=sys.stderr))
    if ckpt is None:
        raise OutputError(
            f"there is no checkpoint to resume from in '{directory}' (a run writes one when it is stopped by "
            "SIGINT/SIGTERM, and every run.checkpoint_interval simulated / run.checkpoint_wall_interval wall "
            "seconds); run without --resume to start again"
        )
    where = f"checkpoint '{ckpt.path}'"
    if ckpt.meta.get("precision") != precision:
        raise CheckpointError(f"{where} was written in {ckpt.meta.get('precision')} but this run is in {precision}; "
                              "allowed: the same numerics.precision (or --precision) as the interrupted run")
    try:
        before = parse_scene(ckpt.scene_text, source=str(ckpt.path)).to_dict()
    except SceneError as exc:
        log(f"warpflow: warning: the scene stored in {where} cannot be compared with this one ({exc})", file=sys.stderr)
        before = scene.to_dict()
    now = scene.to_dict()
    changed = [(f"{sec}.{k}", before.get(sec, {}).get(k), v) for sec, table in now.items()
               for k, v in table.items() if before.get(sec, {}).get(k) != v]
    fatal = [c for c in changed if c[0].startswith("terrain.") or c[0] in RESUME_FIXED_KEYS]
    if fatal:
        listed = "; ".join(f"{k} = {new!r} (was {old!r})" for k, old, new in fatal)
        raise CheckpointError(f"{where} was written by a different scene: {listed}; allowed: resume with the "
                              f"same [terrain] and {', '.join(RESUME_FIXED_KEYS)} (other keys may change)")
    if changed:
        listed = "; ".join(f"{k} = {new!r} (was {old!r})" for k, old, new in changed)
        log(f"warpflow: warning: resuming with a changed scene: {listed}", file=sys.stderr)
    written_on = ckpt.meta.get("device")
    if written_on and written_on != device:
        log(f"warpflow: warning: {where} was written on {written_on}, resumed on {device}: the continuation is "
            "not bitwise identical to an uninterrupted run", file=sys.stderr)
    return ckpt


def _check_solver_arrays(ckpt: Checkpoint, sim: Simulation) -> None:
    """Every array the solver's checkpoint() has, with the same shape and dtype."""
    for key, a in sim.solver.checkpoint().items():
        b = ckpt.solver.get(key)
        if b is None or b.shape != a.shape or b.dtype != a.dtype:
            got = "missing" if b is None else f"{b.dtype}{list(b.shape)}"
            raise CheckpointError(f"checkpoint '{ckpt.path}' holds solver array {key!r} as {got}, this run needs "
                                  f"{a.dtype}{list(a.shape)}; allowed: the terrain, model, integrator and precision "
                                  "of the interrupted run")


#: Scene keys that must not change between a run and its resumption (besides all of [terrain]).
RESUME_FIXED_KEYS = ("physics.model", "numerics.integrator", "output.fields", "output.snapshots")


def run_to_directory(scene: Scene, outdir, *, device: str = "cpu", precision: str | None = None,
                     progress: str | None = None, log=print, resume: bool = False,
                     handle_signals: bool = False, stepped=None) -> dict:
    """Run ``scene`` and write all outputs into ``outdir``; returns the summary dict.

    ``stepped``: the run was already stepped elsewhere, as a member of a batch
    (`warpflow.batched.SteppedMember`, a scene without snapshots): its final solver state, step
    count and stop reason are restored instead of running, and the outputs are written as for a
    run of its own (summary.json also says ``extra.batch``).

    ``resume``: continue from the newest checkpoint in ``outdir/checkpoints`` (restores the
    solver, step, time and hazard maxima; appends to snapshots.h5). ``handle_signals``:
    SIGINT/SIGTERM stop the run after the current step, write a checkpoint and the maps so far,
    and raise `RunInterrupted`. A non-finite state raises SimulationError after saving the last
    good state as a checkpoint. Write failures are OutputError naming the file.
    """
    from .snapshots import SnapshotWriter
    from .summary import RunSummary

    terrain = build_terrain(scene)
    release_depth = build_release(scene, terrain)
    check_release(scene, terrain, release_depth)
    out = prepare_output_dir(outdir, resume=resume, log=log)
    with _writing(out / "scene.toml", "writing"):  # the complete scene of this run, every key
        (out / "scene.toml").write_text(scene.to_toml(), encoding="utf-8")
    precision = str(precision or scene.numerics.precision)
    if stepped is not None and (resume or scene.output.snapshots):
        raise ValueError("run_to_directory: stepped= is for a batch member without snapshots, not a resumed run")
    restart = _resume_point(out, scene, precision, device, log) if resume else None
    sim = Simulation(scene, device=device, precision=precision, terrain=terrain, release_depth=release_depth)
    sim.solver.track_maxima(scene.output.arrival_threshold)
    if restart is not None:
        _check_solver_arrays(restart, sim)
    fields = _snapshot_fields(scene)
    snapshot_path = out / "snapshots.h5"
    writer = None
    if scene.output.snapshots:
        if restart is not None:
            if not snapshot_path.exists():
                raise OutputError(f"'{snapshot_path}' is missing, so the run in '{out}' cannot be resumed; "
                                  "run without --resume to start again")
            _truncate_snapshots(snapshot_path, restart.snapshot_count)
        with _writing(snapshot_path, "opening the snapshot file"):
            _require_space(snapshot_path, terrain.z.nbytes)
            writer = SnapshotWriter(snapshot_path, sim.grid, scene_text=scene.to_toml(), crs=terrain.crs,
                                    transform=terrain.metadata.get("transform"), fields=fields,
                                    compression=scene.output.compression,
                                    extra_attrs={"model": str(scene.physics.model), "precision": sim.precision,
                                                 "device": device},
                                    mode="a" if restart is not None else "w", background=True)
            if restart is None:
                writer.write_static("elevation", terrain.z)

        def write_snapshot(s: Simulation):
            with _writing(snapshot_path, f"writing the snapshot at t = {s.time:.6g} s to"):
                arrays = s.fields(fields)
                _require_space(snapshot_path, sum(a.nbytes for a in arrays.values()))
                writer.write(s.time, s.step, arrays)

        sim.add_callback(write_snapshot, output_schedule(scene), name="snapshots")

    def snapshot_count() -> int:
        return writer.count if writer is not None else 0

    bar = ProgressBar(scene.run.end_time, enabled=str(progress or scene.run.progress))
    sim.add_callback(lambda s: bar.update(s.time, s.step), EveryNSteps(1), name="progress")
    last_good = LastGoodState(snapshot_count)
    sim.add_callback(last_good, EveryNSteps(scene.run.nan_check_interval), name="last_good_state")
    checkpointer = Checkpointer(checkpoint_dir(out), scene.to_toml(), keep=scene.run.keep_checkpoints,
                                snapshot_count=snapshot_count, end_time=scene.run.end_time, device=device)

    def write_checkpoint_(s: Simulation):
        with _writing(checkpointer.directory, "writing the checkpoint"):
            checkpointer(s)

    sim.add_callback(write_checkpoint_, CheckpointSchedule(scene.run.checkpoint_interval,
                                                           scene.run.checkpoint_wall_interval), name="checkpoint")
    resumed_from = None
    if restart is not None:
        sim.restore_state(restart.state)
        checkpointer.last_step, checkpointer.last_path = restart.step, restart.path
        resumed_from = {"checkpoint": str(restart.path), "step": restart.step, "time": restart.time}
        log(f"warpflow: resuming from {restart.path} (t = {restart.time:.6g} s, step {restart.step}, "
            f"{restart.snapshot_count} snapshots)", file=sys.stderr)

    guard = stop_on_signals(sim) if handle_signals else nullcontext([])
    try:
        with guard as received:
            stats = sim.run() if stepped is None else _restore_stepped(sim, stepped)
    except SimulationError as exc:
        raise SimulationError(f"{exc}. {_save_last_good(sim, last_good, checkpointer)}") from None
    finally:
        bar.close()
        if writer is not None:  # the snapshots still being written in the background
            with _writing(snapshot_path, "writing the snapshots to"):
                writer.close()

    final_depth = sim.field("depth")
    maxima = sim.solver.maxima()
    if received and stats.stop_reason.startswith("interrupted"):
        signum = received[0]
        try:  # a checkpoint is always a good state
            sim.check_finite()
        except SimulationError as exc:
            raise SimulationError(f"{exc}. {_save_last_good(sim, last_good, checkpointer)}") from None
        with _writing(checkpointer.directory, "writing the checkpoint of the interrupted run"):
            path = checkpointer.write(sim, reason=stats.stop_reason)
        maps = write_maps(out, scene, sim, final_depth, maxima, log=log)
        raise RunInterrupted(
            f"{stats.stop_reason} at t = {sim.time:.6g} s (step {sim.step} of the run, end time "
            f"{scene.run.end_time:g} s): checkpoint written to '{path}'"
            + (f", maps so far ({', '.join(maps)}) in '{out}'" if maps else "")
            + "; the run is unfinished (no summary.json)",
            signum=signum, checkpoint=path, time=sim.time, step=sim.step)

    maps_written = write_maps(out, scene, sim, final_depth, maxima, log=log)
    wall_time = sim.wall_time
    summary = RunSummary(
        released_volume=sim.released_volume,
        final_volume=sim.volume(),
        relative_mass_change=(sim.volume() - sim.released_volume) / sim.released_volume
        if sim.released_volume > 0 else 0.0,
        simulated_time=sim.time,
        steps=sim.step,
        wall_time=wall_time,
        cell_updates_per_second=stats.cells * sim.step / wall_time if wall_time > 0 else float("nan"),
        cells=stats.cells,
        device=device,
        precision=sim.precision,
        model=str(scene.physics.model),
        warpflow_version=__version__,
        extra={
            "stop_reason": stats.stop_reason,
            "max_depth": float(final_depth.max(initial=0.0)),
            "negative_depth_clips": sim.solver.negative_depth_events()[0],
            "outputs": ["scene.toml"] + ["snapshots.h5"] * bool(writer) + maps_written,
            "grid": {"nx": sim.grid.nx, "ny": sim.grid.ny, "dx": sim.grid.dx, "dy": sim.grid.dy},
            "resumed_from": resumed_from,
            "footprint": footprint_summary(maxima["max_depth"], final_depth, sim.terrain,
                                           scene.output.arrival_threshold, release_depth),
            **(stepped.summary_extra if stepped is not None else {}),
        },
    )
    with _writing(out / "summary.json", "writing"):
        summary.write(out / "summary.json")
    remove_checkpoints(checkpoint_dir(out))  # the run is complete: nothing left to resume
    return summary.to_dict()


def _restore_stepped(sim: Simulation, stepped):
    """A run stepped as a batch member: its final state, step count and wall time, as `sim.run`
    would have left them (`warpflow.batched.step_members`)."""
    from .simulation import RunStats

    sim.restore_state({"solver": stepped.state, "step": stepped.steps, "wall_time": stepped.wall_time,
                       "released_volume": sim.released_volume})
    return RunStats(stepped.steps, sim.time, stepped.wall_time, sim.grid.nx * sim.grid.ny, stepped.stop_reason)


def _save_last_good(sim: Simulation, last_good: LastGoodState, checkpointer: Checkpointer) -> str:
    """Save the newest good state (the last checkpoint, or the state at the last passed NaN
    check if newer) and say where it is."""
    state = last_good.state
    if state is not None and (checkpointer.last_step is None or state["step"] > checkpointer.last_step):
        try:
            path = checkpointer.write_state(state, sim, reason=f"last good state before non-finite values "
                                                               f"(step {sim.step})",
                                            snapshot_count=last_good.snapshots)
        except OSError as exc:
            return f"The last good state could not be saved ({describe_os_error(exc, checkpointer.directory, 'writing into')})"
        step, t = state["step"], state["time"]
    elif checkpointer.last_path is not None:
        path, step = checkpointer.last_path, checkpointer.last_step
        t = read_checkpoint(path).time
    else:
        return "No good state could be saved"
    return (f"The last good state (t = {t:.6g} s, step {step}) is saved in '{path}': continue from it with "
            "--resume after changing the numerics (e.g. a smaller numerics.cfl; a changed [terrain], such as more "
            "terrain.smoothing_passes, needs a fresh run), or inspect it with warpflow.checkpoint.read_checkpoint")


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
            with _writing(out / f"{name}.tif", "writing the map"):
                write_map(out / f"{name}.tif", np.asarray(array, dtype=np.float64), sim.terrain,
                          description=description, units=units, tags={"depth_direction": "normal"})
            written.append(f"{name}.tif")
    with _writing(out / "solid_fraction.tif", "writing the map"):  # two-phase runs only
        written += write_solid_fraction_map(out, sim)
    if "deposit_png" in wanted:
        try:
            from .render import render_deposit, rendering_available

            ok, reason = rendering_available()
            if ok:
                with _writing(out / "deposit.png", "rendering"):
                    render_deposit(out / "deposit.png", sim.terrain, final_depth,
                                   title=f"deposit at t = {sim.time:.3g} s")
                written.append("deposit.png")
            else:
                log(f"warpflow: deposit.png skipped: {reason}", file=sys.stderr)
        except ImportError as exc:
            log(f"warpflow: deposit.png skipped, pyvista unavailable ({exc})", file=sys.stderr)
    return written
