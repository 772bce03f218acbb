"""Numba kernels of the lens solid and its files: noding, caps, walls, checks, text.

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
    "ear_clip_faces",
    "zip_walls",
    "cap_faces",
    "unique_points",
    "node_rings",
    "collinear_faces",
    "float32_zero_area",
    "surface_area",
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
    """Write integer ``v`` at ``out[pos:]`` as a fixed-point decimal; return the end.

    ``decimals`` digits after the point; ``tmp`` is scratch of at least 40 bytes.
    """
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
    """Build the 50-byte records of a binary STL: normal, 3 corners (float32), attribute 0.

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


@njit(cache=True)
def _orient(ax, az, bx, bz, cx, cz):
    """Twice the signed area of (a, b, c), relative to a (> 0: counter-clockwise)."""
    return (bx - ax) * (cz - az) - (bz - az) * (cx - ax)


@njit(cache=True, nogil=True)
def ear_clip_faces(pts, start, size, faces, max_size):
    """Triangulate simple counter-clockwise polygons by ear clipping, no Steiner point.

    A corner is clipped only when it is strictly convex and no other corner of the
    remaining polygon lies inside or on the triangle it cuts off (a corner at the same
    place as one of the ear's corners counts as blocking, unless it is that corner);
    every triangle is therefore counter-clockwise, inside the polygon, and a polygon of
    k corners gives k - 2 triangles. A polygon without such an ear (collinear runs,
    corners touching), or one with more than ``max_size`` corners, is marked failed and
    left to the caller.

    Parameters
    ----------
    pts : ndarray of shape (P, 2), float64
        All polygons' corners back to back.
    start, size : ndarray of shape (K,), int64
        Polygon ``j`` is ``pts[start[j]:start[j] + size[j]]``.
    faces : ndarray of shape (M,), int64
        The polygons to triangulate.
    max_size : int

    Returns
    -------
    tri : ndarray of shape (T, 3), int64
        Indices into ``pts``; the triangles of ``faces[m]`` are consecutive.
    owner : ndarray of shape (T,), int64
        Position ``m`` (into ``faces``) of every triangle's polygon.
    ok : ndarray of shape (M,), bool
        False for the polygons left untriangulated.
    """
    m = faces.shape[0]
    total = 0
    for j in range(m):
        total += size[faces[j]] - 2
    tri = np.empty((total, 3), dtype=np.int64)
    owner = np.empty(total, dtype=np.int64)
    ok = np.zeros(m, dtype=np.bool_)
    nxt = np.empty(max_size, dtype=np.int64)
    prv = np.empty(max_size, dtype=np.int64)
    t = 0
    for j in range(m):
        f = faces[j]
        k = size[f]
        s0 = start[f]
        if k < 3 or k > max_size:
            continue
        for i in range(k):
            nxt[i] = (i + 1) % k
            prv[i] = (i - 1 + k) % k
        t0 = t
        left = k
        cur = 0
        stall = 0
        while left > 3 and stall < left:
            a, b, c = prv[cur], cur, nxt[cur]
            ax, az = pts[s0 + a, 0], pts[s0 + a, 1]
            bx, bz = pts[s0 + b, 0], pts[s0 + b, 1]
            cx, cz = pts[s0 + c, 0], pts[s0 + c, 1]
            ear = _orient(ax, az, bx, bz, cx, cz) > 0
            if ear:
                q = nxt[c]
                while q != a:
                    px, pz = pts[s0 + q, 0], pts[s0 + q, 1]
                    if (_orient(ax, az, bx, bz, px, pz) >= 0
                            and _orient(bx, bz, cx, cz, px, pz) >= 0
                            and _orient(cx, cz, ax, az, px, pz) >= 0):
                        ear = False
                        break
                    q = nxt[q]
            if ear:
                tri[t, 0] = s0 + a
                tri[t, 1] = s0 + b
                tri[t, 2] = s0 + c
                owner[t] = j
                t += 1
                nxt[a] = c
                prv[c] = a
                left -= 1
                cur = a
                stall = 0
            else:
                cur = c
                stall += 1
        if left == 3:
            a, b, c = prv[cur], cur, nxt[cur]
            if _orient(pts[s0 + a, 0], pts[s0 + a, 1], pts[s0 + b, 0], pts[s0 + b, 1],
                       pts[s0 + c, 0], pts[s0 + c, 1]) > 0:
                tri[t, 0] = s0 + a
                tri[t, 1] = s0 + b
                tri[t, 2] = s0 + c
                owner[t] = j
                t += 1
                ok[j] = True
                continue
        t = t0  # failed: drop its triangles
    return tri[:t], owner[:t], ok


