"""Light at a glass surface: Fresnel reflectance, Snell refraction, the roulette (§5).

Floats only. Directions are unit 3-vectors ``(dx, dy, dz)``; a surface is given by its
unit normal. The photon loop (:mod:`.photon`) calls :func:`_surface_event` at every hit.
"""

from __future__ import annotations

import math

from numba import njit

from .rng import _next

__all__ = ["fresnel_unpolarised", "refract", "reflect"]


@njit(cache=True)
def fresnel_unpolarised(cos_i, n1, n2):
    """Unpolarised Fresnel reflectance and the cosine of the refraction angle.

    Exact Fresnel equations (Born & Wolf §1.5.2) for light going from index ``n1`` into
    ``n2`` at incidence ``θ_i`` (``cos_i = cos θ_i ≥ 0``), with Snell's law
    ``n1 sin θ_i = n2 sin θ_t``::

        r_s = (n1 cos θ_i − n2 cos θ_t) / (n1 cos θ_i + n2 cos θ_t)
        r_p = (n2 cos θ_i − n1 cos θ_t) / (n2 cos θ_i + n1 cos θ_t)
        R   = (r_s² + r_p²) / 2

    Returns
    -------
    R : float
        Reflectance in [0, 1]; 1 under total internal reflection.
    cos_t : float
        cos θ_t, or -1.0 under total internal reflection.
    """
    return _fresnel_eta(cos_i, n1, n2, n1 / n2)


@njit(cache=True, inline="always")
def _fresnel_eta(cos_i, n1, n2, eta):
    """:func:`fresnel_unpolarised` with ``eta = n1/n2`` given (no division for it)."""
    sin2_t = eta * eta * (1.0 - cos_i * cos_i)
    if sin2_t >= 1.0:
        return 1.0, -1.0
    cos_t = math.sqrt(1.0 - sin2_t)
    a = n1 * cos_i
    b = n2 * cos_t
    c = n2 * cos_i
    e = n1 * cos_t
    # (r_s² + r_p²)/2 over one common denominator: one division instead of two
    s_m = (a - b) * (c + e)
    p_m = (c - e) * (a + b)
    den = (a + b) * (c + e)
    return 0.5 * (s_m * s_m + p_m * p_m) / (den * den), cos_t


@njit(cache=True, inline="always")
def refract(dx, dy, dz, fx, fy, fz, cos_i, cos_t, eta):
    """Refracted unit direction (vector form of Snell's law).

    ``t = η d + (η cos θ_i − cos θ_t) f`` with ``f`` the unit normal facing the incoming
    ray (``d·f = −cos θ_i``) and ``η = n1/n2``.
    """
    k = eta * cos_i - cos_t
    return eta * dx + k * fx, eta * dy + k * fy, eta * dz + k * fz


@njit(cache=True, inline="always")
def reflect(dx, dy, dz, fx, fy, fz, cos_i):
    """Mirror reflection ``r = d + 2 cos θ_i f`` (``f`` facing the incoming ray)."""
    k = 2.0 * cos_i
    return dx + k * fx, dy + k * fy, dz + k * fz


@njit(cache=True, inline="always")
def _interact(dx, dy, dz, sx, sy, sz, cs, n1, n2, eta, st):
    """Fresnel roulette at a surface of unit normal s (cs = d·s ≠ 0), n1 → n2, η = n1/n2.

    Draws the photon's next random number ``u`` from the stream state ``st`` and
    reflects if u < R; under total internal reflection (R = 1) it reflects without
    drawing one. Returns the new direction, whether the photon was reflected, and the
    new stream state.
    """
    if cs < 0.0:
        fx, fy, fz, ci = sx, sy, sz, -cs
    else:
        fx, fy, fz, ci = -sx, -sy, -sz, cs
    rr, ct = _fresnel_eta(ci, n1, n2, eta)
    if rr < 1.0:
        st, u = _next(st)
        if u >= rr:
            ox, oy, oz = refract(dx, dy, dz, fx, fy, fz, ci, ct, eta)
            return ox, oy, oz, False, st
    ox, oy, oz = reflect(dx, dy, dz, fx, fy, fz, ci)
    return ox, oy, oz, True, st


@njit(cache=True, inline="always")
def _surface_event(dx, dy, dz, sx, sy, sz, cs, gx, gz, entering, ng, inv_ng, st):
    """Play the Fresnel roulette where a photon meets the glass surface of normal (gx, 0, gz).

    ``entering``: from the air into glass of index ``ng`` (``inv_ng`` = 1/ng), else out
    of it. The roulette uses the shading normal s (cs = d·s ≠ 0, the geometric normal
    unless a fabrication error bends it). If the bent normal sends the ray to the wrong
    side of the true surface (a steep fillet or bump), the ray is mirrored back across
    the geometric surface, as a second bounce on the fillet would, keeping its sideways
    deflection. Returns the new direction, whether it was reflected, the stream state.
    """
    if entering:
        n1 = 1.0
        n2 = ng
        eta = inv_ng
    else:
        n1 = ng
        n2 = 1.0
        eta = ng
    ox, oy, oz, refl, st = _interact(dx, dy, dz, sx, sy, sz, cs, n1, n2, eta, st)
    og = ox * gx + oz * gz
    if (og < 0.0) != (entering != refl):
        ox -= 2.0 * og * gx
        oz -= 2.0 * og * gz
    return ox, oy, oz, refl, st


@njit(cache=True, inline="always")
def _rotate_xz(nx, nz, phi):
    c = math.cos(phi)
    s = math.sin(phi)
    return nx * c - nz * s, nx * s + nz * c
