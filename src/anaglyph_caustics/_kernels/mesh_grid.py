"""Numba kernels that put a triangle mesh on an integer grid: weld, remap, compact.

The validated interface is :func:`anaglyph_caustics.exchange.grid.snap_arrays`. Every
kernel is a single pass (or a radix sort) over flat int64/float64 arrays, written in
place where the caller gives up its array, and ``nogil``. Each computes exactly what the
numpy expression named in its docstring computes (the tests compare them).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "grid_points",
    "weld_sorted",
    "remap_drop_repeated",
    "compress_rows",
    "shared_corner_mask",
    "faces_touching",
    "compact_vertices",
    "scale_points",
    "radix_argsort",
]


@njit(cache=True, nogil=True)
def grid_points(v, grid):
    """Round ``v / grid`` to int64 (``np.rint``) and find the per-axis min and max.

    Parameters
    ----------
    v : ndarray of shape (V, 3), float64
    grid : float

    Returns
    -------
    ig : ndarray of shape (V, 3), int64
    lo, hi : ndarray of shape (3,), int64
    """
    n = v.shape[0]
    ig = np.empty((n, 3), dtype=np.int64)
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for k in range(3):
        lo[k] = np.iinfo(np.int64).max
        hi[k] = np.iinfo(np.int64).min
    for i in range(n):
        for k in range(3):
            x = np.int64(np.rint(v[i, k] / grid))
            ig[i, k] = x
            if x < lo[k]:
                lo[k] = x
            if x > hi[k]:
                hi[k] = x
    return ig, lo, hi


@njit(cache=True, nogil=True)
def radix_argsort(keys):
    """Sort non-negative int64 ``keys`` stably (LSD radix, 11-bit digits): the order.

    Equal to ``np.argsort(keys, kind="stable")``; ``keys`` is left unchanged (see
    :func:`_radix_sort_in_place`).

    Parameters
    ----------
    keys : ndarray of shape (N,), int64, all >= 0

    Returns
    -------
    ndarray of shape (N,), int64
    """
    return _radix_sort_in_place(keys.copy())[0]


@njit(cache=True, nogil=True)
def _radix_sort_in_place(keys):
    """Sort ``keys`` (non-negative int64) stably: ``(order, sorted keys)``.

    ``keys`` is overwritten (it is one of the two buffers the passes alternate between;
    the sorted keys are the other or it). The keys travel with the order, so every pass
    reads both in sequence.
    """
    n = keys.shape[0]
    order = np.arange(n)
    if n < 2:
        return order, keys
    top = keys.max()
    k_cur = keys
    k_tmp = np.empty(n, dtype=np.int64)
    o_tmp = np.empty(n, dtype=np.int64)
    cnt = np.empty(2049, dtype=np.int64)
    shift = 0
    while shift < 63 and (top >> shift) > 0:
        cnt[:] = 0
        for i in range(n):
            cnt[((k_cur[i] >> shift) & 2047) + 1] += 1
        for d in range(2048):
            cnt[d + 1] += cnt[d]
        for i in range(n):
            k = k_cur[i]
            d = (k >> shift) & 2047
            p = cnt[d]
            k_tmp[p] = k
            o_tmp[p] = order[i]
            cnt[d] = p + 1
        order, o_tmp = o_tmp, order
        k_cur, k_tmp = k_tmp, k_cur
        shift += 11
    return order, k_cur


@njit(cache=True, nogil=True)
def weld_sorted(ig, lo, span):
    """Find the unique grid points, in the order of ``np.unique`` on their linear keys.

    The key of a point is ``((x - lo_x) * span_y + (y - lo_y)) * span_z + (z - lo_z)``
    (the caller checks that it fits in int64).

    Parameters
    ----------
    ig : ndarray of shape (V, 3), int64
    lo, span : ndarray of shape (3,), int64
        Per-axis minimum and ``max - min + 1``.

    Returns
    -------
    n_unique : int
    points : ndarray of shape (U, 3), int64
        The distinct points by increasing key (``ig[first]`` of ``np.unique``).
    inverse : ndarray of shape (V,), int64
        Index of every input point's unique point.
    """
    n = ig.shape[0]
    key = np.empty(n, dtype=np.int64)
    for i in range(n):
        key[i] = ((ig[i, 0] - lo[0]) * span[1] + (ig[i, 1] - lo[1])) * span[2] + (
            ig[i, 2] - lo[2])
    order, skey = _radix_sort_in_place(key)
    inv = np.empty(n, dtype=np.int64)
    u = -1
    for r in range(n):
        if r == 0 or skey[r] != skey[r - 1]:
            u += 1
        inv[order[r]] = u
    nu = u + 1
    pts = np.empty((nu, 3), dtype=np.int64)
    u = -1
    for r in range(n):
        o = order[r]
        if inv[o] != u:
            u = inv[o]
            pts[u, 0] = ig[o, 0]
            pts[u, 1] = ig[o, 1]
            pts[u, 2] = ig[o, 2]
    return nu, pts, inv


@njit(cache=True, nogil=True)
def remap_drop_repeated(f, inv, points):
    """Remap ``f = inv[f]``, drop the rows with a repeated index, find the flat ones; in place.

    Parameters
    ----------
    f : ndarray of shape (F, 3), int64
        Overwritten: its first ``n_kept`` rows are ``inv[f][~repeated]``.
    inv : ndarray of shape (V,), int64
    points : ndarray of shape (V, 3), int64
        The corners ``f`` indexes before remapping (grid points; ``points[i]`` is the
        welded point ``inv[i]``'s coordinates).

    Returns
    -------
    n_kept : int
    flat : ndarray of shape (Z,), int64
        The rows among the first ``n_kept`` whose corners are collinear (exact integer
        cross product zero): ``np.nonzero(mesh_check.zero_area_faces(welded, f[:n_kept]))[0]``,
        read from ``points`` in the order of ``f`` before remapping (near in memory).
    """
    n = 0
    flat = np.empty(16, dtype=np.int64)
    n_flat = 0
    for i in range(f.shape[0]):
        i0, i1, i2 = f[i, 0], f[i, 1], f[i, 2]
        a = inv[i0]
        b = inv[i1]
        c = inv[i2]
        if a == b or b == c or a == c:
            continue
        ux = points[i1, 0] - points[i0, 0]
        uy = points[i1, 1] - points[i0, 1]
        uz = points[i1, 2] - points[i0, 2]
        vx = points[i2, 0] - points[i0, 0]
        vy = points[i2, 1] - points[i0, 1]
        vz = points[i2, 2] - points[i0, 2]
        if (uy * vz - uz * vy == 0) and (uz * vx - ux * vz == 0) and (ux * vy - uy * vx == 0):
            if n_flat == len(flat):
                flat = np.concatenate((flat, np.empty(n_flat, dtype=np.int64)))
            flat[n_flat] = n
            n_flat += 1
        f[n, 0] = a
        f[n, 1] = b
        f[n, 2] = c
        n += 1
    return n, flat[:n_flat].copy()


@njit(cache=True, nogil=True)
def compress_rows(f, keep):
    """Move the rows ``f[keep]`` to the front of ``f`` in place: their count.

    Parameters
    ----------
    f : ndarray of shape (F, 3), int64
        Overwritten: its first ``n`` rows are ``f[keep]`` (order kept).
    keep : ndarray of shape (F,), bool

    Returns
    -------
    n : int
    """
    n = 0
    for i in range(f.shape[0]):
        if keep[i]:
            if n != i:
                f[n, 0] = f[i, 0]
                f[n, 1] = f[i, 1]
                f[n, 2] = f[i, 2]
            n += 1
    return n


@njit(cache=True, nogil=True)
def shared_corner_mask(inv, n_points):
    """Mark the points several corners were welded into: ``np.bincount(inv) > 1``."""
    cnt = np.zeros(n_points, dtype=np.int32)
    for i in range(inv.shape[0]):
        if cnt[inv[i]] < 2:
            cnt[inv[i]] += 1
    return cnt > 1


@njit(cache=True, nogil=True)
def faces_touching(f, mask):
    """Return the faces with a corner in ``mask``: ``np.nonzero(mask[f].any(axis=1))[0]``."""
    out = np.empty(16, dtype=np.int64)
    n = 0
    for i in range(f.shape[0]):
        if mask[f[i, 0]] or mask[f[i, 1]] or mask[f[i, 2]]:
            if n == len(out):
                out = np.concatenate((out, np.empty(n, dtype=np.int64)))
            out[n] = i
            n += 1
    return out[:n].copy()


@njit(cache=True, nogil=True)
def compact_vertices(f, n_points):
    """Drop the points no face uses: ``remap = np.cumsum(used) - 1; f = remap[f]`` in place.

    Parameters
    ----------
    f : ndarray of shape (F, 3), int64
        Overwritten with the new indices.
    n_points : int

    Returns
    -------
    used : ndarray of shape (n_points,), bool
    n_used : int
    """
    used = np.zeros(n_points, dtype=np.bool_)
    for i in range(f.shape[0]):
        for k in range(3):
            used[f[i, k]] = True
    remap = np.empty(n_points, dtype=np.int64)
    n = 0
    for j in range(n_points):
        remap[j] = n
        if used[j]:
            n += 1
    if n < n_points:
        for i in range(f.shape[0]):
            for k in range(3):
                f[i, k] = remap[f[i, k]]
    return used, n


@njit(cache=True, nogil=True)
def scale_points(p, used, n_used, grid):
    """Return ``p[used].astype(np.float64) * grid`` (``n_used`` rows)."""
    out = np.empty((n_used, 3), dtype=np.float64)
    n = 0
    for j in range(p.shape[0]):
        if used[j]:
            out[n, 0] = np.float64(p[j, 0]) * grid
            out[n, 1] = np.float64(p[j, 1]) * grid
            out[n, 2] = np.float64(p[j, 2]) * grid
            n += 1
    return out
