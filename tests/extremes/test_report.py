"""scripts/extremes_report.py: the table it builds from the tests' records (without running the
suite, which is what the script does)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from extremes_report import BEGIN, END, cases, format_table, replace_block  # noqa: E402


def records():
    values = dict(case="pit[granular]", steps=10, simulated_time=4.0, wall_time=0.5, max_speed=2.0,
                  bulk_max_speed=1.0, speed_bound=18.6, worst_relative_volume_change=1e-16, volume_bound=1e-12,
                  min_depth=0.0, negative_depth_events=0, end_state="share in the pit 1.0000")
    return [
        dict(nodeid="tests/extremes/test_terrain.py::test_pit_is_sound[granular]", outcome="passed",
             findings=[], duration=0.5, properties=values),
        dict(nodeid="tests/extremes/test_terrain.py::test_pit_collects_the_mass[granular]", outcome="xfail",
             findings=["EXT-3"], duration=0.0, properties=values),
        dict(nodeid="tests/extremes/test_report.py::test_no_case", outcome="passed", findings=[], duration=0.0,
             properties={}),
    ]


def test_one_row_per_case_with_every_test_outcome():
    """The two tests of one case make one row: its numbers and both outcomes with the EXT id;
    tests without a case (this file's) make none."""
    entries = cases(records())
    assert list(entries) == ["pit[granular]"]
    assert entries["pit[granular]"]["outcomes"] == ["sound: passed", "end: xfail EXT-3"]
    table = format_table(entries).splitlines()
    assert len(table) == 3 and table[0].startswith("| case | steps |")
    assert "| `pit[granular]` | 10 | 4 | 0.5 | 2 | 1 | 18.6 | 1e-16 | 1e-12 | 0 | 0 |" in table[2]
    assert table[2].endswith("| sound: passed; end: xfail EXT-3 |")


def test_replace_block_keeps_the_rest_of_the_page():
    page = f"# title\n\ntext\n{BEGIN}\nold table\n{END}\nmore\n"
    assert replace_block(page, "new") == f"# title\n\ntext\n{BEGIN}\nnew\n{END}\nmore\n"
