"""Accuracy presets: ``--accuracy fast | balanced | reference`` (docs/ACCURACY.md).

A preset is a short list of ``[numerics]`` scene overrides picked from the speed/accuracy front
that ``scripts/tradeoff.py`` measured on three reference problems (the Mangeney granular dam
break, a smooth wave problem, the paper's curved chute with full physics). It leaves the grid
and the physics alone: the grid belongs to the terrain (``terrain.dx`` / ``terrain.resolution``)
and is the largest lever on accuracy, and the physics is the user's model choice.

The preset is applied before the user's overrides, so ``--set`` always wins::

    warpflow run scene.toml -o out --accuracy fast --set numerics.cfl=0.2

From Python, put the preset's overrides first::

    from warpflow.presets import preset_overrides
    scene = load_scene("scene.toml", overrides=[*preset_overrides("balanced"), "run.end_time=60"])

This module imports only the standard library and warpflow.scene.
"""

from __future__ import annotations

from dataclasses import dataclass

from .scene import SceneError

__all__ = ["Preset", "PRESETS", "PRESET_NAMES", "preset_overrides"]


@dataclass(frozen=True)
class Preset:
    """A named set of scene overrides and the measurements it was chosen from."""

    name: str
    overrides: tuple[str, ...]
    measured: str  # where it sits on the front of docs/ACCURACY.md, in numbers


# The numbers are from docs/accuracy.csv (scripts/tradeoff.py; 2-core CPU, CPU time of the time
# stepping; "paper" = minmod, RK2, CFL 0.1, float32 on the same grid).
PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset(
        "fast",
        ("numerics.limiter=minmod", "numerics.integrator=rk2", "numerics.cfl=0.25", "numerics.precision=float32"),
        "PROVISIONAL",
    ),
    Preset(
        "balanced",
        ("numerics.limiter=generalized_minmod", "numerics.theta=1.5", "numerics.integrator=rk2", "numerics.cfl=0.2",
         "numerics.precision=float32"),
        "PROVISIONAL",
    ),
    Preset(
        "reference",
        ("numerics.limiter=mc", "numerics.integrator=rk2", "numerics.cfl=0.1", "numerics.precision=float64"),
        "PROVISIONAL",
    ),
)}

PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)


def preset_overrides(name: str) -> list[str]:
    """The ``section.key=value`` overrides of the preset ``name`` (SceneError naming the allowed
    names if there is none)."""
    try:
        return list(PRESETS[name].overrides)
    except KeyError:
        raise SceneError("is not an accuracy preset", subject=f"--accuracy {name!r}",
                         allowed=", ".join(PRESET_NAMES) + " (docs/ACCURACY.md)") from None
