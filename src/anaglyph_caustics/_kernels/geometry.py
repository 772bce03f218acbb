"""Numba kernels of the row outlines: curved-prism subdivision and outline emission.

Floats and arrays only; no dataclasses, no I/O. The validated public interface is
:func:`anaglyph_caustics.geometry.build_geometry`.

Conventions (see :mod:`anaglyph_caustics._kernels.prism`): light travels towards -z and
leaves a piece of the prism's bottom whose angle magnitude is ``a``; a piece that deflects
towards +x (sign ``s = +1``) is high on its left and low on its right, a piece with
``s = -1`` is mirrored. A piece of horizontal width ``h`` whose *lower* end lies at height
``z0`` has its centre at ``z0 + (h/2) tan a``, which is exactly what
:func:`prism.facet_height` computes, so ``prism.solve_mag(|Δx|, QUANTITY_SHIFT, h, z0, ...)``
gives the angle whose centre ray (mean of λ_cyan and λ_red, Eq. 5) is shifted by ``Δx``.

Subdivision (paper §3 "single curved", Fig. 5b, Fig. 6, Algorithm A1 line 12). A prism
over ``[x_L, x_R]`` serving the pixel centred at ``P`` is split into ``k`` pieces of equal
width. Every piece must send its centre ray to ``P``; pieces left of ``P`` deflect towards
+x, pieces right of ``P`` towards -x. The lowest point of the prism is the boundary where
the sign changes (or the right/left end if all pieces share one sign). Starting there at
the prism's level ``z_low``, the pieces are solved outwards one after the other: the lower
end of every piece is the upper end of the piece solved before it, so the heights and
angles are consistent by construction, exactly (no fixed-point iteration is needed for a
given ``z_low``). Going outwards both |Δx| and the height grow; |Δx|/z grows because
``tan a · tan(β - a) < 1`` below the critical angle, so |α| grows outwards: the bottom is
convex and no concave area is left inside the prism (the paper reaches this by iterating
Fig. 6's angle/position updates).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import prism as _p

__all__ = [
    "MODE_SHIFT",
    "MODE_LEAST_SQUARES",
    "solve_prisms",
    "emit_rows",
]

MODE_SHIFT = 0  # every piece's mean centre ray lands on the pixel centre (planar, single-curved)
MODE_LEAST_SQUARES = 1  # least squares of red and cyan landing errors (double-curved)


@njit(cache=True)
def _tan_dev(a, n):
    """tan(β - a) with sin β = n sin a (sideways slope of a refracted ray)."""
    return math.tan(math.asin(n * math.sin(a)) - a)


@njit(cache=True)
def _ls_residual_slope(a, h, z0, u_c, u_r, n_c, n_r):
    """dF/da of F(a) = (z T_c - u_c)² + (z T_r - u_r)², z = z0 + (h/2) tan a."""
    ta = math.tan(a)
    z = z0 + 0.5 * h * ta
    dz = 0.5 * h * (1.0 + ta * ta)
    ca = math.cos(a)
    bc = math.asin(n_c * math.sin(a))
    br = math.asin(n_r * math.sin(a))
    tc = math.tan(bc - a)
    tr = math.tan(br - a)
    dtc = (1.0 + tc * tc) * (n_c * ca / math.cos(bc) - 1.0)
    dtr = (1.0 + tr * tr) * (n_r * ca / math.cos(br) - 1.0)
    ec = z * tc - u_c
    er = z * tr - u_r
    return 2.0 * ec * (dz * tc + z * dtc) + 2.0 * er * (dz * tr + z * dtr)


@njit(cache=True)
def _solve_ls(h, z0, u_c, u_r, n_c, n_r, a_max):
    """Angle magnitude in [0, a_max] minimising the red/cyan landing errors (bisection on F')."""
    lo = 0.0
    hi = a_max
    if _ls_residual_slope(lo, h, z0, u_c, u_r, n_c, n_r) >= 0.0:
        return 0.0
    if _ls_residual_slope(hi, h, z0, u_c, u_r, n_c, n_r) <= 0.0:
        return hi
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if _ls_residual_slope(mid, h, z0, u_c, u_r, n_c, n_r) > 0.0:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-16:
            break
    return 0.5 * (lo + hi)


@njit(cache=True)
def _solve_shift(target, h, z0, n_c, n_r, a_max, guess):
    """Angle magnitude in [0, a_max] whose centre ray is shifted by ``target`` (Eq. 5).

    The same equation as ``prism.solve_mag(target, QUANTITY_SHIFT, h, z0, ...)`` (the
    shift is strictly increasing in the angle), by a safeguarded Newton iteration started
    at ``guess``: a piece's angle is close to its prism's planar angle, and in the
    alignment iterations to its previous value, so 2-4 steps reach machine precision.
    Returns ``a_max`` when ``target`` is not reachable (reported by the caller).
    """
    if target <= 0.0:
        return 0.0
    lo = 0.0
    hi = a_max
    a = guess
    if not (lo < a < hi):
        a = 0.5 * (lo + hi)
    for _ in range(100):
        f, df = _p._value_and_slope(a, _p.QUANTITY_SHIFT, h, z0, n_c, n_r)
        r = f - target
        if r > 0.0:
            hi = a
        else:
            lo = a
        if abs(r) <= 4e-16 * target:  # converged to rounding (|δa| ~ 1e-16 rad)
            return a
        a_new = a - r / df if df > 0.0 else 0.5 * (lo + hi)
        if not (lo < a_new < hi):
            a_new = 0.5 * (lo + hi)
        if abs(a_new - a) <= 1e-15 or hi - lo <= 1e-15:
            a = a_new
            break
        a = a_new
    if a_max - a < 1e-12:
        f, _ = _p._value_and_slope(a_max, _p.QUANTITY_SHIFT, h, z0, n_c, n_r)
        if f < target:
            return a_max
    return a


@njit(cache=True)
def _solve_ls_newton(h, z0, u_c, u_r, n_c, n_r, a_max, guess):
    """Zero of dF/da (least squares of the red and cyan errors) near ``guess``.

    Newton steps with a central-difference second derivative, safeguarded by bisection
    inside a bracket grown from ``guess``; falls back to :func:`_solve_ls`.
    """
    eps = 1e-7
    lo = max(0.0, guess - 1e-3)
    hi = min(a_max, guess + 1e-3)
    glo = _ls_residual_slope(lo, h, z0, u_c, u_r, n_c, n_r)
    ghi = _ls_residual_slope(hi, h, z0, u_c, u_r, n_c, n_r)
    if not (glo < 0.0 < ghi):
        return _solve_ls(h, z0, u_c, u_r, n_c, n_r, a_max)
    a = min(max(guess, lo), hi)
    for _ in range(60):
        g = _ls_residual_slope(a, h, z0, u_c, u_r, n_c, n_r)
        if g > 0.0:
            hi = a
        elif g < 0.0:
            lo = a
        else:
            return a
        gp = (_ls_residual_slope(a + eps, h, z0, u_c, u_r, n_c, n_r)
              - _ls_residual_slope(a - eps, h, z0, u_c, u_r, n_c, n_r)) / (2.0 * eps)
        a_new = a - g / gp if gp > 0.0 else 0.5 * (lo + hi)
        if not (lo < a_new < hi):
            a_new = 0.5 * (lo + hi)
        if abs(a_new - a) <= 1e-15 or hi - lo <= 1e-15:
            return a_new
        a = a_new
    return a


@njit(cache=True)
def _solve_piece(mode, dx_mag, h, z0, u_c, u_r, n_c, n_r, a_max, guess):
    a = _solve_shift(dx_mag, h, z0, n_c, n_r, a_max, guess)
    if mode == MODE_SHIFT:
        return a
    return _solve_ls_newton(h, z0, u_c, u_r, n_c, n_r, a_max, a)


@njit(cache=True)
def solve_prisms(x_left, x_right, pixel_x, disparity, n_pieces, z_low, b_start, mode,
                 n_c, n_r, a_max, guess, warm, bx, bz, p_alpha, p_land, p_disp, p_zc):
    """Subdivide and solve every prism (see the module docstring).

    Parameters
    ----------
    x_left, x_right : ndarray of shape (P,)
        Facet x-interval of each prism, metres.
    pixel_x : ndarray of shape (P,)
        x of the pixel centre each prism serves, metres.
    disparity : ndarray of shape (P,)
        Target disparity of each prism's pixel (used by the least-squares mode), metres.
    n_pieces : ndarray of shape (P,), int64
        Number of planar pieces ``k`` of each prism (1 = planar prism).
    z_low : ndarray of shape (P,)
        Height of each prism's lowest point above the screen, metres.
    b_start : ndarray of shape (P + 1,), int64
        Prism ``p`` owns boundaries ``b_start[p] .. b_start[p] + n_pieces[p]`` and pieces
        ``b_start[p] - p .. b_start[p] - p + n_pieces[p] - 1``.
    mode : int
        ``MODE_SHIFT`` or ``MODE_LEAST_SQUARES``.
    n_c, n_r : float
        Refractive indices at λ_cyan and λ_red.
    a_max : float
        Largest angle magnitude, radians.
    guess : ndarray of shape (P,)
        Start of the angle iteration of every piece of a prism (e.g. its planar |α|).
    warm : bool
        Start instead from the angles already in ``p_alpha`` (a previous solve).
    bx, bz : ndarray of shape (B,)
        Output: x and z of every piece boundary, metres.
    p_alpha, p_land, p_disp, p_zc : ndarray of shape (B - P,)
        Output per piece: signed angle (rad), landing x of the mean centre ray (m),
        disparity x_cyan - x_red of the centre ray (m), centre height (m).
    """
    for p in range(x_left.size):
        k = n_pieces[p]
        b0 = b_start[p]
        q0 = b0 - p
        w = x_right[p] - x_left[p]
        h = w / k
        P = pixel_x[p]
        D = disparity[p]
        for j in range(k + 1):
            bx[b0 + j] = x_left[p] + j * h
        bx[b0 + k] = x_right[p]
        # number of pieces deflecting towards +x (their centre left of the pixel)
        m = 0
        for j in range(k):
            if 0.5 * (bx[b0 + j] + bx[b0 + j + 1]) <= P:
                m = j + 1
        bz[b0 + m] = z_low[p]
        # pieces left of the low point, deflecting towards +x, solved leftwards
        g_prev = guess[p]
        for j in range(m - 1, -1, -1):
            hj = bx[b0 + j + 1] - bx[b0 + j]
            c = 0.5 * (bx[b0 + j] + bx[b0 + j + 1])
            z0 = bz[b0 + j + 1]
            # start from the previous iteration, else from the neighbouring piece
            g0 = abs(p_alpha[q0 + j]) if warm else g_prev
            a = _solve_piece(mode, P - c, hj, z0, P - c + 0.5 * D, P - c - 0.5 * D, n_c, n_r,
                             a_max, g0)
            bz[b0 + j] = z0 + hj * math.tan(a)
            p_alpha[q0 + j] = a
            g_prev = a
        # pieces right of the low point, deflecting towards -x, solved rightwards
        g_prev = guess[p]
        for j in range(m, k):
            hj = bx[b0 + j + 1] - bx[b0 + j]
            c = 0.5 * (bx[b0 + j] + bx[b0 + j + 1])
            z0 = bz[b0 + j]
            g0 = abs(p_alpha[q0 + j]) if warm else g_prev
            a = _solve_piece(mode, c - P, hj, z0, c - P - 0.5 * D, c - P + 0.5 * D, n_c, n_r,
                             a_max, g0)
            bz[b0 + j + 1] = z0 + hj * math.tan(a)
            p_alpha[q0 + j] = -a
            g_prev = a
        for j in range(k):
            a = abs(p_alpha[q0 + j])
            s = 1.0 if p_alpha[q0 + j] >= 0.0 else -1.0
            zc = 0.5 * (bz[b0 + j] + bz[b0 + j + 1])
            c = 0.5 * (bx[b0 + j] + bx[b0 + j + 1])
            tc = _tan_dev(a, n_c)
            tr = _tan_dev(a, n_r)
            p_zc[q0 + j] = zc
            p_land[q0 + j] = c + s * zc * 0.5 * (tc + tr)
            p_disp[q0 + j] = s * zc * (tc - tr)


@njit(cache=True)
def _push(vx, vz, vk, vp, n, x, z, kind, pix):
    vx[n] = x
    vz[n] = z
    vk[n] = kind
    vp[n] = pix
    return n + 1


@njit(cache=True)
def _teeth(g, tooth, min_feature):
    """Return the number and width of the zigzag teeth fitted into a gap of width ``g``.

    Teeth are at most ``tooth`` wide; if that makes them narrower than ``min_feature``,
    fewer, wider teeth are used; 0 teeth where even one would be too narrow.
    """
    n_teeth = int(math.ceil(g / tooth * (1.0 - 1e-12)))
    if n_teeth < 1:
        n_teeth = 1
    t = g / n_teeth
    if t < min_feature:
        n_teeth = int(math.floor(g / (min_feature)))
        if n_teeth > 0:
            t = g / n_teeth
    return n_teeth, t


@njit(cache=True)
def _fill(vx, vz, vk, vp, n, xa, xb, base, zb, has_right, tooth, min_feature, k_vert,
          k_zig, k_other, z_snap):
    """Emit the fill of the empty stretch [xa, xb] (the current point is at x = xa).

    A 45° zigzag, teeth pointing down with their tips at ``base`` and the valleys between
    them at ``base + t/2``, ``t = (xb - xa)/n_teeth`` <= ``tooth``; teeth narrower than
    ``min_feature`` are merged (fewer, wider teeth); a stretch narrower than
    ``min_feature`` becomes a flat piece at ``base``. Vertical steps join the fill to
    the current point and to ``(xb, zb)`` when ``has_right``; steps of at most
    ``z_snap`` are left out.
    """
    g = xb - xa
    n_teeth, t = _teeth(g, tooth, min_feature)
    if n_teeth == 0:
        zf = base
        if abs(vz[n - 1] - zf) > z_snap:
            n = _push(vx, vz, vk, vp, n, xa, zf, k_vert, -1)
        n = _push(vx, vz, vk, vp, n, xb, zf, k_other, -1)
    else:
        zv = base + 0.5 * t
        if abs(vz[n - 1] - zv) > z_snap:
            n = _push(vx, vz, vk, vp, n, xa, zv, k_vert, -1)
        for i in range(n_teeth):
            n = _push(vx, vz, vk, vp, n, xa + (i + 0.5) * t, base, k_zig, -1)
            xe = xb if i == n_teeth - 1 else xa + (i + 1) * t
            n = _push(vx, vz, vk, vp, n, xe, zv, k_zig, -1)
    if has_right and abs(vz[n - 1] - zb) > z_snap:
        n = _push(vx, vz, vk, vp, n, xb, zb, k_vert, -1)
    return n


@njit(cache=True)
def emit_rows(row_start, bx, bz, b_start, n_pieces, column, x0, x1, z_empty, z_top,
              tooth, min_feature, z_snap, k_top, k_facet, k_vert, k_zig, k_side, k_other,
              vx, vz, vk, vp, v_start):
    """Write every row's outline polygon into flat arrays.

    Parameters
    ----------
    row_start : ndarray of shape (R + 1,), int64
        Prisms ``row_start[r] .. row_start[r + 1] - 1`` belong to row ``r`` (sorted by x).
    bx, bz, b_start, n_pieces :
        The solved piece boundaries of :func:`solve_prisms`.
    column : ndarray of shape (P,), int64
        Pixel column of each prism.
    x0, x1 : float
        Common x extent of all rows, metres.
    z_empty : float
        Tip height of the fill in rows without prisms, metres.
    z_top : float
        Height of the flat top, metres.
    tooth, min_feature : float
        Largest zigzag tooth width and the smallest feature, metres.
    z_snap : float
        Steps smaller than this are closed without a vertical segment, metres.
    k_* : int
        The ``SEG_*`` kind codes.
    vx, vz, vk, vp : ndarray
        Output buffers (large enough), vertex x, z, kind and pixel of the segment that
        *starts* at each vertex.
    v_start : ndarray of shape (R + 1,), int64
        Output: row ``r`` owns vertices ``v_start[r] .. v_start[r + 1] - 1``.

    Returns
    -------
    int
        Total number of vertices written.
    """
    # vertices are written with the kind of the segment ARRIVING at them; the kinds are
    # shifted to "segment starting at the vertex" at the end of each row.
    n = 0
    for r in range(row_start.size - 1):
        v0 = n
        p0 = row_start[r]
        p1 = row_start[r + 1]
        if p1 == p0:
            n = _start_fill(vx, vz, vk, vp, n, x0, x1, z_empty, 0.0, False, tooth,
                            min_feature, k_vert, k_zig, k_other, k_side, z_snap)
        else:
            first_b = b_start[p0]
            n = _start_fill(vx, vz, vk, vp, n, x0, bx[first_b], bz[first_b], bz[first_b],
                            True, tooth, min_feature, k_vert, k_zig, k_other, k_side, z_snap)
            for p in range(p0, p1):
                b0 = b_start[p]
                k = n_pieces[p]
                if p > p0:
                    xa = vx[n - 1]
                    if bx[b0] > xa:
                        base = max(vz[n - 1], bz[b0])
                        n = _fill(vx, vz, vk, vp, n, xa, bx[b0], base, bz[b0], True, tooth,
                                  min_feature, k_vert, k_zig, k_other, z_snap)
                    elif abs(vz[n - 1] - bz[b0]) > z_snap:
                        n = _push(vx, vz, vk, vp, n, bx[b0], bz[b0], k_vert, -1)
                for j in range(1, k + 1):
                    n = _push(vx, vz, vk, vp, n, bx[b0 + j], bz[b0 + j], k_facet, column[p])
            xa = vx[n - 1]
            base = vz[n - 1]
            n = _fill(vx, vz, vk, vp, n, xa, x1, base, 0.0, False, tooth, min_feature,
                      k_vert, k_zig, k_other, z_snap)
        # close: right side up, top, left side down
        n = _push(vx, vz, vk, vp, n, x1, z_top, k_side, -1)
        n = _push(vx, vz, vk, vp, n, x0, z_top, k_top, -1)
        # shift "arriving" kinds to "starting" kinds: segment i goes from vertex i to i+1
        first_kind = k_side  # the left side arrives at the first vertex
        for i in range(v0, n - 1):
            vk[i] = vk[i + 1]
            vp[i] = vp[i + 1]
        vk[n - 1] = first_kind
        vp[n - 1] = -1
        v_start[r] = v0
        v_start[r + 1] = n
    return n


@njit(cache=True)
def _start_fill(vx, vz, vk, vp, n, xa, xb, base, zb, has_right, tooth, min_feature,
                k_vert, k_zig, k_other, k_side, z_snap):
    """Emit the fill at the left end of a row: :func:`_fill` starting on its first valley."""
    g = xb - xa
    n_teeth, t = _teeth(g, tooth, min_feature)
    zs = base if n_teeth == 0 else base + 0.5 * t
    n = _push(vx, vz, vk, vp, n, xa, zs, k_side, -1)
    return _fill(vx, vz, vk, vp, n, xa, xb, base, zb, has_right, tooth, min_feature,
                 k_vert, k_zig, k_other, z_snap)


def empty_buffers(n):
    """Output buffers for :func:`emit_rows` with room for ``n`` vertices."""
    return (np.empty(n), np.empty(n), np.empty(n, np.int8), np.empty(n, np.int32))


@njit(cache=True)
def chain_levels(row_start, rise_l, rise_r, s_left, s_right, has_gap, threshold, z_h,
                 decide, group, z_low):
    """Heights of the prisms' lowest points for alignments (b) and (c) (Fig. 10).

    Within a group, prisms are joined continuously: the next prism starts at the height
    where the previous one ended, also across a filled gap. Each group is then lifted so
    that its lowest point is at ``z_h``. With ``decide``, groups are formed greedily from
    the left: a prism starts a new group when adding it would make the group's height
    span exceed ``threshold`` (``inf`` gives one group per row, alignment (c)); a group is
    never broken where a prism deflecting towards +x meets one deflecting towards -x
    without a gap between them (a V, joined continuously anyway). Otherwise ``group`` is
    read as given.

    A vertical step between two groups (no gap) must not stand in the light of the prisms
    next to it: if the left prism deflects towards +x, the step must go up (or not at
    all); if the right prism deflects towards -x, it must go down. Groups are lifted
    (never lowered) until this holds; one forward and one backward sweep suffice
    because the two constraints never meet at one step, but the sweeps repeat until
    nothing changes.

    Parameters
    ----------
    row_start : ndarray of shape (R + 1,), int64
        Prism ranges of the rows.
    rise_l, rise_r : ndarray of shape (P,)
        Height of each prism's left and right end above its lowest point, metres.
    s_left, s_right : ndarray of shape (P,)
        Deflection sign (+1 towards +x, -1 towards -x) of the first and last piece.
    has_gap : ndarray of shape (P,), bool
        A filled gap lies between prism ``p - 1`` and prism ``p`` (same row).
    threshold : float
        Largest group height span, metres.
    z_h : float
        Screen distance, metres.
    decide : bool
        Form the groups (first call) or reuse ``group``.
    group : ndarray of shape (P,), int64
        In/out: group number of every prism (counting per row from 0).
    z_low : ndarray of shape (P,)
        Output: height of every prism's lowest point, metres.
    """
    for r in range(row_start.size - 1):
        p0 = row_start[r]
        p1 = row_start[r + 1]
        if p1 == p0:
            continue
        # relative heights of the lowest points, chained
        rel = np.empty(p1 - p0)
        rel[0] = 0.0
        g = 0
        group[p0] = 0 if decide else group[p0]
        gmin = 0.0
        gmax = max(rise_l[p0], rise_r[p0])
        for p in range(p0 + 1, p1):
            end_prev = rel[p - 1 - p0] + rise_r[p - 1]
            low = end_prev - rise_l[p]
            if decide:
                top = low + max(rise_l[p], rise_r[p])
                span = max(gmax, top) - min(gmin, low)
                v_join = (s_right[p - 1] > 0) and (s_left[p] < 0) and not has_gap[p]
                if span > threshold and not v_join:
                    g += 1
                    low = 0.0
                    gmin = 0.0
                    gmax = max(rise_l[p], rise_r[p])
                else:
                    gmin = min(gmin, low)
                    gmax = max(gmax, top)
                group[p] = g
            elif group[p] != group[p - 1]:
                low = 0.0
            rel[p - p0] = low
        n_groups = group[p1 - 1] + 1
        offset = np.full(n_groups, np.inf)
        for p in range(p0, p1):
            offset[group[p]] = min(offset[group[p]], rel[p - p0])
        for i in range(n_groups):
            offset[i] = z_h - offset[i]
        # lift groups until no step blocks light
        for _ in range(4 * n_groups + 4):
            changed = False
            for p in range(p0 + 1, p1):  # forward: left prism deflects to +x -> step up
                ga = group[p - 1]
                gb = group[p]
                if ga != gb and not has_gap[p] and s_right[p - 1] > 0:
                    z_end = rel[p - 1 - p0] + offset[ga] + rise_r[p - 1]
                    z_start = rel[p - p0] + offset[gb] + rise_l[p]
                    if z_start < z_end:
                        offset[gb] += z_end - z_start
                        changed = True
            for p in range(p1 - 1, p0, -1):  # backward: right prism deflects to -x -> step down
                ga = group[p - 1]
                gb = group[p]
                if ga != gb and not has_gap[p] and s_left[p] < 0:
                    z_end = rel[p - 1 - p0] + offset[ga] + rise_r[p - 1]
                    z_start = rel[p - p0] + offset[gb] + rise_l[p]
                    if z_end < z_start:
                        offset[ga] += z_start - z_end
                        changed = True
            if not changed:
                break
        for p in range(p0, p1):
            z_low[p] = rel[p - p0] + offset[group[p]]