@njit(cache=True, nogil=True)
def zip_walls(outline, segs, ring_lo, orig_lo, pieces_lo, gidx_lo,
              ring_hi, orig_hi, pieces_hi, gidx_hi):
    """Triangulate wall quads that carry extra points on their bottom and/or top edge.

    The wall of outline segment ``i`` is a planar strip between the same segment on the
    bottom plane (``p`` points of the noded bottom ring, ends included) and on the top
    plane (``q`` points). Walking both point rows along the segment and advancing the one
    whose next point comes first (the bottom on ties) gives ``p + q - 2`` triangles with
    no Steiner point; every triangle has the current bottom point, the current top point
    and the next point of the advanced row, so the strip is covered once.

    Parameters
    ----------
    outline : ndarray of shape (N, 2)
        The row's original outline, metres.
    segs : ndarray of shape (S,), int64
        Segments to triangulate.
    ring_lo, ring_hi : ndarray of shape (B, 2) and (U, 2)
        Noded rings on the bottom and top plane.
    orig_lo, orig_hi : ndarray of shape (N,), int64
        Position of every original corner in its noded ring.
    pieces_lo, pieces_hi : ndarray of shape (N,), int64
        Number of noded pieces of every original segment.
    gidx_lo, gidx_hi : ndarray of shape (B,) and (U,), int64
        Mesh vertex index of every noded ring point.

    Returns
    -------
    ndarray of shape (T, 3), int64
        Triangles ``(bottom, top, next)`` in mesh vertex indices.
    """
    m = outline.shape[0]
    nb = ring_lo.shape[0]
    nt = ring_hi.shape[0]
    total = 0
    for s in range(segs.shape[0]):
        total += pieces_lo[segs[s]] + pieces_hi[segs[s]]
    out = np.empty((total, 3), dtype=np.int64)
    w = 0
    for s in range(segs.shape[0]):
        i = segs[s]
        x0, z0 = outline[i, 0], outline[i, 1]
        dx = outline[(i + 1) % m, 0] - x0
        dz = outline[(i + 1) % m, 1] - z0
        p = pieces_lo[i] + 1
        q = pieces_hi[i] + 1
        b0 = orig_lo[i]
        u0 = orig_hi[i]
        ib = 0
        jt = 0
        while ib < p - 1 or jt < q - 1:
            if jt == q - 1:
                bottom = True
            elif ib == p - 1:
                bottom = False
            else:
                pb = (b0 + ib + 1) % nb
                pt = (u0 + jt + 1) % nt
                tb = (ring_lo[pb, 0] - x0) * dx + (ring_lo[pb, 1] - z0) * dz
                tt = (ring_hi[pt, 0] - x0) * dx + (ring_hi[pt, 1] - z0) * dz
                bottom = tb <= tt
            out[w, 0] = gidx_lo[(b0 + ib) % nb]
            out[w, 1] = gidx_hi[(u0 + jt) % nt]
            if bottom:
                ib += 1
                out[w, 2] = gidx_lo[(b0 + ib) % nb]
            else:
                jt += 1
                out[w, 2] = gidx_hi[(u0 + jt) % nt]
            w += 1
    return out


