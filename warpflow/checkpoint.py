"""Restart checkpoints of a run: atomic files in ``OUTDIR/checkpoints/``.

A checkpoint is one ``.npz`` file, ``ckpt_<step>.npz`` (the step count, at least six digits),
read back with `read_checkpoint`:

* ``solver/<name>``  the solver's ``checkpoint()`` arrays (raw, padded, solver precision): all
  the next step depends on, so restoring them continues a run bitwise on the same device and
  precision; the hazard maxima are among them;
* ``meta``           JSON text: ``format`` = "warpflow-checkpoint", ``format_version``,
  ``warpflow_version``, ``created``, ``step``, ``time``, ``wall_time``, ``snapshot_count``
  (complete snapshots in snapshots.h5 at that step), ``released_volume``, ``device``,
  ``precision``, ``model``, ``solver`` (class name), ``reason`` (why it was written);
* ``scene``          the scene's TOML text.

Writes are atomic (`write_atomic`): a temporary file in the same directory, flushed and
fsynced, then ``os.replace``d over the final name and the directory fsynced. A process killed
at any instant leaves the earlier checkpoints whole; the newest readable one is what
``--resume`` uses. The ``keep`` newest are kept.

Checkpointing never changes a run: `CheckpointSchedule` does not shorten dt (unlike output
times) and a checkpoint only reads the state, so a run with checkpoints, one without, and one
resumed from any checkpoint give the same arrays.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import threading
import time as _time
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from .schedule import Schedule, time_tolerance
from .summary import write_atomic

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "CHECKPOINT_DIR",
    "CheckpointError",
    "Checkpoint",
    "CheckpointSchedule",
    "Checkpointer",
    "LastGoodState",
    "SignalAbort",
    "checkpoint_dir",
    "checkpoint_path",
    "list_checkpoints",
    "read_checkpoint",
    "latest_checkpoint",
    "prune_checkpoints",
    "remove_checkpoints",
    "write_atomic",
    "write_checkpoint",
    "stop_on_signals",
]

FORMAT = "warpflow-checkpoint"
FORMAT_VERSION = 1
CHECKPOINT_DIR = "checkpoints"
_NAME = re.compile(r"^ckpt_(\d+)\.npz$")
_SOLVER_PREFIX = "solver/"


class CheckpointError(ValueError):
    """A checkpoint that cannot be read or does not fit the run resuming from it."""


# ---------------------------------------------------------------------- files


def checkpoint_dir(outdir: str | os.PathLike) -> Path:
    return Path(outdir) / CHECKPOINT_DIR


def checkpoint_path(directory: str | os.PathLike, step: int) -> Path:
    return Path(directory) / f"ckpt_{int(step):06d}.npz"


def write_checkpoint(path: str | os.PathLike, solver_state: dict[str, np.ndarray], meta: dict[str, Any],
                     scene_text: str) -> Path:
    """Write one checkpoint file atomically (module docstring for the contents)."""
    from . import __version__

    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "warpflow_version": __version__,
            "created": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"), **meta}
    arrays = {_SOLVER_PREFIX + k: np.asarray(v) for k, v in solver_state.items()}
    arrays["meta"] = np.array(json.dumps(meta))
    arrays["scene"] = np.array(scene_text)
    return write_atomic(path, lambda f: np.savez(f, **arrays))


@dataclass
class Checkpoint:
    """A checkpoint read back: ``state`` is what `Simulation.restore_state` takes."""

    path: Path
    meta: dict[str, Any]
    scene_text: str
    solver: dict[str, np.ndarray] = field(repr=False)

    @property
    def step(self) -> int:
        return int(self.meta["step"])

    @property
    def time(self) -> float:
        return float(self.meta["time"])

    @property
    def snapshot_count(self) -> int:
        return int(self.meta.get("snapshot_count", 0))

    @property
    def state(self) -> dict[str, Any]:
        return {"solver": self.solver, "step": self.step, "time": self.time,
                "wall_time": float(self.meta.get("wall_time", 0.0)),
                "released_volume": float(self.meta["released_volume"])}


def read_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Read a checkpoint file; CheckpointError names the file and what is wrong."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            names = list(z.files)
            if "meta" not in names or "scene" not in names:
                raise CheckpointError(f"checkpoint '{path}' is not a warpflow checkpoint (no meta/scene entries); "
                                      f"allowed: files written by warpflow ({FORMAT} version <= {FORMAT_VERSION})")
            meta = json.loads(str(z["meta"][()]))
            scene_text = str(z["scene"][()])
            solver = {n[len(_SOLVER_PREFIX):]: z[n] for n in names if n.startswith(_SOLVER_PREFIX)}
    except CheckpointError:
        raise
    except Exception as exc:  # OSError, zipfile.BadZipFile, ValueError, JSONDecodeError, ...
        raise CheckpointError(f"checkpoint '{path}' cannot be read ({type(exc).__name__}: {exc}); "
                              "allowed: a complete checkpoint file (an older one is used if there is one)") from None
    if meta.get("format") != FORMAT or not isinstance(meta.get("format_version"), int) \
            or meta["format_version"] > FORMAT_VERSION:
        raise CheckpointError(f"checkpoint '{path}' has format {meta.get('format')!r} version "
                              f"{meta.get('format_version')!r}; allowed: {FORMAT!r} version <= {FORMAT_VERSION}")
    for key in ("step", "time", "released_volume"):
        if key not in meta:
            raise CheckpointError(f"checkpoint '{path}' lacks meta[{key!r}]")
    return Checkpoint(path, meta, scene_text, solver)


def list_checkpoints(directory: str | os.PathLike) -> list[Path]:
    """Checkpoint files in ``directory``, oldest (smallest step) first; temporary files are not listed."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = []
    for p in directory.iterdir():
        m = _NAME.match(p.name)
        if m and p.is_file():
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


