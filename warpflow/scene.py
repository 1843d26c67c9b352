"""Scene configuration: a TOML file mirrored by frozen dataclasses.

Every parameter is declared once, as a field of its section's dataclass, together with its
unit, paper symbol, valid range (or the Enum of its choices) and a one-line description.
`PARAMETERS` is read off those declarations; the validation, the TOML writer and the key
tables of docs/SCENES.md (`scene_reference_markdown()`) all come from it, so they cannot drift.

    scene = load_scene("my_scene.toml", overrides=["physics.basal_friction_angle=20"])
    scene.physics.basal_friction_angle      # 20.0
    scene.to_toml()                         # a complete, commented record of the run

Errors are `SceneError` (a `ValueError`) with a one-paragraph message naming the file, the key
as `section.key`, the offending value and what is allowed.

This module imports only the standard library (no Warp, rasterio, h5py or pyvista).
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import importlib.resources
import json
import math
import os
import re
import sys
import tomllib
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

__all__ = [
    "SceneError",
    "Scene",
    "TerrainConfig",
    "ReleaseConfig",
    "PhysicsConfig",
    "NumericsConfig",
    "RunConfig",
    "OutputConfig",
    "Param",
    "Range",
    "PARAMETERS",
    "SECTIONS",
    "CROSS_FIELD_RULES",
    "CFL_POSITIVITY_LIMIT",
    "parameter",
    "load_scene",
    "parse_scene",
    "default_scene",
    "embedded_scene",
    "embedded_scene_names",
    "scene_to_toml",
    "apply_overrides",
    "resolve_path",
    "scene_reference_markdown",
    # choices
    "TerrainKind",
    "ReleaseKind",
    "ThicknessDirection",
    "Model",
    "EarthPressure",
    "PressureForm",
    "FluidFriction",
    "NavierScaling",
    "Limiter",
    "Integrator",
    "Flux",
    "Precision",
    "Boundary",
    "Progress",
    "OutputField",
    "MapKind",
]

#: Largest Courant number for which minmod + KT stays positive per Euler stage in 2-D
#: (MODEL.md §9 finding 15); SSP-RK keeps it, being a convex combination of Euler stages.
CFL_POSITIVITY_LIMIT = 0.25


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------

_NO_VALUE = object()


class SceneError(ValueError):
    """An invalid scene. The message is one paragraph:

    ``scene 'x.toml': physics.basal_friction_angle = 95.0 is out of range; allowed: 0 < value < 90 (degrees)``

    Attributes: ``key`` ("section.key", or the section name, or None), ``value`` (the offending
    value, or None), ``allowed`` (text), ``source`` (file or "<string>", or None).
    """

    def __init__(
        self,
        problem: str,
        *,
        key: str | None = None,
        value: Any = _NO_VALUE,
        allowed: str | None = None,
        source: str | None = None,
        origin: str | None = None,
        subject: str | None = None,
    ):
        self.problem = problem
        self.subject = subject
        self.key = key
        self._value = value
        self.allowed = allowed
        self.source = source
        self.origin = origin
        super().__init__(self._compose())

    @property
    def value(self) -> Any:
        return None if self._value is _NO_VALUE else self._value

    def _compose(self) -> str:
        text = ""
        if self.source:
            text += f"scene {self.source!r}: "
        subject = self.subject
        if subject is None and self.key is not None and self._value is not _NO_VALUE:
            subject = f"{self.key} = {_format_value(self._value)}"
        if subject:
            text += subject
            if self.origin:
                text += f" (set by override {self.origin!r})"
            text += " "
        text += self.problem
        if self.allowed:
            text += f"; allowed: {self.allowed}"
        return text.replace("\r", " ").replace("\n", " ")  # one paragraph

    def _with(self, **changes: Any) -> SceneError:
        fields = dict(
            key=self.key, value=self._value, allowed=self.allowed, source=self.source,
            origin=self.origin, subject=self.subject,
        )
        fields.update(changes)
        return SceneError(self.problem, **fields)


# --------------------------------------------------------------------------------------------
# Choices
# --------------------------------------------------------------------------------------------


class TerrainKind(enum.StrEnum):
    DEM = "dem"
    FLAT = "flat"
    INCLINED_PLANE = "inclined_plane"
    CURVED_CHUTE = "curved_chute"
    PARABOLIC_BOWL = "parabolic_bowl"
    RUGGED = "rugged"


class ReleaseKind(enum.StrEnum):
    PARABOLOID = "paraboloid"
    CYLINDER = "cylinder"
    RASTER = "raster"
    POLYGON = "polygon"
    CHUTE_CAP = "chute_cap"
    NONE = "none"


class ThicknessDirection(enum.StrEnum):
    NORMAL = "normal"
    VERTICAL = "vertical"


class Model(enum.StrEnum):
    GRANULAR = "granular"
    FLUID = "fluid"
    TWO_PHASE = "two_phase"
    FULL = "full"


class EarthPressure(enum.StrEnum):
    HYDROSTATIC = "hydrostatic"
    SAVAGE_HUTTER = "savage_hutter"


class PressureForm(enum.StrEnum):
    CONSERVATIVE = "conservative"
    POTENTIAL = "potential"


class FluidFriction(enum.StrEnum):
    NONE = "none"
    MANNING = "manning"
    NAVIER = "navier"


class NavierScaling(enum.StrEnum):
    OVER_NR = "over_NR"
    LITERAL = "literal"


class Limiter(enum.StrEnum):
    FIRST_ORDER = "first_order"
    MINMOD = "minmod"
    GENERALIZED_MINMOD = "generalized_minmod"
    MC = "mc"


class Integrator(enum.StrEnum):
    RK2 = "rk2"
    RK3 = "rk3"


class Flux(enum.StrEnum):
    KT = "kt"
    CENTRAL_UPWIND = "central_upwind"


class Precision(enum.StrEnum):
    FLOAT32 = "float32"
    FLOAT64 = "float64"


class Boundary(enum.StrEnum):
    OPEN = "open"
    WALL = "wall"


class Progress(enum.StrEnum):
    AUTO = "auto"
    ALWAYS = "always"
    NEVER = "never"


class OutputField(enum.StrEnum):
    DEPTH = "depth"
    VELOCITY_X = "velocity_x"
    VELOCITY_Y = "velocity_y"
    SPEED = "speed"
    MOMENTUM_X = "momentum_x"
    MOMENTUM_Y = "momentum_y"
    SOLID_FRACTION = "solid_fraction"
    PORE_PRESSURE = "pore_pressure"
    FREE_SURFACE = "free_surface"


class MapKind(enum.StrEnum):
    DEPOSIT_DEPTH = "deposit_depth"
    MAX_DEPTH = "max_depth"
    MAX_SPEED = "max_speed"
    MAX_PRESSURE = "max_pressure"
    ARRIVAL_TIME = "arrival_time"
    DEPOSIT_PNG = "deposit_png"


# --------------------------------------------------------------------------------------------
# Declaring a parameter
# --------------------------------------------------------------------------------------------


def _number(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


@dataclass(frozen=True)
class Range:
    """A closed, open or half-open interval; None means unbounded on that side."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def __contains__(self, value: float) -> bool:
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and (value >= self.high if self.high_open else value > self.high):
            return False
        return True

    def describe(self, what: str = "value") -> str:
        lo = None if self.low is None else f"{_number(self.low)} {'<' if self.low_open else '<='} "
        hi = None if self.high is None else f" {'<' if self.high_open else '<='} {_number(self.high)}"
        if lo and hi:
            return f"{lo}{what}{hi}"
        if lo:
            return f"{what} {'>' if self.low_open else '>='} {_number(self.low)}"
        if hi:
            return f"{what}{hi}"
        return f"any finite {what}"