@njit(cache=True, nogil=True)
def cap_faces(ra, rb, ga, gb, pa0, pb0, da, db):
    r"""Faces of the symmetric difference of two noded rings, from their shared points.

    Face ``k`` runs along A's arc from shared point ``pa0[k]`` for ``da[k]`` steps, then
    back along B's arc from ``pb0[k] + db[k] - 1`` to ``pb0[k] + 1`` (``da[k] + db[k]``
    corners). Its signed area (shoelace formula about its first corner) tells which
    side it is on: positive = counter-clockwise = A \ B ("up"); a clockwise face (B \ A)
    is reversed so that every face comes out counter-clockwise; zero-area faces are
    dropped.

    Parameters
    ----------
    ra, rb : ndarray of shape (NA, 2) and (NB, 2), float64
    ga, gb : ndarray of shape (NA,) and (NB,), int64
        Mesh vertex index of every ring point.
    pa0, pb0, da, db : ndarray of shape (K,), int64

    Returns
    -------
    pts : ndarray of shape (P, 2)
    gid : ndarray of shape (P,), int64
    start, length : ndarray of shape (F,), int64
    up : ndarray of shape (F,), bool
    """
    na = ra.shape[0]
    nb = rb.shape[0]
    nk = da.shape[0]
    total = 0
    for k in range(nk):
        total += da[k] + db[k]
    pts = np.empty((total, 2))
    gid = np.empty(total, dtype=np.int64)
    start = np.empty(nk, dtype=np.int64)
    length = np.empty(nk, dtype=np.int64)
    up = np.empty(nk, dtype=np.bool_)
    tmp = np.empty((total, 2))
    tg = np.empty(total, dtype=np.int64)
    pos = 0
    nf = 0
    for k in range(nk):
        n = da[k] + db[k]
        for j in range(n):
            if j <= da[k]:
                i = (pa0[k] + j) % na
                tmp[j, 0] = ra[i, 0]
                tmp[j, 1] = ra[i, 1]
                tg[j] = ga[i]
            else:
                i = (pb0[k] + da[k] + db[k] - j) % nb
                tmp[j, 0] = rb[i, 0]
                tmp[j, 1] = rb[i, 1]
                tg[j] = gb[i]
        x0 = tmp[0, 0]
        z0 = tmp[0, 1]
        cr = 0.0
        for j in range(n):
            j1 = j + 1 if j + 1 < n else 0
            cr += (tmp[j, 0] - x0) * (tmp[j1, 1] - z0) - (tmp[j1, 0] - x0) * (tmp[j, 1] - z0)
        if cr == 0.0:
            continue
        start[nf] = pos
        length[nf] = n
        up[nf] = cr > 0
        for j in range(n):
            src = j if cr > 0 else n - 1 - j
            pts[pos + j, 0] = tmp[src, 0]
            pts[pos + j, 1] = tmp[src, 1]
            gid[pos + j] = tg[src]
        pos += n
        nf += 1
    return pts[:pos], gid[:pos], start[:nf], length[:nf], up[:nf]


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


@njit(cache=True, nogil=True)
def collinear_faces(points, faces):
    """Mask of the triangles whose three integer corners are collinear (exact).

    Parameters
    ----------
    points : ndarray of shape (V, 3), int64
        Corners in grid units (|coordinate| below 2**31, so the cross product is exact).
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    ndarray of shape (F,), bool
    """
    nf = faces.shape[0]
    out = np.zeros(nf, dtype=np.bool_)
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        ux = points[b, 0] - points[a, 0]
        uy = points[b, 1] - points[a, 1]
        uz = points[b, 2] - points[a, 2]
        vx = points[c, 0] - points[a, 0]
        vy = points[c, 1] - points[a, 1]
        vz = points[c, 2] - points[a, 2]
        out[i] = (uy * vz - uz * vy == 0) and (uz * vx - ux * vz == 0) and (
            ux * vy - uy * vx == 0)
    return out


@njit(cache=True, nogil=True)
def float32_zero_area(vertices, faces):
    """Mask of the triangles of zero area once their corners are rounded to float32.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float64
        Corners (e.g. millimetres, as an STL stores them).
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    ndarray of shape (F,), bool
        True where the cross product of the float32 edge vectors, computed in float64
        from the float32 values, is zero.
    """
    nf = faces.shape[0]
    out = np.zeros(nf, dtype=np.bool_)
    for i in range(nf):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        ax = np.float64(np.float32(vertices[a, 0]))
        ay = np.float64(np.float32(vertices[a, 1]))
        az = np.float64(np.float32(vertices[a, 2]))
        ux = np.float64(np.float32(vertices[b, 0])) - ax
        uy = np.float64(np.float32(vertices[b, 1])) - ay
        uz = np.float64(np.float32(vertices[b, 2])) - az
        vx = np.float64(np.float32(vertices[c, 0])) - ax
        vy = np.float64(np.float32(vertices[c, 1])) - ay
        vz = np.float64(np.float32(vertices[c, 2])) - az
        out[i] = (uy * vz - uz * vy == 0) and (uz * vx - ux * vz == 0) and (
            ux * vy - uy * vx == 0)
    return out


@njit(cache=True, nogil=True)
def surface_area(vertices, faces):
    """Total area of the triangles, in the vertices' unit squared.

    Parameters
    ----------
    vertices : ndarray of shape (V, 3), float64
    faces : ndarray of shape (F, 3), int64

    Returns
    -------
    float
    """
    total = 0.0
    for i in range(faces.shape[0]):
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
        total += 0.5 * math.sqrt(nx * nx + ny * ny + nz * nz)
    return total