def latest_checkpoint(directory: str | os.PathLike, warn: Callable[[str], Any] | None = None) -> Checkpoint | None:
    """The newest readable checkpoint (an unreadable one is reported through ``warn`` and skipped)."""
    for path in reversed(list_checkpoints(directory)):
        try:
            return read_checkpoint(path)
        except CheckpointError as exc:
            if warn is not None:
                warn(f"{exc}; trying an older one")
    return None


def prune_checkpoints(directory: str | os.PathLike, keep: int) -> list[Path]:
    """Delete all but the ``keep`` newest checkpoints; returns those deleted."""
    paths = list_checkpoints(directory)
    doomed = paths[:-keep] if keep > 0 else paths
    for p in doomed:
        p.unlink(missing_ok=True)
    return doomed


def remove_checkpoints(directory: str | os.PathLike) -> int:
    """Delete every checkpoint and leftover temporary file, and the directory if then empty;
    returns the number of checkpoints deleted."""
    directory = Path(directory)
    if not directory.is_dir():
        return 0
    n = 0
    for p in directory.iterdir():
        if _NAME.match(p.name):
            p.unlink(missing_ok=True)
            n += 1
        elif p.name.startswith(".ckpt_") and p.name.endswith(".tmp"):
            p.unlink(missing_ok=True)
    try:
        directory.rmdir()
    except OSError:  # something else lives there
        pass
    return n


# ---------------------------------------------------------------------- when and what


class CheckpointSchedule(Schedule):
    """Due at the first step at or after each multiple of ``interval`` simulated seconds (0 =
    never), and once ``wall_interval`` wall-clock seconds have passed since the last checkpoint
    (0 = never). Its ``next_time`` is infinite: checkpoints never shorten dt."""

    def __init__(self, interval: float = 0.0, wall_interval: float = 0.0,
                 clock: Callable[[], float] = _time.monotonic) -> None:
        super().__init__()
        for name, value in (("interval", interval), ("wall_interval", wall_interval)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"CheckpointSchedule: {name} must be a finite number >= 0 (seconds), got {value!r}")
        self.interval = float(interval)
        self.wall_interval = float(wall_interval)
        self.clock = clock
        self._next_k = 1
        self._wall_last = clock()

    def _reached_k(self, t: float) -> int:
        """Largest k whose time k * interval is reached at t (tolerance of `time_tolerance`)."""
        k = max(0, math.floor(t / self.interval))
        while t >= (k + 1) * self.interval - time_tolerance((k + 1) * self.interval):
            k += 1
        while k > 0 and t < k * self.interval - time_tolerance(k * self.interval):
            k -= 1
        return k

    def _is_due(self, step: int, t: float) -> bool:
        due = False
        if self.interval:
            k = self._reached_k(t)
            if k >= self._next_k:
                self._next_k = k + 1
                due = True
        if self.wall_interval and self.clock() - self._wall_last >= self.wall_interval:
            due = True
        if due:
            self._wall_last = self.clock()
        return due

    def reset(self, t: float | None = None) -> None:
        super().reset(t)
        self._next_k = 1 if (t is None or not self.interval) else self._reached_k(float(t)) + 1
        self._wall_last = self.clock()

    def __repr__(self) -> str:
        return f"CheckpointSchedule(interval={self.interval!r}, wall_interval={self.wall_interval!r})"


