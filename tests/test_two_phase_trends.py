"""The paper's parameter trends with the full model (MODEL §6.1, §6.2, §6.4; scripts/two_phase_trends.py).

The chute runs on half the paper's grid (81 x 37 nodes, Delta = 1 scaled) to keep the suite
fast; the dam break is uniform across the flume, so a 4-row strip between the side walls at
the paper's Delta = 0.05 carries it. Numbers measured at the paper's resolution are in
docs/MODEL_NOTES.md. All quantities are scaled (MODEL §1): the front is the last centre-line
cell with h > 1e-3.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from two_phase_trends import chute, dam_break  # noqa: E402

from warpflow.scene import embedded_scene  # noqa: E402
from warpflow.simulation import Simulation, build_release  # noqa: E402

HALF = 0.5


@pytest.fixture(scope="module")
def chute_runs():
    runs = {}
    for eub, nz in ((0.0, 0.0), (0.05, 0.0), (0.1, 0.0), (0.0, 0.8)):
        runs[eub, nz] = chute(eub, nz, refine=HALF, times=(14.0,))
    return runs


def test_chute_runout_grows_with_basal_pore_pressure(chute_runs):
    """Fig. 6: a larger Eu|_b (less effective basal stress) drives the bulk further. Measured here
    41 / 46 / 47 at t = 14 (half grid); the 1-D prototype of MODEL §6.4 gives 49 / 57 / 59
    without lateral spreading."""
    fronts = [chute_runs[eub, 0.0]["t14"]["front"] for eub in (0.0, 0.05, 0.1)]
    assert fronts[0] < fronts[1] < fronts[2], fronts
    assert 36.0 <= fronts[0] <= 52.0  # past the transition (X = 24..34), as the paper's Fig. 6
    for run in chute_runs.values():
        assert max(abs(m) for m in run["mass_change"]) < 1e-12
        assert run["negative_events"] == 0
    # the pore pressure saturates at the liquefaction bound e_sat ~ (1 - alpha) c / (Eu_b alpha)
    assert chute_runs[0.1, 0.0]["t14"]["e_max"] < chute_runs[0.05, 0.0]["t14"]["e_max"]


def test_chute_hypoplastic_tension_steepens_and_concentrates(chute_runs):
    """Fig. 7: N_Z = 0.8 keeps the mass together: a higher, steeper body (centre-line peak and
    largest downslope gradient ahead of it) and a higher peak solid height h nu_s."""
    a, b = chute_runs[0.0, 0.0]["t14"], chute_runs[0.0, 0.8]["t14"]
    assert b["h_max"] > 1.15 * a["h_max"]
    assert b["front_slope"] > 1.15 * a["front_slope"]
    assert b["solid_height_max"] > 1.15 * a["solid_height_max"]
    assert abs(b["front"] - a["front"]) <= 3.0  # runout barely changes (Fig. 7)


@pytest.fixture(scope="module")
def dam_runs():
    return {
        "without": dam_break(False),
        "with": dam_break(True),
        "with_uncapped": dam_break(True, overrides=["physics.tension_cap=false"]),
    }


def test_dam_break_fluidises_without_the_extra_fields(dam_runs):
    """Run (a), Eu = Eu|_b = N_Z = 0: a smooth profile, front at X ~ 5.1 at t = 1.98 (MODEL §6.4),
    the rear dropping by t = 3.96."""
    a1, a2 = dam_runs["without"]["t1.98"], dam_runs["without"]["t3.96"]
    assert a1["front"] == pytest.approx(5.1, abs=0.3)
    assert a1["max_slope"] < 0.8 and a2["max_slope"] < 0.5
    assert a2["h_at"][1.0] < 0.985 and a2["h_at"][2.0] < 0.75


def test_dam_break_extra_fields_keep_the_rear_and_a_steep_front(dam_runs):
    """Run (b), (Eu, Eu|_b, N_Z) = (0.00125, 0.125, 1.5), with the §9 guards (tension cap on):
    at t = 3.96 the rear keeps the initial height and the front is shorter and steeper than (a)."""
    a, b = dam_runs["without"]["t3.96"], dam_runs["with"]["t3.96"]
    assert b["h_at"][1.0] > 0.995 and b["h_at"][2.0] > a["h_at"][2.0] + 0.1
    assert b["front"] < a["front"] - 0.5
    assert b["max_slope"] > 1.5 * a["max_slope"]


def test_dam_break_cliff_of_the_prototype_without_the_tension_cap(dam_runs):
    """With the tension cap of §9 finding 4 off (the 1-D prototype of MODEL §6.4 had none), run (b)
    reproduces the prototype: h = 1.0 / 1.0 / 0.97 at X = 0 / 1 / 2, a step to h ~ 0.09 at
    X = 3.5, front ~ 4.0, the solid front ~ 3.4 behind the water front, nearly arrested by 3.96."""
    b1, b2 = dam_runs["with_uncapped"]["t1.98"], dam_runs["with_uncapped"]["t3.96"]
    for x, h in ((0.0, 1.0), (1.0, 1.0), (2.0, 0.97)):
        assert b1["h_at"][x] == pytest.approx(h, abs=0.03)
    assert b1["h_at"][3.5] < 0.2
    assert b1["front"] == pytest.approx(4.0, abs=0.3)
    assert b1["solid_front"] == pytest.approx(3.4, abs=0.3)
    assert b1["solid_front"] < b1["front"] - 0.2  # water runs out ahead of the solid cliff
    assert b1["max_slope"] > 3 * dam_runs["without"]["t1.98"]["max_slope"]
    assert b2["front"] - b1["front"] < 0.6  # nearly arrested


def test_scene_levels_choose_their_specialisation():
    """make_solver: model = "two_phase" has no e and no Z unless physics.pore_pressure /
    physics.hypoplasticity switch them on; "full" has both; fields come back in physical units."""
    base = ["terrain.nx=21", "terrain.ny=15", "terrain.dx=0.1", "numerics.precision=float64", "output.times=[]"]
    expect = {
        ("physics.model=two_phase",): ("qs", "qf", "msx", "msy", "mfx", "mfy"),
        ("physics.model=two_phase", "physics.pore_pressure=true"): ("qs", "qf", "msx", "msy", "mfx", "mfy", "qe"),
        ("physics.model=two_phase", "physics.hypoplasticity=true"):
            ("qs", "qf", "msx", "msy", "mfx", "mfy", "z11", "z22", "z12", "z33"),
        ("physics.model=full",): ("qs", "qf", "msx", "msy", "mfx", "mfy", "qe", "z11", "z22", "z12", "z33"),
    }
    for extra, fields in expect.items():
        sim = Simulation(embedded_scene("chute", base + list(extra)), device="cpu")
        assert sim.solver.FIELDS == fields
        h = sim.field("depth")
        assert h.max() > 0.1  # metres
        np.testing.assert_allclose(h, build_release(sim.scene, sim.terrain), rtol=1e-13, atol=0)
        nu = sim.field("solid_fraction")
        assert np.all(nu[h > 0] == pytest.approx(0.5))
        e = sim.field("pore_pressure")
        assert np.all(e[h > 0] == pytest.approx(0.001 if "qe" in fields else 0.0))
