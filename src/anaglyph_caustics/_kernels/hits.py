"""Hit queries of the photon tracer: where a ray in a row's (x, z) plane meets the outline.

Geometry. Every lens row is a counter-clockwise polygon in the (x, z) plane extruded
over ``[y0, y1]``. Its segments are stored globally (index ``s``): start point
``(ax, az)``, edge vector ``(ex, ez)``, outward unit normal ``(nx, nz) = (ez, -ex)/|e|``
(outward for a counter-clockwise outline). A photon's path is a straight 3-D line
``p + t d`` with ``|d| = 1``; since all normals lie in the x-z plane, the intersection
with a segment is found in 2-D from ``(x, z)`` and ``(d_x, d_z)`` and the same ``t`` moves
``y``. Each row has a uniform grid of bins over x; bin ``b`` lists every segment whose
x-extent overlaps it (CSR arrays ``cell_ptr``/``cell_seg``), and a ray walks the bins it
crosses (a 1-D DDA, :func:`_find_hit`), so it tests only nearby segments.

Height-field rows. Most rows are a full-width flat top over a bottom that never goes back
in x (prisms, vertical steps, zigzag): stored from the top on, the rest of the outline is
one chain of segments ordered left to right. Along a ray with d_x > 0 the distance grows
with x, so the first chain segment the ray crosses, in chain order, is the nearest one;
:func:`_chain_hit` walks the chain from the ray's x (two or three segments for most
rays) and skips blocks of :data:`BLOCK` segments whose z-range the ray passes above or
below.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["BLOCK", "point_in_row"]

#: Segments per block of a height-field chain (:func:`_chain_hit` skips whole blocks).
BLOCK = 16
_BLK = BLOCK
_Z_MARGIN = 1e-9  # metres: slack of the block test
_T_EPS = 1e-11  # metres: hits closer than this to the ray's origin are ignored
_TOOTH_MARGIN = 1e-12  # metres: a zigzag shortcut's top hit must be this far inside the span
#: Index cast for the hottest array reads: numba adds negative-index wraparound code (a
#: shift, a mask and a reload of the array's length) to every read with a signed index,
#: none with an unsigned one. Only for indices known to be ≥ 0; the kernel is about 5 %
#: faster with these reads than with signed ones.
_U = np.uint64
#: Safe fast-math flags: no "nnan"/"ninf" (infinities are used), no reassociation.
_FASTMATH = {"nsz", "arcp", "contract", "afn"}


@njit(cache=True, inline="always")
def _bin_of(x, x0, inv_bw, nb):
    b = int(math.floor((x - x0) * inv_bw))
    if b < 0:
        b = 0
    elif b >= nb:
        b = nb - 1
    return b


@njit(cache=True, fastmath=_FASTMATH, inline="always")
def _top_hit(px, pz, dx, dz, z_top, xmin, xmax, tmax):
    """Closed-form hit of a row's full-width flat top (from (x_max, z_top) to (x_min, z_top)).

    ``t = (z_top − z)/d_z``, a hit if _T_EPS < t < tmax and x_min ≤ x + t d_x ≤ x_max.
    Returns (hit, t, u) with u the parameter along the top.
    """
    if (dz > 0.0 and pz < z_top) or (dz < 0.0 and pz > z_top):
        tt = (z_top - pz) / dz
        if tt > _T_EPS and tt < tmax:
            xh = px + tt * dx
            if xh >= xmin and xh <= xmax:
                return True, tt, (xmax - xh) / (xmax - xmin)
    return False, tmax, 0.0


@njit(cache=True, fastmath=_FASTMATH, inline="always")
def _segment_hit(seg4, us, px, pz, dx, dz, tmax):
    """Whether the 2-D ray meets segment ``us`` at _T_EPS < t < tmax, 0 ≤ u ≤ 1.

    Division-free until the hit is accepted. Returns (hit, t, u).
    """
    sx = seg4[us, 2]
    sz = seg4[us, 3]
    den = dx * sz - dz * sx
    if den == 0.0:
        return False, 0.0, 0.0
    qx = seg4[us, 0] - px
    qz = seg4[us, 1] - pz
    nt = qx * sz - qz * sx
    nu = qx * dz - qz * dx
    if den < 0.0:
        den = -den
        nt = -nt
        nu = -nu
    if nu < 0.0 or nu > den or nt <= _T_EPS * den or nt >= tmax * den:
        return False, 0.0, 0.0
    return True, nt / den, nu / den


@njit(cache=True, inline="always")
def _exit_t(p, d, lo, hi):
    """Distance along a ray (coordinate ``p``, direction component ``d``) to leave [lo, hi].

    The slab of a row in y or in z: ``(hi − p)/d`` going up, ``(lo − p)/d`` going down,
    infinite when the ray runs parallel to it.
    """
    if d > 0.0:
        return (hi - p) / d
    if d < 0.0:
        return (lo - p) / d
    return math.inf


@njit(cache=True, fastmath=_FASTMATH, inline="always")
def _tooth_span(seg4, d):
    """Left end, apex and right end (x, m) of a zigzag tooth; ``d`` is its descending flank."""
    ud = _U(d)
    apex = seg4[ud, 0] + seg4[ud, 2]
    return seg4[ud, 0], apex, apex + seg4[ud + _U(1), 2]


@njit(cache=True, fastmath=_FASTMATH, inline="always")
def _find_hit(r, px, pz, dx, dz, last, tmax, row_nb, row_x0, row_bw, row_inv_bw, row_cell0,
              cell_ptr, cell_seg, seg4, row_top_seg, z_top, row_xmin, row_xmax):
    """Nearest segment of row ``r`` hit by the 2-D ray, with 0 < t < tmax.

    A row's full-width flat top (``row_top_seg[r] >= 0``: from (x_max, z_top) to
    (x_min, z_top)) is not in the bin lists; it is intersected first, in closed form
    (``t = (z_top − z)/d_z``, hit if x_min ≤ x + t d_x ≤ x_max), which also shortens the
    walk.

    ``seg4[s] = (ax, az, ex, ez)``: start point and edge vector of segment s. Walks the
    row's x-bins from the ray's origin; the intersection test is division-free until a
    candidate is accepted. Returns (segment index or -1, t, u) with u the parameter
    along the segment.
    """
    ur = _U(r)  # unsigned indices: no negative-index wraparound code (see _U)
    nb = row_nb[ur]
    x0 = row_x0[ur]
    bw = row_bw[ur]
    b = _bin_of(px, x0, row_inv_bw[ur], nb)
    best = -1
    best_t = tmax
    best_u = 0.0
    c0 = row_cell0[ur]
    top = row_top_seg[ur]
    if top >= 0 and top != last:
        hit, tt, uu = _top_hit(px, pz, dx, dz, z_top, row_xmin[ur], row_xmax[ur], best_t)
        if hit:
            best = top
            best_t = tt
            best_u = uu
    inv_dx = 1.0 / dx if dx != 0.0 else 0.0
    while True:
        if dx > 0.0:
            tb = (x0 + (b + 1) * bw - px) * inv_dx
        elif dx < 0.0:
            tb = (x0 + b * bw - px) * inv_dx
        else:
            tb = math.inf
        cb = _U(c0 + b)
        j0 = cell_ptr[cb]
        j1 = cell_ptr[cb + _U(1)]
        for j in range(j0, j1):
            s = cell_seg[_U(j)]
            us_ = _U(s)
            if s == last:
                continue
            hit, tt, uu = _segment_hit(seg4, us_, px, pz, dx, dz, best_t)
            if hit:
                best = s
                best_t = tt
                best_u = uu
        if tb >= best_t:
            return best, best_t, best_u
        if dx > 0.0:
            b += 1
        else:
            b -= 1
        if b < 0 or b >= nb:
            return best, best_t, best_u


@njit(cache=True, fastmath=_FASTMATH, inline="always")
def _chain_start(k, px, dx, k_lo, k_hi, seg4):
    """First chain segment to test from a point at x = px of a height-field row.

    From a guess ``k``: for dx >= 0 the lowest k whose right end is >= px (candidates
    lie from there on), for dx < 0 the highest k whose left end is <= px.
    """
    while k > k_lo and seg4[_U(k - 1), 0] + seg4[_U(k - 1), 2] >= px:
        k -= 1
    while k < k_hi - 1 and seg4[_U(k), 0] + seg4[_U(k), 2] < px:
        k += 1
    if dx < 0.0:
        while k < k_hi - 1 and seg4[_U(k + 1), 0] <= px:
            k += 1
    return k


@njit(cache=True, fastmath=_FASTMATH, inline="always")
def _chain_hit(k, k_lo, k_hi, px, pz, dx, dz, last, tmax, seg4, blk_z, top, z_top, xmin, xmax):
    """:func:`_find_hit` for a height-field row, by walking its chain in x.

    The row is its full-width top (segment ``top``) and the chain ``k_lo .. k_hi - 1``
    of left-to-right segments below it. Along a ray with d_x > 0, t grows with x, so the
    first chain segment hit in x order is the nearest; the walk stops there, or where
    the chain passes x(tmax) or the top's hit point. A block of ``_BLK`` segments
    (``blk_z[b] = (z_min, z_max)`` of segments ``_BLK·b ...``) whose z-range the ray
    stays above or below over the block's x-range is skipped whole. Same tests and tie
    rules as :func:`_find_hit`. Starts at ``k`` (see :func:`_chain_start`).
    """
    best = -1
    best_t = tmax
    best_u = 0.0
    if top != last:
        hit, tt, uu = _top_hit(px, pz, dx, dz, z_top, xmin, xmax, best_t)
        if hit:
            best = top
            best_t = tt
            best_u = uu
    if dx >= 0.0:
        if best_t < math.inf:
            xl = px + best_t * dx
        elif dx > 0.0:
            xl = math.inf
        else:
            xl = px
        step = 1
        edge = 0
    else:
        xl = px + best_t * dx if best_t < math.inf else -math.inf
        step = -1
        edge = _BLK - 1
    slope = math.nan  # dz/dx, computed at the first block boundary
    k_first = k
    while k >= k_lo and k < k_hi:
        uk = _U(k)
        ax = seg4[uk, 0]
        sx = seg4[uk, 2]
        if step > 0:
            if ax > xl:
                break
        elif ax + sx < xl:
            break
        if (k & (_BLK - 1)) == edge and k != k_first:
            # entering a block: skip it if the ray passes above or below all of it
            if step > 0:
                ke = min(k + _BLK - 1, k_hi - 1)
                xa = max(ax, px)
                xb = min(seg4[_U(ke), 0] + seg4[_U(ke), 2], xl)
                knext = k + _BLK
            else:
                ke = max(k - _BLK + 1, k_lo)
                xb = min(ax + sx, px)
                xa = max(seg4[_U(ke), 0], xl)
                knext = k - _BLK
            if slope != slope:
                slope = dz / dx
            za = pz + (xa - px) * slope
            zb = pz + (xb - px) * slope
            b = _U(k // _BLK)
            if (max(za, zb) < blk_z[b, 0] - _Z_MARGIN
                    or min(za, zb) > blk_z[b, 1] + _Z_MARGIN):
                k = knext
                continue
        if k != last:
            hit, tt, uu = _segment_hit(seg4, uk, px, pz, dx, dz, best_t)
            if hit:
                return k, tt, uu
        k += step
    return best, best_t, best_u


@njit(cache=True, inline="always")
def _fold(y, dy, y0, hgt):
    """Fold an unfolded y back into [y0, y0 + hgt] (mirrors at the sheet's side faces)."""
    v = (y - y0) / hgt
    fl = math.floor(v)
    if int(fl) & 1:
        return y0 + hgt - (v - fl) * hgt, -dy
    return y0 + (v - fl) * hgt, dy


@njit(cache=True)
def point_in_row(r, px, pz, row_nb, row_x0, row_inv_bw, row_cell0, row_xmin, row_xmax,
                 cell_ptr, cell_seg, seg4, row_top_seg, z_top):
    """Whether (px, pz) lies inside row ``r``'s outline (even-odd rule, ray towards +z).

    The full-width flat top (not in the bin lists) is crossed iff x_min ≤ px < x_max
    (the half-open rule of the listed segments) and z_top > pz.
    """
    if px < row_xmin[r] or px > row_xmax[r]:
        return False
    b = _bin_of(px, row_x0[r], row_inv_bw[r], row_nb[r])
    c0 = row_cell0[r]
    inside = False
    if row_top_seg[r] >= 0 and row_xmin[r] <= px < row_xmax[r] and z_top > pz:
        inside = True
    for j in range(cell_ptr[c0 + b], cell_ptr[c0 + b + 1]):
        s = cell_seg[j]
        xa = seg4[s, 0]
        xb = xa + seg4[s, 2]
        if (xa <= px < xb) or (xb <= px < xa):
            zc = seg4[s, 1] + seg4[s, 3] * (px - xa) / seg4[s, 2]
            if zc > pz:
                inside = not inside
    return inside


# Called copies (not inlined) for the rarely taken sites of :func:`.photon.trace_batch`:
# the general loop and the step below a row. Inlining every site nearly doubles the
# kernel's compile time, for no measurable speed.
# (``py_func`` is the Python function under a dispatcher; with NUMBA_DISABLE_JIT=1 the
# decorated names are plain functions already.)
def _called_copy(f):
    return njit(cache=True, fastmath=_FASTMATH)(getattr(f, "py_func", f))


_chain_hit_call = _called_copy(_chain_hit)
_chain_start_call = _called_copy(_chain_start)
_find_hit_call = _called_copy(_find_hit)


@njit(cache=True)
def _row_of_y(y, row_y0, row_y1):
    """Index of the row (sorted by y) whose extrusion contains y, or -1."""
    lo = 0
    hi = row_y0.size - 1
    if hi < 0 or y < row_y0[0] or y > row_y1[hi]:
        return -1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if row_y0[mid] <= y:
            lo = mid
        else:
            hi = mid - 1
    if y <= row_y1[lo]:
        return lo
    return -1