class Checkpointer:
    """The checkpoint callback of a run: ``checkpointer(sim)`` writes ``sim``'s state into
    ``directory`` (after checking that it is finite: a checkpoint is always a good state) and
    keeps the ``keep`` newest. ``snapshot_count()`` tells how many snapshots are complete."""

    def __init__(self, directory: str | os.PathLike, scene_text: str, *, keep: int = 2,
                 snapshot_count: Callable[[], int] = lambda: 0, end_time: float = math.inf,
                 device: str = "cpu") -> None:
        self.directory = Path(directory)
        self.scene_text = scene_text
        self.keep = max(1, int(keep))
        self.snapshot_count = snapshot_count
        self.end_time = float(end_time)
        self.device = device
        self.last_step: int | None = None
        self.last_path: Path | None = None

    def __call__(self, sim) -> None:
        if sim.time >= self.end_time - time_tolerance(self.end_time):
            return  # the run ends with this step: its outputs follow at once
        sim.check_finite()
        self.write_state(sim.checkpoint_state(), sim, reason="periodic", snapshot_count=self.snapshot_count())

    def write(self, sim, reason: str) -> Path:
        """Checkpoint ``sim`` now (e.g. when it was stopped by a signal)."""
        if self.last_step == sim.step and self.last_path is not None and self.last_path.exists():
            return self.last_path
        return self.write_state(sim.checkpoint_state(), sim, reason=reason, snapshot_count=self.snapshot_count())

    def write_state(self, state: dict[str, Any], sim, *, reason: str, snapshot_count: int) -> Path:
        """Write a state taken earlier with ``sim.checkpoint_state()``."""
        self.directory.mkdir(parents=True, exist_ok=True)
        solver = state["solver"]
        meta = {
            "step": int(state["step"]), "time": float(state["time"]), "wall_time": float(state["wall_time"]),
            "snapshot_count": int(snapshot_count), "released_volume": float(state["released_volume"]),
            "device": str(self.device), "precision": str(sim.precision), "model": str(sim.scene.physics.model),
            "solver": type(sim.solver).__name__, "grid": {"nx": sim.grid.nx, "ny": sim.grid.ny},
            "reason": reason,
        }
        target = checkpoint_path(self.directory, state["step"])
        try:
            path = write_checkpoint(target, solver, meta, self.scene_text)
        except OSError as exc:  # name the checkpoint, not its temporary file
            raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from exc
        self.last_step, self.last_path = int(state["step"]), path
        prune_checkpoints(self.directory, self.keep)
        return path


class LastGoodState:
    """Callback run right after the NaN check on its schedule: keeps, in memory, the state that
    check found finite (and the snapshot count then), for the watchdog to save on a failure."""

    def __init__(self, snapshot_count: Callable[[], int] = lambda: 0) -> None:
        self.snapshot_count = snapshot_count
        self.state: dict[str, Any] | None = None
        self.snapshots = 0

    def __call__(self, sim) -> None:
        self.state = sim.checkpoint_state()
        self.snapshots = self.snapshot_count()


# ---------------------------------------------------------------------- signals


class SignalAbort(KeyboardInterrupt):
    """A second SIGINT/SIGTERM while a stop was pending: stop at once (``signum`` says which)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextmanager
def stop_on_signals(sim, signals=(signal.SIGINT, signal.SIGTERM)) -> Iterator[list[int]]:
    """While active, SIGINT/SIGTERM ask ``sim`` to stop after the current step, without its
    end-of-run callbacks; a second one raises `SignalAbort` at once. Yields the list of the
    signal numbers received. Outside the main thread (where Python allows no handlers) it does
    nothing."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def handler(signum, frame):
        if received:
            raise SignalAbort(signum)
        received.append(signum)
        sim.stop(f"interrupted by {signal.Signals(signum).name}", final=False)

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield received
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
