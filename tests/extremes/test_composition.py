"""Extreme compositions of the two-phase mixture: solid fraction 0, 1e-3, 0.5, nu_max - 1e-3 and
1 - 1e-4 (fluid almost absent), and a density ratio of 0.99 (grains nearly buoyant), at the
``two_phase`` level and the ``full`` level (pore pressure and hypoplasticity with the paper's
dam-break numbers Eu|_b = 0.125, Eu = 0.00125, N_Z = 1.5).

A 1 m deep mixture block slides down a 35 degree strip (walls) for 2.5 s, inviscid and without
fluid basal friction (N_R = inf, Navier number 0), delta_b = 25 deg, in physical units with
L = 1 m. Each phase mass must be conserved to 1e-12 on its own.
"""

from __future__ import annotations

from functools import cache

import pytest

from .runs import assert_sound, publish, two_phase_plane

NU_MAX = 0.75  # TwoPhaseParameters.max_solid_fraction
FRACTIONS = (0.0, 1e-3, 0.5, NU_MAX - 1e-3, 1.0 - 1e-4)
FULL = dict(euler_basal=0.125, euler=0.00125, hypoplastic_number=1.5, pore_pressure=0.001, stress=0.1)


@cache
def mixture(level: str, solid_fraction: float, density_ratio: float = 1.06 / 2.65):
    extra = FULL if level == "full" else {}
    case = f"composition[{level},nu_s={solid_fraction:g},alpha={density_ratio:.3g}]"
    return two_phase_plane(case, level, solid_fraction, density_ratio=density_ratio, **extra)


CASES = [(level, nu, 1.06 / 2.65) for level in ("two_phase", "full") for nu in FRACTIONS] + [
    ("two_phase", 0.5, 0.99), ("full", 0.5, 0.99)]


@pytest.mark.parametrize("level, solid_fraction, density_ratio", CASES)
def test_composition_is_sound(level, solid_fraction, density_ratio, record_property):
    """Finite, no negative phase depth, no positivity failure, each phase's volume to 1e-12, and
    every phase in every cell below the frictionless bound 2 sqrt(g cos h0) + g sin t (19.7 m/s)."""
    m = mixture(level, solid_fraction, density_ratio)
    publish(record_property, m)
    assert_sound(m)


@pytest.mark.parametrize("level, solid_fraction, density_ratio", CASES)
def test_composition_slides_as_its_friction_allows(level, solid_fraction, density_ratio, record_property):
    """Drag, buoyancy and the pressures are internal forces of the mixture, so its density-weighted
    centre of mass accelerates along the slope at no more than g sin(theta) (3% numerical
    margin) and, at the two_phase level, at no less than the Coulomb value g (sin - w_s (1 - alpha)
    tan(delta) cos) (3% margin; friction pushes the solid's upslope-moving rear downslope, so it
    may exceed it). At the full level pore pressure (which may turn negative) and the hypoplastic
    tension change the friction: it must still slide, at no less than half the Coulomb value."""
    m = mixture(level, solid_fraction, density_ratio)
    publish(record_property, m)
    a, g_sin, coulomb = m.end("acceleration"), m.end("g_sin"), m.end("coulomb_acceleration")
    low = 0.97 * coulomb if level == "two_phase" else 0.5 * coulomb
    assert low <= a <= 1.03 * g_sin, f"a_com = {a:.3f} m/s^2 not in [{low:.3f}, {1.03 * g_sin:.3f}]"
