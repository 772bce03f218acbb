"""Numba kernels of the lens solid and its files: checks and fixed-point text.

Floats and integer arrays only; no trimesh, no file I/O. The validated public interface
is :mod:`anaglyph_caustics.exchange.mesh` / :mod:`anaglyph_caustics.exchange.mesh_io`.
All kernels are ``nogil`` so that writers can run them in parallel threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "CHECK_OK",
    "CHECK_DEGENERATE",
    "CHECK_OPEN",
    "edge_check",
    "signed_volume",
    "format_fixed",
    "stl_records",
]

CHECK_OK = 0
CHECK_DEGENERATE = 1  # a triangle repeats a vertex index
CHECK_OPEN = 2  # a directed edge is repeated or has no opposite edge


@njit(cache=True, nogil=True)
def edge_check(faces, n_vertices):
    """Check that every directed edge occurs once and its reverse occurs once.

    Equivalent to "every undirected edge is shared by exactly two triangles, in opposite
    directions" (a closed, consistently oriented 2-manifold edge structure).

    Parameters
    ----------
    faces : ndarray of shape (F, 3), int64
        Vertex indices in ``[0, n_vertices)``.
    n_vertices : int

    Returns
    -------
    int
        :data:`CHECK_OK`, :data:`CHECK_DEGENERATE` or :data:`CHECK_OPEN`.
    """
    nf = faces.shape[0]
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        if a == b or b == c or a == c:
            return CHECK_DEGENERATE
        if a < 0 or b < 0 or c < 0 or a >= n_vertices or b >= n_vertices or c >= n_vertices:
            return CHECK_OPEN
    # outgoing edges of every vertex (CSR)
    cnt = np.zeros(n_vertices + 1, dtype=np.int64)
    for i in range(nf):
        for j in range(3):
            cnt[faces[i, j] + 1] += 1
    for v in range(n_vertices):
        cnt[v + 1] += cnt[v]
    fill = cnt[:-1].copy()
    dst = np.empty(3 * nf, dtype=np.int64)
    for i in range(nf):
        for j in range(3):
            a = faces[i, j]
            b = faces[i, (j + 1) % 3]
            dst[fill[a]] = b
            fill[a] += 1
    # no directed edge twice
    for v in range(n_vertices):
        lo, hi = cnt[v], cnt[v + 1]
        for p in range(lo, hi):
            for q in range(p + 1, hi):
                if dst[p] == dst[q]:
                    return CHECK_OPEN
    # every directed edge a -> b has b -> a (then exactly one, by the test above)
    for a in range(n_vertices):
        for p in range(cnt[a], cnt[a + 1]):
            b = dst[p]
            found = False
            for q in range(cnt[b], cnt[b + 1]):
                if dst[q] == a:
                    found = True
                    break
            if not found:
                return CHECK_OPEN
    return CHECK_OK


@njit(cache=True, nogil=True)
def signed_volume(vertices, faces):
    """Signed volume Σ p0 · (p1 × p2) / 6 of a closed triangle mesh (divergence theorem).

    Coordinates are taken relative to the bounding-box centre (smaller terms, less
    cancellation); the terms are summed in blocks of 1024 and the block sums with
    Kahan compensation, so the rounding error stays far below 1e-12 relative.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float64
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    float
        Volume in the cube of the vertices' unit (positive for outward normals).
    """
    nv = vertices.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = np.inf
        hi[k] = -np.inf
    for i in range(nv):
        for k in range(3):
            x = vertices[i, k]
            if x < lo[k]:
                lo[k] = x
            if x > hi[k]:
                hi[k] = x
    cx = 0.5 * (lo[0] + hi[0])
    cy = 0.5 * (lo[1] + hi[1])
    cz = 0.5 * (lo[2] + hi[2])
    total = 0.0
    comp = 0.0
    block = 0.0
    nf = faces.shape[0]
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        x0, y0, z0 = vertices[a, 0] - cx, vertices[a, 1] - cy, vertices[a, 2] - cz
        x1, y1, z1 = vertices[b, 0] - cx, vertices[b, 1] - cy, vertices[b, 2] - cz
        x2, y2, z2 = vertices[c, 0] - cx, vertices[c, 1] - cy, vertices[c, 2] - cz
        block += (x0 * (y1 * z2 - z1 * y2) - y0 * (x1 * z2 - z1 * x2)
                  + z0 * (x1 * y2 - y1 * x2))
        if (i & 1023) == 1023 or i == nf - 1:
            yk = block - comp
            t = total + yk
            comp = (t - total) - yk
            total = t
            block = 0.0
    return total / 6.0


@njit(cache=True)
def _write_number(out, pos, v, decimals, tmp):
    """Write integer ``v`` at ``out[pos:]`` as a decimal with ``decimals`` digits after
    the point; return the position after it. ``tmp`` is scratch of at least 40 bytes."""
    if v < 0:
        out[pos] = 45  # '-'
        pos += 1
        v = -v
    # digits from the last one backwards into tmp (unsigned: cheap division by 10)
    u = np.uint64(v)
    ten = np.uint64(10)
    n = 0
    for _ in range(decimals):
        tmp[n] = np.uint8(48 + u % ten)
        u //= ten
        n += 1
    if decimals > 0:
        tmp[n] = 46  # '.'
        n += 1
    while True:
        tmp[n] = np.uint8(48 + u % ten)
        u //= ten
        n += 1
        if u == 0:
            break
    for q in range(n):
        out[pos + q] = tmp[n - 1 - q]
    return pos + n


@njit(cache=True, nogil=True)
def format_fixed(values, decimals, literals, literal_start):
    """Text lines ``lit0 v0 lit1 v1 ... v(k-1) litk`` for every row of an integer array.

    A fixed-point formatter: ``values`` holds the numbers times ``10**decimals`` (already
    rounded to integers), and every number is written with exactly ``decimals`` digits
    after the point (``decimals = 0``: plain integers; a leading ``-`` for negative
    numbers, at least one digit before the point). The text of one row is the literal
    pieces and the numbers interleaved.

    Parameters
    ----------
    values : ndarray of shape (N, k), int64
        Absolute values below 2**62.
    decimals : int
        Digits after the decimal point, 0 to 18.
    literals : ndarray of shape (L,), uint8
        The k + 1 literal pieces back to back (ASCII).
    literal_start : ndarray of shape (k + 2,), int64
        Piece ``j`` is ``literals[literal_start[j]:literal_start[j + 1]]``.

    Returns
    -------
    ndarray of shape (B,), uint8
        The text of all rows.
    """
    n, k = values.shape
    lit_total = literal_start[k + 1] - literal_start[0]
    # at most 19 digits, a sign and a point per number
    out = np.empty(n * (lit_total + k * (21 + decimals)), dtype=np.uint8)
    tmp = np.empty(64, dtype=np.uint8)
    pos = 0
    for i in range(n):
        for j in range(k + 1):
            for c in range(literal_start[j], literal_start[j + 1]):
                out[pos] = literals[c]
                pos += 1
            if j < k:
                pos = _write_number(out, pos, values[i, j], decimals, tmp)
    return out[:pos]


@njit(cache=True, nogil=True)
def stl_records(vertices, faces):
    """The 50-byte records of a binary STL: normal, three corners (float32), attribute 0.

    The unit normal is computed in float64 from the corners,
    ``n = (p1 - p0) × (p2 - p0) / |…|`` (zero for a zero-area triangle), then rounded to
    float32 like the corners.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float64
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    ndarray of shape (F * 50,), uint8
        Little-endian records (the machine must be little-endian, as numba targets are).
    """
    nf = faces.shape[0]
    out = np.zeros(nf * 50, dtype=np.uint8)
    rec = np.empty(12, dtype=np.float32)
    rec_b = rec.view(np.uint8)
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        ux = vertices[b, 0] - vertices[a, 0]
        uy = vertices[b, 1] - vertices[a, 1]
        uz = vertices[b, 2] - vertices[a, 2]
        vx = vertices[c, 0] - vertices[a, 0]
        vy = vertices[c, 1] - vertices[a, 1]
        vz = vertices[c, 2] - vertices[a, 2]
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        ln = math.sqrt(nx * nx + ny * ny + nz * nz)
        if ln > 0:
            nx /= ln
            ny /= ln
            nz /= ln
        else:
            nx = 0.0
            ny = 0.0
            nz = 0.0
        rec[0] = nx
        rec[1] = ny
        rec[2] = nz
        for j in range(3):
            p = faces[i, j]
            rec[3 + 3 * j] = vertices[p, 0]
            rec[4 + 3 * j] = vertices[p, 1]
            rec[5 + 3 * j] = vertices[p, 2]
        o = i * 50
        for q in range(48):
            out[o + q] = rec_b[q]
    return out
