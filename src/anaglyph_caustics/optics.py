"""Prism optics of the paper, vectorised over whole images (paper §3, §3.1).

Sign convention
---------------
A positive angle α tilts the facet so that light is deflected towards +x (the facet is
high on the left, low on the right); a negative α mirrors the prism. The disparity is
``d = x_cyan - x_red`` (Eq. 3) on the screen. With the red filter over the left eye, a
point *in front of* the screen has crossed disparity (its red image to the right of its
cyan image), i.e. ``d < 0``; a point behind the screen has ``d > 0``; ``d = 0`` lies on
the screen plane. The screen is the plane z = 0, light travels towards -z, the viewer
looks at the screen from the lens side with x to the right and y up.

Every function takes the refractive indices at the design wavelengths (see
:meth:`anaglyph_caustics.materials.Glasses.indices`), the width ``w`` of the prism's facet
and the common height ``z_h`` of the prisms' lowest points above the screen (Fig. 8a);
``w = 0`` gives the paper's idealisation of a prism at height ``z_p = z_h``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernels import prism as _k

__all__ = [
    "critical_angle",
    "disparity",
    "mean_shift",
    "parallax_motion",
    "alpha_for_disparity",
    "alpha_for_shift",
    "alpha_for_parallax",
    "max_theoretical_disparity",
    "transmission",
    "blend_alpha",
    "oblique_exit_angle",
    "rotation_parallax",
    "alpha_for_rotation",
    "tilt_limit",
]


def critical_angle(n):
    """Critical angle of total internal reflection, asin(1/n), radians."""
    return np.arcsin(1.0 / np.asarray(n, dtype=float))


@njit(cache=True)
def _forward(alpha, w, z_h, n_c, n_r, quantity, out):
    for i in range(alpha.size):
        a = abs(alpha[i])
        s = 1.0 if alpha[i] >= 0 else -1.0
        if quantity == _k.QUANTITY_DISPARITY:
            out[i] = s * _k.disparity_mag(a, w[i], z_h, n_c, n_r)
        elif quantity == _k.QUANTITY_SHIFT:
            out[i] = s * _k.shift_mean_mag(a, w[i], z_h, n_c, n_r)
        else:
            out[i] = s * _k.parallax_mag(a, n_c, n_r)


@njit(cache=True)
def _inverse(target, w, z_h, n_c, n_r, a_max, quantity, out):
    for i in range(target.size):
        t = target[i]
        s = 1.0 if t >= 0 else -1.0
        out[i] = s * _k.solve_mag(abs(t), quantity, w[i], z_h, n_c, n_r, a_max)


def _broadcast(x, w):
    x = np.asarray(x, dtype=float)
    w = np.broadcast_to(np.asarray(w, dtype=float), x.shape)
    return np.ascontiguousarray(x).ravel(), np.ascontiguousarray(w).ravel(), x.shape


def _forward_call(alpha, w, z_h, n_c, n_r, quantity):
    a, ww, shape = _broadcast(alpha, w)
    out = np.empty_like(a)
    _forward(a, ww, float(z_h), float(n_c), float(n_r), quantity, out)
    out = out.reshape(shape)
    return float(out) if out.ndim == 0 else out


def _inverse_call(target, w, z_h, n_c, n_r, a_max, quantity):
    t, ww, shape = _broadcast(target, w)
    out = np.empty_like(t)
    a_max = float(a_max) if a_max is not None else float(critical_angle(n_c)) * (1 - 1e-12)
    _inverse(t, ww, float(z_h), float(n_c), float(n_r), a_max, quantity, out)
    out = out.reshape(shape)
    return float(out) if out.ndim == 0 else out


def disparity(alpha, n_cyan, n_red, z_h, width=0.0):
    """Disparity d of a prism's pixel, Eqs. 1-4.

    Parameters
    ----------
    alpha : array_like
        Signed facet angle α, radians (|α| below the critical angle of λ_cyan).
    n_cyan, n_red : float
        Refractive index at λ_cyan and λ_red.
    z_h : float
        Height of the prism's lowest point above the screen, metres.
    width : array_like
        Horizontal facet width w_p, metres (broadcast against ``alpha``).

    Returns
    -------
    ndarray or float
        d = Δx_cyan - Δx_red, metres, same shape as ``alpha``.
    """
    return _forward_call(alpha, width, z_h, n_cyan, n_red, _k.QUANTITY_DISPARITY)


def mean_shift(alpha, n_cyan, n_red, z_h, width=0.0):
    """Sideways offset Δx = (Δx_cyan + Δx_red)/2 of the pixel from its prism, Eq. 5 (m)."""
    return _forward_call(alpha, width, z_h, n_cyan, n_red, _k.QUANTITY_SHIFT)


def parallax_motion(alpha, n_cyan, n_red):
    """Parallax motion per unit change of screen distance (dimensionless), §3.1.

    The physically right form of Eq. 9: ``d_m/Δz = tan(asin(n sin α) - α)`` (the printed
    equation drops ``sin α``), averaged over the two design wavelengths as in Eq. 5.
    """
    return _forward_call(alpha, 0.0, 1.0, n_cyan, n_red, _k.QUANTITY_PARALLAX)


def alpha_for_disparity(d, n_cyan, n_red, z_h, width=0.0, max_angle=None):
    """Solve Eqs. 1-4 for α given the disparity ``d`` (m), vectorised.

    Accurate to better than 1e-10 rad (safeguarded Newton iteration). Entries whose
    |d| is not reachable with |α| ≤ ``max_angle`` are NaN.

    Parameters
    ----------
    d : array_like
        Target disparity, metres.
    n_cyan, n_red : float
        Refractive indices at the design wavelengths.
    z_h : float
        Height of the prisms' lowest point above the screen, metres.
    width : array_like
        Facet width, metres.
    max_angle : float, optional
        Largest |α|, radians; default just below the critical angle of λ_cyan.

    Returns
    -------
    ndarray or float
        α, radians, same shape as ``d``.
    """
    return _inverse_call(d, width, z_h, n_cyan, n_red, max_angle, _k.QUANTITY_DISPARITY)


def alpha_for_shift(shift, n_cyan, n_red, z_h, width=0.0, max_angle=None):
    """Solve Eq. 5 for α given the pixel's offset Δx from its prism (m); NaN if unreachable."""
    return _inverse_call(shift, width, z_h, n_cyan, n_red, max_angle, _k.QUANTITY_SHIFT)


