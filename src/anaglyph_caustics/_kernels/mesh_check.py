"""Numba checks of a triangle mesh: closed and oriented, volume, area, zero-area faces.

Integer and float arrays only; the validated interface is
:func:`anaglyph_caustics.exchange.mesh.check_solid` and the writers of
:mod:`anaglyph_caustics.exchange`. All kernels are ``nogil`` so that writers can run them
in parallel threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "CHECK_OK",
    "CHECK_DEGENERATE",
    "CHECK_OPEN",
    "edge_cross",
    "edge_check",
    "signed_volume",
    "zero_area_faces",
    "zero_area_faces_f32",
    "volume_and_area",
    "volume_and_zero_area_f32",
    "volume_and_zero_area_f32_on_grid",
]

CHECK_OK = 0
CHECK_DEGENERATE = 1  # a triangle repeats a vertex index
CHECK_OPEN = 2  # a directed edge is repeated or has no opposite edge


@njit(cache=True, nogil=True)
def edge_check(faces, n_vertices):
    """Check that every directed edge occurs once and its reverse occurs once.

    Equivalent to "every undirected edge is shared by exactly two triangles, in opposite
    directions" (a closed, consistently oriented 2-manifold edge structure).

    Every corner ``a`` of a triangle ``(.., p, a, n, ..)`` gives ``a`` one outgoing edge
    (to ``n``) and one incoming edge (from ``p``), so both lists of a vertex have as many
    entries as it has corners and share one CSR layout, filled in one pass. The test is
    then local to each vertex: its outgoing targets have no repeat and are, sorted, its
    incoming sources (``a -> b`` has its reverse iff ``b`` is among ``a``'s sources; equal
    counts make the inclusion an equality).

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
    if n_vertices >= 2**31:  # pragma: no cover - 50 GB of mesh; int32 lists below
        return _edge_check_wide(faces, n_vertices)
    nf = faces.shape[0]
    cnt = np.zeros(n_vertices + 1, dtype=np.int64)
    for i in range(nf):  # (repeats, bounds and the corners per vertex in one pass)
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        if a == b or b == c or a == c:
            return CHECK_DEGENERATE
        if a < 0 or b < 0 or c < 0 or a >= n_vertices or b >= n_vertices or c >= n_vertices:
            return CHECK_OPEN
        cnt[a + 1] += 1
        cnt[b + 1] += 1
        cnt[c + 1] += 1
    for v in range(n_vertices):
        cnt[v + 1] += cnt[v]
    fill = cnt[:-1].copy()
    # (target, source) side by side: one cache line written per corner
    pair = np.empty((3 * nf, 2), dtype=np.int32)
    for i in range(nf):
        for j in range(3):
            a = faces[i, j]
            p = fill[a]
            pair[p, 0] = faces[i, (j + 1) % 3]
            pair[p, 1] = faces[i, (j + 2) % 3]
            fill[a] = p + 1
    dst = np.empty(64, dtype=np.int32)
    src = np.empty(64, dtype=np.int32)
    for v in range(n_vertices):
        lo, hi = cnt[v], cnt[v + 1]
        m = hi - lo
        if m > 64:  # a vertex of many corners (a fan): sorted copies
            d = np.sort(pair[lo:hi, 0])
            s = np.sort(pair[lo:hi, 1])
        else:
            for q in range(m):
                dst[q] = pair[lo + q, 0]
                src[q] = pair[lo + q, 1]
            _sort_small(dst, m)
            _sort_small(src, m)
            d = dst
            s = src
        for q in range(m):
            if d[q] != s[q] or (q > 0 and d[q] == d[q - 1]):
                return CHECK_OPEN
    return CHECK_OK


@njit(cache=True, nogil=True)
def _sort_small(x, m):
    """Sort ``x[:m]`` in place (insertion sort: a vertex has a handful of corners)."""
    for p in range(1, m):
        t = x[p]
        q = p - 1
        while q >= 0 and x[q] > t:
            x[q + 1] = x[q]
            q -= 1
        x[q + 1] = t


