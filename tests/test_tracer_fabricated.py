"""Light that leaks through the tool-rounded valleys of the zigzag fill (closed form)."""

import math

import numpy as np
from scipy import integrate
from test_tracer_geometries import PMMA, zigzag_strip

from anaglyph_caustics.geometry import as_fabricated
from anaglyph_caustics.geometry_types import SEG_OTHER
from anaglyph_caustics.process import get_process
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation.tracer import TraceLens, trace

WAVELENGTH = 550e-9
N = float(PMMA.refractive_index(WAVELENGTH))


def reflectance(ti, n1, n2):
    """Unpolarised Fresnel reflectance from Fresnel's sine and tangent laws."""
    if ti == 0.0:
        return ((n1 - n2) / (n1 + n2)) ** 2
    s = n1 / n2 * math.sin(ti)
    if s >= 1.0:
        return 1.0
    tt = math.asin(s)
    rs = math.sin(ti - tt) / math.sin(ti + tt)
    rp = math.tan(ti - tt) / math.tan(ti + tt)
    return 0.5 * (rs * rs + rp * rp)


def leak_fraction(radius, pitch, teeth, n):
    r"""Fraction of the sunlight on a rounded zigzag that leaves through its valleys.

    Vertical light enters the flat top with the transmission ``T_0 = 1 - ((n-1)/(n+1))²``
    and meets the bottom, a height field, at the x where it entered. On the 45° flanks the
    incidence is 45°, beyond the critical angle θ_c = asin(1/n) (n > √2): total internal
    reflection. In each of the ``teeth - 1`` inner valleys the tool left an arc of radius
    r whose normal turns from -45° to 45°; the point at ``x = r sin φ`` from the valley's
    axis has the normal at φ from the vertical, so light meets it at incidence |φ| and
    leaves through it where |φ| < θ_c, with the Fresnel transmission T(φ). Over the
    strip's width ``teeth · pitch`` the first-pass leak is

    .. math::

        F = T_0 \frac{teeth - 1}{teeth \cdot pitch} \int_{-θ_c}^{θ_c} T(φ)\, r \cos φ \, dφ,

    the arc's horizontal extent with |φ| < θ_c being ``2 r sin θ_c`` per valley. (The
    light that leaves there does not hit the lens again: it leaves at γ = asin(n sin φ)
    − φ from the vertical, which stays below the flanks' 45° except within 0.2° of θ_c,
    where T vanishes.)
    """
    t0 = 1.0 - reflectance(0.0, 1.0, n)
    theta_c = math.asin(1.0 / n)
    j, _ = integrate.quad(lambda p: (1.0 - reflectance(abs(p), n, 1.0)) * radius * math.cos(p),
                          -theta_c, theta_c, points=[0.0])
    return t0 * (teeth - 1) / (teeth * pitch) * j


def leak_fraction_chords(row, n, width):
    """The same first-pass leak summed over the outline's arc chords (their own normals)."""
    v = np.asarray(row.vertices)
    e = np.roll(v, -1, axis=0) - v
    t0 = 1.0 - reflectance(0.0, 1.0, n)
    total = 0.0
    for i in np.flatnonzero(row.segment_kind == SEG_OTHER):
        ex, ez = e[i]
        incidence = math.atan2(abs(ez), abs(ex))  # the chord's normal from the vertical
        total += abs(ex) * (1.0 - reflectance(incidence, n, 1.0))
    return t0 * total / width


def _trace(geometry, photons, max_bounces):
    params = SimulationParameters(photons=photons, seed=3, sun_diameter=0.0,
                                  wavelengths=(WAVELENGTH,), max_bounces=max_bounces)
    return trace(TraceLens(geometry, PMMA, np.array([0.0]), np.array([0.0]), 1e-3, 1e-3, 0.2),
                 params)


def test_rounded_valleys_leak_the_light_of_the_closed_form():
    """Traced, a tool-rounded zigzag sends the closed-form leak to the screen (4 σ)."""
    teeth, pitch, radius = 8, 4e-3, 0.5e-3
    strip = zigzag_strip(teeth=teeth, pitch=pitch, thickness=2e-3)
    fab = as_fabricated(strip, get_process("mill", tool_radius=radius, edge_radius=0.0,
                                           min_feature=radius))
    expected = leak_fraction(radius, pitch, teeth, N)
    chords = leak_fraction_chords(fab.rows[0], N, teeth * pitch)
    # the polygonal arcs (sagitta ≤ 1 µm) transmit what the true arcs do to 3 %: a
    # chord's normal differs from the arc's by up to half its angle (3.6° here), which
    # moves the edge of the transmitting range at θ_c, where T falls steeply to 0
    assert abs(chords - expected) <= 0.03 * expected
    photons = 200_000
    # two interactions at most: the top, then the bottom; what reflects anywhere stops
    res = _trace(fab, photons, max_bounces=2)
    got = (res.to_screen_direct + res.to_screen_ghost) / res.emitted
    sigma = math.sqrt(chords * (1 - chords) / res.emitted)
    assert abs(got - chords) <= 4 * sigma, (got, chords, sigma)
    assert res.emitted == photons
    # the designed strip's sharp valleys leak nothing on the first pass
    sharp = _trace(strip, 20_000, max_bounces=2)
    assert sharp.to_screen_direct + sharp.to_screen_ghost == 0
    # with every bounce traced, more of the rounded strip's light finds its way out
    full = _trace(fab, 100_000, max_bounces=32)
    assert (full.to_screen_direct + full.to_screen_ghost) / full.emitted > got