def _positive() -> Range:
    return Range(0, None, low_open=True)


def _non_negative() -> Range:
    return Range(0)


def _unit_interval() -> Range:
    return Range(0, 1)


def _open_angle() -> Range:
    return Range(0, 90, low_open=True, high_open=True)


@dataclass(frozen=True)
class _Spec:
    unit: str
    symbol: str
    range: Range | None
    doc: str
    note: str
    is_path: bool
    lengths: tuple[int, ...] | None


def _param(
    default: Any,
    doc: str,
    *,
    unit: str = "",
    symbol: str = "",
    range: Range | None = None,
    note: str = "",
    is_path: bool = False,
    lengths: tuple[int, ...] | None = None,
) -> Any:
    """A dataclass field carrying its unit, paper symbol, valid range and description."""
    spec = _Spec(unit, symbol, range, doc, note, is_path, lengths)
    return field(default=default, metadata={"param": spec})


@dataclass(frozen=True)
class Param:
    """One scene parameter, as declared on its section's dataclass."""

    section: str
    name: str
    type: Any  # float, int, bool, str, an Enum class, tuple[float, ...] or tuple[SomeEnum, ...]
    default: Any
    unit: str
    symbol: str
    range: Range | None
    doc: str
    note: str = ""
    is_path: bool = False
    lengths: tuple[int, ...] | None = None

    @property
    def key(self) -> str:
        return f"{self.section}.{self.name}"

    @property
    def item_type(self) -> Any:
        """Element type of a list parameter, else None."""
        if typing.get_origin(self.type) is tuple:
            return typing.get_args(self.type)[0]
        return None

    @property
    def enum(self) -> type[enum.Enum] | None:
        """The Enum of the choices (of the items, for a list), else None."""
        t = self.item_type or self.type
        return t if isinstance(t, type) and issubclass(t, enum.Enum) else None

    @property
    def choices(self) -> tuple[str, ...]:
        return tuple(m.value for m in self.enum) if self.enum else ()

    def type_name(self) -> str:
        item = self.item_type
        if item is not None:
            return "list of choices" if self.enum else f"list of {_TYPE_NAMES[item]}"
        return "choice" if self.enum else _TYPE_NAMES[self.type]

    def allowed(self, with_unit: bool = True) -> str:
        """What is allowed, as said in error messages (and, without the unit, in docs/SCENES.md)."""
        unit = f" ({self.unit})" if self.unit and with_unit else ""
        if self.enum and self.item_type is not None:
            text = "a list of distinct names from " + ", ".join(json.dumps(c) for c in self.choices)
        elif self.enum:
            text = "one of " + ", ".join(json.dumps(c) for c in self.choices)
        elif self.type is bool:
            text = "true or false"
        elif self.type is str:
            text = "a file path (relative to the scene file), or \"\"" if self.is_path else "a string"
        elif self.item_type is not None:
            n = " or ".join(str(n) for n in self.lengths) + " " if self.lengths else ""
            what = "numbers" if self.item_type is float else "integers"
            text = f"a list of {n}{what}"
            if self.range:
                text += f", each {self.range.describe('item')}"
            text += unit
        else:
            text = (self.range or Range()).describe() + unit
            if self.type is int and with_unit:
                text += ", an integer"
        if self.note:
            text += f" ({self.note})"
        return text


_TYPE_NAMES = {float: "float", int: "integer", bool: "boolean", str: "string"}


# --------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------


class _Section:
    """Base of the section dataclasses: coerces and validates each field on construction."""

    section: ClassVar[str]

    def __post_init__(self) -> None:
        for p in _section_params(type(self)):
            object.__setattr__(self, p.name, _coerce(p, getattr(self, p.name)))

    def to_dict(self) -> dict[str, Any]:
        return {p.name: _plain(getattr(self, p.name)) for p in _section_params(type(self))}


@dataclass(frozen=True)
class TerrainConfig(_Section):
    section: ClassVar[str] = "terrain"

    kind: TerrainKind = _param(
        TerrainKind.CURVED_CHUTE, "terrain source: a DEM raster or one of the synthetic terrains"
    )
    path: str = _param(
        "",
        'DEM raster (GeoTIFF or ASCII grid) for kind = "dem"; stored as an absolute path',
        is_path=True,
    )
    nx: int = _param(161, "grid points in x of a synthetic terrain", range=Range(3))
    ny: int = _param(73, "grid points in y of a synthetic terrain", range=Range(3))
    dx: float = _param(
        0.05, "grid spacing of a synthetic terrain (Δx = Δy)", unit="m", symbol="Δ", range=_positive()
    )
    slope_deg: float = _param(
        30.0,
        "inclination of inclined_plane; base slope of rugged",
        unit="degrees",
        symbol="θ",
        range=Range(0, 89.9),
    )
    bowl_curvature: float = _param(
        0.05, "parabolic_bowl z_b = bowl_curvature · r²", unit="1/m", range=_positive()
    )
    length_scale: float = _param(
        0.1,
        "metres per paper unit of the curved_chute geometry (MODEL §1.1, §6.1)",
        unit="m",
        symbol="L",
        range=_positive(),
    )
    rugged_amplitude: float = _param(
        5.0, "amplitude of the random relief of rugged", unit="m", range=_non_negative()
    )
    seed: int = _param(0, "random seed of rugged", range=_non_negative())
    crop: tuple[float, ...] = _param(
        (),
        "[xmin, ymin, xmax, ymax] window cut from the DEM, in its CRS units; [] = whole raster",
        unit="m",
        lengths=(0, 4),
    )
    resolution: float = _param(
        0.0, "resample the DEM to this spacing; 0 = keep", unit="m", range=_non_negative()
    )
    smoothing_passes: int = _param(
        0, "passes of a 3×3 smoothing filter over the DEM (MODEL §9 finding 16)", range=_non_negative()
    )


