"""Numba triangulation of the lens solid: polygons, walls and caps.

Ear clipping of simple polygons (:func:`ear_clip_faces`), the wall quads of a row whose
edges carry extra points (:func:`zip_walls`) and the caps between two noded rings
(:func:`cap_faces`); the validated interface is
:func:`anaglyph_caustics.exchange.mesh.lens_solid`.
``nogil``, so that writers can run them in parallel threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "ear_clip_faces",
    "zip_walls",
    "cap_faces",
]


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
