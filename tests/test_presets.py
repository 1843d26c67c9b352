"""``--accuracy fast|balanced|reference`` (warpflow/presets.py, docs/ACCURACY.md).

The preset's values land in the scene that ``warpflow run`` and ``warpflow demo`` run, every
``--set`` wins over the preset, an unknown name exits with status 2 naming the allowed ones, and
each preset is a point that scripts/tradeoff.py measured (its rows in docs/accuracy.csv).
"""

from __future__ import annotations

import csv
import tomllib
from pathlib import Path

import pytest

from warpflow import cli, outputs
from warpflow.presets import PRESET_NAMES, PRESETS, preset_overrides
from warpflow.scene import SceneError, parse_scene

REPO = Path(__file__).resolve().parents[1]
PLANE = REPO / "warpflow" / "scenes" / "granular_plane.toml"
ACCURACY_CSV = REPO / "docs" / "accuracy.csv"
SMALL = ["--set=terrain.nx=21", "--set=terrain.ny=11", "--set=terrain.dx=0.2", "--set=run.end_time=0.05",
         "--set=output.times=[]", "--set=output.maps=[]", "--set=output.snapshots=false"]


class Captured(Exception):
    """Raised by the stand-in for run_to_directory: the scene and options the CLI would run."""

    def __init__(self, scene, kwargs):
        super().__init__("captured")
        self.scene, self.kwargs = scene, kwargs


@pytest.fixture
def no_run(monkeypatch):
    def capture(scene, outdir, **kwargs):
        raise Captured(scene, kwargs)

    monkeypatch.setattr(outputs, "run_to_directory", capture)


def scene_run_by(*argv) -> Captured:
    with pytest.raises(Captured) as caught:
        cli.main([str(a) for a in argv])
    return caught.value


def preset_values(name: str) -> dict:
    """The preset's numerics as a validated scene holds them."""
    numerics = parse_scene({}, overrides=preset_overrides(name)).numerics
    keys = [item.partition("=")[0].split(".", 1)[1] for item in PRESETS[name].overrides]
    return {k: getattr(numerics, k) for k in keys}


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_preset_values_land_in_the_scene_of_run(no_run, tmp_path, name):
    run = scene_run_by("run", PLANE, "-o", tmp_path / "out", "--accuracy", name)
    expected = preset_values(name)
    assert {k: getattr(run.scene.numerics, k) for k in expected} == expected
    assert run.scene.terrain.nx == 201, "a preset must not touch the grid"


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_preset_values_land_in_the_scene_of_demo(no_run, tmp_path, name):
    run = scene_run_by("demo", "-o", tmp_path / "out", "--accuracy", name)
    expected = preset_values(name)
    assert {k: getattr(run.scene.numerics, k) for k in expected} == expected
    assert str(run.scene.physics.model) == "granular", "a preset must not touch the physics"


def test_set_wins_over_the_preset(no_run, tmp_path):
    fast = preset_values("fast")
    run = scene_run_by("run", PLANE, "-o", tmp_path / "out", "--set", "numerics.cfl=0.05", "--accuracy", "fast",
                       "--set", "numerics.limiter=first_order", "--precision", "float64")
    numerics = run.scene.numerics
    assert numerics.cfl == 0.05 and str(numerics.limiter) == "first_order"
    assert numerics.integrator == fast["integrator"] and numerics.precision == fast["precision"]
    assert run.kwargs["precision"] == "float64", "--precision still overrides the preset's precision"


def test_without_a_preset_the_scene_keeps_its_numerics(no_run, tmp_path):
    run = scene_run_by("run", PLANE, "-o", tmp_path / "out")
    assert run.scene.numerics.cfl == 0.1 and str(run.scene.numerics.limiter) == "minmod"


def test_unknown_preset_exits_2_naming_the_allowed_ones(tmp_path, capsys):
    for argv in (["run", PLANE, "-o", tmp_path / "out"], ["demo", "-o", tmp_path / "out"]):
        rc = cli.main([str(a) for a in argv] + ["--accuracy", "fastest"])
        err = capsys.readouterr().err
        assert rc == 2
        assert err.startswith("warpflow: error: --accuracy 'fastest' is not an accuracy preset")
        assert "allowed: fast, balanced, reference" in " ".join(err.split())
        assert "Traceback" not in err
    assert not (tmp_path / "out").exists()
    with pytest.raises(SceneError, match="fast, balanced, reference"):
        preset_overrides("Fast")


def test_a_run_with_a_preset_records_it_in_scene_toml(tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli.main(["run", str(PLANE), "-o", str(out), "--accuracy", "fast", *SMALL, "--set", "numerics.theta=1.2"])
    assert rc == 0, capsys.readouterr().err
    numerics = tomllib.loads((out / "scene.toml").read_text())["numerics"]
    for key, value in preset_values("fast").items():
        assert numerics[key] == getattr(value, "value", value), key
    assert numerics["theta"] == 1.2


def test_every_preset_was_measured_on_every_problem():
    """The presets are points of the sweep: docs/accuracy.csv has their runs on all three problems,
    at every grid of each, finished, with exactly the preset's numerics."""
    with open(ACCURACY_CSV, newline="") as f:
        rows = list(csv.DictReader(f))
    problems = sorted({r["problem"] for r in rows})
    assert problems == ["chute", "mangeney", "order"]
    for name in PRESET_NAMES:
        expected = {k: str(getattr(v, "value", v)) for k, v in preset_values(name).items()}
        for problem in problems:
            levels = {r["level"] for r in rows if r["problem"] == problem and r["axis"] != "beyond"}
            mine = [r for r in rows if r["problem"] == problem and r["axis"] == "preset" and r["setting"] == name]
            assert {r["level"] for r in mine} == levels, f"{name} on {problem}"
            for r in mine:
                assert r["status"] == "ok", f"{name} on {problem} at {r['level']}: {r['status']}"
                measured = {k: r[k] for k in ("limiter", "integrator", "precision")}
                measured["cfl"] = str(float(r["cfl"]))
                assert measured == {k: (str(float(v)) if k == "cfl" else v) for k, v in expected.items()
                                    if k in measured}, f"{name} on {problem}"
