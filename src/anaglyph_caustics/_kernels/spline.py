"""The stereo matcher's sub-pixel refinement: cubic B-spline samples along the rows.

The stereo matcher's sub-pixel refinement (:func:`anaglyph_caustics.simulation.screen.
match_disparity`) samples the right view at ``(row, column + d)`` for every pixel, and
at ``± 0.1`` bins beside that for the slope. :func:`row_samples` gives the same numbers
as ``scipy.ndimage.map_coordinates(coef, [rows, cols + d], order=3, mode="constant",
prefilter=False)`` (SciPy's ``NI_GeometricTransform`` and
``get_spline_interpolation_weights`` in ``ni_interpolation.c`` / ``ni_splines.c``):
the same weights, the same mirrored coefficients at the edges, the same 16 products
``(c · w_row) · w_col`` summed in the same order, 0 outside ``[0, W − 1]``; so the bits
are SciPy's (``tests/test_screen.py`` compares them, so a SciPy whose interpolation
rounds differently shows up there). :func:`refine_terms` and :func:`refine_step` do the
rest of each refinement step pixel by pixel, the numbers of the numpy expressions they
stand for. :func:`rows_mix` mixes the image rows of the ideal views into the screen
grid's rows. Compiled without fast-math, so that no step is reordered or fused.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["row_samples", "refine_terms", "refine_step", "rows_mix"]


@njit(cache=True, nogil=True)
def rows_mix(cy, v):
    """``cy @ v`` summed in the order of ``v``'s rows, over the nonzero entries of ``cy``.

    The ideal views' rows (:func:`anaglyph_caustics.simulation.screen.ideal_views`): each
    grid row is covered by a few image rows, so the product is a sum of a few weighted
    image rows. Summed one after the other, without fast-math, its bits depend neither
    on the machine nor on a BLAS library's number of threads, as a matrix product's do.

    Parameters
    ----------
    cy : ndarray of shape (Hs, H)
        Share of each grid row that each image row covers.
    v : ndarray of shape (H, W)

    Returns
    -------
    ndarray of shape (Hs, W)
    """
    hs, h = cy.shape
    w = v.shape[1]
    out = np.zeros((hs, w))
    for i in range(hs):
        for j in range(h):
            c = cy[i, j]
            if c != 0.0:
                for k in range(w):
                    out[i, k] += c * v[j, k]
    return out


@njit(cache=True, inline="always")
def _weights(x):
    """Cubic B-spline weights of the 4 knots around ``x`` (SciPy's order-3 formulas)."""
    x = x - math.floor(x)
    y = x
    z = 1.0 - x
    w1 = (y * y * (y - 2.0) * 3.0 + 4.0) / 6.0
    w2 = (z * z * (z - 2.0) * 3.0 + 4.0) / 6.0
    w0 = z * z * z / 6.0
    w3 = 1.0
    w3 -= w0
    w3 -= w1
    w3 -= w2
    return w0, w1, w2, w3


@njit(cache=True, inline="always")
def _mirror(idx, n):
    """SciPy's mirror extension of the coefficient index ``idx`` into ``[0, n)``."""
    if n <= 1:
        return 0
    s2 = 2 * n - 2
    if idx < 0:
        idx = s2 * (-idx // s2) + idx
        return idx + s2 if idx <= 1 - n else -idx
    if idx >= n:
        idx -= s2 * (idx // s2)
        if idx >= n:
            idx = s2 - idx
    return idx


@njit(cache=True, inline="always")
def _sample(coef, r0, r1, r2, r3, wr, x):
    """Spline value at column ``x`` of the row whose 4 coefficient rows are ``r0..r3``.

    ``wr``: the rows' weights. 0 outside ``[0, W − 1]`` (NaN included).
    """
    w = coef.shape[1]
    if not (x >= 0.0 and x <= w - 1):
        return 0.0
    wc = _weights(x)
    c0 = int(math.floor(x)) - 1
    if c0 >= 0 and c0 + 3 < w:
        c = (c0, c0 + 1, c0 + 2, c0 + 3)
    else:
        c = (_mirror(c0, w), _mirror(c0 + 1, w), _mirror(c0 + 2, w), _mirror(c0 + 3, w))
    t = 0.0
    for i, ri in enumerate((r0, r1, r2, r3)):
        for j in range(4):
            coeff = coef[ri, c[j]]
            coeff *= wr[i]
            coeff *= wc[j]
            t += coeff
    return t


@njit(cache=True, inline="always")
def _row_knots(r, h):
    """Return the 4 coefficient rows around row ``r`` of ``h`` (mirrored at the edges)."""
    return _mirror(r - 1, h), _mirror(r, h), _mirror(r + 1, h), _mirror(r + 2, h)


@njit(cache=True, inline="always")
def _value_and_slope(coef, rows, wr, x, delta):
    """Return the spline at column ``x`` of a row and its slope (central, over ±delta)."""
    r0, r1, r2, r3 = rows
    v = _sample(coef, r0, r1, r2, r3, wr, x)
    g = (_sample(coef, r0, r1, r2, r3, wr, x + delta)
         - _sample(coef, r0, r1, r2, r3, wr, x - delta)) / (2.0 * delta)
    return v, g


@njit(cache=True, nogil=True)
def row_samples(coef, shift, delta, value, slope):
    """Sample a view's cubic spline at every pixel moved along its row, and its slope.

    Parameters
    ----------
    coef : ndarray of shape (H, W)
        Cubic B-spline coefficients of the view (``scipy.ndimage.spline_filter`` of it,
        order 3, mode ``"constant"``).
    shift : ndarray of shape (H, W)
        Shift ``d`` of each pixel along its row, bins: pixel ``(r, c)`` is sampled at
        ``x = c + d[r, c]``.
    delta : float
        Half-step of the slope's central difference, bins.
    value : ndarray of shape (H, W)
        Out: the spline at ``(r, x)``.
    slope : ndarray of shape (H, W)
        Out: ``(S(r, x + delta) − S(r, x − delta)) / (2 delta)``, per bin.
    """
    h, w = coef.shape
    wr = _weights(0.0)  # every row is sampled at a knot
    for r in range(h):
        rows = _row_knots(r, h)
        for c in range(w):
            value[r, c], slope[r, c] = _value_and_slope(coef, rows, wr, float(c) + shift[r, c],
                                                        delta)


@njit(cache=True, nogil=True)
def refine_terms(coef, left, shift, delta, num, den):
    """Lucas-Kanade terms of the stereo matcher's sub-pixel refinement, at every pixel.

    With ``S`` and ``S'`` the right view's spline and slope at ``x = c + d`` as
    :func:`row_samples` gives them, ``e = L − S``: ``num = e · S'`` and ``den = S'²``
    (the numbers of those numpy expressions on :func:`row_samples`' arrays).

    Parameters
    ----------
    coef : ndarray of shape (H, W)
        Cubic B-spline coefficients of the right view.
    left : ndarray of shape (H, W)
        The left view, in the right view's units.
    shift : ndarray of shape (H, W)
        Disparity ``d`` of each pixel, bins.
    delta : float
        Half-step of the slope's central difference, bins.
    num, den : ndarray of shape (H, W)
        Out: ``e · S'`` and ``S'²``.
    """
    h, w = coef.shape
    wr = _weights(0.0)
    for r in range(h):
        rows = _row_knots(r, h)
        for c in range(w):
            v, g = _value_and_slope(coef, rows, wr, float(c) + shift[r, c], delta)
            e = left[r, c] - v
            num[r, c] = e * g
            den[r, c] = g * g


@njit(cache=True, nogil=True)
def refine_step(num_w, den_w, flat_limit, max_step, shift, ok):
    """One Lucas-Kanade step of every pixel's disparity, in place.

    Where the windowed ``den_w`` exceeds ``flat_limit``:
    ``shift += clip(num_w / den_w, −max_step, max_step)``; elsewhere (no gradient in the
    window) ``shift`` stays and ``ok`` is cleared. The numbers of the same numpy steps.

    Parameters
    ----------
    num_w, den_w : ndarray of shape (H, W)
        The windowed sums of :func:`refine_terms`' ``num`` and ``den``.
    flat_limit : float
        Largest ``den_w`` of a window without gradient.
    max_step : float
        Largest step, bins.
    shift : ndarray of shape (H, W)
        Disparity, bins; updated.
    ok : ndarray of shape (H, W), bool
        Cleared where the window is flat; updated.
    """
    h, w = shift.shape
    for r in range(h):
        for c in range(w):
            dn = den_w[r, c]
            if dn <= flat_limit:
                step = 0.0
                ok[r, c] = False
            else:
                step = num_w[r, c] / dn
            shift[r, c] += min(max(step, -max_step), max_step)
