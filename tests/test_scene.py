"""Scene files: parsing, defaults, round trip, every class of invalid input, overrides, docs."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from warpflow import scene as sc
from warpflow.scene import SceneError, apply_overrides, load_scene, parse_scene

REPO = Path(__file__).resolve().parents[1]


def error_of(text_or_dict, overrides=(), source="x.toml") -> SceneError:
    with pytest.raises(SceneError) as info:
        parse_scene(text_or_dict, overrides, source=source)
    return info.value


def assert_names(err: SceneError, *parts: str) -> None:
    message = str(err)
    assert "\n" not in message, message
    for part in parts:
        assert part in message, f"{part!r} not in: {message}"


# ---------------------------------------------------------------------------------------------
# Valid scenes
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["chute", "dam_break_fluid", "granular_plane"])
def test_embedded_scene_parses_and_round_trips(name):
    scene = sc.embedded_scene(name)
    assert scene.source.endswith(f"{name}.toml")
    again = parse_scene(scene.to_toml())
    assert again == scene
    assert parse_scene(scene.to_toml(comments=False)) == scene


def test_embedded_scene_names():
    assert sc.embedded_scene_names() == ["chute", "dam_break_fluid", "granular_plane"]
    assert_names(pytest.raises(SceneError, sc.embedded_scene, "chutes").value, "'chutes'", "chute")


def test_default_scene_is_the_lab_scale_chute():
    s = sc.default_scene()
    assert s.terrain.kind is sc.TerrainKind.CURVED_CHUTE
    assert (s.terrain.nx, s.terrain.ny, s.terrain.dx, s.terrain.length_scale) == (161, 73, 0.05, 0.1)
    assert s.release.kind is sc.ReleaseKind.CHUTE_CAP
    assert s.release.height == pytest.approx(0.2 / math.cos(math.radians(40)), abs=1e-6)
    assert s.physics.model is sc.Model.GRANULAR and s.physics.basal_friction_angle == 23.0
    assert s.numerics.cfl == 0.1 and s.numerics.limiter == "minmod" and s.numerics.integrator == "rk2"
    time_unit = math.sqrt(0.1 / 9.81)
    assert s.run.end_time == pytest.approx(14 * time_unit, abs=1e-6)
    assert s.output.times == pytest.approx((10 * time_unit, 14 * time_unit), abs=1e-6)


def test_empty_scene_takes_every_default():
    s = parse_scene("")
    assert s == sc.Scene()
    assert s.physics == sc.PhysicsConfig()
    for p in sc.PARAMETERS:
        assert getattr(getattr(s, p.section), p.name) == p.default, p.key


def test_defaults_fill_in_around_given_keys():
    s = parse_scene("[physics]\nbasal_friction_angle = 20\n[run]\nend_time = 3\n")
    assert s.physics.basal_friction_angle == 20.0 and isinstance(s.physics.basal_friction_angle, float)
    assert s.run.end_time == 3.0
    assert s.physics.gravity == 9.81 and s.numerics == sc.NumericsConfig()


def test_derived_defaults():
    s = parse_scene({"release": {"radius_x": 0.3}, "numerics": {"dry_tolerance": 1e-3}})
    assert s.release.radius_y == 0.0 and s.release.semi_axis_y == 0.3
    assert s.numerics.desingularisation_depth == pytest.approx(1e-2)
    s = parse_scene({"release": {"radius_y": 0.2}, "numerics": {"velocity_threshold": 0.05}})
    assert s.release.semi_axis_y == 0.2 and s.numerics.desingularisation_depth == 0.05


def test_values_take_their_declared_types():
    s = parse_scene('[numerics]\nlimiter = "mc"\n[output]\ntimes = [1, 1.2]\nfields = ["speed"]\n')
    assert s.numerics.limiter is sc.Limiter.MC and s.numerics.limiter == "mc"
    assert s.output.times == (1.0, 1.2) and all(type(t) is float for t in s.output.times)
    assert s.output.fields == (sc.OutputField.SPEED,)


def test_round_trip_of_a_scene_using_every_kind_of_value(tmp_path):
    text = """
