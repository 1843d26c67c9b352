"""Snapshot files (HDF5) and the JSON run summary: the two outputs of a run."""

import json
import math
import os
import shutil
from dataclasses import dataclass

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")

import warpflow
from warpflow.snapshots import SnapshotWriter, read_snapshot, read_snapshots
from warpflow.summary import RunSummary, write_json_atomic


@dataclass(frozen=True)
class FakeGrid:  # duck-typed like warpflow.dem.Grid
    nx: int = 7
    ny: int = 5
    dx: float = 2.0
    dy: float = 3.0
    x0: float = 1000.0
    y0: float = 5000.0


SCENE = '[scene]\nname = "test"\n# a comment with unicode: \u00b5\n\n[time]\nend = 1.5\n'
CRS = 'PROJCS["WGS 84 / UTM zone 32N",GEOGCS["WGS 84"]]'


def make_fields(k, grid=FakeGrid()):
    rng = np.random.default_rng(k)
    shape = (grid.ny, grid.nx)
    return {
        "h": rng.random(shape, dtype=np.float32),
        "hu": rng.standard_normal(shape).astype(np.float64),
        "state": rng.random((3,) + shape),  # stacked components keep their shape
    }


def write_three(path, **kwargs):
    written = []
    with SnapshotWriter(path, FakeGrid(), scene_text=SCENE, crs=CRS, **kwargs) as writer:
        writer.write_static("elevation", np.arange(35, dtype=np.float64).reshape(5, 7))
        for k, (t, step) in enumerate([(0.0, 0), (0.5, 41), (1.5, 97)]):
            fields = make_fields(k)
            writer.write(t, step, fields, attrs={"dt": 0.01 * (k + 1), "note": f"k={k}"})
            written.append(fields)
        assert writer.count == 3
    assert writer.closed
    return written


def test_round_trip_is_bitwise(tmp_path):
    path = tmp_path / "run.h5"
    written = write_three(path, extra_attrs={"solver": "hll", "cfl": 0.45})
    run = read_snapshots(path)
    assert len(run) == 3
    np.testing.assert_array_equal(run.times, [0.0, 0.5, 1.5])
    np.testing.assert_array_equal(run.steps, [0, 41, 97])
    assert run.field_names == ("h", "hu", "state")
    for k, snap in enumerate(run):
        assert snap.index == k
        assert snap.time == run.times[k] and snap.step == run.steps[k]
        assert snap.attrs["note"] == f"k={k}" and snap.attrs["dt"] == 0.01 * (k + 1)
        assert snap.fields.keys() == written[k].keys()
        for name, array in written[k].items():
            assert snap.fields[name].dtype == array.dtype
            assert np.array_equal(snap.fields[name], array)
    last = read_snapshot(path)
    assert last.step == 97 and np.array_equal(last.fields["hu"], written[2]["hu"])
    assert read_snapshot(path, 1).time == 0.5
    with pytest.raises(IndexError):
        run[3]


def test_root_attributes(tmp_path):
    path = tmp_path / "run.h5"
    write_three(path, extra_attrs={"solver": "hll", "cfl": 0.45})
    run = read_snapshots(path)
    a = run.attrs
    assert a["format"] == "warpflow-snapshots" and a["format_version"] == 1
    assert a["warpflow_version"] == warpflow.__version__
    assert a["created"].endswith("Z") and a["created"][4] == "-" and "T" in a["created"]
    assert run.scene_text == SCENE and a["scene"] == SCENE
    assert tuple(run.grid) == (7, 5, 2.0, 3.0, 1000.0, 5000.0)
    assert run.grid.nx == 7 and isinstance(run.grid.nx, int)
    assert a["orientation"] == "south-up: row j increases with Y"
    assert run.crs == CRS
    # north-up export of the grid (x0, y0 = centre of cell [0, 0]): xmin = x0 - dx/2,
    # ymax = y0 + (ny - 1/2) dy
    assert run.transform == (999.0, 2.0, 0.0, 5013.5, 0.0, -3.0)
    assert a["solver"] == "hll" and a["cfl"] == 0.45
    x, y = run.cell_centres()
    np.testing.assert_array_equal(x, 1000.0 + 2.0 * np.arange(7))
    np.testing.assert_array_equal(y, 5000.0 + 3.0 * np.arange(5))
    assert run.static_names == ("elevation",)
    assert np.array_equal(run.static("elevation"), np.arange(35.0).reshape(5, 7))


