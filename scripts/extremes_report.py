"""Run the extremes suite (tests/extremes/) and print the table of docs/EXTREMES.md from what it measured.

    python scripts/extremes_report.py                          # run, print the markdown table
    python scripts/extremes_report.py --write docs/EXTREMES.md # ... and replace the table there
    python scripts/extremes_report.py --json out.json -- -k pit  # raw records; pytest arguments after --

Every case's numbers come from the tests themselves: each test attaches the measurements of its
case (`record_property`, see tests/extremes/runs.py `publish`), and this script collects them
with the outcome of every test (passed, xfailed with its EXT id, failed), one row per case.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEGIN = "<!-- extremes-table:begin (scripts/extremes_report.py writes this block) -->"
END = "<!-- extremes-table:end -->"


class Collector:
    """pytest plugin: each test's outcome and its user properties."""

    def __init__(self):
        self.tests = []

    def pytest_runtest_logreport(self, report):
        if report.when == "call" or (report.when == "setup" and report.outcome != "passed"):
            if hasattr(report, "wasxfail"):
                outcome = "xfail" if report.outcome == "skipped" else "xpass"
            else:
                outcome = report.outcome
            ids = sorted(set(re.findall(r"EXT-\d+", getattr(report, "wasxfail", "") or "")))
            self.tests.append(dict(nodeid=report.nodeid, outcome=outcome, findings=ids,
                                   duration=report.duration, properties=dict(report.user_properties)))


def run_suite(pytest_args) -> tuple[list[dict], float, float]:
    """The records of every test, the wall and the CPU time [s] of the pytest run."""
    import pytest

    collector = Collector()
    start, cpu = time.perf_counter(), time.process_time()
    pytest.main([str(ROOT / "tests" / "extremes"), "-q", "-p", "no:cacheprovider", *pytest_args], plugins=[collector])
    return collector.tests, time.perf_counter() - start, time.process_time() - cpu


def test_kind(nodeid: str) -> str:
    """"sound" for the common assertions (test_*_is_sound, test_*_are_sound), else "end"."""
    name = nodeid.split("::")[-1].split("[")[0]
    return "sound" if name.endswith(("_is_sound", "_are_sound")) else "end"


def cases(tests: list[dict]) -> dict[str, dict]:
    """One entry per case: its measurements (from the first test that published them) and the
    outcomes of its tests."""
    out: dict[str, dict] = {}
    for t in tests:
        name = t["properties"].get("case")
        if name is None:
            continue
        entry = out.setdefault(name, {"values": {}, "outcomes": []})
        for key, value in t["properties"].items():
            entry["values"].setdefault(key, value)
        if "end_state" in t["properties"]:  # a later test may have added end-state numbers
            entry["values"]["end_state"] = t["properties"]["end_state"]
        label = t["outcome"] if not t["findings"] else f"{t['outcome']} {', '.join(t['findings'])}"
        entry["outcomes"].append(f"{test_kind(t['nodeid'])}: {label}")
    return out


def _g(x, digits=3) -> str:
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if isinstance(x, float) and math.isnan(x):
            return "-"
        if x == 0:
            return "0"
        return f"{x:.{digits}g}"
    return str(x)


COLUMNS = ("case", "steps", "t [s]", "wall [s]", "max speed [m/s]", "bulk max speed", "speed bound",
           "mass error", "mass bound", "min depth [m]", "neg. events", "end state", "tests")


def format_table(entries: dict[str, dict]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for name, e in entries.items():
        v = e["values"]
        row = [f"`{name}`", _g(v.get("steps")), _g(v.get("simulated_time"), 4), _g(v.get("wall_time"), 2),
               _g(v.get("max_speed")), _g(v.get("bulk_max_speed")), _g(v.get("speed_bound")),
               _g(v.get("worst_relative_volume_change"), 2), _g(v.get("volume_bound"), 1), _g(v.get("min_depth"), 2),
               _g(v.get("negative_depth_events")), str(v.get("end_state", "")).replace("|", "\\|"),
               "; ".join(e["outcomes"])]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def code_state() -> str:
    """The commit the numbers are from, and whether the numerical code differed from it."""
    import subprocess

    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    dirty = git("status", "--porcelain", "--", "kernels", "warpflow/solver.py", "warpflow/two_phase_solver.py")
    return f"commit {commit}" + (" with uncommitted changes to the kernels or solvers" if dirty else "")


def summary_line(tests: list[dict], wall: float, cpu: float) -> str:
    counts: dict[str, int] = {}
    for t in tests:
        counts[t["outcome"]] = counts.get(t["outcome"], 0) + 1
    tally = ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
    return f"{len(tests)} tests ({tally}) in {wall:.0f} s wall, {cpu:.0f} s CPU, {code_state()}."


def replace_block(text: str, block: str) -> str:
    """``text`` with everything between the BEGIN and END markers replaced by ``block``."""
    start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
    return text[:start] + "\n" + block + "\n" + text[end:]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", type=Path, help="markdown file whose table block is replaced")
    parser.add_argument("--json", type=Path, help="write the raw per-test records here")
    parser.add_argument("pytest_args", nargs="*", help="passed to pytest (after --)")
    args = parser.parse_args(argv)
    tests, wall, cpu = run_suite(args.pytest_args)
    table = format_table(cases(tests)) + "\n\n" + summary_line(tests, wall, cpu)
    print(table)
    if args.json:
        args.json.write_text(json.dumps(tests, indent=1, default=str))
    if args.write:
        args.write.write_text(replace_block(args.write.read_text(), table))
    return 0 if all(t["outcome"] in ("passed", "xfail") for t in tests) else 1


if __name__ == "__main__":
    sys.exit(main())
