"""A scene from a DEM and a release alone: ``warpflow run --dem DEM --release RELEASE``.

`scene_from_dem` fills in everything a scene file would say with the defaults below (and the
scene defaults of docs/SCENES.md for the rest), applies ``--set`` overrides, and validates the
result like a scene file. The CLI prints the scene it built and every run writes it to
``OUTDIR/scene.toml``, so ``warpflow run OUTDIR/scene.toml`` repeats the run and the file is a
starting point for a scene of one's own.

Defaults of a quick scene (on top of the scene defaults):

* ``terrain.kind = "dem"``, ``terrain.path`` = the DEM (absolute);
* ``release.kind = "raster"`` (thickness raster), or ``"polygon"`` for ``.geojson``, ``.json`` and
  ``.shp`` files (uniform ``release.height``, default `POLYGON_HEIGHT`, or ``release.volume``);
  ``release.thickness_direction = "vertical"``, the convention of GIS thickness rasters;
* ``physics.model`` = ``model`` (granular or fluid);
* ``run.end_time`` = `END_TIME` s; ``output.interval`` = a tenth of ``run.end_time`` unless set;
* ``output.maps`` = every map (GeoTIFFs and deposit.png).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from .scene import MapKind, Scene, SceneError, parse_scene

END_TIME = 300.0  # s
POLYGON_HEIGHT = 1.0  # m, uniform release thickness inside a polygon unless release.height/volume is set
POLYGON_SUFFIXES = (".geojson", ".json", ".shp")
QUICK_MODELS = ("granular", "fluid")
SOURCE = "<warpflow run --dem>"


def release_kind_of(path: str | os.PathLike[str]) -> str:
    """"polygon" for GeoJSON / shapefile names, else "raster"."""
    return "polygon" if Path(path).suffix.lower() in POLYGON_SUFFIXES else "raster"


def _overridden(overrides: Iterable[str]) -> set[str]:
    return {item.partition("=")[0].strip() for item in overrides}


def scene_from_dem(dem: str | os.PathLike[str], release: str | os.PathLike[str] | Mapping, model: str = "granular",
                   overrides: Iterable[str] = ()) -> Scene:
    """The scene of ``warpflow run --dem DEM --release RELEASE [--model M] [--set k=v ...]``.

    ``release`` is a thickness raster or polygon file, or (from Python) a whole ``[release]``
    table such as ``{"kind": "paraboloid", "x": ..., "y": ..., "radius_x": 55.0, "height": 30.0}``.
    Paths are resolved against the current directory. Files are not opened here (the run reads
    them and reports a bad file). Raises SceneError for a bad model or override."""
    overrides = [overrides] if isinstance(overrides, str) else list(overrides)
    model = str(model)
    if model not in QUICK_MODELS:
        raise SceneError(f"--model {model!r} is not a model of a quick scene",
                         allowed="granular or fluid (for the two-phase models write a scene file, or add "
                                 "--set physics.model=two_phase)")
    if isinstance(release, Mapping):
        kind, table = str(release.get("kind", "")), {"thickness_direction": "vertical", **release}
    else:
        kind = release_kind_of(release)
        table = {"kind": kind, "path": os.path.abspath(os.fspath(release)), "thickness_direction": "vertical"}
    data = {
        "terrain": {"kind": "dem", "path": os.path.abspath(os.fspath(dem))},
        "release": table,
        "physics": {"model": model},
        "run": {"end_time": END_TIME},
        "output": {"maps": [m.value for m in MapKind]},
    }
    if kind == "polygon" and "height" not in table:
        table["height"] = POLYGON_HEIGHT
    scene = parse_scene(data, overrides=overrides, source=SOURCE, base_dir=os.getcwd())
    if "output.interval" not in _overridden(overrides):
        interval = scene.run.end_time / 10.0
        scene = scene.replace(**{"output.interval": interval})
    return scene


def describe(scene: Scene, outdir: str | os.PathLike[str] = "OUTDIR") -> str:
    """What the CLI prints before a quick run: a line and the complete scene TOML."""
    kept = os.path.join(os.fspath(outdir), "scene.toml")
    return (f"warpflow: scene built from --dem/--release with these defaults (written to {kept}; edit it and "
            f"run `warpflow run {kept} -o ...` to change any of them):\n" + scene.to_toml())


def scene_for_run_args(args) -> Scene | None:
    """The quick scene for parsed ``warpflow run`` arguments, or None when a SCENE file is given.

    Exactly one of SCENE and --dem; --release needs --dem and --dem needs --release; --model goes
    with --dem (a scene file sets physics.model itself). Violations are SceneErrors (exit 2)."""
    scene_file = getattr(args, "scene", None)
    dem = getattr(args, "dem", None)
    release = getattr(args, "release", None)
    model = getattr(args, "model", None)
    if scene_file is not None and dem is not None:
        raise SceneError(f"both a scene file ({scene_file!r}) and --dem ({dem!r}) were given",
                         allowed="exactly one of them: `warpflow run SCENE.toml -o OUTDIR` or "
                                 "`warpflow run --dem DEM --release RELEASE -o OUTDIR`")
    if scene_file is None and dem is None:
        raise SceneError("neither a scene file nor --dem was given",
                         allowed="exactly one of them: `warpflow run SCENE.toml -o OUTDIR` or "
                                 "`warpflow run --dem DEM --release RELEASE -o OUTDIR`")
    if dem is None:
        extra = [name for name, value in (("--release", release), ("--model", model)) if value is not None]
        if extra:
            raise SceneError(f"{' and '.join(extra)} {'go' if len(extra) > 1 else 'goes'} with --dem, but a scene "
                             f"file ({scene_file!r}) was given",
                             allowed="a scene file sets the release and physics.model itself; override them with "
                                     "--set release.path=... or --set physics.model=...")
        return None
    if release is None:
        raise SceneError(f"--dem {dem!r} was given without --release",
                         allowed="--release RELEASE: a thickness raster (GeoTIFF, ASCII grid) or a polygon file "
                                 "(.geojson, .json, .shp)")
    return scene_from_dem(dem, release, model or "granular", getattr(args, "overrides", ()) or ())


__all__ = ["scene_from_dem", "scene_for_run_args", "describe", "release_kind_of", "END_TIME", "POLYGON_HEIGHT"]
