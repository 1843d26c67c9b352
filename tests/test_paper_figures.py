"""scripts/paper_figures.py and scripts/regularisation_study.py on coarse grids (``--quick``: a
quarter of the paper's resolution). The pictures must show every curve in its colour, and the
numbers written next to them must keep the paper's order; docs/CONVERGENCE.md has the runs at
the paper's grid."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import paper_figures  # noqa: E402
import regularisation_study  # noqa: E402

from warpflow.render import rendering_available  # noqa: E402

AVAILABLE, REASON = rendering_available()
needs_rendering = pytest.mark.skipif(not AVAILABLE, reason=f"off-screen rendering impossible here: {REASON}")


def image(path):
    pil = pytest.importorskip("PIL.Image")
    with pil.open(path) as img:
        return np.asarray(img.convert("RGB"), dtype=np.int64)


def pixels(rgb, colour, tol=40):
    """Pixels within ``tol`` of ``colour`` in every channel."""
    return int(np.count_nonzero(np.all(np.abs(rgb - np.array(colour)) <= tol, axis=2)))


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@needs_rendering
def test_dam_break_figures_draw_each_case_and_keep_the_fronts_in_order(tmp_path):
    paths = paper_figures.main(["--quick", "--only", "dam_break", "--out", str(tmp_path)])
    assert sorted(p.name for p in paths) == ["dam_break_front_zoom.png", "dam_break_profiles.png",
                                            "paper_figures_dam_break.csv"]
    profiles, zoom = image(tmp_path / "dam_break_profiles.png"), image(tmp_path / "dam_break_front_zoom.png")
    for rgb in (profiles, zoom):
        assert rgb.std() > 10.0
        assert pixels(rgb, (0, 0, 0)) > 2000  # (a) and (b), axes, labels
        assert pixels(rgb, (0, 0, 255)) > 300  # (b) with the tension cap off
    assert pixels(zoom, (255, 0, 0)) > 300 and pixels(zoom, (255, 0, 255)) > 150  # h nu_s of (b), cap off
    assert pixels(profiles, (128, 128, 128), tol=12) > 300  # the initial block, grey dashed
    front = {(r["case"][:3], float(r["t"])): float(r["front"]) for r in read_rows(paths[-1])}
    for t in paper_figures.DAM_TIMES:
        # MODEL §6.4: the fields keep the mass together; without the cap the front is shortest
        assert front["(b)", t] < front["(a)", t] - 0.3
    rows = read_rows(paths[-1])
    capped, uncapped = ([float(r["front_slope"]) for r in rows if r["case"] == c and float(r["t"]) > 3]
                        for c in ("(b) Eu_b = 0.125, N_Z = 1.5", "(b) tension cap off"))
    assert uncapped[0] > 1.3 * capped[0]


@needs_rendering
def test_chute_figures_show_both_contoured_cases_and_the_hypoplastic_trend(tmp_path):
    paths = paper_figures.main(["--quick", "--only", "chute_nz", "--out", str(tmp_path)])
    names = {p.name for p in paths}
    assert {"chute_nz_profiles.png", "chute_nz_height_contours.png", "chute_nz_solid_contours.png"} <= names
    for name in ("chute_nz_height_contours.png", "chute_nz_solid_contours.png"):
        rgb = image(tmp_path / name)
        assert pixels(rgb, (0, 0, 0), tol=60) > 1000  # N_Z = 0, black
        assert pixels(rgb, (128, 128, 128), tol=25) > 1000  # N_Z = 0.8, grey
    assert pixels(image(tmp_path / "chute_nz_profiles.png"), (255, 0, 0), tol=60) > 1000  # h nu_s in red
    rows = {(r["case"], float(r["t"])): r for r in read_rows(tmp_path / "paper_figures_chute_nz.csv")}
    low, high = rows["Eu_b = 0, N_Z = 0", 14.0], rows["Eu_b = 0, N_Z = 0.8", 14.0]
    assert float(high["h_max"]) > 1.1 * float(low["h_max"])  # Fig. 7: higher, steeper, more solid
    assert float(high["front_slope"]) > 1.1 * float(low["front_slope"])
    assert float(high["peak_solid_height"]) > 1.1 * float(low["peak_solid_height"])


def test_regularisation_study_tables_the_refinement_changes(tmp_path):
    """Dam break with the fields at 4 Delta and 2 Delta: the capped front keeps its slope under
    refinement while the uncapped one steepens (the ill-posed cliff of MODEL §9 finding 4)."""
    rows = regularisation_study.run_all("dam_break", 0, 2, 0.25, settings=("guards_on", "cap_off"))
    assert len(rows) == 3 * 2 * 2  # (b) capped, (b) uncapped, (a): two grids, two times
    table = {(r["case"], r["setting"], r["t"]): r for r in regularisation_study.changes(rows)}
    assert len(table) == 6
    r = table["dam (b) fields", "cap_off", 1.98]
    assert (r["from"], r["to"]) == ("4D", "2D") and r["spacing"] == pytest.approx(0.2)
    assert r["slope_ratio"] == pytest.approx(r["front_slope_fine"] / r["front_slope_coarse"])
    assert r["d_front_cells"] == pytest.approx((r["front_fine"] - r["front_coarse"]) / 0.2)
    capped = table["dam (b) fields", "guards_on", 1.98]["slope_ratio"]
    assert capped < 1.15 < r["slope_ratio"]
    out = regularisation_study.write_csv(tmp_path / "changes.csv", list(table.values()))
    assert len(read_rows(out)) == 6
