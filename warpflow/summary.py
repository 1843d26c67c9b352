"""Run summary written as JSON, atomically (a reader never sees a half-written file)."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Callable

import numpy as np

__all__ = ["to_jsonable", "write_json_atomic", "RunSummary"]


def to_jsonable(value: Any) -> Any:
    """Plain JSON types from numpy scalars/arrays, enums, paths, tuples and dataclasses.

    NaN and infinities become None (JSON null): strict JSON has no spelling for them.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, enum.Enum):
        return to_jsonable(value.value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, (complex, np.complexfloating)):
        raise TypeError(f"cannot write complex value {value!r} as JSON")
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if hasattr(value, "to_dict"):
            return to_jsonable(value.to_dict())
        return to_jsonable(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(to_jsonable(k)): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in value]
    raise TypeError(f"cannot write {type(value).__name__} value {value!r} as JSON")


def _fsync_directory(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # not possible on every platform
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path: str | os.PathLike, write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(file)`` on a temporary file next to ``path``, fsync it and rename it to
    ``path``: readers see the old file or the complete new one, never a part."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)  # mkstemp makes the file 0600; give it what a plain open() would
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _fsync_directory(path.parent)
    return path


def write_json_atomic(path: str | os.PathLike, data: Any, *, indent: int = 2) -> None:
    """Write ``data`` as JSON to ``path``: temporary file in the same directory, fsync, rename."""
    text = json.dumps(to_jsonable(data), indent=indent, allow_nan=False) + "\n"
    write_atomic(path, lambda f: f.write(text.encode("utf-8")))


def _default_version() -> str:
    from . import __version__

    return __version__


@dataclass
class RunSummary:
    """What a run did and how fast. Units in ``UNITS``; ``extra`` holds anything else."""

    released_volume: float  # m^3, volume of material released at t = 0
    final_volume: float  # m^3, volume in the domain at the end
    relative_mass_change: float  # (final - released) / released, dimensionless
    simulated_time: float  # s
    steps: int
    wall_time: float  # s
    cell_updates_per_second: float  # cells * steps / wall_time
    cells: int
    device: str
    precision: str
    model: str
    warpflow_version: str = field(default_factory=_default_version)
    extra: dict = field(default_factory=dict)

    UNITS = {
        "released_volume": "m^3",
        "final_volume": "m^3",
        "relative_mass_change": "1",
        "simulated_time": "s",
        "wall_time": "s",
        "cell_updates_per_second": "1/s",
    }

    @classmethod
    def from_run(
        cls,
        *,
        released_volume: float,
        final_volume: float,
        simulated_time: float,
        steps: int,
        wall_time: float,
        cells: int,
        device: str,
        precision: str,
        model: str,
        extra: dict | None = None,
    ) -> "RunSummary":
        """Build a summary, deriving relative_mass_change and cell_updates_per_second."""
        released = float(released_volume)
        final = float(final_volume)
        change = (final - released) / released if released != 0.0 else math.nan
        rate = cells * steps / wall_time if wall_time > 0 else math.nan
        return cls(
            released_volume=released,
            final_volume=final,
            relative_mass_change=change,
            simulated_time=float(simulated_time),
            steps=int(steps),
            wall_time=float(wall_time),
            cell_updates_per_second=float(rate),
            cells=int(cells),
            device=str(device),
            precision=str(precision),
            model=str(model),
            extra=dict(extra or {}),
        )

    def to_dict(self) -> dict:
        """Plain-JSON dict (NaN -> None) with a ``units`` entry."""
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        data["units"] = dict(self.UNITS)
        return to_jsonable(data)

    def write(self, path: str | os.PathLike) -> None:
        write_json_atomic(path, self.to_dict())