def alpha_for_parallax(motion, n_cyan, n_red, max_angle=None):
    """Solve the corrected Eq. 9 for α given the parallax motion per unit Δz; NaN if unreachable."""
    return _inverse_call(motion, 0.0, 1.0, n_cyan, n_red, max_angle, _k.QUANTITY_PARALLAX)


def max_theoretical_disparity(n_cyan, n_red, z_p=1.0):
    """Maximum theoretical disparity d_tm, Eq. 6 (n_air ≈ 1), metres.

    ``z_p (tan(90° - asin(1/n_c)) - tan(asin(n_r/n_c) - asin(1/n_c)))``: at the critical
    angle of λ_cyan, the cyan ray grazes the facet and the red ray leaves at
    asin(n_r/n_c). About 0.22 z_p for PMMA (paper, §3).
    """
    ac = math.asin(1.0 / n_cyan)
    return z_p * (math.tan(math.pi / 2 - ac) - math.tan(math.asin(n_red / n_cyan) - ac))


def transmission(alpha, n):
    """Fresnel transmission c_t at the exit facet, Eq. 8 (unpolarised, with the cosines).

    Parameters
    ----------
    alpha : array_like
        Facet angle, radians (sign ignored).
    n : float
        Refractive index at the mean wavelength λ_∅.

    Returns
    -------
    ndarray or float
        c_t in [0, 1].
    """
    a = np.abs(np.asarray(alpha, dtype=float))
    out = np.empty_like(a)
    _transmission_array(np.ascontiguousarray(a).ravel(), float(n), out.ravel())
    return float(out) if out.ndim == 0 else out


@njit(cache=True)
def _transmission_array(a, n, out):
    for i in range(a.size):
        out[i] = _k.transmission(a[i], n)


def blend_alpha(alpha_anaglyph, alpha_parallax, weight):
    """Weighted average of the anaglyph and parallax angles (§3.1): 0 → anaglyph, 1 → parallax."""
    w = float(weight)
    return (1.0 - w) * np.asarray(alpha_anaglyph) + w * np.asarray(alpha_parallax)


# --------------------------------------------------------------------------- rotation (§3.1)


