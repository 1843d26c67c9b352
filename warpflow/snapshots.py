"""Self-describing HDF5 snapshots of a run.

Layout of a snapshot file::

    /                       attrs: format="warpflow-snapshots", format_version=1,
                                   warpflow_version, created (ISO 8601 UTC), scene (TOML text),
                                   nx, ny, dx, dy, x0, y0, orientation, crs, transform,
                                   fields (declared field names, may be empty), + extra_attrs
    /grid/x   (nx,)         cell-centre X: x0 + i dx
    /grid/y   (ny,)         cell-centre Y: y0 + j dy
    /terrain/<name>         static fields, e.g. /terrain/elevation (write_static)
    /snapshots/000000/      one dataset per field, shape (..., ny, nx); attrs time, step, ...
    /snapshots/000001/ ...
    /index/time, /index/step   1-D, one entry per complete snapshot

Arrays are indexed ``[j, i]`` (row, column), south-up: row j increases with Y. ``x0, y0`` is
the centre of cell ``[0, 0]`` (as in ``warpflow.dem.Grid``). ``transform`` is the GDAL geotransform of a
north-up raster export of the same grid, ``[xmin, dx, 0, ymax, 0, -dy]``, unless given.

``/index`` is the authority on which snapshots are complete: it is extended only after a
snapshot's datasets and attributes are written, then the file is flushed. A process that dies
mid-write loses at most the snapshot in progress; reopening with ``mode="a"`` discards its
leftovers and continues the numbering.

``background=True`` writes each snapshot in a worker thread while the run goes on: `write`
copies the arrays and returns, the worker compresses them chunk by chunk with ``zlib`` (which
releases the GIL, so the stepping thread keeps launching kernels; HDF5's own deflate filter
holds it) and stores the compressed chunks directly. The file is the same either way: chunked
datasets with the standard shuffle and deflate filters, readable by any HDF5 tool. `count`,
`flush` and `close` wait for the pending snapshots, and an error of the worker is raised by the
next call.

Restarting a run from its last snapshot::

    from warpflow.snapshots import read_snapshots, SnapshotWriter

    run = read_snapshots("run.h5")
    last = run[-1]                       # Snapshot: time, step, fields, attrs
    scene = warpflow.parse_scene(run.scene_text)   # the scene that produced the run
    # Build the simulation from `scene` and the same terrain, then overwrite its state with
    # last.fields (the snapshot must hold every state field the solver needs, not only the
    # plotted ones), its time with last.time and its step count with last.step.
    # Call schedule.reset(last.time) on time-based schedules so that outputs already
    # written are not written again, and append to the same file:
    writer = SnapshotWriter("run.h5", grid, mode="a")   # numbering continues
"""

from __future__ import annotations

import json
import math
import os
import zlib
from concurrent.futures import ThreadPoolExecutor
from collections import namedtuple
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any, Iterator, Mapping

import h5py
import numpy as np

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "ORIENTATION",
    "GridInfo",
    "Snapshot",
    "SnapshotFile",
    "SnapshotWriter",
    "read_snapshots",
    "read_snapshot",
]

FORMAT = "warpflow-snapshots"
FORMAT_VERSION = 1
ORIENTATION = "south-up: row j increases with Y"
_INDEX_DIGITS = 6
_CHUNK = 256

GridInfo = namedtuple("GridInfo", ["nx", "ny", "dx", "dy", "x0", "y0"])

_RESERVED_ATTRS = frozenset(
    {"format", "format_version", "warpflow_version", "created", "scene", "orientation",
     "crs", "transform", "fields", *GridInfo._fields}
)


def _grid_info(grid: Any) -> GridInfo:
    try:
        info = GridInfo(
            int(grid.nx), int(grid.ny), float(grid.dx), float(grid.dy),
            float(grid.x0), float(grid.y0),
        )
    except AttributeError as exc:
        raise TypeError(
            f"grid must have attributes nx, ny, dx, dy, x0, y0 (e.g. warpflow.dem.Grid): {exc}"
        ) from None
    if info.nx < 1 or info.ny < 1:
        raise ValueError(f"grid: nx and ny must be >= 1, got nx={info.nx}, ny={info.ny}")
    if not (info.dx > 0 and info.dy > 0 and math.isfinite(info.dx) and math.isfinite(info.dy)):
        raise ValueError(f"grid: dx and dy must be finite and > 0, got dx={info.dx}, dy={info.dy}")
    return info


