"""Numba noding of neighbouring rows' outlines: shared points and mutual crossings.

:func:`unique_points` finds the distinct points of a set, :func:`node_rings` inserts the
crossings and touching corners of two closed rings into both, so that the solid's
faces meet edge to edge; the validated interface is
:func:`anaglyph_caustics.exchange.mesh.lens_solid` (with a numpy reference there).
``nogil``, so that writers can run them in parallel threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "unique_points",
    "node_rings",
]


@njit(cache=True, nogil=True)
def unique_points(pts, offset):
    """Distinct points of a (P, 2) array, sorted by x then z, and every point's index.

    Two points are the same when both coordinates compare equal (bit-identical apart
    from the sign of zero).

    Parameters
    ----------
    pts : ndarray of shape (P, 2), float64
    offset : int
        Added to every index.

    Returns
    -------
    uniq : ndarray of shape (U, 2)
        The distinct points in (x, z) order.
    inverse : ndarray of shape (P,), int64
        ``uniq[inverse[i] - offset] == pts[i]``.
    """
    n = pts.shape[0]
    order = np.argsort(pts[:, 0], kind="mergesort")
    # within runs of equal x, order by z (insertion sort: the runs are short)
    i = 0
    while i < n:
        j = i + 1
        while j < n and pts[order[j], 0] == pts[order[i], 0]:
            j += 1
        for a in range(i + 1, j):
            key = order[a]
            b = a - 1
            while b >= i and pts[order[b], 1] > pts[key, 1]:
                order[b + 1] = order[b]
                b -= 1
            order[b + 1] = key
        i = j
    uniq = np.empty((n, 2))
    inverse = np.empty(n, dtype=np.int64)
    u = -1
    for a in range(n):
        p = order[a]
        if u < 0 or pts[p, 0] != uniq[u, 0] or pts[p, 1] != uniq[u, 1]:
            u += 1
            uniq[u, 0] = pts[p, 0]
            uniq[u, 1] = pts[p, 1]
        inverse[p] = u + offset
    return uniq[:u + 1], inverse


@njit(cache=True)
def _insert_points(ring, e, t, px, pz, m):
    """Insert ``m`` points (segment ``e``, parameter ``t``) into a ring, in order.

    Stable sort by (segment, t) with the original corners first on their segment;
    an inserted point equal to the one before it is dropped (originals always stay).
    Returns the new ring and the position of every original corner in it.
    """
    n = ring.shape[0]
    # the inserted points bucketed by segment (counting sort, stable), each bucket
    # sorted by t (insertion sort, stable: buckets hold a few points): the order of a
    # stable sort by (segment, t)
    start = np.zeros(n + 1, dtype=np.int64)
    for j in range(m):
        start[e[j] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    order = np.empty(m, dtype=np.int64)
    for j in range(m):
        order[fill[e[j]]] = j
        fill[e[j]] += 1
    for i in range(n):
        for q in range(start[i] + 1, start[i + 1]):
            key = order[q]
            r = q - 1
            while r >= start[i] and t[order[r]] > t[key]:
                order[r + 1] = order[r]
                r -= 1
            order[r + 1] = key
    out = np.empty((n + m, 2))
    orig = np.empty(n, dtype=np.int64)
    c = 0
    for i in range(n):
        out[c, 0] = ring[i, 0]
        out[c, 1] = ring[i, 1]
        orig[i] = c
        c += 1
        for q in range(start[i], start[i + 1]):
            j = order[q]
            if px[j] == out[c - 1, 0] and pz[j] == out[c - 1, 1]:
                continue  # the same point found from two segment pairs
            out[c, 0] = px[j]
            out[c, 1] = pz[j]
            c += 1
    return out[:c], orig


@njit(cache=True, inline="always")
def _on_segment(ptx, ptz, ox, oz, ux, uz, lu, tol):
    """Whether a point lies on the segment o + t·u (length lu) away from its ends.

    Returns (hit, t): hit when the point is within ``tol`` of the segment's line and more
    than ``tol`` from both ends; t is its parameter along the segment.
    """
    wx, wz = ptx - ox, ptz - oz
    t = (wx * ux + wz * uz) / (lu * lu)
    dist = abs(ux * wz - uz * wx) / lu
    return dist <= tol and t * lu > tol and (1 - t) * lu > tol, t


@njit(cache=True)
def _grown(arr, n, size):
    """Return a copy of ``arr`` of length ``size`` whose first n entries are ``arr[:n]``."""
    out = np.empty(size, dtype=arr.dtype)
    out[:n] = arr[:n]
    return out


@njit(cache=True, nogil=True)
def node_rings(a, b, tol):
    """Insert the mutual crossings and touching corners of two closed rings.

    For every pair of segments (one of each ring) whose bounding boxes overlap within
    ``tol``: a corner of one ring within ``tol`` of the interior of a segment of the
    other is inserted into that segment (parameter ``t = (w · d) / |d|²``, distance
    ``|d × w| / |d|``); a proper crossing of the two interiors, ``x = p + t r`` with
    ``t = ((q - p) × s) / (r × s)`` and ``u = ((q - p) × r) / (r × s)``, is inserted
    into both, with the same coordinates. This is ``exchange.mesh._node_pair`` (the
    numpy reference) as one loop.

    Parameters
    ----------
    a, b : ndarray of shape (N, 2) and (M, 2), float64
        Closed rings (the last corner joins the first), metres.
    tol : float
        On-segment distance and end margin, metres.

    Returns
    -------
    ring_a : ndarray of shape (N', 2)
    orig_a : ndarray of shape (N,), int64
        Position of every original corner of ``a`` in ``ring_a``.
    ring_b : ndarray of shape (M', 2)
    orig_b : ndarray of shape (M,), int64
    """
    na = a.shape[0]
    nb = b.shape[0]
    # segment boxes; B's sorted by their left end
    bx0 = np.empty(nb)
    bx1 = np.empty(nb)
    bz0 = np.empty(nb)
    bz1 = np.empty(nb)
    for j in range(nb):
        j1 = (j + 1) % nb
        bx0[j] = min(b[j, 0], b[j1, 0])
        bx1[j] = max(b[j, 0], b[j1, 0])
        bz0[j] = min(b[j, 1], b[j1, 1])
        bz1[j] = max(b[j, 1], b[j1, 1])
    # B's segments in a uniform grid of nb cells over x (a segment is listed in every
    # cell its x range touches); an A segment is tested against the segments listed in
    # the cells of its own (grown) x range, each once
    xmin = bx0.min()
    xmax = bx1.max()
    n_cell = max(nb, 1)
    cell = (xmax - xmin) / n_cell
    if not cell > 0:
        cell = 1.0
    cnt = np.zeros(n_cell + 1, dtype=np.int64)
    for j in range(nb):
        c0 = min(max(int((bx0[j] - xmin) / cell), 0), n_cell - 1)
        c1 = min(max(int((bx1[j] - xmin) / cell), 0), n_cell - 1)
        for c in range(c0, c1 + 1):
            cnt[c + 1] += 1
    for c in range(n_cell):
        cnt[c + 1] += cnt[c]
    fill = cnt[:-1].copy()
    members = np.empty(cnt[n_cell], dtype=np.int64)
    for j in range(nb):
        c0 = min(max(int((bx0[j] - xmin) / cell), 0), n_cell - 1)
        c1 = min(max(int((bx1[j] - xmin) / cell), 0), n_cell - 1)
        for c in range(c0, c1 + 1):
            members[fill[c]] = j
            fill[c] += 1
    stamp = np.full(nb, -1, dtype=np.int64)
    # extra points, at most 3 per pair for each ring; grown as needed
    cap = 4 * (na + nb) + 16
    ea = np.empty(cap, dtype=np.int64)
    ta = np.empty(cap)
    xa = np.empty(cap)
    za = np.empty(cap)
    eb = np.empty(cap, dtype=np.int64)
    tb = np.empty(cap)
    xb = np.empty(cap)
    zb = np.empty(cap)
    ma = 0
    mb = 0
    cand = np.empty(nb, dtype=np.int64)
    for i in range(na):
        i1 = (i + 1) % na
        px, pz = a[i, 0], a[i, 1]
        rx, rz = a[i1, 0] - px, a[i1, 1] - pz
        ax0 = min(px, a[i1, 0]) - tol
        ax1 = max(px, a[i1, 0]) + tol
        az0 = min(pz, a[i1, 1]) - tol
        az1 = max(pz, a[i1, 1]) + tol
        # candidates: the B segments listed in the grid cells of [ax0, ax1]
        nc = 0
        if ax1 >= xmin and ax0 <= xmax:
            c0 = min(max(int((ax0 - xmin) / cell), 0), n_cell - 1)
            c1 = min(max(int((ax1 - xmin) / cell), 0), n_cell - 1)
            for c in range(c0, c1 + 1):
                for q in range(cnt[c], cnt[c + 1]):
                    j = members[q]
                    if stamp[j] != i:
                        stamp[j] = i
                        cand[nc] = j
                        nc += 1
        lr = math.hypot(rx, rz)
        for c in range(nc):
            j = cand[c]
            if not (ax0 <= bx1[j] and bx0[j] <= ax1 and az0 <= bz1[j] and bz0[j] <= az1):
                continue
            if ma + 3 > ea.shape[0] or mb + 3 > eb.shape[0]:
                k2 = 2 * ea.shape[0]
                ea, ta, xa, za = (_grown(ea, ma, k2), _grown(ta, ma, k2), _grown(xa, ma, k2),
                                  _grown(za, ma, k2))
                eb, tb, xb, zb = (_grown(eb, mb, k2), _grown(tb, mb, k2), _grown(xb, mb, k2),
                                  _grown(zb, mb, k2))
            j1 = (j + 1) % nb
            qx, qz = b[j, 0], b[j, 1]
            sxv, szv = b[j1, 0] - qx, b[j1, 1] - qz
            ls = math.hypot(sxv, szv)
            # corners of B inside segment i of A (q, then the next corner, read from the
            # ring: q + s may differ from it in the last bit, and the same corner found
            # from the next segment would then be inserted twice)
            for end in range(2):
                ptx = b[j1, 0] if end else qx
                ptz = b[j1, 1] if end else qz
                hit, t = _on_segment(ptx, ptz, px, pz, rx, rz, lr, tol)
                if hit:
                    ea[ma] = i
                    ta[ma] = t
                    xa[ma] = ptx
                    za[ma] = ptz
                    ma += 1
            # corners of A inside segment j of B (p, then the next corner)
            for end in range(2):
                ptx = a[i1, 0] if end else px
                ptz = a[i1, 1] if end else pz
                hit, u = _on_segment(ptx, ptz, qx, qz, sxv, szv, ls, tol)
                if hit:
                    eb[mb] = j
                    tb[mb] = u
                    xb[mb] = ptx
                    zb[mb] = ptz
                    mb += 1
            # proper crossing of the interiors
            den = rx * szv - rz * sxv
            if abs(den) > 1e-30:
                qpx, qpz = qx - px, qz - pz
                t = (qpx * szv - qpz * sxv) / den
                u = (qpx * rz - qpz * rx) / den
                if t * lr > tol and (1 - t) * lr > tol and u * ls > tol and (1 - u) * ls > tol:
                    x = px + t * rx
                    z = pz + t * rz
                    ea[ma] = i
                    ta[ma] = t
                    xa[ma] = x
                    za[ma] = z
                    ma += 1
                    eb[mb] = j
                    tb[mb] = u
                    xb[mb] = x
                    zb[mb] = z
                    mb += 1
    ring_a, orig_a = _insert_points(a, ea, ta, xa, za, ma)
    ring_b, orig_b = _insert_points(b, eb, tb, xb, zb, mb)
    return ring_a, orig_a, ring_b, orig_b
