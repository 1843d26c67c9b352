"""The benchmark scripts run (issue #6: `scripts/bench_*.py --quick` is exercised on the CPU).
They measure speed; nothing here times anything, it checks that each row is complete and sane."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_bench_kernels_quick_measures_every_configuration(tmp_path):
    """Dry Coulomb and the full model, one and two CPU threads, 32^2 and 64^2: a positive,
    finite rate per row, written to the CSV."""
    rows = _script("bench_kernels").main(["--quick", "--models", "granular", "full", "--precision", "float32",
                                          "--threads", "1", "2", "--csv", str(tmp_path / "k.csv")])
    assert {(r["model"], r["threads"], r["n"]) for r in rows} >= {("granular", 1, 32), ("granular", 2, 64),
                                                                  ("full", 1, 32), ("full", 1, 64)}
    assert all(math.isfinite(r["cell_updates_per_second"]) and r["cell_updates_per_second"] > 0 for r in rows)
    assert (tmp_path / "k.csv").read_text().count("\n") == len(rows) + 1


def test_bench_breakdown_quick_times_every_kernel_of_a_step(tmp_path):
    """Per-kernel times of one step (dry Coulomb and the full model, 32^2): every kernel of the
    stage appears with a positive time, the shares add up to one, and the CSV has every row."""
    rows = _script("bench_breakdown").main(["--quick", "--csv", str(tmp_path / "b.csv")])
    for model in ("granular", "full"):
        mine = [r for r in rows if r["model"] == model]
        # (the two-phase update stores the primitives of the state it writes: no primitives kernel)
        kernels = {"face_x", "face_y", "drain", "update", "choose_dt"} | ({"primitives"} if model == "granular" else set())
        assert kernels <= {r["kernel"] for r in mine}
        assert all(r["ms_per_step"] > 0 for r in mine)
        assert math.isclose(sum(r["share"] for r in mine), 1.0, rel_tol=1e-9)
    assert (tmp_path / "b.csv").read_text().count("\n") == len(rows) + 1


def test_bench_breakdown_csv_holds_rows_with_different_columns(tmp_path):
    """On CUDA with --graph the in-graph rows lack the register columns of the kernel rows: the
    CSV's header is the union of the columns, and every row is written (a header taken from the
    first row alone raised ValueError on the GPU machine)."""
    import csv

    rows = [{"kernel": "graph:step", "ms_per_step": 0.05},
            {"kernel": "update", "ms_per_step": 0.3, "registers": 255, "local_bytes": 24}]
    _script("bench_breakdown").write_csv(rows, tmp_path / "b.csv")
    with open(tmp_path / "b.csv", newline="") as f:
        read = list(csv.DictReader(f))
    assert list(read[0]) == ["kernel", "ms_per_step", "registers", "local_bytes"]
    assert [r["kernel"] for r in read] == ["graph:step", "update"]
    assert read[0]["registers"] == "" and read[1]["registers"] == "255"


def test_bench_scenes_quick_runs_the_chute_with_the_full_model(tmp_path):
    """The curved chute (full model) for 0.1 s: steps taken, mass conserved to float32 round-off."""
    rows = _script("bench_scenes").main(["--quick", "--scenes", "chute", "--json", str(tmp_path / "s.json")])
    (row,) = rows
    assert row["model"] == "full" and row["steps"] > 0 and abs(row["mass_change"]) < 1e-5
    assert (tmp_path / "s.json").exists()


def test_bench_ensemble_quick_batched_members_equal_members_alone(tmp_path):
    """Frank Slide, 2 members, 0.5 s: a positive, finite members-per-hour for both ways of
    running them, the batched members bitwise equal to the members run alone, CSV written."""
    import pytest

    from conftest import SHARED_DATA

    if not (SHARED_DATA / "frankslide").is_dir():
        pytest.skip(f"Frank Slide data not found in {SHARED_DATA / 'frankslide'}")
    rows = _script("bench_ensemble").main(["--quick", "--scenes", "frank", "--data", str(SHARED_DATA),
                                           "--csv", str(tmp_path / "e.csv")])
    assert [r["mode"] for r in rows] == ["one_after_another", "batched"]
    assert all(math.isfinite(r["members_per_hour"]) and r["members_per_hour"] > 0 for r in rows)
    assert rows[1]["max_q_difference"] == 0.0 and rows[1]["steps_max"] == rows[0]["steps_max"] > 0
    assert (tmp_path / "e.csv").read_text().count("\n") == len(rows) + 1
