"""Stiff two-phase terms: drag c_D = 0 and 1e6, a basal pore pressure beyond the normal stress
(full liquefaction), a hypoplastic number N_Z = 10, and permeabilities of 1e-20 and 1e-2 m^2.

The set-up is that of test_composition.py (a 1 m mixture block, nu_s = 0.5, on a walled strip,
inviscid, no fluid basal friction, delta_b = 25 deg, L = 1 m). Drag, pore-pressure diffusion
and friction are point-implicit or clipped, so none of them may shorten the CFL step.
"""

from __future__ import annotations

import math
from functools import cache

import pytest

from .runs import G, assert_sound, publish, two_phase_plane

ALPHA = 1.06 / 2.65


@cache
def drag(drag_coefficient: float):
    return two_phase_plane(f"drag[c_D={drag_coefficient:g}]", "two_phase", 0.5, drag_coefficient=drag_coefficient)


LIQUEFACTION = dict(slope_deg=15.0, euler_basal=10.0, euler=0.1, pore_pressure=1.0)


@cache
def liquefied():
    """15 degree strip, below delta_b = 25 deg; e0 = 1 with Eu|_b = 10: Eu|_b alpha e = 4 exceeds the
    buoyant normal stress (1 - alpha) c = 0.58, so the clamp sets e = e_sat and N_eff = 0."""
    return two_phase_plane("liquefaction[Eu_b=10]", "pore", 0.5, **LIQUEFACTION)


@cache
def hypoplastic(level: str):
    return two_phase_plane(f"hypoplastic[N_Z=10,{level}]", level, 0.5, hypoplastic_number=10.0,
                           euler_basal=0.1, euler=0.001, pore_pressure=0.001, stress=0.1)


@cache
def permeable(permeability: float):
    return two_phase_plane(f"permeability[k0={permeability:g}]", "pore", 0.5, permeability=permeability,
                           euler_basal=0.1, euler=0.001, pore_pressure=0.5)


RUNS = {
    "drag 0": lambda: drag(0.0),
    "drag 1e6": lambda: drag(1e6),
    "liquefaction": liquefied,
    "N_Z 10 hypo": lambda: hypoplastic("hypo"),
    "N_Z 10 full": lambda: hypoplastic("full"),
    "k0 1e-20": lambda: permeable(1e-20),
    "k0 1e-2": lambda: permeable(1e-2),
}


@pytest.mark.parametrize("run", list(RUNS))
def test_stiff_case_is_sound(run, record_property):
    """Finite, no negative phase depth, no positivity failure, each phase's volume to 1e-12, speeds
    below the frictionless bound 2 sqrt(g cos h0) + g sin t (19.7 m/s; 12.5 m/s on 15 deg)."""
    m = RUNS[run]()
    publish(record_property, m)
    assert_sound(m)


def test_infinite_drag_locks_the_phases_without_shortening_the_step(record_property):
    """c_D = 1e6: the implicit exchange locks the phases (slip below 1e-4 of the largest speed) and
    the run takes no more than 5% more steps than with the default c_D = 6 (the CFL step, not the
    drag, sets dt)."""
    stiff, default = drag(1e6), drag(6.0)
    publish(record_property, stiff)
    assert stiff.end("max_slip") <= 1e-4 * stiff["max_speed"]
    assert stiff["steps"] <= 1.05 * default["steps"], (stiff["steps"], default["steps"])


def test_zero_drag_lets_the_fluid_run_ahead(record_property):
    """c_D = 0: nothing holds the fluid back (no drag, no basal friction, no viscosity): its centroid
    accelerates at least at g sin(theta) (3% margin; the pressure of the lagging solid may push it
    on) and leaves the solid, held by friction, behind."""
    m = drag(0.0)
    publish(record_property, m)
    assert m.end("fluid_acceleration") >= 0.97 * m.end("g_sin")
    assert m.end("solid_acceleration") < m.end("fluid_acceleration")


def test_liquefied_mixture_slides_without_friction(record_property):
    """Full liquefaction: e is clamped to e_sat = (1 - alpha) c / (Eu|_b alpha) (MODEL §9 finding 10),
    never above it, so N_eff = 0; the mixture slides as if frictionless, a = g sin(theta) within
    3%, although delta_b = 25 deg exceeds the 15 deg slope."""
    m = liquefied()
    publish(record_property, m)
    e_sat = (1.0 - ALPHA) * math.cos(math.radians(15.0)) / (LIQUEFACTION["euler_basal"] * ALPHA)
    assert m.end("max_pore_pressure") <= e_sat * (1.0 + 1e-12)
    assert abs(m.end("acceleration") / (G * math.sin(math.radians(15.0))) - 1.0) <= 0.03


@pytest.mark.parametrize("level", ["hypo", "full"])
def test_large_hypoplastic_number_keeps_a_bounded_sliding_body(level, record_property):
    """N_Z = 10 (the paper's largest is 1.5): the tension (capped at 0.9 p^s, MODEL §9 finding 4)
    must neither stop the slide (a_com >= half the Coulomb value) nor pile the body up (its depth
    stays below the 1 m it was released with)."""
    m = hypoplastic(level)
    publish(record_property, m)
    assert m.end("acceleration") >= 0.5 * m.end("coulomb_acceleration")
    assert m.end("max_depth") <= 1.0


def test_impermeable_mixture_keeps_its_pore_pressure_within_the_clamp(record_property):
    """k0 = 1e-20 m^2: no diffusion; dilatancy and loading drive e, which must stay within
    -c/Eu|_b <= e <= e_sat (MODEL §9 finding 10) on the 35 degree strip."""
    m = permeable(1e-20)
    publish(record_property, m)
    c = math.cos(math.radians(35.0))
    e_sat = (1.0 - ALPHA) * c / (0.1 * ALPHA)
    assert -c / 0.1 * (1.0 + 1e-12) <= m.end("min_pore_pressure")
    assert m.end("max_pore_pressure") <= e_sat * (1.0 + 1e-12)


def test_very_permeable_mixture_drains_its_pore_pressure(record_property):
    """k0 = 1e-2 m^2: the point-implicit diffusion factor 1/(1 + 2 dt kappa/h^2) drains e within a
    few steps: after 2.5 s |e| <= 2% of the initial 0.5."""
    m = permeable(1e-2)
    publish(record_property, m)
    assert max(abs(m.end("max_pore_pressure")), abs(m.end("min_pore_pressure"))) <= 0.02 * 0.5
