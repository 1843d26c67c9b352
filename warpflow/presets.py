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


# The numbers are from docs/accuracy.csv (scripts/tradeoff.py, 2026-12-14, 2-core CPU, CPU time of the
# time stepping). "paper" = the paper's numerics, minmod, RK2, CFL 0.1, float32, on the same grid; the
# ratios are at the paper's grid of each problem (Mangeney N = 480, smooth waves N = 400, chute 161 x 73).
PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset(
        "fast",
        ("numerics.limiter=minmod", "numerics.integrator=rk2", "numerics.cfl=0.25", "numerics.precision=float32"),
        "the paper's scheme at the largest CFL number the scene allows: L1 error 0.996 / 0.956 / 1.03 x the "
        "paper's (Mangeney / smooth waves / chute) for 0.41 / 0.41 / 0.54 x its CPU time (fourth session); on the front at "
        "every grid of the Mangeney and smooth problems and at 2 of the 4 chute grids (balanced at the "
        "others). The error changes by at most 6% between CFL 0.1 and 0.5 on all three problems; runs "
        "stayed stable to 0.5, lost accuracy at 0.75 and the chute blew up at 1.0",
    ),
    Preset(
        "balanced",
        ("numerics.limiter=generalized_minmod", "numerics.theta=1.5", "numerics.integrator=rk2", "numerics.cfl=0.2",
         "numerics.precision=float32"),
        "a sharper limiter for a quarter more steps than fast: L1 0.676 / 0.769 / 0.84 x the paper's for 0.54 / "
        "0.51 / 0.57 x its CPU time (fourth session); on the front at every grid of the Mangeney problem and of the chute and "
        "at four of the five of the smooth problem; more accurate (0.55-0.91 x) and cheaper (0.45-0.59 x) than "
        "the paper's numerics on every grid of every problem",
    ),
    Preset(
        "reference",
        ("numerics.limiter=mc", "numerics.integrator=rk2", "numerics.cfl=0.1", "numerics.precision=float64",
         "numerics.cuda_fast_math=false"),
        "the most accurate settings measured on the 1-D problems, for verification: L1 0.642 / 0.736 / 1.32 x "
        "the paper's for 1.21 / 1.13 / 1.30 x its CPU time (fourth session); the lowest error of all settings "
        "(or tied) on every grid of the Mangeney and smooth problems (float64 removes the float32 round-off "
        "floor). On the chute (full physics) it is now worse than the paper's numerics (1.32 x, cause not "
        "isolated): use balanced there (0.84 x). "
        "RK3 is not used: it never lowered the error (and in float32 its stage weights drift the mass). "
        "IEEE arithmetic on CUDA too (no fast math)",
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