@njit(cache=True, nogil=True)
def _edge_check_wide(faces, n_vertices):  # pragma: no cover - meshes of 2**31 vertices
    """:func:`edge_check` with int64 lists."""
    nf = faces.shape[0]
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        if a == b or b == c or a == c:
            return CHECK_DEGENERATE
        if a < 0 or b < 0 or c < 0 or a >= n_vertices or b >= n_vertices or c >= n_vertices:
            return CHECK_OPEN
    cnt = np.zeros(n_vertices + 1, dtype=np.int64)
    for i in range(nf):
        for j in range(3):
            cnt[faces[i, j] + 1] += 1
    for v in range(n_vertices):
        cnt[v + 1] += cnt[v]
    fill = cnt[:-1].copy()
    dst = np.empty(3 * nf, dtype=np.int64)
    src = np.empty(3 * nf, dtype=np.int64)
    for i in range(nf):
        for j in range(3):
            a = faces[i, j]
            p = fill[a]
            dst[p] = faces[i, (j + 1) % 3]
            src[p] = faces[i, (j + 2) % 3]
            fill[a] = p + 1
    for v in range(n_vertices):
        lo, hi = cnt[v], cnt[v + 1]
        d = np.sort(dst[lo:hi])
        s = np.sort(src[lo:hi])
        for p in range(hi - lo):
            if d[p] != s[p] or (p > 0 and d[p] == d[p - 1]):
                return CHECK_OPEN
    return CHECK_OK


@njit(cache=True, nogil=True)
def _box_centre(vertices):
    """Centre of the vertices' bounding box, ``(cx, cy, cz)``."""
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = np.inf
        hi[k] = -np.inf
    for i in range(vertices.shape[0]):
        for k in range(3):
            x = vertices[i, k]
            if x < lo[k]:
                lo[k] = x
            if x > hi[k]:
                hi[k] = x
    return 0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])


@njit(cache=True, nogil=True, inline="always")
def _six_tet_volume(points, a, b, c, cx, cy, cz, unit):
    """Six times the signed volume of the tetrahedron (centre, a, b, c).

    The corners are ``points[i] * unit`` (``unit`` 1.0 for vertices: ``x * 1.0`` is
    ``x``, so the terms are the same to the bit).
    """
    x0 = points[a, 0] * unit - cx
    y0 = points[a, 1] * unit - cy
    z0 = points[a, 2] * unit - cz
    x1 = points[b, 0] * unit - cx
    y1 = points[b, 1] * unit - cy
    z1 = points[b, 2] * unit - cz
    x2 = points[c, 0] * unit - cx
    y2 = points[c, 1] * unit - cy
    z2 = points[c, 2] * unit - cz
    return (x0 * (y1 * z2 - z1 * y2) - y0 * (x1 * z2 - z1 * x2)
            + z0 * (x1 * y2 - y1 * x2))


@njit(cache=True, nogil=True, inline="always")
def _kahan_add(total, comp, value):
    """Add ``value`` to the compensated sum ``(total, comp)``; the new pair."""
    yk = value - comp
    t = total + yk
    return t, (t - total) - yk


@njit(cache=True, nogil=True, inline="always")
def edge_cross(points, a, b, c):
    """Return ``(p_b − p_a) × (p_c − p_a)`` of the corners ``p_i = points[i]``.

    In the corners' own arithmetic (exact for int64 grid points), as ``(nx, ny, nz)``.
    """
    ux = points[b, 0] - points[a, 0]
    uy = points[b, 1] - points[a, 1]
    uz = points[b, 2] - points[a, 2]
    vx = points[c, 0] - points[a, 0]
    vy = points[c, 1] - points[a, 1]
    vz = points[c, 2] - points[a, 2]
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx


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
    cx, cy, cz = _box_centre(vertices)
    total = 0.0
    comp = 0.0
    block = 0.0
    nf = faces.shape[0]
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        block += _six_tet_volume(vertices, a, b, c, cx, cy, cz, 1.0)
        if (i & 1023) == 1023 or i == nf - 1:
            total, comp = _kahan_add(total, comp, block)
            block = 0.0
    return total / 6.0


@njit(cache=True, nogil=True)
def zero_area_faces(points, faces):
    """Mask of the triangles whose edge vectors' cross product is zero.

    ``(p1 - p0) × (p2 - p0)`` is computed in the corners' own arithmetic: exactly for
    int64 grid points (|coordinate| below 2**31, so no product overflows), in float64
    for float64 corners. The triangles an STL file makes degenerate are found by passing
    the corners rounded to float32 and back (``v.astype(np.float32).astype(np.float64)``).

    Parameters
    ----------
    points : ndarray of shape (V, 3), int64 or float64
        Corners (grid units, or e.g. millimetres).
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    ndarray of shape (F,), bool
        True where the cross product is zero: two corners equal, or the three collinear.
    """
    nf = faces.shape[0]
    out = np.zeros(nf, dtype=np.bool_)
    for i in range(nf):
        nx, ny, nz = edge_cross(points, faces[i, 0], faces[i, 1], faces[i, 2])
        out[i] = nx == 0 and ny == 0 and nz == 0
    return out


