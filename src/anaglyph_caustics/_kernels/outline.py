"""Numba kernels for row outlines on an integer grid: collinear corners, simplicity.

The validated interface is :func:`anaglyph_caustics.exchange.grid.snap_outline` (and
:func:`~anaglyph_caustics.exchange.grid.snap_geometry` for :func:`nearest_in_window`).
All arithmetic of the simplicity tests is on int64 grid coordinates, so every
orientation test is exact.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["drop_collinear", "ring_simple_orientation", "nearest_in_window"]


@njit(cache=True, nogil=True)
def drop_collinear(g):
    """Remove repeated corners and corners on the line through their neighbours.

    Rounds of: mark every corner equal to its predecessor or on the straight line from
    its predecessor to its successor, going on in the same direction (cross product 0,
    dot product > 0); drop the first of every run of consecutive marked corners (the
    ring is cyclic: the last is kept when the first is dropped), until none is marked
    or fewer than 3 are left.

    Parameters
    ----------
    g : ndarray of shape (N, 2), int64
        The ring's corners (not closed), grid units.

    Returns
    -------
    ndarray of shape (M, 2), int64
    """
    g = g.copy()
    n = g.shape[0]
    drop = np.zeros(n, dtype=np.bool_)
    while n >= 3:
        any_drop = False
        for i in range(n):
            p = (i - 1) % n
            q = (i + 1) % n
            ux = g[i, 0] - g[p, 0]
            uy = g[i, 1] - g[p, 1]
            vx = g[q, 0] - g[i, 0]
            vy = g[q, 1] - g[i, 1]
            dup = ux == 0 and uy == 0
            straight = ux * vy - uy * vx == 0 and ux * vx + uy * vy > 0
            drop[i] = dup or straight
            any_drop = any_drop or drop[i]
        if not any_drop:
            break
        first = -1
        last = -1
        prev_marked = False
        keep = np.ones(n, dtype=np.bool_)
        for i in range(n):
            if drop[i]:
                if first < 0:
                    first = i
                last = i
                if not prev_marked:
                    keep[i] = False
                prev_marked = True
            else:
                prev_marked = False
        if first == 0 and last == n - 1 and last != first and not keep[last]:
            keep[last] = True
        k = 0
        for i in range(n):
            if keep[i]:
                g[k, 0] = g[i, 0]
                g[k, 1] = g[i, 1]
                k += 1
        n = k
    return g[:n].copy()


@njit(cache=True, nogil=True)
def _orient(ax, ay, bx, by, cx, cy):
    """Sign of the cross product (b - a) × (c - a): 1, -1 or 0 (collinear)."""
    d = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if d > 0:
        return 1
    if d < 0:
        return -1
    return 0


@njit(cache=True, nogil=True)
def _on_box(ax, ay, bx, by, px, py):
    """Whether ``p`` (collinear with ``a`` and ``b``) lies in the box of the segment ab."""
    return min(ax, bx) <= px <= max(ax, bx) and min(ay, by) <= py <= max(ay, by)


@njit(cache=True, nogil=True)
def ring_simple_orientation(g):
    """Prove a ring simple with non-zero area: its orientation, or 0 when not proved.

    Sweeps the segments by their smallest x; every pair whose bounding boxes meet is
    tested exactly (integer orientations, and for a corner on the other segment's line
    whether it lies on that segment). The ring is proved simple when no two
    non-neighbouring segments meet and every corner turns (a non-zero orientation with
    its neighbours: neighbouring segments then meet only at their shared corner); a
    contact, a spike or a zero area gives 0 and the caller decides another way.

    Why the answer is GEOS's ``is_simple`` on the ring scaled by the grid spacing (as
    :func:`~anaglyph_caustics.exchange.grid.snap_outline` passes it, metres): GEOS
    decides whether two segments meet with exact orientation predicates on the doubles.
    With every coordinate below ``C = 2**22`` units, two segments of integer corners
    that do not meet are more than ``1 / L > 2**-23.5`` units apart (``L < 2**23.5``
    the longer one's length), while scaling and rounding move each corner by at most
    ``C * 2**-53 = 2**-31`` units (the relative rounding of one product): the scaled
    segments stay about 90 times that movement from meeting; and a turn (an
    orientation of at least 1 unit²) changes by under ``2 L 2**-29.5 = 2**-5`` unit²,
    keeping its sign. A larger ring (4 m at 1 µm) is left to GEOS.

    Parameters
    ----------
    g : ndarray of shape (N, 2), int64
        Corners (not closed); 0 is returned if any |coordinate| reaches 2**22.

    Returns
    -------
    int
        1 (simple, counter-clockwise), -1 (simple, clockwise) or 0 (not proved).
    """
    n = g.shape[0]
    if n < 3:
        return 0
    lim = 1 << 22
    for i in range(n):
        if abs(g[i, 0]) >= lim or abs(g[i, 1]) >= lim:
            return 0
    # neighbours: a turn at every corner
    for i in range(n):
        p = (i - 1) % n
        q = (i + 1) % n
        if _orient(g[p, 0], g[p, 1], g[i, 0], g[i, 1], g[q, 0], g[q, 1]) == 0:
            return 0
    x0 = np.empty(n, dtype=np.int64)
    x1 = np.empty(n, dtype=np.int64)
    for i in range(n):
        j = (i + 1) % n
        x0[i] = min(g[i, 0], g[j, 0])
        x1[i] = max(g[i, 0], g[j, 0])
    order = np.argsort(x0, kind="mergesort")  # (numba's quicksort is slow on runs)
    active = np.empty(n, dtype=np.int64)
    n_active = 0
    for r in range(n):
        s = order[r]
        sa = (s + 1) % n
        ax, ay, bx, by = g[s, 0], g[s, 1], g[sa, 0], g[sa, 1]
        ylo, yhi = min(ay, by), max(ay, by)
        k = 0
        for t in range(n_active):
            o = active[t]
            if x1[o] < x0[s]:
                continue  # ended before this one starts: drop from the active set
            active[k] = o
            k += 1
            if o == (s + 1) % n or s == (o + 1) % n:
                continue  # neighbours: tested by their turn above
            oa = (o + 1) % n
            cx, cy, dx, dy = g[o, 0], g[o, 1], g[oa, 0], g[oa, 1]
            if max(cy, dy) < ylo or min(cy, dy) > yhi:
                continue
            o1 = _orient(ax, ay, bx, by, cx, cy)
            o2 = _orient(ax, ay, bx, by, dx, dy)
            o3 = _orient(cx, cy, dx, dy, ax, ay)
            o4 = _orient(cx, cy, dx, dy, bx, by)
            if o1 != o2 and o3 != o4:
                return 0  # they cross or touch
            # a corner on the other segment's line: contact iff it lies on the segment
            if ((o1 == 0 and _on_box(ax, ay, bx, by, cx, cy))
                    or (o2 == 0 and _on_box(ax, ay, bx, by, dx, dy))
                    or (o3 == 0 and _on_box(cx, cy, dx, dy, ax, ay))
                    or (o4 == 0 and _on_box(cx, cy, dx, dy, bx, by))):
                return 0
        n_active = k
        active[n_active] = s
        n_active += 1
    area2 = 0
    for i in range(n):
        j = (i + 1) % n
        area2 += g[i, 0] * g[j, 1] - g[j, 0] * g[i, 1]
    if area2 > 0:
        return 1
    if area2 < 0:
        return -1
    return 0


@njit(cache=True, nogil=True)
def nearest_in_window(a, order, ax, q, radius):
    """Nearest corner of ``a`` to every point of ``q`` among those within ``radius`` in x.

    Parameters
    ----------
    a : ndarray of shape (N, 2), float64
        Corners.
    order, ax : ndarray of shape (N,)
        ``np.argsort(a[:, 0])`` and ``a[order, 0]``.
    q : ndarray of shape (M, 2), float64
        Query points.
    radius : float
        Window half-width, the unit of ``a``.

    Returns
    -------
    best : ndarray of shape (M,), int64
        Index into ``a`` of the nearest corner in the window (squared Euclidean
        distance), -1 where the window is empty.
    sure : ndarray of shape (M,), bool
        True where that is the nearest corner of all of ``a``: it lies within ``radius``
        (so every corner outside the window is farther) and every other corner in the
        window is farther by more than a relative 1e-9 (no near tie).
    """
    m = q.shape[0]
    best = np.full(m, -1, dtype=np.int64)
    sure = np.zeros(m, dtype=np.bool_)
    r2 = radius * radius
    for i in range(m):
        qx, qz = q[i, 0], q[i, 1]
        lo = np.searchsorted(ax, qx - radius, side="left")
        hi = np.searchsorted(ax, qx + radius, side="right")
        d1 = np.inf
        d2 = np.inf
        j1 = -1
        for p in range(lo, hi):
            j = order[p]
            d = (qx - a[j, 0]) ** 2 + (qz - a[j, 1]) ** 2
            if d < d1:
                d2 = d1
                d1 = d
                j1 = j
            elif d < d2:
                d2 = d
        best[i] = j1
        sure[i] = j1 >= 0 and d1 * (1 + 1e-9) < r2 and d2 > d1 * (1 + 1e-9)
    return best, sure