def oblique_exit_angle(alpha, n, incidence):
    """Eqs. 1-2 generalised to light that meets the flat top at an angle (§3.1, rotation).

    The sun's rays travel in the x-z plane at the angle φ = ``incidence`` from -z towards
    +x (a sun off the normal, or equally a lens tilted by -φ about the prisms' axis y).
    They refract at the flat top, ``sin φ_in = sin φ / n``, meet the facet of angle α at
    α + φ_in, leave it at ``β = asin(n sin(α + φ_in))`` and travel at ``γ = β - α`` from
    -z towards +x. At φ = 0 this is Eqs. 1-2: ``sin β = n sin α``, deviation β - α.

    Parameters
    ----------
    alpha : array_like
        Facet angle, radians (α > 0 deflects towards +x).
    n : float or array_like
        Refractive index.
    incidence : float or array_like
        φ, radians.

    Returns
    -------
    ndarray or float
        γ, radians; NaN where the facet reflects totally (``n sin(α + φ_in) ≥ 1``).
    """
    a = np.asarray(alpha, dtype=float)
    n = np.asarray(n, dtype=float)
    phi_in = np.arcsin(np.sin(np.asarray(incidence, dtype=float)) / n)
    s = n * np.sin(a + phi_in)
    with np.errstate(invalid="ignore"):
        g = np.where(np.abs(s) < 1.0, np.arcsin(np.clip(s, -1.0, 1.0)), np.nan) - a
    return float(g) if g.ndim == 0 else g


def _rotation_one(a, n):
    b = np.arcsin(n * np.sin(a))
    return np.cos(a) / (np.cos(b) * np.cos(b - a) ** 2)


def rotation_parallax(alpha, n_cyan, n_red):
    """Motion of a pixel per unit tilt and unit height, at normal incidence (§3.1).

    A ray leaving a facet at height z lands at ``x = z tan γ(α, φ)``
    (:func:`oblique_exit_angle`); its motion per radian of tilt is ``z r(α)`` with::

        r(α) = d tan γ / dφ |_(φ=0) = cos α / (cos β cos²(β - α)),  sin β = n sin α,

    averaged over the two design wavelengths as in Eq. 5. r(0) = 1: undeviated light
    moves with the sun; r grows with |α| without bound towards total internal
    reflection, and is even in α, so it orders depths only for α of one sign (the
    paper's remark in §3.1).

    Parameters
    ----------
    alpha : array_like
        Facet angle, radians.
    n_cyan, n_red : float
        Refractive indices at the design wavelengths.

    Returns
    -------
    ndarray or float
        r, dimensionless (metres of motion per metre of height per radian of tilt).
    """
    a = np.abs(np.asarray(alpha, dtype=float))
    with np.errstate(invalid="ignore"):
        r = 0.5 * (_rotation_one(a, float(n_cyan)) + _rotation_one(a, float(n_red)))
    return float(r) if r.ndim == 0 else r


def alpha_for_rotation(r, n_cyan, n_red, max_angle):
    """Solve :func:`rotation_parallax` for α ≥ 0 given r ≥ 1; NaN where unreachable.

    r is monotonic in α on [0, max_angle]: the inverse is a table of 20 001 angles,
    interpolated and refined by two Newton steps on a numerical slope (better than
    1e-10 rad).
    """
    r = np.asarray(r, dtype=float)
    grid = np.linspace(0.0, float(max_angle), 20001)
    table = rotation_parallax(grid, n_cyan, n_red)
    a = np.interp(r, table, grid)
    h = 1e-7
    for _ in range(2):
        f = rotation_parallax(a, n_cyan, n_red) - r
        df = (rotation_parallax(a + h, n_cyan, n_red) - rotation_parallax(a - h, n_cyan,
                                                                          n_red)) / (2 * h)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(df > 0, f / np.where(df > 0, df, 1.0), 0.0)  # r is flat at α = 0
        a = np.clip(a - step, 0.0, float(max_angle))
    a = np.where((r >= 1.0 - 1e-12) & (r <= table[-1] * (1 + 1e-12)), a, np.nan)
    return float(a) if a.ndim == 0 else a


def tilt_limit(alpha, n):
    """Largest tilt before a facet reflects totally: ``asin(n sin(θ_c - |α|))``, radians.

    For α > 0 the limit is on the side of positive incidence φ (light travelling towards
    +x, the facet's own deflection), for α < 0 on the negative side; the other side
    reaches total reflection much later (or never within 90°). ``θ_c = asin(1/n)``.
    """
    n = float(n)
    tc = math.asin(1.0 / n)
    a = np.abs(np.asarray(alpha, dtype=float))
    v = np.arcsin(np.clip(n * np.sin(np.clip(tc - a, 0.0, None)), -1.0, 1.0))
    return float(v) if v.ndim == 0 else v