def test_given_transform_and_no_crs(tmp_path):
    path = tmp_path / "t.h5"
    with SnapshotWriter(path, FakeGrid(), transform=[1, 2, 0, 3, 0, -4]) as w:
        w.write(0.0, 0, {"h": np.zeros((5, 7))})
    run = read_snapshots(path)
    assert run.crs == "" and run.transform == (1.0, 2.0, 0.0, 3.0, 0.0, -4.0)
    with pytest.raises(ValueError, match="6 GDAL geotransform"):
        SnapshotWriter(tmp_path / "bad.h5", FakeGrid(), transform=[1, 2, 3])


def test_compression_and_chunking(tmp_path):
    path = tmp_path / "run.h5"
    grid = FakeGrid(nx=300, ny=20)
    with SnapshotWriter(path, grid, compression=6) as w:
        w.write(0.0, 0, {"h": np.zeros((20, 300), np.float32)})
    with h5py.File(path, "r") as f:
        dset = f["snapshots/000000/h"]
        assert dset.compression == "gzip" and dset.compression_opts == 6
        assert dset.shuffle and dset.chunks == (20, 256)
        assert dset.dtype == np.float32
        assert f["index/time"].maxshape == (None,)


@pytest.mark.parametrize("level", [0, 4])
def test_background_writer_gives_the_same_file_and_standard_filters(tmp_path, level):
    """The writer compresses the chunks itself (zlib, so that a background write releases the GIL)
    and stores them directly: the datasets must read back bitwise through HDF5's own shuffle and
    deflate filters, edge chunks included (a 300 x 517 grid is 2 x 3 chunks of 256, the last ones
    partial), in the background as in the foreground, with the filters declared as h5py's own
    would; compressed, the mostly-zero field takes less room than its raw bytes."""
    grid = FakeGrid(nx=517, ny=300)
    sizes = {}
    for background in (False, True):
        frames = [make_fields(k, grid) for k in range(3)]
        frames[1]["h"][:, 100:] = 0.0  # compressible
        path = tmp_path / f"run_{background}.h5"
        w = SnapshotWriter(path, grid, compression=level, background=background)
        for k, fields in enumerate(frames):
            assert w.write(0.5 * k, 10 * k, fields) == k
            fields["h"][:] = -1.0  # the writer must have taken its own copy
        assert w.count == 3
        w.close()
        run = read_snapshots(path)
        assert len(run) == 3
        for k in range(3):
            expected = make_fields(k, grid)
            if k == 1:
                expected["h"][:, 100:] = 0.0
            assert run[k].time == 0.5 * k and run[k].step == 10 * k
            for name, array in expected.items():
                assert run[k].fields[name].dtype == array.dtype
                np.testing.assert_array_equal(run[k].fields[name], array)
        with h5py.File(path, "r") as f:
            d = f["snapshots/000001/h"]
            assert d.chunks == (256, 256) and d.shuffle
            assert d.compression == ("gzip" if level else None)
            sizes[background] = d.id.get_storage_size()
    raw = 300 * 517 * 4  # the float32 field's bytes (uncompressed, the storage holds 6 whole chunks)
    assert sizes[True] == sizes[False]
    if level:
        assert sizes[True] < 0.5 * raw
    else:
        assert sizes[True] > raw


def test_background_writer_raises_the_workers_error(tmp_path):
    """An error in the background worker is not lost: the next call raises it, and the snapshots
    already complete stay readable."""
    w = SnapshotWriter(tmp_path / "run.h5", FakeGrid(), background=True)
    w.write(0.0, 0, make_fields(0))
    assert w.count == 1

    def fail(*args):
        raise OSError(28, "No space left on device")

    w._store = fail
    w.write(1.0, 1, make_fields(1))
    with pytest.raises(OSError, match="No space left"):
        w.close()
    assert len(read_snapshots(tmp_path / "run.h5")) == 1


def test_append_continues_numbering(tmp_path):
    path = tmp_path / "run.h5"
    write_three(path)
    created = read_snapshots(path).attrs["created"]
    with SnapshotWriter(path, FakeGrid(), mode="a") as w:
        assert w.count == 3
        assert w.write(2.0, 120, make_fields(3)) == 3
    run = read_snapshots(path)
    assert len(run) == 4 and run.steps[-1] == 120
    assert run.scene_text == SCENE and run.attrs["created"] == created  # root kept
    assert np.array_equal(run[3].fields["h"], make_fields(3)["h"])
    with h5py.File(path, "r") as f:
        assert sorted(f["snapshots"]) == ["000000", "000001", "000002", "000003"]
    with pytest.raises(ValueError, match="grid"):
        SnapshotWriter(path, FakeGrid(nx=8), mode="a")