def _crs_text(crs: Any) -> str:
    if crs is None:
        return ""
    if isinstance(crs, str):
        return crs
    if hasattr(crs, "to_wkt"):  # rasterio / pyproj CRS
        return crs.to_wkt()
    return str(crs)


def _transform_values(transform: Any, grid: GridInfo) -> np.ndarray:
    if transform is None:
        xmin = grid.x0 - 0.5 * grid.dx
        ymax = grid.y0 + (grid.ny - 0.5) * grid.dy
        return np.array([xmin, grid.dx, 0.0, ymax, 0.0, -grid.dy], dtype=np.float64)
    if hasattr(transform, "to_gdal"):  # affine.Affine
        transform = transform.to_gdal()
    values = np.asarray(transform, dtype=np.float64).ravel()
    if values.shape != (6,):
        raise ValueError(
            f"transform must be 6 GDAL geotransform numbers [xmin, dx, rx, ymax, ry, -dy], "
            f"got {values.size} values"
        )
    return values


def _attr_value(value: Any) -> Any:
    # HDF5 attributes hold numbers, strings and arrays; mappings are stored as JSON text.
    if isinstance(value, Mapping):
        return json.dumps(value)
    return value


def _plain(value: Any) -> Any:
    """HDF5 attribute value -> plain Python (str, int, float, bool) or np.ndarray."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray) and value.dtype.kind in "OS":
        return [v.decode("utf-8") if isinstance(v, bytes) else v for v in value.tolist()]
    return value


def _as_numpy(array: Any) -> np.ndarray:
    if not isinstance(array, np.ndarray) and hasattr(array, "numpy"):  # warp / torch arrays
        array = array.numpy()
    return np.asarray(array)


def _not_snapshot_file(path: Any, why: str) -> ValueError:
    return ValueError(
        f"{os.fspath(path)!s} is not a warpflow snapshot file ({why}); expected an HDF5 file "
        f"with root attribute format={FORMAT!r} and format_version <= {FORMAT_VERSION}"
    )


def _check_format(f: h5py.File, path: Any) -> None:
    fmt = _plain(f.attrs.get("format", None))
    if fmt != FORMAT:
        raise _not_snapshot_file(path, f"root attribute format is {fmt!r}")
    version = _plain(f.attrs.get("format_version", None))
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise _not_snapshot_file(path, f"format_version is {version!r}, written by a newer warpflow?")
    if "index/time" not in f or "index/step" not in f:
        raise _not_snapshot_file(path, "the /index group is missing")


def _open_for_reading(path: Any) -> h5py.File:
    if not os.path.exists(path):
        raise FileNotFoundError(f"snapshot file not found: {os.fspath(path)}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise _not_snapshot_file(path, f"not readable as HDF5: {exc}") from None
    try:
        _check_format(f, path)
    except Exception:
        f.close()
        raise
    return f


def _complete_count(f: h5py.File) -> int:
    # A crash between extending /index/time and /index/step leaves them unequal.
    return min(f["index/time"].shape[0], f["index/step"].shape[0])


def _group_name(index: int) -> str:
    return f"snapshots/{index:0{_INDEX_DIGITS}d}"


class SnapshotWriter:
    """Writes snapshots of a run to one HDF5 file; see the module docstring for the layout.

    ``fields``: names of the fields to store; ``write`` then stores exactly those (others in
    the dict it is given are ignored, a missing one is an error). Empty: store every field
    given. ``mode="w"`` creates (truncates) the file; ``mode="a"`` appends to an existing
    snapshot file of the same grid, keeping its root attributes and continuing its numbering
    (the other keyword arguments, except ``compression``, are then ignored).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        grid: Any,
        *,
        scene_text: str = "",
        crs: Any = None,
        transform: Any = None,
        fields: tuple[str, ...] | list[str] = (),
        compression: int = 4,
        extra_attrs: Mapping[str, Any] | None = None,
        mode: str = "w",
        background: bool = False,
    ) -> None:
        if mode not in ("w", "a"):
            raise ValueError(f"SnapshotWriter: mode must be 'w' or 'a', got {mode!r}")
        if isinstance(compression, bool) or not isinstance(compression, int) or not (
            0 <= compression <= 9
        ):
            raise ValueError(
                f"SnapshotWriter: compression must be a gzip level 0..9, got {compression!r}"
            )
        self.path = os.fspath(path)
        self.grid = _grid_info(grid)
        self.compression = compression
        self.fields: tuple[str, ...] = tuple(fields)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="warpflow-snapshots") if background else None
        self._pending: list = []
        self._queued = 0
        if mode == "a" and os.path.exists(self.path):
            self._file = self._open_append()
        else:
            self._file = self._create(scene_text, crs, transform, extra_attrs)
        self._count = _complete_count(self._file)
        self._queued = self._count
        self._file.flush()

    # ------------------------------------------------------------------ setup
    def _create(self, scene_text, crs, transform, extra_attrs) -> h5py.File:
        from . import __version__

        grid = self.grid
        transform_values = _transform_values(transform, grid)
        extra = dict(extra_attrs or {})
        clash = sorted(_RESERVED_ATTRS.intersection(extra))
        if clash:
            raise ValueError(f"SnapshotWriter: extra_attrs may not redefine reserved attributes {clash}")
        f = h5py.File(self.path, "w")
        try:
            a = f.attrs
            a["format"] = FORMAT
            a["format_version"] = FORMAT_VERSION
            a["warpflow_version"] = __version__
            a["created"] = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
            a["scene"] = str(scene_text)
            for name, value in grid._asdict().items():
                a[name] = value
            a["orientation"] = ORIENTATION
            a["crs"] = _crs_text(crs)
            a["transform"] = transform_values
            a["fields"] = np.array(self.fields, dtype=h5py.string_dtype())
            for key, value in extra.items():
                a[key] = _attr_value(value)
            f["grid/x"] = grid.x0 + np.arange(grid.nx) * grid.dx
            f["grid/y"] = grid.y0 + np.arange(grid.ny) * grid.dy
            f["grid/x"].attrs["units"] = "m"
            f["grid/y"].attrs["units"] = "m"
            f.create_dataset("index/time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(1024,))
            f.create_dataset("index/step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(1024,))
            f.require_group("snapshots")
        except Exception:
            f.close()
            raise
        return f

    def _open_append(self) -> h5py.File:
        try:
            f = h5py.File(self.path, "a")
        except OSError as exc:
            raise _not_snapshot_file(self.path, f"not writable as HDF5: {exc}") from None
        try:
            _check_format(f, self.path)
            stored = GridInfo(*(_plain(f.attrs[k]) for k in GridInfo._fields))
            if not all(np.isclose(a, b, rtol=1e-12, atol=0) for a, b in zip(stored, self.grid)):
                raise ValueError(
                    f"SnapshotWriter: cannot append to {self.path}: its grid {tuple(stored)} "
                    f"differs from {tuple(self.grid)}"
                )
            if not self.fields:
                self.fields = tuple(_plain(f.attrs.get("fields", [])) or ())
            # Truncate a half-finished index entry and drop groups of unfinished snapshots.
            n = _complete_count(f)
            f["index/time"].resize((n,))
            f["index/step"].resize((n,))
            for name in list(f.require_group("snapshots")):
                if int(name) >= n:
                    del f["snapshots"][name]
        except Exception:
            f.close()
            raise
        return f

    def _dataset_options(self, shape: tuple[int, ...]) -> dict:
        if 0 in shape or len(shape) == 0:
            return {}
        chunks = tuple(1 for _ in shape[:-2]) + tuple(min(n, _CHUNK) for n in shape[-2:])
        options: dict = {"chunks": chunks, "shuffle": True}
        if self.compression > 0:
            options.update(compression="gzip", compression_opts=self.compression)
        return options

    def _check_shape(self, name: str, array: np.ndarray) -> None:
        expected = (self.grid.ny, self.grid.nx)
        if array.ndim < 2 or array.shape[-2:] != expected:
            raise ValueError(
                f"field {name!r} has shape {array.shape}; expected (..., ny, nx) = (..., "
                f"{expected[0]}, {expected[1]}), indexed [j, i] south-up"
            )

    # ------------------------------------------------------------------ writing
    @property
    def count(self) -> int:
        """Number of complete snapshots in the file (after the pending ones are written)."""
        self.wait()
        return self._count

    def wait(self) -> None:
        """Block until every queued snapshot is in the file; re-raise the first error of the
        background worker (the snapshots queued after it are not written)."""
        pending, self._pending = self._pending, []
        error = None
        for future in pending:
            exc = future.exception()
            if exc is not None and error is None:
                error = exc
        if error is not None:
            self._queued = self._count
            raise error

    @property
    def closed(self) -> bool:
        return self._file is None

    def _require_open(self) -> h5py.File:
        if self._file is None:
            raise ValueError(f"SnapshotWriter for {self.path} is closed")
        return self._file

    def write_static(self, name: str, array: Any) -> None:
        """Store a time-independent field as ``/terrain/<name>`` (replacing an older one)."""
        f = self._require_open()
        data = _as_numpy(array)
        self._check_shape(name, data)
        group = f.require_group("terrain")
        if name in group:
            del group[name]
        group.create_dataset(name, data=data, **self._dataset_options(data.shape))
        f.flush()

    def write(
        self,
        time: float,
        step: int,
        fields: Mapping[str, Any],
        attrs: Mapping[str, Any] | None = None,
    ) -> int:
        """Store one snapshot; returns its index. The file is flushed before returning."""
        f = self._require_open()
        time = float(time)
        if not math.isfinite(time):
            raise ValueError(f"SnapshotWriter.write: time must be finite, got {time!r}")
        if isinstance(step, bool) or int(step) != step or step < 0:
            raise ValueError(f"SnapshotWriter.write: step must be an integer >= 0, got {step!r}")
        step = int(step)
        if self.fields:
            missing = [n for n in self.fields if n not in fields]
            if missing:
                raise ValueError(
                    f"SnapshotWriter.write: fields {missing} declared at construction are "
                    f"missing; got {sorted(fields)}"
                )
            names = self.fields
        else:
            names = tuple(fields)
        arrays = {n: _as_numpy(fields[n]) for n in names}
        for n, a in arrays.items():
            self._check_shape(n, a)
        user_attrs = dict(attrs or {})
        for key in ("time", "step"):
            if key in user_attrs:
                raise ValueError(f"SnapshotWriter.write: attrs may not redefine {key!r}")

        index = self._queued
        self._queued += 1
        if self._pool is None:
            self._store(f, index, time, step, arrays, user_attrs)
        else:
            if any(fut.done() and fut.exception() is not None for fut in self._pending):
                self.wait()  # raises the worker's error
            # own copies: the caller's arrays may be reused by the run before the worker is done
            arrays = {n: np.array(a, copy=True) for n, a in arrays.items()}
            self._pending = [fut for fut in self._pending if not fut.done()]
            self._pending.append(self._pool.submit(self._store, f, index, time, step, arrays, user_attrs))
        return index

    def _write_chunks(self, dset, a: np.ndarray, chunks: tuple[int, ...]) -> None:
        """Store ``a`` in ``dset`` chunk by chunk, each chunk shuffled and deflated here, as
        HDF5's shuffle and deflate filters would (edge chunks padded with the fill value 0)."""
        level = self.compression
        size = a.dtype.itemsize
        grid = [range(0, n, c) for n, c in zip(a.shape, chunks)]
        for start in np.ndindex(*[len(g) for g in grid]):
            offset = tuple(g[k] for g, k in zip(grid, start))
            block = a[tuple(slice(o, o + c) for o, c in zip(offset, chunks))]
            if block.shape != chunks:
                padded = np.zeros(chunks, dtype=a.dtype)
                padded[tuple(slice(0, n) for n in block.shape)] = block
                block = padded
            raw = np.ascontiguousarray(block).view(np.uint8)
            if size > 1:
                raw = raw.reshape(-1, size).T
            data = raw.tobytes()
            if level > 0:
                data = zlib.compress(data, level)
            dset.id.write_direct_chunk(offset, data)

    def _store(self, f: h5py.File, index: int, time: float, step: int, arrays: dict, user_attrs: dict) -> None:
        """Write snapshot ``index`` and extend the index (in the worker thread if background)."""
        group_name = _group_name(index)
        if group_name in f:  # leftovers of a snapshot that never reached the index
            del f[group_name]
        group = f.create_group(group_name)
        for n, a in arrays.items():
            options = self._dataset_options(a.shape)
            if options:
                dset = group.create_dataset(n, shape=a.shape, dtype=a.dtype, **options)
                self._write_chunks(dset, a, options["chunks"])
            else:
                group.create_dataset(n, data=a)
        group.attrs["time"] = time
        group.attrs["step"] = step
        for key, value in user_attrs.items():
            group.attrs[key] = _attr_value(value)
        # The index is extended last: it marks the snapshot complete.
        for name, value in (("index/time", time), ("index/step", step)):
            dset = f[name]
            dset.resize((index + 1,))
            dset[index] = value
        self._count = index + 1
        f.flush()

    def flush(self) -> None:
        self.wait()
        self._require_open().flush()

    def close(self) -> None:
        """Write the pending snapshots and close the file (a worker's error is raised after the
        file is closed)."""
        if self._file is None:
            return
        try:
            self.wait()
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True)
                self._pool = None
            self._file.close()
            self._file = None

    def __enter__(self) -> "SnapshotWriter":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


# ---------------------------------------------------------------------- reading
@dataclass
class Snapshot:
    """One stored state: ``fields[name]`` has shape (..., ny, nx), indexed [j, i] south-up."""

    index: int
    time: float
    step: int
    fields: dict[str, np.ndarray]
    attrs: dict[str, Any]


@dataclass
class SnapshotFile:
    """Contents of a snapshot file: metadata in memory, snapshots read on access."""

    path: str
    times: np.ndarray
    steps: np.ndarray
    field_names: tuple[str, ...]
    attrs: dict[str, Any]
    scene_text: str
    grid: GridInfo
    static_names: tuple[str, ...] = field(default=())

    @property
    def crs(self) -> str:
        return self.attrs["crs"]

    @property
    def transform(self) -> tuple[float, ...]:
        return tuple(float(v) for v in self.attrs["transform"])

    def __len__(self) -> int:
        return len(self.times)

    def __getitem__(self, index: int) -> Snapshot:
        n = len(self)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
            raise TypeError(f"snapshot index must be an integer, got {index!r}")
        if not -n <= index < n:
            raise IndexError(f"snapshot index {index} out of range for {n} snapshots in {self.path}")
        index = int(index) % n
        with _open_for_reading(self.path) as f:
            group = f[_group_name(index)]
            fields = {name: group[name][()] for name in group}
            attrs = {k: _plain(v) for k, v in group.attrs.items()}
        return Snapshot(index, float(self.times[index]), int(self.steps[index]), fields, attrs)

    def __iter__(self) -> Iterator[Snapshot]:
        for i in range(len(self)):
            yield self[i]

    def static(self, name: str) -> np.ndarray:
        """A static field written with ``write_static``, e.g. ``static("elevation")``."""
        with _open_for_reading(self.path) as f:
            if f"terrain/{name}" not in f:
                raise KeyError(f"no static field {name!r} in {self.path}; have {list(self.static_names)}")
            return f["terrain"][name][()]

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) cell-centre coordinates, shapes (nx,) and (ny,)."""
        with _open_for_reading(self.path) as f:
            return f["grid/x"][()], f["grid/y"][()]


def read_snapshots(path: str | os.PathLike) -> SnapshotFile:
    """Open a snapshot file's metadata; index the result to read snapshots."""
    path = os.fspath(path)
    with _open_for_reading(path) as f:
        n = _complete_count(f)
        times = f["index/time"][:n]
        steps = f["index/step"][:n]
        attrs = {k: _plain(v) for k, v in f.attrs.items()}
        declared = tuple(attrs.get("fields") or ())
        if declared:
            field_names = declared
        elif n > 0:
            field_names = tuple(f[_group_name(0)])
        else:
            field_names = ()
        static_names = tuple(f["terrain"]) if "terrain" in f else ()
    grid = GridInfo(*(attrs[k] for k in GridInfo._fields))
    return SnapshotFile(
        path=path,
        times=times,
        steps=steps,
        field_names=field_names,
        attrs=attrs,
        scene_text=attrs.get("scene", ""),
        grid=grid,
        static_names=static_names,
    )


def read_snapshot(path: str | os.PathLike, index: int = -1) -> Snapshot:
    """One snapshot (the last by default)."""
    return read_snapshots(path)[index]