@njit(cache=True, nogil=True)
def zero_area_faces_f32(vertices, scale, faces):
    """:func:`zero_area_faces` of the corners ``vertices * scale`` rounded to float32.

    The same mask as ``zero_area_faces((vertices * scale).astype(np.float32)
    .astype(np.float64), faces)`` without the two (V, 3) copies.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float64
    scale : float
        E.g. 1e3, metres to the millimetres an STL holds.
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    ndarray of shape (F,), bool
    """
    nf = faces.shape[0]
    out = np.zeros(nf, dtype=np.bool_)
    p = np.empty((3, 3))
    for i in range(nf):
        for j in range(3):
            for k in range(3):
                p[j, k] = np.float64(np.float32(vertices[faces[i, j], k] * scale))
        nx, ny, nz = edge_cross(p, 0, 1, 2)
        out[i] = nx == 0 and ny == 0 and nz == 0
    return out


@njit(cache=True, nogil=True)
def volume_and_area(vertices, faces):
    """Compute ``signed_volume`` and the total area of the triangles in one pass.

    The volume is summed in the same order as by :func:`signed_volume`, so it is the same
    to the bit; the area is in the vertices' unit squared.
    """
    cx, cy, cz = _box_centre(vertices)
    total = 0.0
    comp = 0.0
    block = 0.0
    area = 0.0
    nf = faces.shape[0]
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        block += _six_tet_volume(vertices, a, b, c, cx, cy, cz, 1.0)
        if (i & 1023) == 1023 or i == nf - 1:
            total, comp = _kahan_add(total, comp, block)
            block = 0.0
        nx, ny, nz = edge_cross(vertices, a, b, c)
        area += 0.5 * math.sqrt(nx * nx + ny * ny + nz * nz)
    return total / 6.0, area


@njit(cache=True, nogil=True)
def volume_and_zero_area_f32(vertices, scale, faces):
    """Compute :func:`signed_volume` and the count of :func:`zero_area_faces_f32` in one pass.

    Each triangle's corners are read once for both; the volume is summed in the same
    order as by :func:`signed_volume`, so it is the same to the bit.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float64
    scale : float
        E.g. 1e3, metres to the millimetres an STL holds (for the float32 test only).
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    volume : float
        In the cube of the vertices' unit.
    n_zero : int
        Triangles of zero area once ``vertices * scale`` is rounded to float32.
    """
    cx, cy, cz = _box_centre(vertices)
    return _volume_and_zero_area_f32(vertices, 1.0, scale, faces, cx, cy, cz)


@njit(cache=True, nogil=True)
def volume_and_zero_area_f32_on_grid(points, grid, scale, faces, vertices):
    """:func:`volume_and_zero_area_f32` of a mesh on a grid, read from other corner indices.

    The triangles ``faces`` index the grid points ``points``; the mesh's own vertices
    ``vertices`` (whose bounding box centres the volume sum) hold the same corners in
    another order (``points[j] * grid`` for the points some face uses). The result is
    that of ``volume_and_zero_area_f32(vertices, scale, faces')``, ``faces'`` the
    triangles in the vertices' indices, to the bit; reading ``points`` in the order of the
    faces' construction keeps the reads near in memory.

    Parameters
    ----------
    points : ndarray of shape (P, 3), int64
        Grid points, grid units.
    grid : float
        Grid spacing, the vertices' unit (a corner is ``np.float64(point) * grid``).
    scale : float
        As :func:`volume_and_zero_area_f32`.
    faces : ndarray of shape (F, 3), int64
        Indices into ``points``.
    vertices : ndarray of shape (V, 3), float64

    Returns
    -------
    volume : float
    n_zero : int
    """
    cx, cy, cz = _box_centre(vertices)
    return _volume_and_zero_area_f32(points, grid, scale, faces, cx, cy, cz)


@njit(cache=True, nogil=True)
def _volume_and_zero_area_f32(points, unit, scale, faces, cx, cy, cz):
    """Run the pass of :func:`volume_and_zero_area_f32` over corners ``points * unit``.

    The volume terms are :func:`_six_tet_volume`'s; the float32 test is
    :func:`zero_area_faces_f32`'s.
    """
    total = 0.0
    comp = 0.0
    block = 0.0
    n_zero = 0
    nf = faces.shape[0]
    p = np.empty((3, 3))
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        block += _six_tet_volume(points, a, b, c, cx, cy, cz, unit)
        if (i & 1023) == 1023 or i == nf - 1:
            total, comp = _kahan_add(total, comp, block)
            block = 0.0
        for j in range(3):
            for k in range(3):
                p[j, k] = np.float64(np.float32(points[faces[i, j], k] * unit * scale))
        nx, ny, nz = edge_cross(p, 0, 1, 2)
        if nx == 0 and ny == 0 and nz == 0:
            n_zero += 1
    return total / 6.0, n_zero