@dataclass(frozen=True)
class ReleaseConfig(_Section):
    section: ClassVar[str] = "release"

    kind: ReleaseKind = _param(
        ReleaseKind.CHUTE_CAP,
        "initial mass: paraboloid/cylinder at (x, y), a thickness raster, a polygon (GeoJSON or "
        "shapefile) of uniform height or volume, the chute's parabolic cap (MODEL §6.1), or none",
    )
    x: float = _param(
        0.8,
        "centre x; for chute_cap the surface arc length ξ_0 from x = 0 (MODEL A30)",
        unit="m",
        symbol="X_0, ξ_0",
    )
    y: float = _param(1.8, "centre y", unit="m", symbol="Y_0, η_0")
    radius_x: float = _param(
        0.4, "semi-axis in x (for chute_cap along the arc length)", unit="m", range=_positive()
    )
    radius_y: float = _param(0.0, "semi-axis in y; 0 = radius_x", unit="m", range=_non_negative())
    height: float = _param(
        0.261081,
        "thickness at the centre (paraboloid, chute_cap) or everywhere (cylinder, polygon)",
        unit="m",
        symbol="h_0",
        range=_positive(),
    )
    path: str = _param(
        "",
        'raster of the initial thickness for kind = "raster", polygon file (.geojson, .json, .shp) '
        'for kind = "polygon"; stored as an absolute path',
        is_path=True,
    )
    thickness_direction: ThicknessDirection = _param(
        ThicknessDirection.NORMAL,
        "height and raster thickness are measured normal to the bed or vertically",
    )
    volume: float = _param(
        0.0, "release volume; 0 = as given, > 0 rescales the thickness to it (polygon: a uniform "
        "thickness of this volume instead of height)", unit="m^3",
        symbol="V", range=_non_negative(),
    )
    solid_fraction: float = _param(
        0.5, "initial solid volume fraction", symbol="ν^s|_0", range=_unit_interval()
    )
    velocity_x: float = _param(0.0, "initial velocity, x component", unit="m/s", symbol="v_X|_0")
    velocity_y: float = _param(0.0, "initial velocity, y component", unit="m/s", symbol="v_Y|_0")
    pore_pressure: float = _param(
        0.001, "initial extra pore-fluid pressure, in units of ρ^f g H", symbol="e^f|_0"
    )
    stress: float = _param(
        0.1,
        "initial hypoplastic stress per diagonal component (MODEL A23)",
        symbol="Z_ii|_0",
        range=_non_negative(),
    )

    @property
    def semi_axis_y(self) -> float:
        """radius_y, or radius_x where radius_y is 0."""
        return self.radius_y or self.radius_x


@dataclass(frozen=True)
class PhysicsConfig(_Section):
    section: ClassVar[str] = "physics"

    model: Model = _param(
        Model.GRANULAR,
        "granular (Savage–Hutter, MODEL §10), fluid (shallow water), two_phase or full (§4)",
    )
    pore_pressure: bool = _param(False, "evolve the extra pore-fluid pressure e^f (MODEL §4.4)")
    hypoplasticity: bool = _param(False, "evolve the hypoplastic intergranular stress Z (MODEL §4.5)")
    curvature: bool = _param(True, "include the centrifugal curvature term κ (MODEL A5)")
    curvature_cap: float = _param(
        2.0,
        "bound on the concave curvature term: κ/g >= -cap · c (0 = none); guards noisy DEMs (MODEL §9 finding 16)",
        symbol="κ_max",
        range=_non_negative(),
    )
    gravity: float = _param(
        9.81, "gravitational acceleration; 1.0 for a scene in scaled units", unit="m/s^2",
        symbol="g", range=_positive(),
    )
    basal_friction_angle: float = _param(
        23.0, "Coulomb basal friction angle", unit="degrees", symbol="δ_b", range=_open_angle()
    )
    internal_friction_angle: float = _param(
        30.0, "internal friction angle", unit="degrees", symbol="φ_int", range=_open_angle()
    )
    earth_pressure: EarthPressure = _param(
        EarthPressure.HYDROSTATIC,
        "lateral pressure coefficient: K = 1, or Savage–Hutter active/passive (MODEL §10)",
    )
    pressure_form: PressureForm = _param(
        PressureForm.CONSERVATIVE,
        "paper's pressure terms, or energy-consistent −g J h ∇_s(z_b + c h) (MODEL §9 finding 6 (iv))",
    )
    fluid_friction: FluidFriction = _param(FluidFriction.NONE, "basal friction of the fluid")
    manning_n: float = _param(
        0.03, "Manning roughness (fluid_friction = \"manning\")", unit="s m^-1/3", symbol="n",
        range=_non_negative(),
    )
    navier_coefficient: float = _param(
        0.0, "Navier slip rate (fluid_friction = \"navier\")", unit="1/s", symbol="k",
        range=_non_negative(),
    )
    # Two-phase and full model (MODEL §6.5 Table A), dimensionless unless a unit is given.
    density_ratio: float = _param(
        1.06 / 2.65, "fluid over solid density ρ^f/ρ^s", symbol="α_ρ",
        range=Range(0, 1, low_open=True),
    )
    drag_coefficient: float = _param(
        6.0, "interphase drag coefficient", symbol="c_D", range=_non_negative()
    )
    viscous_number: float = _param(
        200.0, "viscous number ρ^f H √(gL)/μ^f", symbol="N_R", range=_positive()
    )
    navier_number: float = _param(
        20.0, "fluid basal Navier friction number", symbol="ϑ_b^f", range=_non_negative()
    )
    navier_scaling: NavierScaling = _param(
        NavierScaling.OVER_NR, "Navier term enters as ϑ_b^f/N_R, or literally (MODEL A3)"
    )
    euler: float = _param(
        0.0, "extra pore pressure in the pressure gradients", symbol="Eu", range=_non_negative()
    )
    euler_basal: float = _param(
        0.0, "extra pore pressure in the basal Coulomb friction", symbol="Eu|_b", range=_non_negative()
    )
    hypoplastic_number: float = _param(
        0.0, "hypoplastic stress number", symbol="N_Z", range=_non_negative()
    )
    permeability: float = _param(
        1e-13, "permeability", unit="m^2", symbol="k_0", range=_positive()
    )
    compressibility: float = _param(
        1.0, "compressibility coefficient", symbol="a_D", range=_positive()
    )
    critical_solid_fraction: float = _param(
        0.62, "critical-state solid fraction", symbol="ν_C", range=Range(0, 1, True, True)
    )
    max_solid_fraction: float = _param(
        0.75, "maximum packing solid fraction (MODEL A32)", symbol="ν_max",
        range=Range(0, 1, low_open=True),
    )
    grain_scale: float = _param(
        1e-4, "grain scale (MODEL A38)", unit="m", symbol="δ_P", range=_positive()
    )
    dilatancy_k1: float = _param(
        1.1, "dilatancy tan ψ = κ_1 (ν^s − κ_2 ν_eq)", symbol="κ_1", range=_non_negative()
    )
    dilatancy_k2: float = _param(
        15.0, "dilatancy tan ψ = κ_1 (ν^s − κ_2 ν_eq) (MODEL A14)", symbol="κ_2", range=_non_negative()
    )
    fluid_viscosity_diffusion: float = _param(
        0.01, "fluid viscosity in the pore-pressure diffusivity", unit="Pa s", symbol="μ^f",
        range=_positive(),
    )
    stiffness: float = _param(
        0.01, "hypoplastic stiffness", symbol="a_Z^0", range=_non_negative()
    )
    f_s0: float = _param(0.01, "hypoplastic stiffness factor", symbol="f_s0", range=_non_negative())
    f_D0: float = _param(1.0, "hypoplastic density factor", symbol="f_D0", range=_non_negative())
    exponent_e0: float = _param(0.1, "exponent of f_D (MODEL A20)", symbol="e_0", range=_non_negative())
    exponent_pe0: float = _param(
        1.1, "exponent of f_s (MODEL A20)", symbol="p_e0", range=_non_negative()
    )
    exponent_pn: float = _param(0.3, "barotropy exponent", symbol="p_n", range=_non_negative())
    sigma0: float = _param(
        1e-3, "effective-stress floor in 1/α_D (MODEL A15)", symbol="σ_0", range=_non_negative()
    )
    length_scale: float = _param(
        0.1, "length (= thickness) scale of the dimensionless numbers (MODEL §1.1)", unit="m",
        symbol="L = H", range=_positive(),
    )
    # MODEL §9 guards.
    buoyancy_reduced_centrifugal: bool = _param(
        True, "buoyancy-reduced centrifugal term in the normal stress (MODEL §9 finding 7)"
    )
    pore_pressure_in_wave_speed: bool = _param(
        True, "include Eu e in the local wave speed (MODEL §9 finding 8)"
    )
    clamp_pore_pressure: bool = _param(
        True, "clamp e to keep total pore pressure and σ_b ≥ 0 (MODEL §9 finding 10)"
    )
    tension_cap: bool = _param(
        True, "cap the hypoplastic tension at tension_theta · p^s (MODEL §9 finding 4)"
    )
    tension_theta: float = _param(
        0.9, "tension cap T_eff = min(T, θ p^s)", symbol="θ", range=Range(0, 1, low_open=True)
    )
    z_ramp_solid_fraction: float = _param(
        0.3, "ramp the Z terms to zero below this solid fraction (MODEL §9 finding 12)",
        symbol="ν_contact", range=_unit_interval(),
    )
    z_normal_flux_correction: bool = _param(
        True, "remove the normal part of the Z-tension flux (MODEL §9 finding 9)"
    )