[terrain]
kind = "dem"
path = "dems/valley tif \\"quoted\\".tif"
crop = [0, 10.5, 100, 200]
resolution = 2.5
[release]
kind = "raster"
path = "h0.asc"
volume = 1e6
thickness_direction = "vertical"
[physics]
model = "full"
pore_pressure = true
hypoplasticity = true
earth_pressure = "savage_hutter"
internal_friction_angle = 35.5
permeability = 3.3e-14
[numerics]
limiter = "generalized_minmod"
precision = "float64"
boundary_west = "wall"
[run]
end_time = 181.83
[output]
times = [0.1, 45.0, 181.83]
maps = []
"""
    path = tmp_path / "scene.toml"
    path.write_text(text, encoding="utf-8")
    s = load_scene(path)
    assert s.terrain.path == str(tmp_path / 'dems/valley tif "quoted".tif')
    assert s.release.path == str(tmp_path / "h0.asc")
    assert s.source == str(path)
    again = parse_scene(s.to_toml())
    assert again == s and again.source == "<string>"
    assert again.to_dict() == s.to_dict()


def test_source_is_not_part_of_equality():
    assert parse_scene("", source="a.toml") == parse_scene("", source="b.toml")


def test_direct_construction_validates_and_coerces():
    assert sc.PhysicsConfig(gravity=10).gravity == 10.0
    assert sc.NumericsConfig(limiter="mc").limiter is sc.Limiter.MC
    assert sc.OutputConfig(times=[1, 2]).times == (1.0, 2.0)
    with pytest.raises(SceneError, match="physics.gravity"):
        sc.PhysicsConfig(gravity=-1)
    with pytest.raises(SceneError, match="output.times"):
        sc.Scene(output=sc.OutputConfig(times=[5.0]))


def test_replace():
    s = sc.default_scene()
    t = s.replace(**{"physics.basal_friction_angle": 20, "numerics.limiter": "mc"})
    assert t.physics.basal_friction_angle == 20.0 and t.numerics.limiter is sc.Limiter.MC
    assert s.physics.basal_friction_angle == 23.0
    assert t.source == s.source
    with pytest.raises(SceneError, match="numerics.cfl = 0.5"):
        s.replace(**{"numerics.cfl": 0.5})
    with pytest.raises(SceneError, match="did you mean physics.gravity"):
        s.replace(**{"physics.gravty": 1.0})


def test_relative_paths_are_resolved_against_the_scene_file(tmp_path):
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "scene.toml"
    path.write_text('[terrain]\nkind = "dem"\npath = "../dem.tif"\n', encoding="utf-8")
    assert load_scene(path).terrain.path == str(tmp_path / "dem.tif")
    assert sc.resolve_path("", tmp_path) == ""
    assert sc.resolve_path("/abs/dem.tif", tmp_path) == "/abs/dem.tif"
    assert sc.resolve_path("a/../b.tif", "/base") == "/base/b.tif"


def test_scene_module_imports_no_heavy_dependency():
    code = (
        "import sys, warpflow.scene\n"
        "bad = [m for m in ('warp', 'rasterio', 'h5py', 'pyvista') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------------------------------------
# Invalid input: each class of error names the key, the value and what is allowed
# ---------------------------------------------------------------------------------------------


def test_unknown_section():
    err = error_of("[phisics]\ngravity = 9.81\n")
    assert_names(err, "scene 'x.toml'", "[phisics]", "unknown section", "did you mean [physics]?", "allowed:")
    assert err.key == "phisics"


def test_key_outside_any_section():
    err = error_of("gravity = 9.81\n")
    assert_names(err, "gravity = 9.81", "not in a section", "did you mean physics.gravity?", "allowed:")


def test_unknown_key_with_suggestion():
    err = error_of("[physics]\nbasal_friction_angel = 23\n")
    assert_names(
        err, "physics.basal_friction_angel = 23", "unknown key",
        "did you mean physics.basal_friction_angle?", "allowed:",
    )
    assert err.key == "physics.basal_friction_angel" and err.value == 23


def test_unknown_key_in_the_wrong_section_points_to_the_right_one():
    err = error_of("[terrain]\ngravity = 9.81\n")
    assert_names(err, "terrain.gravity = 9.81", "did you mean physics.gravity?")


def test_unknown_key_without_suggestion_lists_the_keys():
    err = error_of("[run]\nzzz = 1\n")
    assert_names(err, "run.zzz = 1", "unknown key", "allowed: the keys of [run]: end_time, max_steps")


def test_section_that_is_not_a_table():
    assert_names(error_of("physics = 3\n"), "physics = 3", "wrong type", "table")


@pytest.mark.parametrize(
    "toml, key, shown, expected",
    [
        ('[physics]\ngravity = "9.81"\n', "physics.gravity", '"9.81"', "wrong type (string); expected a number"),
        ("[physics]\ngravity = true\n", "physics.gravity", "true", "wrong type (boolean); expected a number"),
        ("[terrain]\nnx = 161.0\n", "terrain.nx", "161.0", "wrong type (float); expected an integer"),
        ("[terrain]\nnx = true\n", "terrain.nx", "true", "wrong type (boolean); expected an integer"),
        ("[physics]\ncurvature = 1\n", "physics.curvature", "1", "wrong type (integer); expected true or false"),
        ("[terrain]\npath = 3\n", "terrain.path", "3", "wrong type (integer); expected a string"),
        ("[numerics]\nlimiter = 2\n", "numerics.limiter", "2", "wrong type (integer)"),
        ("[output]\ntimes = 1.0\n", "output.times", "1.0", "wrong type (float); expected an array"),
        ('[output]\ntimes = [0.5, "1"]\n', "output.times", '[0.5, "1"]', "expected a list of numbers"),
        ("[output]\ntimes = [0.5, true]\n", "output.times", "[0.5, true]", "expected a list of numbers"),
        ("[output]\nfields = \"depth\"\n", "output.fields", '"depth"', "expected an array"),
        ("[physics]\ngravity = nan\n", "physics.gravity", "nan", "not a finite number"),
        ("[physics]\ngravity = inf\n", "physics.gravity", "inf", "not a finite number"),
    ],
)
def test_wrong_type(toml, key, shown, expected):
    err = error_of(toml)
    assert_names(err, f"{key} = {shown}", expected, "allowed:")
    assert err.key == key


@pytest.mark.parametrize(
    "toml, shown, allowed",
    [
        ("[physics]\nbasal_friction_angle = 95.0\n", "physics.basal_friction_angle = 95.0", "0 < value < 90 (degrees)"),
        ("[physics]\nbasal_friction_angle = 0\n", "physics.basal_friction_angle = 0.0", "0 < value < 90 (degrees)"),
        ("[physics]\nbasal_friction_angle = -5\n", "physics.basal_friction_angle = -5.0", "0 < value < 90 (degrees)"),
        ("[physics]\ndensity_ratio = 1.5\n", "physics.density_ratio = 1.5", "0 < value <= 1"),
        ("[terrain]\nnx = 2\n", "terrain.nx = 2", "value >= 3"),
        ("[terrain]\nslope_deg = 90\n", "terrain.slope_deg = 90.0", "0 <= value <= 89.9 (degrees)"),
        ("[release]\nsolid_fraction = 1.2\n", "release.solid_fraction = 1.2", "0 <= value <= 1"),
        ("[output]\ncompression = 10\n", "output.compression = 10", "0 <= value <= 9"),
        ("[output]\ninterval = -1\n", "output.interval = -1.0", "value >= 0 (s)"),
        ("[run]\nend_time = 0\n", "run.end_time = 0.0", "value > 0 (s)"),
        ("[run]\nnan_check_interval = 0\n", "run.nan_check_interval = 0", "value >= 1"),
        ("[numerics]\ntheta = 2.5\n", "numerics.theta = 2.5", "1 <= value <= 2"),
    ],
)
def test_out_of_range(toml, shown, allowed):
    assert_names(error_of(toml), shown, "is out of range", f"allowed: {allowed}")


def test_cfl_above_the_positivity_limit():
    err = error_of("[numerics]\ncfl = 0.3\n")
    assert_names(err, "numerics.cfl = 0.3", "out of range", "0 < value <= 0.25", "positivity limit", "§9 finding 15")
    assert parse_scene("[numerics]\ncfl = 0.25\n").numerics.cfl == sc.CFL_POSITIVITY_LIMIT


def test_bad_choice_lists_the_choices():
    err = error_of('[numerics]\nlimiter = "superbee"\n')
    assert_names(
        err, 'numerics.limiter = "superbee"', "not a valid choice",
        'allowed: one of "first_order", "minmod", "generalized_minmod", "mc"',
    )
    assert_names(error_of('[numerics]\nlimiter = "minmd"\n'), 'did you mean "minmod"?')


def test_bad_choice_in_a_list():
    err = error_of('[output]\nfields = ["depth", "vel"]\n')
    assert_names(err, 'output.fields = ["depth", "vel"]', 'contains "vel"', '"velocity_x"', "allowed:")
    assert_names(error_of('[output]\nmaps = ["max_depth", "max_depth"]\n'), "output.maps", "twice")


def test_crop_needs_four_ordered_numbers():
    assert_names(error_of("[terrain]\ncrop = [0, 1, 2]\n"), "terrain.crop = [0, 1, 2]", "3 items", "0 or 4")
    assert_names(error_of("[terrain]\ncrop = [5, 0, 1, 2]\n"), "terrain.crop", "xmin < xmax")


def test_dem_needs_a_path():
    err = error_of('[terrain]\nkind = "dem"\n')
    assert_names(err, 'terrain.path = ""', 'terrain.kind = "dem"', "allowed:")
    assert err.key == "terrain.path"


def test_raster_release_needs_a_path():
    assert_names(error_of('[release]\nkind = "raster"\n'), 'release.path = ""', 'release.kind = "raster"')


def test_release_solid_fraction_above_max_packing():
    err = error_of("[release]\nsolid_fraction = 0.8\n")
    assert_names(err, "release.solid_fraction = 0.8", "physics.max_solid_fraction = 0.75", "allowed:")
    assert parse_scene({"release": {"solid_fraction": 0.8}, "physics": {"max_solid_fraction": 0.9}})


def test_critical_solid_fraction_below_max():
    err = error_of("[physics]\ncritical_solid_fraction = 0.8\n")
    assert_names(err, "physics.critical_solid_fraction = 0.8", "physics.max_solid_fraction = 0.75")


@pytest.mark.parametrize("model", ["granular", "fluid"])
def test_single_phase_models_forbid_two_phase_switches(model):
    err = error_of(f'[physics]\nmodel = "{model}"\npore_pressure = true\n')
    assert_names(err, "physics.pore_pressure = true", f'physics.model = "{model}"', "two_phase", "full")
    err = error_of(f'[physics]\nmodel = "{model}"\nhypoplasticity = true\npore_pressure = true\n')
    assert_names(err, "physics.pore_pressure and physics.hypoplasticity")
    for ok in ("two_phase", "full"):
        parse_scene({"physics": {"model": ok, "pore_pressure": True, "hypoplasticity": True}})


def test_savage_hutter_needs_internal_at_least_basal():
    err = error_of('[physics]\nearth_pressure = "savage_hutter"\ninternal_friction_angle = 20\n')
    assert_names(
        err, "physics.internal_friction_angle = 20.0", "physics.basal_friction_angle = 23.0",
        "savage_hutter", "allowed: physics.basal_friction_angle (23.0) <= value < 90",
    )
    parse_scene('[physics]\nearth_pressure = "savage_hutter"\ninternal_friction_angle = 23\n')
    parse_scene('[physics]\ninternal_friction_angle = 20\n')  # hydrostatic: no constraint


def test_output_time_beyond_end_time():
    err = error_of("[run]\nend_time = 2.0\n[output]\ntimes = [0.5, 2.5]\n")
    assert_names(err, "output.times = [0.5, 2.5]", "2.5", "after run.end_time = 2.0", "0 < time <= run.end_time (2.0 s)")


def test_output_times_must_increase_and_be_positive():
    assert_names(error_of("[output]\ntimes = [1.0, 0.5]\n"), "output.times = [1.0, 0.5]", "not strictly increasing")
    assert_names(error_of("[output]\ntimes = [0.5, 0.5]\n"), "not strictly increasing")
    assert_names(error_of("[output]\ntimes = [0.0, 0.5]\n"), "output.times = [0.0, 0.5]", "allowed:")


def test_file_not_found(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(SceneError) as info:
        load_scene(missing)
    assert_names(info.value, str(missing), "not found")


def test_toml_syntax_error_gives_the_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[physics]\ngravity = 9.81\nbasal_friction_angle = = 3\n", encoding="utf-8")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert_names(info.value, str(path), "TOML syntax error", "line 3", "basal_friction_angle = = 3")
    assert_names(error_of("[physics]\ngravity ="), "TOML syntax error", "line 2")


def test_scene_error_is_a_value_error():
    assert issubclass(SceneError, ValueError)


# ---------------------------------------------------------------------------------------------
# Overrides
# ---------------------------------------------------------------------------------------------


def test_overrides_of_each_kind_of_value():
    s = parse_scene(
        "",
        [
            "physics.basal_friction_angle=20",
            "run.end_time=2.5",
            "output.times=[0.5,1.0]",
            "numerics.limiter=mc",
            "physics.pore_pressure=true",
            "physics.model=two_phase",
            'release.kind="cylinder"',
            "output.fields=[depth, speed]",
        ],
    )
    assert s.physics.basal_friction_angle == 20.0
    assert s.run.end_time == 2.5
    assert s.output.times == (0.5, 1.0)
    assert s.numerics.limiter is sc.Limiter.MC
    assert s.physics.pore_pressure is True and s.physics.model is sc.Model.TWO_PHASE
    assert s.release.kind is sc.ReleaseKind.CYLINDER
    assert s.output.fields == (sc.OutputField.DEPTH, sc.OutputField.SPEED)


def test_override_string_and_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    s = parse_scene("", ["terrain.kind=dem", "terrain.path=dems/2024.tif", "release.path=2024"])
    assert s.terrain.kind is sc.TerrainKind.DEM
    assert s.terrain.path == str(tmp_path / "dems" / "2024.tif")  # relative to the current directory
    assert s.release.path == str(tmp_path / "2024")  # a number-like word is still a path


def test_override_wins_over_file_value(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[physics]\nbasal_friction_angle = 30\n[numerics]\ncfl = 0.2\n", encoding="utf-8")
    s = load_scene(path, overrides=["physics.basal_friction_angle=20", "physics.basal_friction_angle=21"])
    assert s.physics.basal_friction_angle == 21.0  # later overrides win
    assert s.numerics.cfl == 0.2


def test_override_of_unknown_key_is_an_error():
    err = error_of("", ["physics.gravty=9.81"])
    assert_names(err, "physics.gravty = 9.81", "physics.gravty=9.81", "unknown key", "did you mean physics.gravity?")
    assert_names(error_of("", ["phisics.gravity=1"]), "no section [phisics]", "did you mean physics.gravity?")
    assert_names(error_of("", ["basal_friction_angle=20"]), "did you mean physics.basal_friction_angle?")
    assert_names(error_of("", ["physics.gravity"]), "'physics.gravity'", "section.key=value")


def test_invalid_override_value_names_the_override():
    err = error_of("", ["numerics.cfl=0.5"])
    assert_names(err, "numerics.cfl = 0.5", "(set by override 'numerics.cfl=0.5')", "positivity limit")
    err = error_of("", ["physics.gravity=fast"])
    assert_names(err, 'physics.gravity = "fast"', "wrong type (string)")


def test_apply_overrides_returns_a_new_dict():
    data = {"physics": {"gravity": 9.81}}
    out = apply_overrides(data, ["physics.gravity=1.0", "run.end_time=3"])
    assert out == {"physics": {"gravity": 1.0}, "run": {"end_time": 3}}
    assert data == {"physics": {"gravity": 9.81}}
    with pytest.raises(SceneError, match="output.tims"):
        apply_overrides(data, ["output.tims=[1.0]"])


# ---------------------------------------------------------------------------------------------
# The parameter table and the docs
# ---------------------------------------------------------------------------------------------


def test_every_parameter_is_documented():
    keys = [p.key for p in sc.PARAMETERS]
    assert len(keys) == len(set(keys))
    for p in sc.PARAMETERS:
        assert p.doc, p.key
        assert p.enum or p.type in (bool, str) or p.item_type is not None or p.range is not None or p.key in {
            "release.x", "release.y", "release.velocity_x", "release.velocity_y", "release.pore_pressure",
        }, f"{p.key} has no range"
        if p.range is not None and p.item_type is None:
            assert p.default in p.range, p.key  # every default is valid


def test_scenes_md_holds_the_current_reference():
    text = (REPO / "docs" / "SCENES.md").read_text(encoding="utf-8")
    generated = sc.scene_reference_markdown()
    assert generated in text, "docs/SCENES.md is stale: run `python -m warpflow.scene docs/SCENES.md`"
    for p in sc.PARAMETERS:
        assert f"| `{p.name}` |" in generated


# ---------------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------------

finite = dict(allow_nan=False, allow_infinity=False)
IN_RANGE = {
    "physics.basal_friction_angle": st.floats(0, 90, exclude_min=True, exclude_max=True, **finite),
    "physics.gravity": st.floats(1e-6, 1e3, **finite),
    "physics.density_ratio": st.floats(0, 1, exclude_min=True, **finite),
    "numerics.cfl": st.floats(0, 0.25, exclude_min=True, **finite),
    "numerics.dry_tolerance": st.floats(1e-12, 1.0, **finite),
    "terrain.nx": st.integers(3, 10**6),
    "run.end_time": st.floats(1e-6, 1e6, **finite),
    "output.compression": st.integers(0, 9),
}
OUT_OF_RANGE = {
    "physics.basal_friction_angle": st.one_of(st.floats(max_value=0, **finite), st.floats(min_value=90, **finite)),
    "physics.gravity": st.floats(max_value=0, **finite),
    "physics.density_ratio": st.one_of(st.floats(max_value=0, **finite), st.floats(min_value=1, exclude_min=True, **finite)),
    "numerics.cfl": st.one_of(st.floats(max_value=0, **finite), st.floats(min_value=0.25, exclude_min=True, **finite)),
    "terrain.nx": st.integers(max_value=2),
    "output.compression": st.one_of(st.integers(max_value=-1), st.integers(min_value=10)),
}


def nested(values: dict) -> dict:
    out: dict = {}
    for key, value in values.items():
        section, name = key.split(".")
        out.setdefault(section, {})[name] = value
    return out


@settings(max_examples=60, deadline=None)
@given(st.fixed_dictionaries({}, optional=IN_RANGE))
def test_in_range_values_parse_and_round_trip(values):
    s = parse_scene(nested(values))
    for key, value in values.items():
        section, name = key.split(".")
        assert getattr(getattr(s, section), name) == value
    assert parse_scene(s.to_toml()) == s


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(sorted(OUT_OF_RANGE)).flatmap(lambda k: st.tuples(st.just(k), OUT_OF_RANGE[k])))
def test_out_of_range_values_are_refused_naming_the_key(key_value):
    key, value = key_value
    err = error_of(nested({key: value}))
    assert err.key == key
    assert_names(err, f"{key} = ", "out of range", "allowed:")
    # and the same through an override
    err = error_of("", [f"{key}={value!r}"])
    assert err.key == key


def test_round_trip_keeps_every_float_exactly():
    values = {"release": {"x": 0.1 + 0.2, "height": 1e-300, "velocity_x": -1.5e17}}
    s = parse_scene(values)
    assert parse_scene(s.to_toml()).release == s.release


@settings(max_examples=60, deadline=None)
@given(st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=40))
def test_any_path_text_round_trips(text):
    s = parse_scene({"terrain": {"path": text}, "release": {"path": text}})
    assert s.terrain.path == sc.resolve_path(text, Path.cwd())
    assert parse_scene(s.to_toml()) == s


def test_the_example_in_scenes_md_is_a_valid_scene():
    text = (REPO / "docs" / "SCENES.md").read_text(encoding="utf-8")
    blocks = text.split("```toml\n")[1:]
    assert blocks
    for block in blocks:
        toml = block.split("```")[0]
        s = parse_scene(toml, source=str(REPO / "docs" / "example.toml"))
        if "[terrain]" in toml:
            assert s.terrain.path == str(REPO / "docs" / "dems" / "valley.tif")
