"""Smoke run of scripts/tradeoff.py --quick (the speed/accuracy study of docs/ACCURACY.md).

Tiny grids and five settings on each of the three problems: the CSV, the generated block of
ACCURACY.md and the plot are written, the Pareto fronts are marked, and the paper's numerics get
more accurate under refinement on every problem.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "tradeoff.py"


def load_script():
    spec = importlib.util.spec_from_file_location("tradeoff", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_tradeoff_quick(tmp_path, capsys):
    script = load_script()
    rows = script.main(["--quick", "--out", str(tmp_path), "--cache", str(tmp_path / "cache")])
    capsys.readouterr()
    assert {r["problem"] for r in rows} == set(script.PROBLEMS)
    for name in script.PROBLEMS:
        mine = [r for r in rows if r["problem"] == name]
        assert all(r["status"] == "ok" for r in mine), [(r["setting"], r["status"]) for r in mine]
        assert any(r["pareto_time"] for r in mine) and any(r["pareto_updates"] for r in mine)
        paper = sorted((r for r in mine if r["setting"] == "paper"), key=lambda r: r["level"])
        errors = [r["l1_depth"] for r in paper]
        assert all(math.isfinite(e) for e in errors) and errors == sorted(errors, reverse=True), (name, errors)
        assert all(r["cell_updates"] == r["cells"] * r["steps"] for r in mine)
    rows_again = script.read_csv(tmp_path / "accuracy.csv")
    assert [(r["problem"], r["setting"], r["level"]) for r in rows_again] == \
        [(r["problem"], r["setting"], r["level"]) for r in rows]
    doc = (tmp_path / "ACCURACY.md").read_text()
    assert script.DOC_BEGIN in doc and script.DOC_END in doc and "### chute" in doc
    from warpflow.render import rendering_available

    if rendering_available()[0]:
        assert (tmp_path / "accuracy.png").stat().st_size > 10_000
