"""Numba kernels that put a triangle mesh on an integer grid: weld, remap, compact.

The validated interface is :func:`anaglyph_caustics.exchange.grid.snap_arrays`. Every
kernel is a single pass (or a radix sort) over flat int64/float64 arrays, written in
place where the caller gives up its array, and ``nogil``. Each computes exactly what the
numpy expression named in its docstring computes (the tests compare them).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .mesh_check import edge_cross

__all__ = [
    "grid_points",
    "weld_sorted",
    "remap_drop_repeated",
    "compress_rows",
    "shared_corner_mask",
    "faces_touching",
    "corner_mask",
    "first_index",
    "renumber",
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
    return _radix_sort_from(keys, 0)


@njit(cache=True, nogil=True)
def _radix_sort_from(keys, shift):
    """:func:`_radix_sort_in_place` on the bits of ``keys`` from ``shift`` up only."""
    n = keys.shape[0]
    order = np.arange(n)
    if n < 2:
        return order, keys
    top = keys.max()
    k_cur = keys
    k_tmp = np.empty(n, dtype=np.int64)
    o_tmp = np.empty(n, dtype=np.int64)
    cnt = np.empty(2049, dtype=np.int64)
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
def _sort_by_x_then_fix(key, shift):
    """Stable sort of ``key`` (overwritten): ``(order, sorted keys)``.

    A radix sort on the bits from ``shift`` up (x), then an insertion sort of the full
    keys within each run of equal x: points given plane by plane, each plane sorted by
    x and z, are then nearly in order. Where the runs need many moves, the rest is a
    radix sort of all bits (the same order).
    """
    n = key.shape[0]
    order, skey = _radix_sort_from(key, shift)
    moves = 0
    budget = 4 * n + 1024
    i = 0
    while i < n:
        x = skey[i] >> shift
        j = i + 1
        while j < n and (skey[j] >> shift) == x:
            j += 1
        for a in range(i + 1, j):  # (strict comparison: stable)
            k, o = skey[a], order[a]
            b = a - 1
            while b >= i and skey[b] > k:
                skey[b + 1] = skey[b]
                order[b + 1] = order[b]
                b -= 1
                moves += 1
            skey[b + 1] = k
            order[b + 1] = o
        if moves > budget:  # (equal keys keep their order: a stable sort of this order)
            o2, skey = _radix_sort_from(skey, 0)
            return order[o2], skey
        i = j
    return order, skey


@njit(cache=True, nogil=True)
def _bits(m):
    """Bits of the non-negative int ``m``."""
    b = 0
    while (m >> b) > 0:
        b += 1
    return b


@njit(cache=True, nogil=True)
def weld_sorted(ig, lo, span):
    """Find the unique grid points, in the order of ``np.unique`` on their linear keys.

    The key of a point is ``((x - lo_x) * span_y + (y - lo_y)) * span_z + (z - lo_z)``
    (the caller checks that it fits in int64): the points by x, then y, then z. They are
    sorted by x first and then within each x (:func:`_sort_by_x_then_fix`) when the three
    offsets fit side by side in 62 bits, else by the keys.

    Parameters
    ----------
    ig : ndarray of shape (V, 3), int64
    lo, span : ndarray of shape (3,), int64
        Per-axis minimum and ``max - min + 1``.

    Returns
    -------
    n_unique : int
    first : ndarray of shape (U,), int64
        For every distinct point, by increasing key, the index of its first occurrence
        in ``ig`` (``return_index`` of ``np.unique``).
    inverse : ndarray of shape (V,), int64
        Index of every input point's unique point.
    """
    n = ig.shape[0]
    key = np.empty(n, dtype=np.int64)
    by, bz = _bits(span[1] - 1), _bits(span[2] - 1)
    if _bits(span[0] - 1) + by + bz <= 62:  # (x, y, z) side by side: the same order
        for i in range(n):
            key[i] = ((ig[i, 0] - lo[0]) << (by + bz)) | ((ig[i, 1] - lo[1]) << bz) | (
                ig[i, 2] - lo[2])
        order, skey = _sort_by_x_then_fix(key, by + bz)
    else:
        for i in range(n):
            key[i] = ((ig[i, 0] - lo[0]) * span[1] + (ig[i, 1] - lo[1])) * span[2] + (
                ig[i, 2] - lo[2])
        order, skey = _radix_sort_in_place(key)
    inv = np.empty(n, dtype=np.int64)
    first = np.empty(n, dtype=np.int64)
    u = -1
    for r in range(n):  # (the sort is stable: a key's first place is its first point)
        if r == 0 or skey[r] != skey[r - 1]:
            u += 1
            first[u] = order[r]
        inv[order[r]] = u
    return u + 1, first[:u + 1].copy(), inv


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
        nx, ny, nz = edge_cross(points, i0, i1, i2)
        if nx == 0 and ny == 0 and nz == 0:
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
def corner_mask(f, n_points):
    """Mark the points some face uses: ``np.isin(np.arange(n_points), f)``."""
    used = np.zeros(n_points, dtype=np.bool_)
    for i in range(f.shape[0]):
        for k in range(3):
            used[f[i, k]] = True
    return used


@njit(cache=True, nogil=True)
def first_index(first, used, n_points):
    """Index of every used distinct point's first occurrence among the used ones.

    ``out[first[u]] = np.cumsum(used)[u] - 1`` for every ``u`` with ``used[u]``; the
    other entries of ``out`` (shape ``(n_points,)``, int64) are not set.
    """
    out = np.empty(n_points, dtype=np.int64)
    n = 0
    for u in range(first.shape[0]):
        if used[u]:
            out[first[u]] = n
            n += 1
    return out


@njit(cache=True, nogil=True)
def renumber(f, new_index):
    """Replace every index of ``f`` by its new one, in place: ``f[:] = new_index[f]``."""
    for i in range(f.shape[0]):
        for k in range(3):
            f[i, k] = new_index[f[i, k]]


@njit(cache=True, nogil=True)
def scale_points(p, pick, grid):
    """Return ``p[pick].astype(np.float64) * grid``."""
    out = np.empty((pick.shape[0], 3), dtype=np.float64)
    for n in range(pick.shape[0]):
        j = pick[n]
        out[n, 0] = np.float64(p[j, 0]) * grid
        out[n, 1] = np.float64(p[j, 1]) * grid
        out[n, 2] = np.float64(p[j, 2]) * grid
    return out