def test_declared_fields_select_and_require(tmp_path):
    path = tmp_path / "run.h5"
    with SnapshotWriter(path, FakeGrid(), fields=("h",)) as w:
        w.write(0.0, 0, make_fields(0))  # hu, state ignored
        with pytest.raises(ValueError, match=r"fields \['h'\] declared"):
            w.write(1.0, 1, {"hu": np.zeros((5, 7))})
        with pytest.raises(ValueError, match=r"shape \(7, 5\); expected"):
            SnapshotWriter(tmp_path / "x.h5", FakeGrid()).write(0.0, 0, {"h": np.zeros((7, 5))})
    run = read_snapshots(path)
    assert len(run) == 1 and run.field_names == ("h",) and list(run[0].fields) == ["h"]


def test_not_a_snapshot_file(tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["data"] = np.zeros(3)
    with pytest.raises(ValueError, match=r"other\.h5 is not a warpflow snapshot file.*format='warpflow-snapshots'"):
        read_snapshots(other)
    with pytest.raises(ValueError, match=r"other\.h5 is not a warpflow snapshot file"):
        SnapshotWriter(other, FakeGrid(), mode="a")
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    with pytest.raises(ValueError, match=r"notes\.h5 is not a warpflow snapshot file"):
        read_snapshot(text)
    with pytest.raises(FileNotFoundError):
        read_snapshots(tmp_path / "missing.h5")


def test_crash_loses_only_the_snapshot_in_progress(tmp_path):
    path = tmp_path / "run.h5"
    crashed = tmp_path / "crashed.h5"
    writer = SnapshotWriter(path, FakeGrid(), scene_text=SCENE)
    writer.write(0.0, 0, make_fields(0))
    writer.write(0.5, 10, make_fields(1))
    writer.flush()
    shutil.copyfile(path, crashed)  # the file as a killed process would leave it
    writer.write(1.0, 20, make_fields(2))
    writer.close()
    run = read_snapshots(crashed)
    assert len(run) == 2 and list(run.steps) == [0, 10]
    assert np.array_equal(run[1].fields["hu"], make_fields(1)["hu"])
    assert len(read_snapshots(path)) == 3
    # A restart appends to the crashed copy and continues at index 2.
    with SnapshotWriter(crashed, FakeGrid(), mode="a") as w:
        assert w.write(1.0, 20, make_fields(2)) == 2
    assert list(read_snapshots(crashed).steps) == [0, 10, 20]


def test_unfinished_snapshot_group_is_discarded_on_append(tmp_path):
    path = tmp_path / "run.h5"
    with SnapshotWriter(path, FakeGrid()) as w:
        w.write(0.0, 0, make_fields(0))
    with h5py.File(path, "a") as f:  # died after the datasets, before the index
        f.create_group("snapshots/000001")["h"] = np.ones((5, 7))
    assert len(read_snapshots(path)) == 1
    with SnapshotWriter(path, FakeGrid(), mode="a") as w:
        w.write(0.5, 5, {"h": np.full((5, 7), 2.0)})
    assert np.all(read_snapshot(path).fields["h"] == 2.0)


# ---------------------------------------------------------------- summary.json
def test_write_json_atomic(tmp_path):
    path = tmp_path / "summary.json"
    path.write_text("old")
    data = {
        "volume": np.float32(1.5),
        "steps": np.int64(12),
        "profile": np.array([1.0, np.nan, np.inf]),
        "bad": math.nan,
        "ok": np.bool_(True),
        "nested": {"t": (0.5, -math.inf)},
    }
    write_json_atomic(path, data)
    assert os.listdir(tmp_path) == ["summary.json"]  # no temporary left behind
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {
        "volume": 1.5, "steps": 12, "profile": [1.0, None, None], "bad": None, "ok": True,
        "nested": {"t": [0.5, None]},
    }
    with pytest.raises(TypeError):
        write_json_atomic(path, {"x": object()})
    assert os.listdir(tmp_path) == ["summary.json"] and json.loads(path.read_text())["steps"] == 12


def test_run_summary(tmp_path):
    summary = RunSummary.from_run(
        released_volume=1000.0, final_volume=1000.5, simulated_time=10.0, steps=2000,
        wall_time=4.0, cells=10_000, device="cpu", precision="float32", model="two-phase",
        extra={"nan_cells": np.int32(0)},
    )
    assert summary.relative_mass_change == pytest.approx(5e-4)
    assert summary.cell_updates_per_second == 5e6
    assert summary.warpflow_version == warpflow.__version__
    path = tmp_path / "summary.json"
    summary.write(path)
    data = json.loads(path.read_text())
    assert data["steps"] == 2000 and data["extra"] == {"nan_cells": 0}
    assert data["units"]["released_volume"] == "m^3"
    empty = RunSummary.from_run(
        released_volume=0.0, final_volume=0.0, simulated_time=0.0, steps=0, wall_time=0.0,
        cells=4, device="cpu", precision="float64", model="m",
    )
    assert empty.to_dict()["relative_mass_change"] is None