@dataclass(frozen=True)
class NumericsConfig(_Section):
    section: ClassVar[str] = "numerics"

    cfl: float = _param(
        0.1,
        "Courant number of the time step (0.1 in the paper)",
        symbol="C",
        range=Range(0, CFL_POSITIVITY_LIMIT, low_open=True),
        note="0.25 is the positivity limit of the scheme, MODEL §9 finding 15",
    )
    limiter: Limiter = _param(Limiter.MINMOD, "slope limiter of the reconstruction (MODEL §5.2)")
    theta: float = _param(
        1.5, "generalized_minmod parameter", symbol="θ", range=Range(1, 2)
    )
    integrator: Integrator = _param(Integrator.RK2, "SSP Runge–Kutta time integrator")
    flux: Flux = _param(Flux.KT, "Kurganov–Tadmor or central-upwind numerical flux (MODEL §5.1)")
    precision: Precision = _param(Precision.FLOAT32, "floating-point precision of the kernels")
    dry_tolerance: float = _param(
        1e-4, "depth below which a cell is dry", unit="m", symbol="h_dry", range=_positive()
    )
    velocity_threshold: float = _param(
        0.0,
        "desingularisation depth of velocities and ratios; 0 = 10 · dry_tolerance "
        "(MODEL §9 findings 1, 20)",
        unit="m",
        symbol="q_ε",
        range=_non_negative(),
    )
    static_face_rule: bool = _param(
        True, "no KT diffusion between static cells (MODEL §9 finding 5)"
    )
    max_dt: float = _param(0.0, "cap on the time step; 0 = no cap", unit="s", range=_non_negative())
    boundary_west: Boundary = _param(Boundary.OPEN, "boundary at x = xmin")
    boundary_east: Boundary = _param(Boundary.OPEN, "boundary at x = xmax")
    boundary_south: Boundary = _param(Boundary.OPEN, "boundary at y = ymin")
    boundary_north: Boundary = _param(Boundary.OPEN, "boundary at y = ymax")
    active_region: bool = _param(
        True, "compute only the bounding box of the wet cells plus a halo (identical results)"
    )
    cpu_threads: int = _param(
        0, "CPU worker threads launching bands of rows; 0 = one per core", range=_non_negative()
    )
    cuda_fast_math: bool = _param(
        True, "CUDA kernels compiled with fast math (approximate division, sqrt, exp, pow: "
        "1.45x faster full model, a few ulp less exact); no effect on the CPU"
    )

    @property
    def desingularisation_depth(self) -> float:
        """velocity_threshold, or 10 · dry_tolerance where it is 0 (auto)."""
        return self.velocity_threshold or 10.0 * self.dry_tolerance


@dataclass(frozen=True)
class RunConfig(_Section):
    section: ClassVar[str] = "run"

    end_time: float = _param(
        1.413493,
        "simulated end time (default: t = 14 in the chute's time unit √(L/g), L = 0.1 m)",
        unit="s",
        symbol="t_end",
        range=_positive(),
    )
    max_steps: int = _param(0, "stop after this many steps; 0 = unlimited", range=_non_negative())
    progress: Progress = _param(Progress.AUTO, "progress bar: auto = only on a terminal")
    nan_check_interval: int = _param(
        100, "check the state for NaN every this many steps", unit="steps", range=Range(1)
    )
    checkpoint_interval: float = _param(
        0.0,
        "write a restart checkpoint (OUTDIR/checkpoints/) at the first step after every this much "
        "simulated time; 0 = none. Never shortens dt, so it does not change the results",
        unit="s",
        range=_non_negative(),
    )
    checkpoint_wall_interval: float = _param(
        600.0, "also write a checkpoint after every this many wall-clock seconds; 0 = none", unit="s",
        range=_non_negative(),
    )
    keep_checkpoints: int = _param(2, "checkpoints kept: the newest this many", range=Range(1))


