"""Scalar numba kernels of the prism optics (paper, Eqs. 1-9).

Only floats in, floats out: no arrays of objects, no I/O. The public, validated and
vectorised versions live in :mod:`anaglyph_caustics.optics`.

Geometry of one prism (paper, Fig. 4, right). Light travels straight down (-z), enters
the flat top at normal incidence, and leaves through the tilted bottom facet, where it
meets the facet at the angle of incidence ``a = |α|`` and is refracted to the angle β
with ``sin β = n sin a`` (Eqs. 1-2, n_air = 1). The ray is deviated from the vertical by
β - a, towards the thick end of the prism, and lands ``z tan(β - a)`` sideways on the
screen, where ``z`` is the height of the exit point above the screen.

The lowest point of every prism is at the common height ``z_h`` (Fig. 8a), so the centre
of a facet of horizontal width ``w`` lies at ``z_c = z_h + (w/2) tan a``. Every kernel here
measures shifts and disparities of the ray through the facet centre, exactly.

All functions take the magnitude ``a`` of the angle; the sign of α (the direction of
deflection) is applied by the callers: α > 0 sends light towards +x.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = [
    "exit_angle",
    "facet_height",
    "shift_one",
    "disparity_mag",
    "shift_mean_mag",
    "parallax_mag",
    "solve_mag",
    "transmission",
    "QUANTITY_DISPARITY",
    "QUANTITY_SHIFT",
    "QUANTITY_PARALLAX",
]

QUANTITY_DISPARITY = 0
QUANTITY_SHIFT = 1
QUANTITY_PARALLAX = 2


@njit(cache=True, fastmath=False)
def exit_angle(a, n):
    """Refraction angle β (rad) for incidence ``a`` inside glass of index ``n``; NaN at TIR."""
    s = n * math.sin(a)
    if s >= 1.0:
        return math.nan
    return math.asin(s)


@njit(cache=True)
def facet_height(a, w, z_h):
    """Height above the screen of the centre of a facet of width ``w`` (m), Fig. 8a."""
    return z_h + 0.5 * w * math.tan(a)


@njit(cache=True)
def shift_one(a, w, z_h, n):
    """Sideways landing shift Δx_λ = z_c tan(β_λ - a) (m) of the centre ray (Eq. 4 terms)."""
    b = exit_angle(a, n)
    return facet_height(a, w, z_h) * math.tan(b - a)


@njit(cache=True)
def disparity_mag(a, w, z_h, n_c, n_r):
    """|d| = Δx_cyan - Δx_red (m), Eqs. 3-4 with Eqs. 1-2 substituted."""
    z = facet_height(a, w, z_h)
    return z * (math.tan(exit_angle(a, n_c) - a) - math.tan(exit_angle(a, n_r) - a))


@njit(cache=True)
def shift_mean_mag(a, w, z_h, n_c, n_r):
    """|Δx| = (Δx_cyan + Δx_red)/2 (m), Eq. 5."""
    z = facet_height(a, w, z_h)
    return 0.5 * z * (math.tan(exit_angle(a, n_c) - a) + math.tan(exit_angle(a, n_r) - a))


@njit(cache=True)
def parallax_mag(a, n_c, n_r):
    """Parallax motion per unit change of screen distance, |d_m|/Δz (dimensionless).

    §3.1: moving the screen by Δz moves a ray by Δz tan(β - a), with β = asin(n sin a).
    The printed Eq. 9, ``tan(asin(n) - α)``, drops the ``sin α`` inside the arcsin; this is
    the physically right relation. It is evaluated at both design wavelengths and
    averaged, consistently with Eq. 5, so that it is the motion of the pixel's centre:
    ``Δx = z_c * parallax_mag`` exactly.
    """
    return 0.5 * (math.tan(exit_angle(a, n_c) - a) + math.tan(exit_angle(a, n_r) - a))


@njit(cache=True)
def _value_and_slope(a, quantity, w, z_h, n_c, n_r):
    """Quantity and its derivative with respect to a, analytically."""
    ca = math.cos(a)
    ta = math.tan(a)
    bc = exit_angle(a, n_c)
    br = exit_angle(a, n_r)
    tc = math.tan(bc - a)
    tr = math.tan(br - a)
    # d/da tan(β - a) = sec²(β - a) (dβ/da - 1), dβ/da = n cos a / cos β
    dtc = (1.0 + tc * tc) * (n_c * ca / math.cos(bc) - 1.0)
    dtr = (1.0 + tr * tr) * (n_r * ca / math.cos(br) - 1.0)
    if quantity == QUANTITY_PARALLAX:
        return 0.5 * (tc + tr), 0.5 * (dtc + dtr)
    z = z_h + 0.5 * w * ta
    dz = 0.5 * w * (1.0 + ta * ta)
    if quantity == QUANTITY_DISPARITY:
        g = tc - tr
        dg = dtc - dtr
    else:
        g = 0.5 * (tc + tr)
        dg = 0.5 * (dtc + dtr)
    return z * g, dz * g + z * dg


@njit(cache=True)
def solve_mag(target, quantity, w, z_h, n_c, n_r, a_max):
    """Solve for the angle magnitude ``a`` in [0, a_max] giving ``target`` (≥ 0).

    ``quantity`` selects what ``target`` is: disparity |d| (m, Eqs. 1-4), mean shift |Δx|
    (m, Eq. 5) or parallax motion |d_m|/Δz (§3.1). Each is strictly increasing in ``a``
    below the critical angle, so a safeguarded Newton iteration (bisection whenever a step
    leaves the bracket) converges to machine precision, far below 1e-10 rad.

    Returns ``a``, or NaN if ``target`` exceeds the value at ``a_max``.
    """
    if target <= 0.0:
        return 0.0
    lo = 0.0
    hi = a_max
    f_hi, _ = _value_and_slope(hi, quantity, w, z_h, n_c, n_r)
    if target > f_hi * (1.0 + 1e-12):
        return math.nan
    if target >= f_hi:
        return hi
    # a good start: linearise about the middle of the bracket
    a = 0.5 * (lo + hi)
    for _ in range(100):
        f, df = _value_and_slope(a, quantity, w, z_h, n_c, n_r)
        r = f - target
        if r > 0.0:
            hi = a
        else:
            lo = a
        step = r / df if df > 0.0 else 0.0
        a_new = a - step
        if not (lo < a_new < hi) or df <= 0.0:
            a_new = 0.5 * (lo + hi)
        # 1e-14 rad is just above the rounding floor of the quantities (~1e-15 relative):
        # a tighter stop only makes Newton fall back to bisection.
        if abs(a_new - a) < 1e-14 or hi - lo < 1e-14:
            a = a_new
            break
        a = a_new
    return a


@njit(cache=True)
def transmission(a, n):
    """Unpolarised Fresnel transmission c_t leaving glass at incidence ``a`` (Eq. 8).

    The printed Eq. 8 lost its cosines; this is the standard form with
    ``r_s = (n cos a - cos β)/(n cos a + cos β)`` and ``r_p = (cos a - n cos β)/(cos a + n cos β)``
    (n_air = 1), ``c_t = 1 - (r_s² + r_p²)/2``. Zero beyond the critical angle.
    """
    b = exit_angle(a, n)
    if math.isnan(b):
        return 0.0
    ca = math.cos(a)
    cb = math.cos(b)
    rs = (n * ca - cb) / (n * ca + cb)
    rp = (ca - n * cb) / (ca + n * cb)
    return 1.0 - 0.5 * (rs * rs + rp * rp)
