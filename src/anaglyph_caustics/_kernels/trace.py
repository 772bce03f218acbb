"""Numba kernels of the spectral photon tracer (paper §5).

Floats and arrays only; the validated interface is
:func:`anaglyph_caustics.simulation.tracer.trace`, which also documents the model.

Geometry. Every lens row is a counter-clockwise polygon in the (x, z) plane extruded
over ``[y0, y1]``. Its segments are stored globally (index ``s``): start point
``(ax, az)``, edge vector ``(ex, ez)``, outward unit normal ``(nx, nz) = (ez, -ex)/|e|``
(outward for a counter-clockwise outline). A photon's path is a straight 3-D line
``p + t d`` with ``|d| = 1``; since all normals lie in the x-z plane, the intersection
with a segment is found in 2-D from ``(x, z)`` and ``(d_x, d_z)`` and the same ``t`` moves
``y``. Each row has a uniform grid of bins over x; bin ``b`` lists every segment whose
x-extent overlaps it (CSR arrays ``cell_ptr``/``cell_seg``), and a ray walks the bins it
crosses (a 1-D DDA), so it tests only nearby segments.

Height-field rows. Most rows are a full-width flat top over a bottom that never goes back
in x (prisms, vertical steps, zigzag): stored from the top on, the rest of the outline is
one chain of segments ordered left to right. Along a ray with d_x > 0 the distance grows
with x, so the first chain segment the ray crosses, in chain order, is the nearest one;
:func:`_chain_hit` walks the chain from the ray's x (two or three segments for most
rays) and skips blocks of :data:`BLOCK` segments whose z-range the ray passes above or
below. For ideal sheets (no fabrication errors, side faces that only fold y) the kernel
traces photons on such rows by a fast path that makes the same tests and draws the same
random numbers as its general loop, including a photon that leaves the row's glass
downwards or sideways and meets the same row again from below; it hands a photon to the
general loop as soon as it does anything else (crosses into another row's slab, comes
back down through the top).

Zigzag teeth. The two flanks of a tooth of the light-blocking fill (a chain segment going
down to the right, then one going up: ``seg_tooth`` pairs them) bound, with the top and
the two verticals through the tooth's ends, a convex piece of glass. A straight path
between two points of its boundary crosses nothing else, so three hits need no chain
walk: from the top (a ray entering over the tooth meets the flank below it, if it meets
it at all), from one flank to the other (after a total reflection), and from there to the
top (if it reaches the top within the tooth's span). Each is checked by one segment or
top test, and the photon goes back to the walk when a check fails; the shortcut takes
total reflections only, so it draws no random number. Most of a lens's area is fill, and
most photons take this path (on the motorcycle lens the kernel takes 112–114 ns per
photon with it, 134–137 ns with the walk instead).

Random numbers. A counter-based generator: photon ``i`` of a run with seed ``S`` has the
stream ``splitmix64(h(S, i) + k·γ)``, ``k = 1, 2, ...``, so results do not depend on the
number of threads or on the batch size.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = [
    "fresnel_unpolarised",
    "refract",
    "reflect",
    "trace_batch",
    "deposit",
    "landing_lines",
    "screen_moments",
    "point_in_row",
    "make_guide",
    "STATUS_DIRECT",
    "STATUS_GHOST",
    "STATUS_RETURNED",
    "STATUS_SIDE",
    "STATUS_STRAY",
]

#: Photon fates (``status`` array of :func:`trace_batch`).
STATUS_DIRECT = 0  # to the screens, straight through the top and one facet
STATUS_GHOST = 1  # to the screens after any other path (internal reflection, re-entry...)
STATUS_RETURNED = 2  # left upwards (reflected at the top, returned by the zigzag...)
STATUS_SIDE = 3  # left the glass through a side face (y plane) or flew off horizontally
STATUS_STRAY = 4  # more than max_bounces interactions (or a numerical leak)

_KIND_TOP = 0
_KIND_FACET = 1

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0  # 2^-53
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
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def _next(state):
    """Advance a splitmix64 state; return (new state, uniform float in [0, 1))."""
    state = state + _GAMMA
    return state, float(_mix(state) >> _S11) * _INV53


@njit(cache=True)
def photon_stream(seed, index):
    """Return the initial random state of photon ``index`` for ``seed`` (both >= 0)."""
    return _mix(_mix(np.uint64(seed) ^ _M2) + np.uint64(index) * _GAMMA)


@njit(cache=True, inline="always")
def _search_right(cdf, v):
    """First index i with cdf[i] > v (numpy's searchsorted, side="right")."""
    lo = 0
    hi = cdf.size
    while lo < hi:
        m = (lo + hi) >> 1
        if cdf[m] <= v:
            lo = m + 1
        else:
            hi = m
    return lo


@njit(cache=True, inline="always")
def _guided_search(cdf, guide, v, scale):
    """``_search_right(cdf, v)`` for 0 ≤ v < cdf[-1] via a guide table (Chen 1974).

    ``guide[g]`` is the answer for ``v = g·cdf[-1]/G``; the answer for v in bucket g is
    at least that, so a short forward scan finds the same index as the binary search.
    ``scale = G / cdf[-1]`` is given by the caller (computed once per run, no division
    here); the guide's margin (see :func:`make_guide`) covers the rounding of ``v·scale``.
    """
    g = int(v * scale)
    if g >= guide.size:
        g = guide.size - 1
    j = guide[g]
    n = cdf.size
    while j < n - 1 and cdf[j] <= v:
        j += 1
    return j


def make_guide(cdf, size=None):
    """Guide table for :func:`_guided_search` (``size`` defaults to 4·len(cdf))."""
    cdf = np.asarray(cdf, dtype=np.float64)
    size = int(size or 4 * cdf.size)
    # a hair (1e-12 relative) below each bucket's start: the kernel's rounding of
    # v/cdf[-1]·size may put a v just below a start into that bucket, and the guide must
    # not point past the answer (the scan only moves forward)
    v = np.arange(size) * (cdf[-1] / size) * (1.0 - 1e-12)
    return np.minimum(np.searchsorted(cdf, v, side="right"), cdf.size - 1).astype(np.int64)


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


# Called copies (not inlined) for the rarely taken sites: the general loop and the step
# below a row. Inlining every site would make trace_batch take about 46 s to compile
# rather than 25, for no measurable speed.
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


@njit(cache=True, inline="always")
def _rotate_xz(nx, nz, phi):
    c = math.cos(phi)
    s = math.sin(phi)
    return nx * c - nz * s, nx * s + nz * c


@njit(parallel=True, cache=True, fastmath=_FASTMATH)
def trace_batch(
    first_index, count, total, seed,
    # geometry: segments; seg4[s] = (ax, az, ex, ez)
    seg4, nx, nz, seg_len, seg_kind, seg_prev, seg_next, vtx_turn, vtx_tlen,
    # geometry: rows (sorted by y)
    row_y0, row_y1, row_xmin, row_xmax, row_zmin, row_zmax, row_up, row_down,
    row_nb, row_x0, row_bw, row_inv_bw, row_cell0, cell_ptr, cell_seg,
    # emission cells: cumulative sampled area, its guide, row, left x, 1/(importance · row
    # height) and photon weight of each cell
    em_cdf, em_guide, em_row, em_x0, em_inv_h, em_weight,
    row_top_seg, row_hf, row_end, hf_first, blk_z, seg_tooth,
    z_top, z_low,
    # source
    cos_sun, sun_tilt, wl_cdf, wl_guide, mono, n_of_k,
    # model
    max_bounces, glued, edge_radius, ripple_slope, ripple_k,
    # labels of the facets: image column (-1: none) and row of each segment
    seg_pixel, seg_row_image,
    # outputs, (count,) or (count, 3)
    out_pos, out_dir, out_k, out_status, out_lab_row, out_lab_col, out_w,
):
    """Trace ``count`` photons with global indices ``first_index ...`` of ``total``.

    Outputs per photon: the point of its last interaction ``out_pos`` (m) and its final
    unit direction ``out_dir``, its wavelength index ``out_k``, its fate ``out_status``
    (``STATUS_*``) and, for direct photons, the label (image row ``out_lab_row``,
    column ``out_lab_col``) of the facet segment it left through (-1, -1 otherwise, or
    when that facet has no pixel), and its weight ``out_w`` (the photon's energy in
    units of the run's energy per photon: 1 for uniform emission, else the weight of its
    emission cell). See :mod:`anaglyph_caustics.simulation.tracer` for the
    model; this kernel has no allocation inside the photon loop. Photons of an ideal
    sheet (not ``glued``, no ``edge_radius``, no ripple) on a height-field row
    (``row_hf``) take the fast path described in the module docstring; every other
    photon, and any photon the fast path hands over, runs the general loop.
    """
    n_rows = row_y0.size
    max_iter = 4 * max_bounces + 2 * n_rows + 16
    round_edges = edge_radius > 0.0
    ideal = not glued and edge_radius == 0.0 and ripple_slope == 0.0
    # per-run constants and small tables, so that the photon loop divides less
    v_scale = em_cdf[-1] / total
    em_gs = em_guide.size / em_cdf[-1]
    n_cells = em_cdf.size
    wl_gs = wl_guide.size / wl_cdf[-1]
    inv_n = 1.0 / n_of_k
    sun_c = 1.0 - cos_sun
    for i in prange(count):
        st = photon_stream(seed, first_index + i)
        # ---- emission: a point of the top area, a direction from the sun disc.
        # Stratified along the emission cells' sampled areas (area × importance) laid end
        # to end: photon i of N lands in the i-th of N equal strips, at a random place in
        # it, so consecutive photons are neighbours on the lens (cache-friendly); within a
        # cell the sampling is uniform, and the cell's weight undoes its importance.
        st, u = _next(st)
        v = (first_index + i + u) * v_scale
        c = _guided_search(em_cdf, em_guide, v, em_gs)
        if c >= n_cells:
            c = n_cells - 1
        r = em_row[c]
        prev_a = em_cdf[c - 1] if c > 0 else 0.0
        x = em_x0[c] + (v - prev_a) * em_inv_h[c]
        if x > row_xmax[r]:
            x = row_xmax[r]
        elif x < row_xmin[r]:
            x = row_xmin[r]
        st, u = _next(st)
        y = row_y0[r] + u * (row_y1[r] - row_y0[r])
        # uniform in solid angle over the cone of half-angle ρ: a point (a, b) uniform
        # in the unit disc (rejection) gives the azimuth and q = a² + b², uniform in
        # [0, 1), gives cos θ = 1 - q (1 - cos ρ)
        while True:
            st, u = _next(st)
            a = 2.0 * u - 1.0
            st, u = _next(st)
            b = 2.0 * u - 1.0
            q = a * a + b * b
            if q < 1.0 and q > 0.0:
                break
        cz = 1.0 - q * sun_c
        # sin θ / √q, as sqrt(1 − cz²)/√q = sqrt((1 − cos ρ)(1 + cz)): no cancellation,
        # one square root and no division
        sz = math.sqrt(sun_c * (1.0 + cz))
        dx = sz * a
        dy = sz * b
        dz = -cz
        if sun_tilt != 0.0:  # the sun's centre off the normal, in the x-z plane (§3.1)
            dx, dz = _rotate_xz(dx, dz, sun_tilt)
            cz = -dz
        if mono:
            k = (first_index + i) % n_of_k.size
        else:
            st, u = _next(st)
            k = _guided_search(wl_cdf, wl_guide, u * wl_cdf[-1], wl_gs)
            if k >= n_of_k.size:
                k = n_of_k.size - 1
        ng = n_of_k[k]
        inv_ng = inv_n[k]
        pending = row_top_seg[r]
        if pending >= 0:
            z = z_top  # the first hit is the row's flat top, at the sampled point
        else:
            h0 = 1e-7  # start just above the top, aimed at the sampled point
            x -= dx * h0 / cz
            y -= dy * h0 / cz
            z = z_top + h0
            if y < row_y0[r] or y > row_y1[r]:
                r = _row_of_y(y, row_y0, row_y1)
        n_int = 0
        reflected = False
        odd = False
        exit_seg = -1
        last = -1
        status = STATUS_STRAY
        general = True
        if ideal and row_hf[r]:
            # ---- fast path: an ideal sheet (no fillets, no ripple, side faces that only
            # fold y) and a height-field row (full-width flat top over a chain z_b(x)).
            # The same events, tests and random numbers as the general loop below,
            # without its bookkeeping: the photon stays in this row while in the glass,
            # y is kept unfolded until it leaves, and hits come from the chain walk.
            general = False
            top = pending
            pending = -1
            ry0 = row_y0[r]
            hgt = row_y1[r] - ry0
            k_lo = top + 1
            k_hi = row_end[r]
            rxmin = row_xmin[r]
            rxmax = row_xmax[r]
            seg = top  # the first hit: the flat top at the sampled point
            t = 0.0
            while True:
                x += t * dx
                z += t * dz
                y += t * dy
                n_int += 1
                if n_int > max_bounces:
                    status = STATUS_STRAY
                    y, dy = _fold(y, dy, ry0, hgt)
                    break
                gx = nx[seg]
                gz = nz[seg]
                cg = dx * gx + dz * gz
                entering = cg < 0.0
                ox, oy, oz, refl, st = _surface_event(dx, dy, dz, gx, 0.0, gz, cg, gx, gz,
                                                      entering, ng, inv_ng, st)
                if refl:
                    reflected = True
                elif not entering:
                    exit_seg = seg
                dx = ox
                dy = oy
                dz = oz
                last = seg
                if not (dx * gx + dz * gz < 0.0):
                    # ---- in the air: what the general loop's next step would find
                    y, dy = _fold(y, dy, ry0, hgt)
                    if seg == top:
                        if dz > 0.0 and z >= z_top:
                            status = STATUS_RETURNED  # nothing lies above the top
                        else:
                            general = True
                    elif dz < 0.0 and z <= z_low:
                        status = STATUS_GHOST
                    else:
                        # under the row: down to the screens unless it meets the row
                        # again or first leaves the row's slab sideways; going up or
                        # sideways (out through a step or a steep facet), it meets the
                        # row again or leaves the slab
                        ty = _exit_t(y, dy, ry0, row_y1[r])
                        tmax = min(ty, _exit_t(z, dz, row_zmin[r], row_zmax[r]))
                        kg = _chain_start_call(seg, x, dx, k_lo, k_hi, seg4)
                        s2, _t, _u = _chain_hit_call(kg, k_lo, k_hi, x, z, dx, dz, seg, tmax, seg4,
                                                blk_z, top, z_top, rxmin, rxmax)
                        if s2 >= 0:
                            seg = s2  # back into the glass (a ghost): the loop's event
                            t = _t
                            continue
                        if dz < 0.0 and (ty == math.inf or z + ty * dz <= z_low):
                            status = STATUS_GHOST
                        else:
                            general = True  # into the neighbouring row's slab
                    break
                # ---- inside the glass: the next hit
                p = seg_tooth[seg]
                if p >= 0 and n_int < max_bounces:
                    # a flank of a zigzag tooth (a V of two chain segments): the glass over
                    # the tooth's span is convex (the V's epigraph under the top), so a ray
                    # from this flank that meets the other flank meets it first, and a ray
                    # from there that reaches the top inside the span meets nothing else:
                    # two hits without a chain walk. Total reflection, the only case
                    # taken here, draws no random number.
                    up_ = _U(p)
                    hit, tb, _u = _segment_hit(seg4, up_, x, z, dx, dz, math.inf)
                    if hit:
                        gx = nx[up_]
                        gz = nz[up_]
                        cg = dx * gx + dz * gz
                        if not cg > 0.0 or ng * ng * (1.0 - cg * cg) < 1.0:
                            seg = p  # no total reflection there: the loop's event
                            t = tb
                            continue
                        x += tb * dx
                        z += tb * dz
                        y += tb * dy
                        n_int += 1
                        kr = 2.0 * cg
                        dx = dx - kr * gx
                        dz = dz - kr * gz
                        reflected = True
                        d = min(seg, p)  # the tooth's descending flank
                        last = p
                        seg = p
                        if dz > 0.0:
                            tt = (z_top - z) / dz
                            xh = x + tt * dx
                            lo_, _apex, hi_ = _tooth_span(seg4, d)
                            if (tt > _T_EPS and xh > lo_ + _TOOTH_MARGIN
                                    and xh < hi_ - _TOOTH_MARGIN):
                                seg = top
                                t = tt
                                continue
                if seg == top:
                    kg = hf_first[row_cell0[r] + _bin_of(x, row_x0[r], row_inv_bw[r], row_nb[r])]
                    p = seg_tooth[kg]
                    if p >= 0 and dz < 0.0:
                        # just in from the top over a zigzag tooth (the bin's first
                        # segment's, or the next one's): the flank under x, if the ray
                        # meets it, is the first hit (the same convexity)
                        d = min(kg, p)
                        lo_, apex, hi_ = _tooth_span(seg4, d)
                        if x >= hi_ and d + 3 < k_hi and seg_tooth[d + 2] == d + 3:
                            d += 2
                            lo_, apex, hi_ = _tooth_span(seg4, d)
                        if x > lo_ and x < hi_:
                            f = d if x < apex else d + 1
                            hit, tb, _u = _segment_hit(seg4, _U(f), x, z, dx, dz, math.inf)
                            if hit:
                                seg = f
                                t = tb
                                continue
                else:
                    kg = seg
                kg = _chain_start(kg, x, dx, k_lo, k_hi, seg4)
                seg, t, _u = _chain_hit(kg, k_lo, k_hi, x, z, dx, dz, last, math.inf, seg4,
                                        blk_z, top, z_top, rxmin, rxmax)
                if seg < 0:
                    status = STATUS_STRAY  # numerical leak out of a closed outline
                    y, dy = _fold(y, dy, ry0, hgt)
                    break
        for _ in range(max_iter if general else 0):
            if pending >= 0:
                seg = pending
                pending = -1
                t = 0.0
                us = (x - seg4[seg, 0]) / seg4[seg, 2]
                inside = False
            else:
                # ---- where is the photon?
                inside = False
                if r >= 0 and last >= 0:
                    # the medium follows from the last surface: in glass iff the photon
                    # moves away from it against its outward normal
                    inside = dx * nx[last] + dz * nz[last] < 0.0
                elif r >= 0 and last == -2:
                    inside = True  # entered through a side face or crossed a glued boundary
                if not inside:
                    if dz < 0.0 and z <= z_low:
                        status = STATUS_GHOST
                        break
                    if dz > 0.0 and z >= z_top:
                        status = STATUS_RETURNED
                        break
                    if r < 0:
                        status = STATUS_GHOST if dz < 0.0 else (
                            STATUS_RETURNED if dz > 0.0 else STATUS_SIDE)
                        break
                # ---- how far may we go in this row?
                if inside and not glued:
                    ty = math.inf  # not needed: a miss from inside is a leak
                    tmax = math.inf  # polished side faces: y folds, (x, z) path unchanged
                else:
                    ty = _exit_t(y, dy, row_y0[r], row_y1[r])
                    tmax = ty
                if not inside:
                    tmax = min(tmax, _exit_t(z, dz, row_zmin[r], row_zmax[r]))
                if row_hf[r]:
                    k_lo = row_top_seg[r] + 1
                    k_hi = row_end[r]
                    if last >= k_lo and last < k_hi:
                        kg = last
                    else:
                        kg = hf_first[row_cell0[r] + _bin_of(x, row_x0[r], row_inv_bw[r],
                                                             row_nb[r])]
                    kg = _chain_start_call(kg, x, dx, k_lo, k_hi, seg4)
                    seg, t, us = _chain_hit_call(kg, k_lo, k_hi, x, z, dx, dz,
                                            last if last >= 0 else -1, tmax, seg4, blk_z,
                                            row_top_seg[r], z_top, row_xmin[r], row_xmax[r])
                else:
                    seg, t, us = _find_hit_call(r, x, z, dx, dz, last if last >= 0 else -1, tmax,
                                           row_nb, row_x0, row_bw, row_inv_bw, row_cell0,
                                           cell_ptr, cell_seg,
                                           seg4, row_top_seg, z_top, row_xmin, row_xmax)
                if seg < 0:
                    # ---- nothing hit before leaving the row's slab
                    if inside and not glued:
                        status = STATUS_STRAY  # numerical leak out of a closed outline
                        break
                    if ty == math.inf:
                        if inside:
                            status = STATUS_STRAY
                        elif dz < 0.0:
                            status = STATUS_GHOST
                        elif dz > 0.0:
                            status = STATUS_RETURNED
                        else:
                            status = STATUS_SIDE
                        break
                    zn = z + ty * dz
                    if not inside and ((dz < 0.0 and zn <= z_low) or (dz > 0.0 and zn >= z_top)):
                        status = STATUS_GHOST if dz < 0.0 else STATUS_RETURNED
                        break
                    x += ty * dx
                    z = zn
                    y = row_y1[r] if dy > 0.0 else row_y0[r]
                    r2 = row_up[r] if dy > 0.0 else row_down[r]
                    in2 = False
                    if r2 >= 0:
                        in2 = point_in_row(r2, x, z, row_nb, row_x0, row_inv_bw, row_cell0,
                                           row_xmin, row_xmax, cell_ptr, cell_seg, seg4,
                                           row_top_seg, z_top)
                    if inside and in2:
                        r = r2  # glued: straight on into the neighbouring row
                        last = -2
                        continue
                    if not inside and not in2:
                        r = r2  # air to air (r2 may be -1: beyond the stack)
                        last = -1
                        if r < 0:
                            status = STATUS_GHOST if dz < 0.0 else (
                                STATUS_RETURNED if dz > 0.0 else STATUS_SIDE)
                            break
                        continue
                    # a side face (normal ±y) between glass and air. From inside, a
                    # reflection (nearly always total, |d_y| is small in glass) leaves the
                    # (x, z) path unchanged, as the sheet model's mirror: not counted.
                    if not inside:
                        n_int += 1
                        odd = True
                        if n_int > max_bounces:
                            status = STATUS_STRAY
                            break
                    ci = abs(dy)
                    fy = -1.0 if dy > 0.0 else 1.0
                    if inside:
                        rr, ct = fresnel_unpolarised(ci, ng, 1.0)
                        eta = ng
                    else:
                        rr, ct = fresnel_unpolarised(ci, 1.0, ng)
                        eta = 1.0 / ng
                    st, u = _next(st)
                    if u < rr:
                        dy = -dy  # reflected: stay in the same row and medium
                        last = -2 if inside else -1
                    else:
                        dx, dy, dz = refract(dx, dy, dz, 0.0, fy, 0.0, ci, ct, eta)
                        if inside:
                            status = STATUS_SIDE
                            break
                        r = r2
                        last = -2
                    continue
            # ---- a surface hit
            x += t * dx
            z += t * dz
            y += t * dy
            if inside and not glued:
                hgt = row_y1[r] - row_y0[r]
                v = (y - row_y0[r]) / hgt
                fl = math.floor(v)
                y = row_y0[r] + (v - fl) * hgt
                if int(fl) & 1:
                    y = row_y1[r] - (v - fl) * hgt
                    dy = -dy
            n_int += 1
            if n_int > max_bounces:
                status = STATUS_STRAY
                break
            gx = nx[seg]
            gz = nz[seg]
            cg = dx * gx + dz * gz
            entering = cg < 0.0  # coming from outside the outline
            # shading normal: geometric, bent by rounded edges and ripple
            sx = gx
            sy = 0.0
            sz_ = gz
            kind = seg_kind[seg]
            if round_edges and kind != _KIND_TOP:
                s0 = us * seg_len[seg]
                s1 = seg_len[seg] - s0
                phi = 0.0
                lt = vtx_tlen[seg]
                if lt > 0.0 and s0 < lt:
                    phi -= 0.5 * vtx_turn[seg] * (1.0 - s0 / lt)
                nxt = seg_next[seg]
                lt = vtx_tlen[nxt]
                if lt > 0.0 and s1 < lt:
                    phi += 0.5 * vtx_turn[nxt] * (1.0 - s1 / lt)
                if phi != 0.0:
                    sx, sz_ = _rotate_xz(sx, sz_, phi)
                dlo = y - row_y0[r]
                dhi = row_y1[r] - y
                if dlo < edge_radius or dhi < edge_radius:
                    if dlo < dhi:
                        psi = -0.5 * math.pi * (1.0 - dlo / edge_radius)
                    else:
                        psi = 0.5 * math.pi * (1.0 - dhi / edge_radius)
                    cp = math.cos(psi)
                    sx *= cp
                    sz_ *= cp
                    sy = math.sin(psi)
            if ripple_slope > 0.0 and kind == _KIND_FACET:
                sy += ripple_slope * math.cos(ripple_k * y)
            bent = not (sy == 0.0 and sx == gx and sz_ == gz)
            if not bent:
                cs = cg  # not bent: the geometric normal, already of unit length
            else:
                nn = math.sqrt(sx * sx + sy * sy + sz_ * sz_)
                sx /= nn
                sy /= nn
                sz_ /= nn
                cs = dx * sx + dy * sy + dz * sz_
            if (cs < 0.0) != entering or cs == 0.0:
                sx = gx  # the bent normal faces the wrong way: use the geometric one
                sy = 0.0
                sz_ = gz
                cs = cg
            ox, oy, oz, refl, st = _surface_event(dx, dy, dz, sx, sy, sz_, cs, gx, gz,
                                                  entering, ng, inv_ng, st)
            if refl:
                reflected = True
            elif not entering:
                exit_seg = seg
            if bent:
                nrm = math.sqrt(ox * ox + oy * oy + oz * oz)
                dx = ox / nrm
                dy = oy / nrm
                dz = oz / nrm
            else:
                # reflection and refraction of a unit vector about a unit normal give a
                # unit vector (|t|² = η² sin²θ_i + cos²θ_t = 1): only rounding drifts,
                # ~1e-16 per event, removed when the photon is recorded
                dx = ox
                dy = oy
                dz = oz
            last = seg
        # ---- record
        out_pos[i, 0] = x
        out_pos[i, 1] = y
        out_pos[i, 2] = z
        nrm = math.sqrt(dx * dx + dy * dy + dz * dz)
        out_dir[i, 0] = dx / nrm
        out_dir[i, 1] = dy / nrm
        out_dir[i, 2] = dz / nrm
        out_k[i] = k
        out_w[i] = em_weight[c]
        lab_r = -1
        lab_c = -1
        if status == STATUS_GHOST:
            if (n_int == 2 and not reflected and not odd and exit_seg >= 0
                    and seg_kind[exit_seg] == _KIND_FACET):
                status = STATUS_DIRECT
                lab_c = seg_pixel[exit_seg]
                if lab_c >= 0:
                    lab_r = seg_row_image[exit_seg]
                else:
                    lab_c = -1
        out_lab_row[i] = lab_r
        out_lab_col[i] = lab_c
        out_status[i] = status


@njit(parallel=True, cache=True)
def landing_lines(pos, dirn, wl_k, status, lab_row, lab_col, weight, chunks,
                  out_line, out_k, out_lab_row, out_lab_col, out_w, tally, tally_w):
    """Compact the photons that reach the screens into their landing lines.

    A photon that leaves its last surface at ``p`` with direction ``d`` (``d_z < 0``)
    lands on the screen plane ``z = z_s`` at ``x = A_x + z_s B_x``, ``y = A_y + z_s B_y``
    with ``A = p_xy − p_z d_xy / d_z`` (where it crosses z = 0) and ``B = d_xy / d_z``:
    four numbers give its landing point on every screen.

    Parameters
    ----------
    pos, dirn : ndarray of shape (N, 3)
    wl_k, status, lab_row, lab_col, weight : ndarray of shape (N,)
        As written by :func:`trace_batch`.
    chunks : int
        Number of parallel chunks (the result does not depend on it).
    out_line : ndarray of shape (N, 4)
        ``(A_x, A_y, B_x, B_y)`` (m, m, 1, 1) of each photon kept, in photon order.
    out_k, out_lab_row, out_lab_col, out_w : ndarray of shape (N,)
        Its wavelength index, label and weight; the label row is -1 unless the photon is
        direct and labelled.
    tally : ndarray of shape (5,), int64
        Photons of each fate (``STATUS_*``) among the N, added in place.
    tally_w : ndarray of shape (5,), float64
        Their summed weights, added in place.

    Returns
    -------
    int
        The number of photons kept (to the screens and going down), first in the outputs.
    """
    n = pos.shape[0]
    counts = np.zeros(chunks + 1, dtype=np.int64)
    fates = np.zeros((chunks, 5), dtype=np.int64)
    fates_w = np.zeros((chunks, 5))
    for c in prange(chunks):
        i0 = (n * c) // chunks
        i1 = (n * (c + 1)) // chunks
        m = 0
        for i in range(i0, i1):
            stt = status[i]
            fates[c, stt] += 1
            fates_w[c, stt] += weight[i]
            if stt <= STATUS_GHOST and dirn[i, 2] < 0.0:
                m += 1
        counts[c + 1] = m
    for c in range(chunks):
        counts[c + 1] += counts[c]
        for f in range(5):
            tally[f] += fates[c, f]
            tally_w[f] += fates_w[c, f]
    for c in prange(chunks):
        i0 = (n * c) // chunks
        i1 = (n * (c + 1)) // chunks
        j = counts[c]
        for i in range(i0, i1):
            stt = status[i]
            dzi = dirn[i, 2]
            if stt > STATUS_GHOST or not dzi < 0.0:
                continue
            bx = dirn[i, 0] / dzi
            by = dirn[i, 1] / dzi
            pz = pos[i, 2]
            out_line[j, 0] = pos[i, 0] - pz * bx
            out_line[j, 1] = pos[i, 1] - pz * by
            out_line[j, 2] = bx
            out_line[j, 3] = by
            out_k[j] = wl_k[i]
            out_w[j] = weight[i]
            if stt == STATUS_DIRECT and lab_row[i] >= 0:
                out_lab_row[j] = lab_row[i]
                out_lab_col[j] = lab_col[i]
            else:
                out_lab_row[j] = -1
                out_lab_col[j] = -1
            j += 1
    return counts[chunks]


@njit(parallel=True, cache=True)
def deposit(line, wl_k, lab_row, lab_col, line_w, count, screen_z, x0, y1, inv_bx, inv_by,
            chan_e, label_e, groups, stripes, images, line_moments):
    """Accumulate landing photons on every screen and in the label moments.

    Race-free and independent of the thread count: in the first pass each parallel task
    owns a group of screens and a stripe of grid rows, in the second a stripe of label
    rows; each reads every photon once, so each bin is summed by one task, in photon
    order.

    Parameters
    ----------
    line : ndarray of shape (N, 4)
        ``(A_x, A_y, B_x, B_y)`` of each photon (:func:`landing_lines`); only the first
        ``count`` are read.
    wl_k, lab_row, lab_col : ndarray of shape (N,)
        Wavelength index and label (image row, column; row -1 if none).
    line_w : ndarray of shape (N,)
        Photon weights: a photon adds ``line_w · chan_e`` (and ``line_w · label_e``).
    count : int
        Number of photons.
    screen_z : ndarray of shape (S,)
        Heights of the screen planes, metres.
    x0, y1 : float
        Left and top edge of the screen grid, metres (grid row 0 is at the top, y = y1).
    inv_bx, inv_by : float
        Inverse bin width and height, 1/m.
    chan_e : ndarray of shape (L, C)
        Energy a photon of each wavelength adds to each channel, W: the energy per photon
        times the channel weight (``energy · channels.T``, one contiguous row per
        wavelength).
    label_e : ndarray of shape (L, 3)
        Likewise for the label moments' weights (``energy · label_w.T``), W.
    groups : int
        Number of screen groups (1 ≤ groups ≤ S).
    stripes : int
        Number of grid-row stripes (image tasks = groups × stripes; label tasks = stripes
        × groups too).
    images : ndarray of shape (S, Hs, Ws, C)
        Accumulated in place.
    line_moments : ndarray of shape (H, W, 3, 8)
        Per label and weight w: ``Σw, Σw·A_x, Σw·A_y, Σw·B_x, Σw·B_y, Σw·A_x², Σw·A_x·B_x,
        Σw·B_x²`` of direct photons, accumulated in place; :func:`screen_moments` turns
        them into the moments on each screen.
    """
    n_s = screen_z.size
    hs = images.shape[1]
    ws = images.shape[2]
    nc = images.shape[3]
    hl = line_moments.shape[0]
    n_tasks = groups * stripes
    for task in prange(n_tasks):
        grp = task // stripes
        q = task % stripes
        s0 = (n_s * grp) // groups
        s1 = (n_s * (grp + 1)) // groups
        g0 = (hs * q) // stripes
        g1 = (hs * (q + 1)) // stripes
        for i in range(count):
            ax = line[i, 0]
            ay = line[i, 1]
            bx = line[i, 2]
            by = line[i, 3]
            k = wl_k[i]
            pw = line_w[i]
            for s in range(s0, s1):
                zs = screen_z[s]
                fr = (y1 - (ay + zs * by)) * inv_by
                if fr >= g0 and fr < g1:
                    fc = (ax + zs * bx - x0) * inv_bx
                    if fc >= 0.0 and fc < ws:
                        gi = int(fr)
                        gj = int(fc)
                        for c in range(nc):
                            images[s, gi, gj, c] += pw * chan_e[k, c]
    for task in prange(n_tasks):
        l0 = (hl * task) // n_tasks
        l1 = (hl * (task + 1)) // n_tasks
        for i in range(count):
            lr = lab_row[i]
            if lr < l0 or lr >= l1:
                continue
            lc = lab_col[i]
            k = wl_k[i]
            ax = line[i, 0]
            ay = line[i, 1]
            bx = line[i, 2]
            by = line[i, 3]
            pw = line_w[i]
            for w in range(3):
                e = pw * label_e[k, w]
                ex = e * ax
                line_moments[lr, lc, w, 0] += e
                line_moments[lr, lc, w, 1] += ex
                line_moments[lr, lc, w, 2] += e * ay
                line_moments[lr, lc, w, 3] += e * bx
                line_moments[lr, lc, w, 4] += e * by
                line_moments[lr, lc, w, 5] += ex * ax
                line_moments[lr, lc, w, 6] += ex * bx
                line_moments[lr, lc, w, 7] += e * bx * bx


@njit(parallel=True, cache=True)
def screen_moments(line_moments, screen_z, out):
    """Label moments on each screen from the screen-independent line moments.

    With ``x = A_x + z_s B_x`` and ``y = A_y + z_s B_y`` on the screen at height z_s::

        Σw·x  = Σw·A_x + z_s Σw·B_x
        Σw·y  = Σw·A_y + z_s Σw·B_y
        Σw·x² = Σw·A_x² + 2 z_s Σw·A_x·B_x + z_s² Σw·B_x²

    Parameters
    ----------
    line_moments : ndarray of shape (H, W, 3, 8)
        As accumulated by :func:`deposit`.
    screen_z : ndarray of shape (S,)
    out : ndarray of shape (S, H, W, 3, 4)
        ``[Σw, Σw·x, Σw·y, Σw·x²]`` per screen, label and weight, written.
    """
    h = line_moments.shape[0]
    w = line_moments.shape[1]
    n_s = screen_z.size
    for r in prange(h):
        for s in range(n_s):
            z = screen_z[s]
            zz = z * z
            z2 = 2.0 * z
            for c in range(w):
                for k in range(3):
                    out[s, r, c, k, 0] = line_moments[r, c, k, 0]
                    out[s, r, c, k, 1] = line_moments[r, c, k, 1] + z * line_moments[r, c, k, 3]
                    out[s, r, c, k, 2] = line_moments[r, c, k, 2] + z * line_moments[r, c, k, 4]
                    out[s, r, c, k, 3] = (line_moments[r, c, k, 5] + z2 * line_moments[r, c, k, 6]
                                          + zz * line_moments[r, c, k, 7])