@dataclass(frozen=True)
class OutputConfig(_Section):
    section: ClassVar[str] = "output"

    times: tuple[float, ...] = _param(
        (), "snapshot times, increasing, each in (0, run.end_time]", unit="s", symbol="t",
        range=_positive(),
    )
    interval: float = _param(
        0.0, "also a snapshot every this much simulated time; 0 = none", unit="s",
        range=_non_negative(),
    )
    fields: tuple[OutputField, ...] = _param(
        (OutputField.DEPTH, OutputField.VELOCITY_X, OutputField.VELOCITY_Y),
        "fields written to each snapshot",
    )
    snapshots: bool = _param(True, "write snapshots at times / interval")
    maps: tuple[MapKind, ...] = _param(
        (MapKind.DEPOSIT_DEPTH, MapKind.MAX_DEPTH, MapKind.MAX_SPEED, MapKind.ARRIVAL_TIME),
        "hazard maps written at the end of the run",
    )
    arrival_threshold: float = _param(
        0.01, "depth that counts as arrival for arrival_time", unit="m", range=_positive()
    )
    compression: int = _param(4, "gzip level of the snapshot files", range=Range(0, 9))


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scene:
    """A complete, validated scene. `source` (file path or "<string>") is not part of equality."""

    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    release: ReleaseConfig = field(default_factory=ReleaseConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    numerics: NumericsConfig = field(default_factory=NumericsConfig)
    run: RunConfig = field(default_factory=RunConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    source: str = field(default="<string>", compare=False)

    def __post_init__(self) -> None:
        for name, cls in _SECTION_CLASSES.items():
            if not isinstance(getattr(self, name), cls):
                raise SceneError(f"Scene.{name} must be a {cls.__name__}", key=name)
        for rule in CROSS_FIELD_RULES:
            rule.check(self)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict (str, int, float, bool, lists), as read from TOML."""
        return {name: getattr(self, name).to_dict() for name in SECTIONS}

    def to_toml(self, comments: bool = True) -> str:
        return scene_to_toml(self, comments=comments)

    def replace(self, **changes: Any) -> Scene:
        """A validated copy with changes given as ``**{"physics.basal_friction_angle": 20}``.

        Relative paths are resolved against the current directory, as for overrides."""
        data = self.to_dict()
        for key, value in changes.items():
            p = _lookup_key(key, value)
            data[p.section][p.name] = _plain(value)
            if p.is_path:
                data[p.section][p.name] = resolve_path(data[p.section][p.name], os.getcwd())
        try:
            return _build(data, self.source)
        except SceneError as err:
            raise err._with(source=self.source) from None


_SECTION_CLASSES: dict[str, type[_Section]] = {
    f.name: f.default_factory for f in dataclasses.fields(Scene) if f.name != "source"  # type: ignore[misc]
}
#: Section names in file order.
SECTIONS: tuple[str, ...] = tuple(_SECTION_CLASSES)


def _section_params(cls: type) -> tuple[Param, ...]:
    return _PARAMS_BY_CLASS[cls]


def _read_params(cls: type) -> tuple[Param, ...]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        spec: _Spec = f.metadata["param"]
        out.append(
            Param(
                section=cls.section,
                name=f.name,
                type=hints[f.name],
                default=f.default,
                unit=spec.unit,
                symbol=spec.symbol,
                range=spec.range,
                doc=spec.doc,
                note=spec.note,
                is_path=spec.is_path,
                lengths=spec.lengths,
            )
        )
    return tuple(out)


_PARAMS_BY_CLASS: dict[type, tuple[Param, ...]] = {cls: _read_params(cls) for cls in _SECTION_CLASSES.values()}
#: Every scene parameter, in file order.
PARAMETERS: tuple[Param, ...] = tuple(p for cls in _SECTION_CLASSES.values() for p in _PARAMS_BY_CLASS[cls])
_BY_KEY: dict[str, Param] = {p.key: p for p in PARAMETERS}


def parameter(key: str) -> Param:
    """The declaration of ``"section.key"``."""
    return _lookup_key(key)


# --------------------------------------------------------------------------------------------
# Value checks
# --------------------------------------------------------------------------------------------


def _kind_of(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        return "array"
    if isinstance(value, dict):
        return "table"
    return type(value).__name__


def _wrong_type(p: Param, value: Any, expected: str) -> SceneError:
    return SceneError(
        f"has the wrong type ({_kind_of(value)}); expected {expected}",
        key=p.key, value=value, allowed=p.allowed(),
    )


def _coerce_number(p: Param, t: type, value: Any, whole: Any) -> float | int:
    """int or float; int is accepted for float, bool is never a number."""
    if t is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _wrong_type(p, whole, "a number" if whole is value else "a list of numbers")
        value = float(value)
        if not math.isfinite(value):
            raise SceneError("is not a finite number", key=p.key, value=whole, allowed=p.allowed())
        return value
    if isinstance(value, bool) or not isinstance(value, int):
        raise _wrong_type(p, whole, "an integer" if whole is value else "a list of integers")
    return value


def _coerce_choice(p: Param, e: type[enum.Enum], value: Any, whole: Any) -> enum.Enum:
    if isinstance(value, e):
        return value
    if not isinstance(value, str):
        raise _wrong_type(p, whole, "a string naming a choice" if whole is value else "a list of strings")
    try:
        return e(value)
    except ValueError:
        close = difflib.get_close_matches(value, [m.value for m in e], n=1)
        hint = f" (did you mean {json.dumps(close[0])}?)" if close else ""
        if whole is value:
            problem = f"is not a valid choice{hint}"
        else:
            problem = f"contains {json.dumps(value)}, which is not a valid choice{hint}"
        raise SceneError(problem, key=p.key, value=whole, allowed=p.allowed()) from None


def _coerce(p: Param, value: Any) -> Any:
    """Check the type and range of one value; return it in its canonical form."""
    item = p.item_type
    if item is not None:
        if not isinstance(value, (list, tuple)):
            raise _wrong_type(p, value, "an array")
        if p.lengths and len(value) not in p.lengths:
            raise SceneError(
                f"has {len(value)} items", key=p.key, value=list(value), allowed=p.allowed()
            )
        if p.enum:
            items = tuple(_coerce_choice(p, item, v, value) for v in value)
            if len(set(items)) != len(items):
                raise SceneError("lists a name twice", key=p.key, value=value, allowed=p.allowed())
            return items
        items = tuple(_coerce_number(p, item, v, value) for v in value)
        if p.range and any(v not in p.range for v in items):
            raise SceneError("has an item out of range", key=p.key, value=value, allowed=p.allowed())
        return items
    if p.enum:
        return _coerce_choice(p, p.enum, value, value)
    if p.type is bool:
        if not isinstance(value, bool):
            raise _wrong_type(p, value, "true or false")
        return value
    if p.type is str:
        if not isinstance(value, str):
            raise _wrong_type(p, value, "a string")
        return value
    value = _coerce_number(p, p.type, value, value)
    if p.range is not None and value not in p.range:
        raise SceneError("is out of range", key=p.key, value=value, allowed=p.allowed())
    return value


# --------------------------------------------------------------------------------------------
# Cross-field rules
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Rule:
    text: str  # as listed in docs/SCENES.md
    check: Callable[[Scene], None]


CROSS_FIELD_RULES: list[_Rule] = []


def _rule(text: str) -> Callable[[Callable[[Scene], None]], Callable[[Scene], None]]:
    def register(fn: Callable[[Scene], None]) -> Callable[[Scene], None]:
        CROSS_FIELD_RULES.append(_Rule(text, fn))
        return fn

    return register


@_rule('terrain.kind = "dem" needs terrain.path.')
def _dem_needs_path(s: Scene) -> None:
    if s.terrain.kind is TerrainKind.DEM and not s.terrain.path:
        raise SceneError(
            'is empty, but terrain.kind = "dem" needs a DEM file',
            key="terrain.path", value=s.terrain.path,
            allowed="the path of a DEM raster (GeoTIFF or ASCII grid), relative to the scene file",
        )


@_rule("terrain.crop, when given, has xmin < xmax and ymin < ymax.")
def _crop_ordered(s: Scene) -> None:
    c = s.terrain.crop
    if c and not (c[0] < c[2] and c[1] < c[3]):
        raise SceneError(
            "is not a window", key="terrain.crop", value=list(c),
            allowed="[xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax, or []",
        )


@_rule('release.kind = "raster" or "polygon" needs release.path.')
def _raster_needs_path(s: Scene) -> None:
    if s.release.kind is ReleaseKind.RASTER and not s.release.path:
        raise SceneError(
            'is empty, but release.kind = "raster" needs a thickness raster',
            key="release.path", value=s.release.path,
            allowed="the path of a raster of initial thickness (m), relative to the scene file",
        )
    if s.release.kind is ReleaseKind.POLYGON and not s.release.path:
        raise SceneError(
            'is empty, but release.kind = "polygon" needs a polygon file',
            key="release.path", value=s.release.path,
            allowed="the path of a GeoJSON (.geojson, .json) or ESRI shapefile (.shp) with the release "
                    "polygons, relative to the scene file",
        )


@_rule("release.solid_fraction ≤ physics.max_solid_fraction.")
def _release_packing(s: Scene) -> None:
    if s.release.solid_fraction > s.physics.max_solid_fraction:
        raise SceneError(
            f"exceeds physics.max_solid_fraction = {_format_value(s.physics.max_solid_fraction)}",
            key="release.solid_fraction", value=s.release.solid_fraction,
            allowed=f"0 <= value <= physics.max_solid_fraction ({_format_value(s.physics.max_solid_fraction)})",
        )


@_rule("physics.critical_solid_fraction < physics.max_solid_fraction.")
def _critical_below_max(s: Scene) -> None:
    p = s.physics
    if not p.critical_solid_fraction < p.max_solid_fraction:
        raise SceneError(
            f"is not below physics.max_solid_fraction = {_format_value(p.max_solid_fraction)}",
            key="physics.critical_solid_fraction", value=p.critical_solid_fraction,
            allowed=f"0 < value < physics.max_solid_fraction ({_format_value(p.max_solid_fraction)}), "
            "since f_D divides by ν_max − ν_C (MODEL A20)",
        )


@_rule(
    'physics.pore_pressure and physics.hypoplasticity need physics.model = "two_phase" or "full" '
    "(they are two-phase physics; the single-phase granular and fluid models forbid them)."
)
def _two_phase_switches(s: Scene) -> None:
    p = s.physics
    if p.model in (Model.TWO_PHASE, Model.FULL):
        return
    on = [name for name in ("pore_pressure", "hypoplasticity") if getattr(p, name)]
    if on:
        names = " and ".join(f"physics.{n}" for n in on)
        raise SceneError(
            f"is not allowed with physics.model = {json.dumps(p.model.value)} "
            f"({names} {'need' if len(on) > 1 else 'needs'} the two-phase model)",
            key=f"physics.{on[0]}", value=True,
            allowed=f'{names} = false, or physics.model = "two_phase" or "full"',
        )


@_rule(
    'physics.internal_friction_angle ≥ physics.basal_friction_angle when physics.earth_pressure = '
    '"savage_hutter" (K_act/pass needs φ ≥ δ_b, MODEL §10).'
)
def _savage_hutter_angles(s: Scene) -> None:
    p = s.physics
    if p.earth_pressure is EarthPressure.SAVAGE_HUTTER and p.internal_friction_angle < p.basal_friction_angle:
        raise SceneError(
            f"is below physics.basal_friction_angle = {_format_value(p.basal_friction_angle)} "
            'with physics.earth_pressure = "savage_hutter"',
            key="physics.internal_friction_angle", value=p.internal_friction_angle,
            allowed=f"physics.basal_friction_angle ({_format_value(p.basal_friction_angle)}) <= value < 90 "
            '(degrees), or physics.earth_pressure = "hydrostatic"',
        )


@_rule("output.times are > 0, strictly increasing and ≤ run.end_time.")
def _output_times(s: Scene) -> None:
    times, end = s.output.times, s.run.end_time
    allowed = f"increasing times with 0 < time <= run.end_time ({_format_value(end)} s)"
    for i, t in enumerate(times):
        if t <= 0:
            problem = f"has {_format_value(t)}, which is not after t = 0"
        elif t > end:
            problem = f"has {_format_value(t)}, which is after run.end_time = {_format_value(end)}"
        elif i and t <= times[i - 1]:
            problem = f"is not strictly increasing at {_format_value(t)}"
        else:
            continue
        raise SceneError(problem, key="output.times", value=list(times), allowed=allowed)


# --------------------------------------------------------------------------------------------
# Building a scene from TOML data
# --------------------------------------------------------------------------------------------


def _suggest(word: str, candidates: Iterable[str]) -> str | None:
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return close[0] if close else None


def _unknown_section(name: str, value: Any = _NO_VALUE) -> SceneError:
    """A top-level name that is not a section: a misspelt [section], or a key outside one."""
    allowed = "sections " + _SECTION_LIST
    if value is _NO_VALUE or isinstance(value, Mapping):
        hint = _suggest(name, SECTIONS)
        problem = "is an unknown section" + (f" (did you mean [{hint}]?)" if hint else "")
        return SceneError(problem, key=name, allowed=allowed, subject=f"[{name}]")
    where = [f"{s}.{name}" for s in _KEYS_ANYWHERE.get(name, ())]
    hint = " or ".join(where) or _suggest(name, _BY_KEY)
    problem = "is not in a section" + (f" (did you mean {hint}?)" if hint else "")
    return SceneError(problem, key=name, value=value, allowed=allowed)


def _unknown_key(section: str, name: str, value: Any = _NO_VALUE) -> SceneError:
    names = [p.name for p in _PARAMS_BY_CLASS[_SECTION_CLASSES[section]]]
    hint = _suggest(name, names)
    elsewhere = [f"{s}.{name}" for s in _KEYS_ANYWHERE.get(name, ()) if s != section]
    if elsewhere:
        problem = f"is an unknown key (did you mean {' or '.join(elsewhere)}?)"
    elif hint:
        problem = f"is an unknown key (did you mean {section}.{hint}?)"
    else:
        problem = "is an unknown key"
    if elsewhere or hint:
        allowed = f"the keys of [{section}] listed in docs/SCENES.md"
    else:
        allowed = f"the keys of [{section}]: " + ", ".join(names)
    return SceneError(problem, key=f"{section}.{name}", value=value, allowed=allowed)


def _lookup_key(key: str, value: Any = _NO_VALUE) -> Param:
    if key in _BY_KEY:
        return _BY_KEY[key]
    section, dot, name = key.partition(".")
    if not dot:
        raise _unknown_section(key, value)
    if section not in _SECTION_CLASSES:
        hint = _suggest(key, _BY_KEY)
        raise SceneError(
            f"is an unknown key: there is no section [{section}]"
            + (f" (did you mean {hint}?)" if hint else ""),
            key=key, value=value, allowed="sections " + _SECTION_LIST,
            subject=None if value is not _NO_VALUE else key,
        )
    raise _unknown_key(section, name, value)


_SECTION_LIST = ", ".join(f"[{s}]" for s in SECTIONS)
_KEYS_ANYWHERE: dict[str, list[str]] = {}
for _p in PARAMETERS:
    _KEYS_ANYWHERE.setdefault(_p.name, []).append(_p.section)


def _build(data: Mapping[str, Any], source: str, base_dir: str | None = None) -> Scene:
    """Validate TOML data and build the Scene (errors carry no source yet)."""
    for name, table in data.items():
        if name not in _SECTION_CLASSES:
            raise _unknown_section(name, table)
        if not isinstance(table, Mapping):
            raise SceneError(
                f"has the wrong type ({_kind_of(table)}); expected a table [{name}]",
                key=name, value=table, allowed="sections " + _SECTION_LIST,
            )
        for key, value in table.items():
            if f"{name}.{key}" not in _BY_KEY:
                raise _unknown_key(name, key, value)
    sections = {}
    for name, cls in _SECTION_CLASSES.items():
        table = dict(data.get(name, {}))
        if base_dir is not None:
            for p in _PARAMS_BY_CLASS[cls]:
                if p.is_path and isinstance(table.get(p.name), str):
                    table[p.name] = resolve_path(table[p.name], base_dir)
        sections[name] = cls(**table)
    return Scene(**sections, source=source)


def resolve_path(path: str, base_dir: str | os.PathLike[str]) -> str:
    """Absolute form of a path from a scene file: ``~`` expanded, relative to ``base_dir``;
    "" stays "" (no file)."""
    if not path:
        return ""
    path = os.path.expanduser(path)
    if not os.path.isabs(path):
        path = os.path.join(os.fspath(base_dir), path)
    return os.path.normpath(os.path.abspath(path))


def _toml_or_word(text: str) -> Any:
    """A TOML value; a bare word that is not TOML is a string, also as a list item."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        pass
    if text.startswith("[") and text.endswith("]"):  # output.fields=[depth,speed]
        inner = text[1:-1].strip()
        return [_toml_or_word(item.strip()) for item in inner.split(",")] if inner else []
    return text


def _override_value(p: Param, text: str) -> Any:
    value = _toml_or_word(text)
    if (p.type is str or (p.enum and p.item_type is None)) and not isinstance(value, str):
        return text  # terrain.path=2024 means the file "2024"
    return value


def _parse_overrides(overrides: Iterable[str]) -> list[tuple[Param, Any, str]]:
    out = []
    if isinstance(overrides, str):
        overrides = [overrides]
    for item in overrides:
        key, eq, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not eq or not key:
            raise SceneError(
                f"override {item!r} is not of the form section.key=value",
                allowed="for example physics.basal_friction_angle=20 or output.times=[0.5,1.0]",
            )
        try:
            p = _lookup_key(key, _toml_or_word(text))
        except SceneError as err:
            raise err._with(origin=item) from None
        value = _override_value(p, text)
        if p.is_path and isinstance(value, str):
            value = resolve_path(value, os.getcwd())
        out.append((p, value, item))
    return out


def apply_overrides(data: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """A copy of TOML data with ``section.key=value`` overrides applied (later ones win).

    The value is read as a TOML value (``20``, ``2.5``, ``[0.5, 1.0]``, ``true``, ``"text"``);
    a bare word that is not valid TOML is taken as a string (``numerics.limiter=mc``).
    Relative paths are resolved against the current directory. Unknown keys are errors."""
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in data.items()}
    for p, value, _ in _parse_overrides(overrides):
        table = out.setdefault(p.section, {})
        if not isinstance(table, dict):
            raise SceneError(
                f"has the wrong type ({_kind_of(table)}); expected a table [{p.section}]",
                key=p.section, value=table, allowed="sections " + _SECTION_LIST,
            )
        table[p.name] = value
    return out


def _syntax_error_text(err: tomllib.TOMLDecodeError, text: str) -> str:
    """'TOML syntax error at line 3, column 5 (Invalid value); the line reads ...'."""
    message = str(err)
    lines = text.splitlines() or [""]
    where = re.search(r"\(at line (\d+), column (\d+)\)", message)
    if where:
        number, column = int(where.group(1)), int(where.group(2))
        place = f"line {number}, column {column}"
    else:  # "(at end of document)"
        number = len(lines)
        place = f"the end of the document, line {number}"
    reason = re.sub(r"\s*\(at [^)]*\)\s*$", "", message)
    line = lines[number - 1] if 0 < number <= len(lines) else ""
    return f"TOML syntax error at {place} ({reason}); the line reads {line.strip()!r}"


def parse_scene(
    text_or_dict: str | Mapping[str, Any],
    overrides: Iterable[str] = (),
    source: str = "<string>",
    base_dir: str | os.PathLike[str] | None = None,
) -> Scene:
    """Build a Scene from TOML text or from already-parsed TOML data.

    Relative paths are resolved against ``base_dir``: by default the directory of ``source``
    when it names a file, else the current directory."""
    if isinstance(text_or_dict, str):
        try:
            data = tomllib.loads(text_or_dict)
        except tomllib.TOMLDecodeError as err:
            raise SceneError(_syntax_error_text(err, text_or_dict), source=source) from None
    elif isinstance(text_or_dict, Mapping):
        data = dict(text_or_dict)
    else:
        raise TypeError(f"parse_scene takes TOML text or a dict, not {type(text_or_dict).__name__}")
    if base_dir is None:
        base_dir = os.getcwd() if source.startswith("<") else os.path.dirname(os.path.abspath(source))
    origins = {}
    try:
        parsed = _parse_overrides(overrides)
        origins = {p.key: item for p, _, item in parsed}
        data = apply_overrides(data, [item for _, _, item in parsed])
        return _build(data, source, base_dir)
    except SceneError as err:
        origin = err.origin or origins.get(err.key or "")
        raise err._with(source=source, origin=origin) from None


def load_scene(path: str | os.PathLike[str], overrides: Iterable[str] = ()) -> Scene:
    """Read, validate and return the scene in a TOML file."""
    name = os.fspath(path)
    try:
        with open(name, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise SceneError(
            f"scene file {name!r} not found (looked in {os.path.abspath(name)!r})",
            allowed="the path of an existing .toml scene file; embedded scenes: "
            + ", ".join(embedded_scene_names()),
        ) from None
    except OSError as err:
        raise SceneError(f"scene file {name!r} cannot be read: {err.strerror or err}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SceneError(f"is not UTF-8 text ({err})", source=name) from None
    return parse_scene(text, overrides, source=name, base_dir=os.path.dirname(os.path.abspath(name)))


def _scenes_dir():
    return importlib.resources.files("warpflow") / "scenes"


def embedded_scene_names() -> list[str]:
    """Names of the scenes shipped with warpflow (``chute``, ...)."""
    return sorted(r.name[:-5] for r in _scenes_dir().iterdir() if r.name.endswith(".toml"))


def embedded_scene(name: str, overrides: Iterable[str] = ()) -> Scene:
    """A scene shipped with warpflow, by name (``"chute"``, ``"dam_break_fluid"``, ...)."""
    names = embedded_scene_names()
    if name not in names:
        hint = _suggest(name, names)
        raise SceneError(
            f"no embedded scene {name!r}" + (f" (did you mean {hint!r}?)" if hint else ""),
            allowed="one of " + ", ".join(names),
        )
    res = _scenes_dir() / f"{name}.toml"
    return parse_scene(res.read_text(encoding="utf-8"), overrides, source=str(res))


def default_scene() -> Scene:
    """The paper's curved chute at lab scale (embedded chute.toml)."""
    return embedded_scene("chute")


# --------------------------------------------------------------------------------------------
# Writing TOML
# --------------------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _format_value(value: Any) -> str:
    """A value as TOML writes it (also used in error messages)."""
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest text that reads back to the same double
    if isinstance(value, str):
        # JSON's escapes are valid in a TOML basic string; TOML also forbids a raw DEL.
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_format_value(v)}" for k, v in value.items()) + "}"
    if hasattr(value, "isoformat"):
        return value.isoformat()
    return repr(value)


def scene_to_toml(scene: Scene, comments: bool = True) -> str:
    """The complete scene as TOML; ``parse_scene(scene_to_toml(s)) == s``.

    With ``comments``, each key carries its unit and description as a trailing comment."""
    lines = [f"# warpflow scene (written from {scene.source})"] if comments else []
    for name in SECTIONS:
        if lines:
            lines.append("")
        lines.append(f"[{name}]")
        section = getattr(scene, name)
        rows = [(p, f"{p.name} = {_format_value(getattr(section, p.name))}") for p in _section_params(type(section))]
        width = max(len(r) for _, r in rows)
        for p, row in rows:
            if comments:
                unit = f"[{p.unit}] " if p.unit else ""
                row = f"{row.ljust(width)}  # {unit}{p.doc}"
            lines.append(row)
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Reference documentation
# --------------------------------------------------------------------------------------------

REFERENCE_BEGIN = "<!-- BEGIN GENERATED: warpflow.scene.scene_reference_markdown() -->"
REFERENCE_END = "<!-- END GENERATED -->"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def scene_reference_markdown() -> str:
    """The key tables and cross-field rules of docs/SCENES.md, generated from PARAMETERS."""
    out = []
    for name, cls in _SECTION_CLASSES.items():
        out.append(f"### [{name}]")
        out.append("")
        out.append("| key | type | default | unit | symbol | allowed | description |")
        out.append("|---|---|---|---|---|---|---|")
        for p in _PARAMS_BY_CLASS[cls]:
            cells = [
                f"`{p.name}`",
                p.type_name(),
                f"`{_format_value(p.default)}`",
                p.unit or "–",
                p.symbol or "",
                p.allowed(with_unit=False),
                p.doc,
            ]
            out.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        out.append("")
    out.append("### Cross-field rules")
    out.append("")
    out.extend(f"- {rule.text}" for rule in CROSS_FIELD_RULES)
    return "\n".join(out) + "\n"


def update_reference(path: str | os.PathLike[str]) -> bool:
    """Rewrite the generated part of docs/SCENES.md in place; True if it changed."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    head, begin, rest = text.partition(REFERENCE_BEGIN)
    _, end, tail = rest.partition(REFERENCE_END)
    if not begin or not end:
        raise ValueError(f"{path}: markers {REFERENCE_BEGIN!r} ... {REFERENCE_END!r} not found")
    new = f"{head}{REFERENCE_BEGIN}\n\n{scene_reference_markdown()}\n{REFERENCE_END}{tail}"
    if new != text:
        with open(path, "w", encoding="utf-8") as f:
            f.write(new)
    return new != text


if __name__ == "__main__":  # python -m warpflow.scene docs/SCENES.md
    for _path in sys.argv[1:] or ["docs/SCENES.md"]:
        print(f"{_path}: {'updated' if update_reference(_path) else 'up to date'}")
