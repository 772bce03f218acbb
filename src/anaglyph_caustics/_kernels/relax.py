"""Numba kernels of the lens computation (paper §4, Algorithm A1 lines 3-10).

Floats and arrays only; the validated wrappers are :mod:`anaglyph_caustics.relaxation`
(the relaxation) and :mod:`anaglyph_caustics.design` (the initial prisms).

State of one prism: its pixel centre ``xp`` on the screen, the horizontal width ``w`` of
its facet and the x position ``x`` of the facet centre. Its angle is a function of these:
the light must land on its own pixel, so the offset ``Δx = xp - x`` fixes
``|α| = solve_mag(|Δx|, QUANTITY_SHIFT, w, ...)`` with the sign of Δx (Eq. 5 at the facet
centre's height ``z_h + (w/2) tan|α|``, Fig. 8a). A prism can reach offsets up to
``reach(w) = shift_mean_mag(a_max, w, ...) = (z_h + (w/2) tan a_max) g(a_max)``, with
``g(a) = (tan(β_c - a) + tan(β_r - a))/2``; this bound is linear in ``w``.

Scaling a prism that sits at the maximum angle shrinks its reach, so it is pulled back
towards its pixel by ``(Δw/2) tan(a_max) g(a_max)``. This is less than ``Δw/2`` for every
angle below the critical angle of λ_cyan: β_λ < 90° gives
``tan(a) tan(β_λ - a) < tan(a) tan(90° - a) = 1`` for both wavelengths, so
``tan(a) g(a) < 1`` (0.56 at 40° in PMMA, 0.88 within 0.01° of the critical angle). Both
edges of a scaled prism therefore move inwards: scaling never creates an overlap.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import prism as _k

__all__ = [
    "reach",
    "solve_from",
    "alpha_from_offset",
    "init_prisms",
    "relax_rows",
    "evaluate_prisms",
]

#: What the second target image is, for the initial prisms and the disparity error.
TARGET_DISPARITY = 0
TARGET_PARALLAX = 1
TARGET_BLEND = 2


@njit(cache=True)
def reach(w, z_h, n_c, n_r, a_max):
    """Largest offset |Δx| (m) a prism of facet width ``w`` reaches with |α| ≤ a_max (Eq. 5)."""
    return _k.shift_mean_mag(a_max, w, z_h, n_c, n_r)


@njit(cache=True)
def solve_from(target, quantity, w, z_h, n_c, n_r, a_max, a_start):
    """:func:`prism.solve_mag` started from a nearby angle ``a_start`` (warm start).

    Same equations and the same bracket safeguard as ``solve_mag`` (Newton steps that leave
    the bracket [0, a_max] fall back to bisection); from a close start Newton converges
    quadratically in two or three steps. Stops when the Newton step is below 1e-14 rad (the
    step before it was ~1e-7 rad, so the error is at rounding level, ~1e-15 rad; the
    rounding floor of the disparity, a difference of tangents, keeps steps near 1e-15
    rad, so a tighter test would only bisect) or the residual is zero. Falls back to
    ``solve_mag`` if it has not converged after 40 steps.
    Returns NaN if ``target`` is beyond the value at ``a_max``.
    """
    if target <= 0.0:
        return 0.0
    f_hi, _ = _k._value_and_slope(a_max, quantity, w, z_h, n_c, n_r)
    if target > f_hi * (1.0 + 1e-12):
        return math.nan
    if target >= f_hi:
        return a_max
    lo = 0.0
    hi = a_max
    a = a_start
    if not (0.0 < a < a_max):
        a = 0.5 * a_max
    for _ in range(40):
        f, df = _k._value_and_slope(a, quantity, w, z_h, n_c, n_r)
        r = f - target
        if r == 0.0:
            return a
        if r > 0.0:
            hi = a
        else:
            lo = a
        a_new = a - r / df if df > 0.0 else 0.5 * (lo + hi)
        if not (lo <= a_new <= hi):
            a_new = 0.5 * (lo + hi)
        if abs(a_new - a) <= 1e-14:
            return a_new
        a = a_new
    return _k.solve_mag(target, quantity, w, z_h, n_c, n_r, a_max)


@njit(cache=True)
def alpha_from_offset(dx, w, z_h, n_c, n_r, a_max, a_start=-1.0):
    """Signed α (rad) sending the light of a prism to the offset ``dx = xp - x`` (m), Eq. 5.

    Solves Eq. 5 at the facet centre's height, ``|Δx| = (z_h + (w/2) tan a) g(a)``, for
    ``a = |α|``; the sign is that of ``dx``. ``a_start`` (a nearby |α|) warm-starts the
    Newton iteration. Offsets beyond the reach by rounding only (relative 1e-12) give
    ±a_max.
    """
    a = solve_from(abs(dx), _k.QUANTITY_SHIFT, w, z_h, n_c, n_r, a_max, a_start)
    if math.isnan(a):
        a = a_max
    return a if dx >= 0.0 else -a


@njit(cache=True)
def _reach_lin(w, z_h, gm, tm):
    """Return reach(w) from ``gm = g(a_max)`` and ``tm = tan(a_max)``.

    The same floating-point operations as ``prism._value_and_slope`` for the shift at
    a_max, so the bound agrees bit for bit with the solver's reachability test.
    """
    return (z_h + 0.5 * w * tm) * gm


@njit(cache=True)
def _k_newton_shift(dx, w, z_h, n_c, n_r, a_max, a_start):
    """Signed α for an offset ``dx`` known to be inside the reach (Eq. 5; warm Newton)."""
    target = abs(dx)
    if target <= 0.0:
        return 0.0
    lo = 0.0
    hi = a_max
    a = a_start
    if not (0.0 < a < a_max):
        a = 0.5 * a_max
    for _ in range(40):
        f, df = _k._value_and_slope(a, _k.QUANTITY_SHIFT, w, z_h, n_c, n_r)
        r = f - target
        if r == 0.0:
            break
        if r > 0.0:
            hi = a
        else:
            lo = a
        a_new = a - r / df if df > 0.0 else 0.5 * (lo + hi)
        if not (lo <= a_new <= hi):
            a_new = 0.5 * (lo + hi)
        if abs(a_new - a) <= 1e-14:
            a = a_new
            break
        a = a_new
    else:
        a = _k.solve_mag(target, _k.QUANTITY_SHIFT, w, z_h, n_c, n_r, a_max)
    return a if dx >= 0.0 else -a


@njit(cache=True)
def _clamp_to_reach(x, xp, w, z_h, gm, tm):
    """Position ``x`` pulled back so that |xp - x| ≤ reach(w)."""
    r = _reach_lin(w, z_h, gm, tm)
    if xp - x > r:
        return xp - r
    if x - xp > r:
        return xp + r
    return x


@njit(cache=True)
def _errors_of(a_signed, w, intensity, target, quantity, q_scale, S, p_s, z_h, n_c, n_r, n_m):
    """(e_i, e_d) of one prism: Eq. 10 and Eq. 11 (relative to the largest |target|)."""
    a = abs(a_signed)
    sgn = 1.0 if a_signed >= 0.0 else -1.0
    i_o = w * _k.transmission(a, n_m) / (S * p_s)
    e_i = 1.0 - i_o / intensity
    if quantity == TARGET_PARALLAX:
        q = sgn * _k.parallax_mag(a, n_c, n_r)
    else:
        q = sgn * _k.disparity_mag(a, w, z_h, n_c, n_r)
    e_d = (q - target) / q_scale
    return e_i, e_d


@njit(cache=True)
def _table(quantity, z_h, n_c, n_r, a_max, n):
    """Values of a quantity at w = 0 on ``n`` angles in [0, a_max] (start values for Newton)."""
    a = np.linspace(0.0, a_max, n)
    f = np.empty(n)
    for k in range(n):
        f[k], _ = _k._value_and_slope(a[k], quantity, 0.0, z_h, n_c, n_r)
    return a, f


@njit(cache=True)
def _start(target, a_tab, f_tab):
    """Angle interpolated from the table for ``target`` (≥ 0); a start for Newton."""
    k = np.searchsorted(f_tab, target)
    if k <= 0:
        return a_tab[1] * 0.5
    if k >= f_tab.size:
        return a_tab[-1] * 0.999
    t = (target - f_tab[k - 1]) / (f_tab[k] - f_tab[k - 1])
    return a_tab[k - 1] + t * (a_tab[k] - a_tab[k - 1])


@njit(cache=True)
def _init_one(inten, t_disp, t_par, mode, blend_w, S, p_s, z_h, n_c, n_r, n_m, a_max, tabs):
    """Compute the initial (α, w) of one pixel: Eqs. 4/9 for α, Eq. 7 for w, together.

    The width of Eq. 7, ``w = I S p_s / c_t(α)``, and the angle that gives the target
    disparity at the facet centre's height (which depends on w) are solved by one Newton
    iteration in α in which w follows the current α (its dependence on α is tiny: the
    iteration converges like Newton's). The final α solves Eqs. 1-4 exactly for the final
    w; Eq. 7 then holds to ~1e-14 relative.

    Returns NaN for α if the target is unreachable with |α| ≤ a_max.
    """
    a_tab, fd_tab, fp_tab = tabs
    a_par = 0.0
    if mode != TARGET_DISPARITY:
        a_par = solve_from(
            abs(t_par),
            _k.QUANTITY_PARALLAX,
            0.0,
            1.0,
            n_c,
            n_r,
            a_max,
            _start(abs(t_par), a_tab, fp_tab),
        )
        if math.isnan(a_par):
            return math.nan, 0.0
        if t_par < 0.0:
            a_par = -a_par
    if mode == TARGET_PARALLAX:
        return a_par, inten * S * p_s / _k.transmission(abs(a_par), n_m)
    target = abs(t_disp)
    sgn = 1.0 if t_disp >= 0.0 else -1.0
    # reachable iff target <= d(a_max, w(a_max)) (both grow with α); d is linear in w
    g_max = fd_tab[-1] / z_h
    t_max = math.tan(a_max)
    w_top = (
        inten
        * S
        * p_s
        / _k.transmission(
            a_max
            if mode == TARGET_DISPARITY
            else max(abs((1.0 - blend_w) * sgn * a_max + blend_w * a_par), abs(a_par)),
            n_m,
        )
    )
    if target > (z_h + 0.5 * w_top * t_max) * g_max * (1.0 + 1e-12):
        return math.nan, w_top
    ad = _start(target, a_tab, fd_tab)
    lo = 0.0
    hi = a_max
    w = 0.0
    alpha = 0.0
    if target <= 0.0:
        ad = 0.0
    for _ in range(100):
        alpha = (
            sgn * ad if mode == TARGET_DISPARITY else (1.0 - blend_w) * sgn * ad + blend_w * a_par
        )
        w = inten * S * p_s / _k.transmission(abs(alpha), n_m)
        if target <= 0.0:
            break
        f, df = _k._value_and_slope(ad, _k.QUANTITY_DISPARITY, w, z_h, n_c, n_r)
        r = f - target
        if r == 0.0:
            break
        if r > 0.0:
            hi = ad
        else:
            lo = ad
        a_new = ad - r / df if df > 0.0 else 0.5 * (lo + hi)
        if not (lo <= a_new <= hi):
            a_new = 0.5 * (lo + hi)
        if abs(a_new - ad) <= 1e-14:
            ad = a_new
            break
        ad = a_new
    if target > (z_h + 0.5 * w * t_max) * g_max * (1.0 + 1e-12):
        return math.nan, w
    # the last step moved α by < 1e-14 rad after w was computed: α solves Eqs. 1-4 for w
    alpha = sgn * ad if mode == TARGET_DISPARITY else (1.0 - blend_w) * sgn * ad + blend_w * a_par
    return alpha, w


@njit(cache=True, parallel=True)
def init_prisms(intensity, t_disp, t_par, pix_x, mode, blend_w, S, p_s, z_h, n_c, n_r, n_m, a_max):
    """Compute the initial prisms of a whole image (Algorithm A1 line 4; Eqs. 4, 5, 7-9).

    Parameters
    ----------
    intensity : ndarray (H, W)
        Target intensity in [0, 1]; 0 means no prism.
    t_disp, t_par : ndarray (H, W)
        Target disparity (m) and parallax motion per unit Δz.
    pix_x : ndarray (H, W)
        Where each prism's mean centre ray is aimed, m: the pixel centres, or a traced
        refinement's per-prism aim points.
    mode : int
        ``TARGET_DISPARITY``, ``TARGET_PARALLAX`` or ``TARGET_BLEND``.

    Returns
    -------
    alpha, width, x : ndarray (H, W)
        Signed angle (NaN where unreachable or inactive), facet width (0 where inactive),
        facet-centre position ``x = xp - Δx`` (Eq. 5; NaN where inactive).
    """
    H, W = intensity.shape
    alpha = np.full((H, W), np.nan)
    width = np.zeros((H, W))
    x = np.full((H, W), np.nan)
    a_tab, fd_tab = _table(_k.QUANTITY_DISPARITY, z_h, n_c, n_r, a_max, 1024)
    _, fp_tab = _table(_k.QUANTITY_PARALLAX, 1.0, n_c, n_r, a_max, 1024)
    tabs = (a_tab, fd_tab, fp_tab)
    for r in prange(H):
        for c in range(W):
            inten = intensity[r, c]
            if inten <= 0.0:
                continue
            a, w = _init_one(
                inten,
                t_disp[r, c],
                t_par[r, c],
                mode,
                blend_w,
                S,
                p_s,
                z_h,
                n_c,
                n_r,
                n_m,
                a_max,
                tabs,
            )
            alpha[r, c] = a
            width[r, c] = w
            if not math.isnan(a):
                s = 1.0 if a >= 0.0 else -1.0
                x[r, c] = pix_x[r, c] - s * _k.shift_mean_mag(abs(a), w, z_h, n_c, n_r)
    return alpha, width, x


@njit(cache=True, parallel=True)
def evaluate_prisms(alpha, width, active, S, p_s, z_h, n_c, n_r, n_m):
    """Designed intensity (Eq. 7), disparity (Eq. 4) and parallax (§3.1) of every prism.

    Returns
    -------
    intensity, disparity, parallax : ndarray (H, W)
        ``w c_t / (S p_s)``; metres; per unit Δz. Zero where inactive.
    """
    H, W = alpha.shape
    i_o = np.zeros((H, W))
    d_o = np.zeros((H, W))
    p_o = np.zeros((H, W))
    for r in prange(H):
        for c in range(W):
            if not active[r, c]:
                continue
            a = abs(alpha[r, c])
            s = 1.0 if alpha[r, c] >= 0.0 else -1.0
            w = width[r, c]
            i_o[r, c] = w * _k.transmission(a, n_m) / (S * p_s)
            d_o[r, c] = s * _k.disparity_mag(a, w, z_h, n_c, n_r)
            p_o[r, c] = s * _k.parallax_mag(a, n_c, n_r)
    return i_o, d_o, p_o


# --------------------------------------------------------------------------- relaxation


@njit(cache=True)
def _overlap(X, Wd, i, j):
    """δ = (x_i + w_i/2) - (x_j - w_j/2) of the neighbours i < j (m)."""
    return (X[i] + 0.5 * Wd[i]) - (X[j] - 0.5 * Wd[j])


@njit(cache=True)
def _pair_overlap_scaled(f, xi, wi, xpi, xj, wj, xpj, z_h, gm, tm):
    """Overlap of a pair after scaling both by ``f`` (pulled back into reach)."""
    xi2 = _clamp_to_reach(xi, xpi, f * wi, z_h, gm, tm)
    xj2 = _clamp_to_reach(xj, xpj, f * wj, z_h, gm, tm)
    return (xi2 + 0.5 * f * wi) - (xj2 - 0.5 * f * wj)


@njit(cache=True)
def _exact_scale_factor(xi, wi, xpi, xj, wj, xpj, z_h, gm, tm):
    """Largest common scale f in [0, 1] leaving the pair without overlap (bisection).

    The overlap after scaling is piecewise linear and increasing in f (see the module
    docstring), so bisection converges; the returned f has overlap ≤ 0. Returns 0 if even
    zero widths overlap (centres pulled past each other).
    """
    if _pair_overlap_scaled(0.0, xi, wi, xpi, xj, wj, xpj, z_h, gm, tm) > 0.0:
        return 0.0
    lo = 0.0
    hi = 1.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if _pair_overlap_scaled(mid, xi, wi, xpi, xj, wj, xpj, z_h, gm, tm) > 0.0:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-16:
            break
    return lo


@njit(cache=True)
def _update(
    k,
    X,
    Wd,
    XP,
    A,
    EI,
    ED,
    IT,
    TQ,
    touched,
    quantity,
    q_scale,
    S,
    p_s,
    z_h,
    n_c,
    n_r,
    n_m,
    a_max,
    gm,
    tm,
):
    """Recompute α (Eq. 5 inverted at the facet's height) and the errors of prism k."""
    dx = XP[k] - X[k]
    if abs(dx) >= _reach_lin(Wd[k], z_h, gm, tm):
        a = a_max if dx >= 0.0 else -a_max  # clamped at the reach: exactly the maximum
    else:
        a = _k_newton_shift(dx, Wd[k], z_h, n_c, n_r, a_max, abs(A[k]))
    A[k] = a
    ei, ed = _errors_of(a, Wd[k], IT[k], TQ[k], quantity, q_scale, S, p_s, z_h, n_c, n_r, n_m)
    EI[k] = ei
    ED[k] = ed
    touched[k] = True


@njit(cache=True)
def _scale_pair(i, j, f, X, Wd, XP, z_h, gm, tm):
    """Scale prisms i and j by f about their centres, pulling back those beyond reach."""
    Wd[i] *= f
    Wd[j] *= f
    X[i] = _clamp_to_reach(X[i], XP[i], Wd[i], z_h, gm, tm)
    X[j] = _clamp_to_reach(X[j], XP[j], Wd[j], z_h, gm, tm)


@njit(cache=True)
def _exact_scale_pair(i, j, X, Wd, XP, z_h, gm, tm):
    """Scale both prisms of the pair exactly enough to remove their overlap."""
    f = _exact_scale_factor(X[i], Wd[i], XP[i], X[j], Wd[j], XP[j], z_h, gm, tm)
    _scale_pair(i, j, f, X, Wd, XP, z_h, gm, tm)
    if f == 0.0 and X[i] > X[j]:
        # Degenerate: even zero-width prisms cross. Both carry no light any more; put them
        # at a common point so that the order is kept.
        m = 0.5 * (X[i] + X[j])
        X[i] = m
        X[j] = m


@njit(cache=True)
def _step(i, j, move_right, X, Wd, XP, cap, omega, p_s, tol, z_h, gm, tm):
    """One relaxation step on the overlapping pair i < j (§4).

    Moves the right prism to the right (``move_right``) or the left prism to the left by
    ``s = min(cap, δ)``, clamped to the prism's reachable offsets, and scales both by
    ``ω^(s/p_s)``. If neither prism can move apart, both are scaled exactly enough to
    remove the overlap. Returns True if anything changed.
    """
    d = _overlap(X, Wd, i, j)
    if d <= tol:
        return False
    s = min(cap, d)
    if move_right:
        lim = XP[j] + _reach_lin(Wd[j], z_h, gm, tm)
        s_act = min(s, max(0.0, lim - X[j]))
        X[j] += s_act
    else:
        lim = XP[i] - _reach_lin(Wd[i], z_h, gm, tm)
        s_act = min(s, max(0.0, X[i] - lim))
        X[i] -= s_act
    changed = False
    if s_act > 0.0:
        f = omega ** (s_act / p_s)
        _scale_pair(i, j, f, X, Wd, XP, z_h, gm, tm)
        changed = True
    if _overlap(X, Wd, i, j) > tol:
        # can either still move apart (in its own pass)?
        free_j = XP[j] + _reach_lin(Wd[j], z_h, gm, tm) - X[j] > tol
        free_i = X[i] - (XP[i] - _reach_lin(Wd[i], z_h, gm, tm)) > tol
        if not (free_i or free_j):
            _exact_scale_pair(i, j, X, Wd, XP, z_h, gm, tm)
            changed = True
    return changed


#: Initial length of the relaxation history; it doubles as iterations run, so its memory
#: follows the iterations done, not the ``max_iter`` allowed.
_HISTORY_START = 1024


@njit(cache=True)
def _grown(a, n):
    """Copy of ``a`` (1-D) with room for ``n`` entries (the new ones zero)."""
    b = np.zeros(n, dtype=a.dtype)
    b[: a.size] = a
    return b


@njit(cache=True)
def _row_error_sums(ei, ed, n):
    """Σ|EI| and Σ|ED| (intensity and disparity errors) over the first ``n`` prisms of a row."""
    se = 0.0
    sd = 0.0
    for k in range(n):
        se += abs(ei[k])
        sd += abs(ed[k])
    return se, sd


@njit(cache=True)
def _count_overlaps(X, Wd, n, tol):
    cnt = 0
    for k in range(n - 1):
        if _overlap(X, Wd, k, k + 1) > tol:
            cnt += 1
    return cnt


@njit(cache=True)
def _row_iteration(
    X,
    Wd,
    XP,
    A,
    EI,
    ED,
    IT,
    TQ,
    touched,
    n,
    quantity,
    q_scale,
    S,
    p_s,
    z_h,
    n_c,
    n_r,
    n_m,
    a_max,
    omega,
    cap,
    tol,
    gm,
    tm,
    dirty,
):
    """Both passes of one relaxation iteration on one row (sorted by position).

    The moves and scalings depend only on positions, widths and the (closed-form) reach;
    α is a function of a prism's position and width (its light lands on its pixel), so it
    is recomputed once per iteration for every prism that changed, which gives the same
    α as recomputing it after every move at a fraction of the cost.
    """
    # left to right: move only the right prism of an overlapping pair to the right
    for k in range(n - 1):
        if _step(k, k + 1, True, X, Wd, XP, cap, omega, p_s, tol, z_h, gm, tm):
            dirty[k] = True
            dirty[k + 1] = True
    # right to left: move only the left prism of an overlapping pair to the left
    for k in range(n - 2, -1, -1):
        if _step(k, k + 1, False, X, Wd, XP, cap, omega, p_s, tol, z_h, gm, tm):
            dirty[k] = True
            dirty[k + 1] = True
    for k in range(n):
        if dirty[k]:
            dirty[k] = False
            _update(
                k,
                X,
                Wd,
                XP,
                A,
                EI,
                ED,
                IT,
                TQ,
                touched,
                quantity,
                q_scale,
                S,
                p_s,
                z_h,
                n_c,
                n_r,
                n_m,
                a_max,
                gm,
                tm,
            )
    return _count_overlaps(X, Wd, n, tol)


@njit(cache=True, parallel=True)
def relax_rows(
    x0,
    w0,
    alpha0,
    pix_x,
    active,
    intensity,
    target,
    quantity,
    q_scale,
    S,
    p_s,
    z_h,
    n_c,
    n_r,
    n_m,
    a_max,
    omega,
    step_cap,
    tol,
    max_iter,
):
    """Relax every row (Algorithm A1 lines 5-10), rows in parallel.

    Parameters
    ----------
    x0, w0, alpha0 : ndarray (H, W)
        Initial facet-centre positions (m), widths (m) and signed angles (rad).
    pix_x : ndarray (H, W)
        Aim point of each prism's mean centre ray (the pixel centres, or a traced
        refinement's aims), m.
    active : ndarray (H, W) of bool
        Pixels with a prism.
    intensity : ndarray (H, W)
        Target intensity (for Eq. 10).
    target, quantity, q_scale
        Target of the disparity error (m, or per unit Δz if ``quantity`` is
        ``TARGET_PARALLAX``) and its normaliser max|target| (Eq. 11 as corrected).
    S, p_s, z_h, n_c, n_r, n_m, a_max : float
        Overall intensity, pixel size (m), screen distance (m), indices, maximum |α|.
    omega : float
        ω^l; a step of s scales both prisms by ω^(s/p_s).
    step_cap : float
        Largest move per step, m.
    tol : float
        Overlap tolerance, m.
    max_iter : int
        Iterations after which remaining overlaps are removed by scaling alone.

    Returns
    -------
    x, w, alpha : ndarray (H, W)
        Relaxed prisms (untouched prisms keep ``alpha0`` bit for bit).
    hist_overlaps : ndarray (K,) int64, hist_ei, hist_ed : ndarray (K,)
        Overlapping pairs, mean |e_i| and mean |e_d| over active pixels, after each
        iteration (entry 0: initial state), K = iterations + 1.
    rows_iter : ndarray (H,) int64
        Iterations each row needed.
    forced : ndarray (H,) bool
        Rows that still overlapped after ``max_iter`` iterations.
    """
    H, W = x0.shape
    gm, _ = _k._value_and_slope(a_max, _k.QUANTITY_PARALLAX, 0.0, 1.0, n_c, n_r)
    tm = math.tan(a_max)
    n_row = np.zeros(H, dtype=np.int64)
    order = np.zeros((H, W), dtype=np.int64)
    X = np.zeros((H, W))
    Wd = np.zeros((H, W))
    XP = np.zeros((H, W))
    A = np.zeros((H, W))
    EI = np.zeros((H, W))
    ED = np.zeros((H, W))
    IT = np.ones((H, W))
    TQ = np.zeros((H, W))
    touched = np.zeros((H, W), dtype=np.bool_)
    dirty = np.zeros((H, W), dtype=np.bool_)
    cnt = np.zeros(H, dtype=np.int64)
    done = np.zeros(H, dtype=np.bool_)
    rows_iter = np.zeros(H, dtype=np.int64)
    forced = np.zeros(H, dtype=np.bool_)
    n_active = 0
    for r in range(H):
        for c in range(W):
            if active[r, c]:
                n_active += 1
    for r in prange(H):
        cols = np.empty(W, dtype=np.int64)
        m = 0
        for c in range(W):
            if active[r, c]:
                cols[m] = c
                m += 1
        n_row[r] = m
        if m == 0:
            done[r] = True
            continue
        xs = np.empty(m)
        for k in range(m):
            xs[k] = x0[r, cols[k]]
        srt = np.argsort(xs, kind="mergesort")  # stable: ties keep column order
        for k in range(m):
            c = cols[srt[k]]
            order[r, k] = c
            X[r, k] = x0[r, c]
            Wd[r, k] = w0[r, c]
            XP[r, k] = pix_x[r, c]
            A[r, k] = alpha0[r, c]
            IT[r, k] = intensity[r, c]
            TQ[r, k] = target[r, c]
            ei, ed = _errors_of(
                alpha0[r, c],
                w0[r, c],
                intensity[r, c],
                target[r, c],
                quantity,
                q_scale,
                S,
                p_s,
                z_h,
                n_c,
                n_r,
                n_m,
            )
            EI[r, k] = ei
            ED[r, k] = ed
        cnt[r] = _count_overlaps(X[r], Wd[r], m, tol)
        if cnt[r] == 0:
            done[r] = True

    denom = max(n_active, 1)
    n_hist = min(max_iter + 1, _HISTORY_START)
    hist_o = np.zeros(n_hist, dtype=np.int64)
    hist_ei = np.zeros(n_hist)
    hist_ed = np.zeros(n_hist)
    row_ei = np.zeros(H)
    row_ed = np.zeros(H)
    for r in range(H):
        row_ei[r], row_ed[r] = _row_error_sums(EI[r], ED[r], n_row[r])
    hist_o[0] = cnt.sum()
    hist_ei[0] = row_ei.sum() / denom
    hist_ed[0] = row_ed.sum() / denom

    it = 0
    while it < max_iter:
        if done.all():
            break
        it += 1
        for r in prange(H):
            if done[r]:
                continue
            cnt[r] = _row_iteration(
                X[r],
                Wd[r],
                XP[r],
                A[r],
                EI[r],
                ED[r],
                IT[r],
                TQ[r],
                touched[r],
                n_row[r],
                quantity,
                q_scale,
                S,
                p_s,
                z_h,
                n_c,
                n_r,
                n_m,
                a_max,
                omega,
                step_cap,
                tol,
                gm,
                tm,
                dirty[r],
            )
            rows_iter[r] = it
            row_ei[r], row_ed[r] = _row_error_sums(EI[r], ED[r], n_row[r])
            if cnt[r] == 0:
                done[r] = True
        if it >= hist_o.size:
            n_hist = min(max_iter + 1, 2 * hist_o.size)
            hist_o = _grown(hist_o, n_hist)
            hist_ei = _grown(hist_ei, n_hist)
            hist_ed = _grown(hist_ed, n_hist)
        hist_o[it] = cnt.sum()
        hist_ei[it] = row_ei.sum() / denom
        hist_ed[it] = row_ed.sum() / denom

    # overlaps left after max_iter: remove them by scaling alone (one sweep suffices, as
    # scaling moves both edges inwards and never creates a new overlap)
    any_forced = False
    for r in range(H):
        if not done[r]:
            forced[r] = True
            any_forced = True
    if any_forced:
        for r in range(H):
            if not forced[r]:
                continue
            for k in range(n_row[r] - 1):
                if _overlap(X[r], Wd[r], k, k + 1) > tol:
                    _exact_scale_pair(k, k + 1, X[r], Wd[r], XP[r], z_h, gm, tm)
                    for j in (k, k + 1):
                        _update(
                            j,
                            X[r],
                            Wd[r],
                            XP[r],
                            A[r],
                            EI[r],
                            ED[r],
                            IT[r],
                            TQ[r],
                            touched[r],
                            quantity,
                            q_scale,
                            S,
                            p_s,
                            z_h,
                            n_c,
                            n_r,
                            n_m,
                            a_max,
                            gm,
                            tm,
                        )
            cnt[r] = _count_overlaps(X[r], Wd[r], n_row[r], tol)
            row_ei[r], row_ed[r] = _row_error_sums(EI[r], ED[r], n_row[r])
        hist_o[it] = cnt.sum()
        hist_ei[it] = row_ei.sum() / denom
        hist_ed[it] = row_ed.sum() / denom

    x_out = x0.copy()
    w_out = w0.copy()
    a_out = alpha0.copy()
    for r in range(H):
        for k in range(n_row[r]):
            c = order[r, k]
            if touched[r, k]:
                x_out[r, c] = X[r, k]
                w_out[r, c] = Wd[r, k]
                a_out[r, c] = A[r, k]
    return (
        x_out,
        w_out,
        a_out,
        hist_o[: it + 1].copy(),
        hist_ei[: it + 1].copy(),
        hist_ed[: it + 1].copy(),
        rows_iter,
        forced,
    )
