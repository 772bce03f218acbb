r"""The lens as one watertight solid: the union of the row extrusions (paper §4, Fig. 3).

Every row outline (a simple counter-clockwise polygon in the x-z plane, metres) is
extruded along y over ``[y_min, y_max]``. Neighbouring rows touch at a common y plane, so
their union is one solid whose surface is

* the **walls**: every outline segment swept over its row's y range (a planar quad, two
  triangles; a few more where a neighbour's outline crosses or touches the segment on the
  shared plane, so that no T-junction is left);
* the **caps**: on the plane between a lower row A and an upper row B, the symmetric
  difference of the two outlines -- ``A \ B`` faces +y (the exposed top face of A) and
  ``B \ A`` faces -y (the exposed bottom face of B); on the two end planes the whole
  outline.

The caps are found without a general polygon overlay: both outlines are first *noded*
(every crossing and every vertex of one lying on a segment of the other is inserted into
both, with bit-identical coordinates); the points the two noded rings share then split
them into arcs, and between two consecutive shared points the arc of A and the arc of B
bound one face of the symmetric difference. The faces are triangulated on their own
corners (quads directly, larger faces by ear clipping -- a numba kernel, manifold3d for
the largest or awkward ones -- which adds no Steiner
point), so the triangle count
stays close to the number of distinct planar facets (a cap face with k corners gives k - 2
triangles, a wall quad 2).

The result is checked (watertight, winding consistent, outward normals, volume equal to
Σ row area × row height) before anyone may write it; see :func:`check_solid`.
"""

from __future__ import annotations

import numpy as np
import shapely

from .._kernels import mesh_check as _kc
from .._kernels import noding as _kno
from .._kernels import triangulate as _kt
from ..errors import GeometryError
from ..geometry_types import LensGeometry
from .solid import SolidMesh

__all__ = ["lens_solid", "check_solid", "expected_volume", "validate_geometry"]

#: Distance below which a vertex counts as lying on a segment, metres.
_ON_SEGMENT_TOL = 1e-12
#: Two rows whose y ranges are closer than this share a plane, metres.
_PLANE_TOL = 1e-9
#: Cap faces with up to this many corners are ear-clipped by the numba kernel
#: (quadratic in the corners); larger ones, and any it cannot clip, by manifold3d.
_EAR_CLIP_MAX = 256


def expected_volume(geometry: LensGeometry) -> float:
    """Σ over rows of outline area × row height, m³ (the union's exact volume)."""
    return float(sum(r.area * r.height for r in geometry.rows))


def validate_geometry(geometry: LensGeometry, *, simple: bool = False) -> list:
    """Check the outlines and return the rows sorted by ``y_min``.

    Parameters
    ----------
    geometry : LensGeometry
    simple : bool
        The caller knows every outline to be a simple ring (e.g. from
        :func:`.grid.snap_outline`, which checks it): skip that test (GEOS, the
        costliest one). Every other test is made.

    Raises
    ------
    GeometryError
        If an outline is not a simple counter-clockwise polygon with finite coordinates,
        a row has no positive height, or two rows overlap in y.
    """
    if len(geometry.rows) == 0:
        raise GeometryError("the lens has no rows; build the geometry from a design first")
    rows = sorted(geometry.rows, key=lambda r: r.y_min)
    for r in rows:
        v = np.asarray(r.vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or not np.all(np.isfinite(v)):
            raise GeometryError(f"row {r.row}: outline must be an (N >= 3, 2) finite array")
        if not (np.isfinite(r.y_min) and np.isfinite(r.y_max) and r.y_max > r.y_min):
            raise GeometryError(f"row {r.row}: y range [{r.y_min}, {r.y_max}] is empty")
        if r.area <= 0:
            raise GeometryError(
                f"row {r.row}: outline is clockwise or degenerate (area {r.area:.3g} m²); "
                "outlines must be counter-clockwise in (x, z)"
            )
        if np.any(np.all(v == np.roll(v, -1, axis=0), axis=1)):
            raise GeometryError(f"row {r.row}: outline has repeated consecutive vertices")
        if not simple and not shapely.LinearRing(v).is_simple:
            raise GeometryError(f"row {r.row}: outline intersects itself")
    for lo, hi in zip(rows[:-1], rows[1:], strict=True):
        if hi.y_min < lo.y_max - _PLANE_TOL:
            raise GeometryError(
                f"rows {lo.row} and {hi.row} overlap in y ([{lo.y_min}, {lo.y_max}] and "
                f"[{hi.y_min}, {hi.y_max}])"
            )
    return rows


# --------------------------------------------------------------------------- noding
def _box_pairs(a0, a1, b0, b1, tol):
    """Index pairs (i, j) of segments whose bounding boxes overlap (grown by ``tol``).

    An interval join on x: B's segments sorted by their left end; a segment of A can
    only meet those whose left end lies in ``[ax0 - w, ax1]``, w the widest segment of B.
    Segments much wider than the rest (the flat top) are joined by brute force so that
    they do not widen every window.
    """
    ax0 = np.minimum(a0[:, 0], a1[:, 0]) - tol
    ax1 = np.maximum(a0[:, 0], a1[:, 0]) + tol
    az0 = np.minimum(a0[:, 1], a1[:, 1]) - tol
    az1 = np.maximum(a0[:, 1], a1[:, 1]) + tol
    bx0 = np.minimum(b0[:, 0], b1[:, 0])
    bx1 = np.maximum(b0[:, 0], b1[:, 0])
    bz0 = np.minimum(b0[:, 1], b1[:, 1])
    bz1 = np.maximum(b0[:, 1], b1[:, 1])
    wb = bx1 - bx0
    wa = ax1 - ax0
    lim_b = 20.0 * np.median(wb) + 1e-300
    lim_a = 20.0 * np.median(wa) + 1e-300
    wide_b = wb > lim_b
    wide_a = wa > lim_a
    nb = np.nonzero(~wide_b)[0]
    order = nb[np.argsort(bx0[nb], kind="stable")]
    sx = bx0[order]
    w = float(wb[nb].max()) if len(nb) else 0.0
    na = np.nonzero(~wide_a)[0]
    lo = np.searchsorted(sx, ax0[na] - w, side="left")
    hi = np.searchsorted(sx, ax1[na], side="right")
    cnt = hi - lo
    ia = np.repeat(na, cnt)
    pos = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(lo, cnt)
    ib = order[pos]
    # the wide ones of either ring against everything of the other
    wa_i, wb_i = np.nonzero(wide_a)[0], np.nonzero(wide_b)[0]
    ia_w1 = np.repeat(wa_i, len(b0))
    ib_w1 = np.tile(np.arange(len(b0)), len(wa_i))
    ia_w2 = np.tile(na, len(wb_i))
    ib_w2 = np.repeat(wb_i, len(na))
    ia = np.concatenate([ia, ia_w1, ia_w2])
    ib = np.concatenate([ib, ib_w1, ib_w2])
    keep = (ax0[ia] <= bx1[ib]) & (bx0[ib] <= ax1[ia]) & (az0[ia] <= bz1[ib]) & (bz0[ib] <= az1[ia])
    return ia[keep], ib[keep]


def _node_pair(a, b):
    """Insert the mutual crossings and touching vertices of rings ``a`` and ``b``.

    The numpy reference of :func:`anaglyph_caustics._kernels.noding.node_rings`, which
    :func:`lens_solid` uses; the tests compare the two.

    Parameters
    ----------
    a, b : ndarray of shape (N, 2) and (M, 2)
        Closed rings (last vertex joins the first), metres.

    Returns
    -------
    (ring_a, orig_a), (ring_b, orig_b)
        The noded rings, shapes (N', 2) and (M', 2), and the position of every original
        vertex in its noded ring, shapes (N,) and (M,). A point inserted into both rings
        has bit-identical coordinates in both.
    """
    a1 = np.roll(a, -1, axis=0)
    b1 = np.roll(b, -1, axis=0)
    # candidate pairs: bounding boxes overlapping within the tolerance; the exact tests
    # below pick the pairs that touch or cross
    ia, ib = _box_pairs(a, a1, b, b1, _ON_SEGMENT_TOL)
    extra_a_edge, extra_a_t, extra_a_pt = [], [], []
    extra_b_edge, extra_b_t, extra_b_pt = [], [], []
    if len(ia):
        p, r = a[ia], a1[ia] - a[ia]
        q, s = b[ib], b1[ib] - b[ib]
        lr = np.hypot(r[:, 0], r[:, 1])
        ls = np.hypot(s[:, 0], s[:, 1])

        def _cross(u, v):
            return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

        def _on(pt, start, d, length):
            # parameter along the segment and distance from it
            w = pt - start
            t = (w[:, 0] * d[:, 0] + w[:, 1] * d[:, 1]) / (length * length)
            dist = np.abs(_cross(d, w)) / length
            inside = (
                (dist <= _ON_SEGMENT_TOL)
                & (t * length > _ON_SEGMENT_TOL)
                & ((1 - t) * length > _ON_SEGMENT_TOL)
            )
            return t, inside

        # vertices of one ring lying inside a segment of the other (touch or overlap);
        # the end corners as stored (q + s can differ from b1 in the last bit, and one
        # corner found from two segments must be inserted once)
        for pt_b in (q, b1[ib]):
            t, inside = _on(pt_b, p, r, lr)
            extra_a_edge.append(ia[inside])
            extra_a_t.append(t[inside])
            extra_a_pt.append(pt_b[inside])
        for pt_a in (p, a1[ia]):
            u, inside = _on(pt_a, q, s, ls)
            extra_b_edge.append(ib[inside])
            extra_b_t.append(u[inside])
            extra_b_pt.append(pt_a[inside])
        # proper crossings (interior of both segments)
        den = _cross(r, s)
        ok = np.abs(den) > 1e-30
        qp = q - p
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(ok, _cross(qp, s) / den, -1.0)
            u = np.where(ok, _cross(qp, r) / den, -1.0)
        proper = (
            ok
            & (t * lr > _ON_SEGMENT_TOL)
            & ((1 - t) * lr > _ON_SEGMENT_TOL)
            & (u * ls > _ON_SEGMENT_TOL)
            & ((1 - u) * ls > _ON_SEGMENT_TOL)
        )
        # exclude crossings where an endpoint already touches (handled above)
        x = p[proper] + t[proper, None] * r[proper]
        extra_a_edge.append(ia[proper])
        extra_a_t.append(t[proper])
        extra_a_pt.append(x)
        extra_b_edge.append(ib[proper])
        extra_b_t.append(u[proper])
        extra_b_pt.append(x)
    return _insert(a, extra_a_edge, extra_a_t, extra_a_pt), _insert(
        b, extra_b_edge, extra_b_t, extra_b_pt
    )


def _snap(b, a, row):
    """Move vertices of ring ``b`` within ``_ON_SEGMENT_TOL`` of a vertex of ``a`` onto it.

    Neighbouring outlines computed separately can hold the "same" corner a few ulps
    apart; without this, the two corners would stay distinct and leave a gap in the
    solid. The move is at most ``_ON_SEGMENT_TOL`` (1 pm).
    """
    tol = _ON_SEGMENT_TOL
    order = np.argsort(a[:, 0], kind="stable")
    ax = a[order, 0]
    lo = np.searchsorted(ax, b[:, 0] - tol, side="left")
    hi = np.searchsorted(ax, b[:, 0] + tol, side="right")
    cnt = hi - lo
    if not np.any(cnt):
        return b
    # candidate pairs (corner of b, corner of a) with x within tol, then the distance
    jb = np.repeat(np.arange(len(b)), cnt)
    ja = order[np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(lo, cnt)]
    d = np.hypot(*(b[jb] - a[ja]).T)
    near = (d <= tol) & (d > 0)
    if not np.any(near):
        return b
    b = b.copy()
    b[jb[near]] = a[ja[near]]
    if np.any(np.all(b == np.roll(b, -1, axis=0), axis=1)):
        raise GeometryError(
            f"row {row.row}: two corners closer than {_ON_SEGMENT_TOL:g} m to one corner of "
            "the neighbouring row; the outline has a feature too small to fabricate"
        )
    return b


def _insert(ring, edges, ts, pts):
    n = len(ring)
    if not edges or sum(len(e) for e in edges) == 0:
        return ring, np.arange(n)
    e = np.concatenate(edges)
    t = np.concatenate(ts)
    pt = np.concatenate(pts)
    # original vertices get key (i, 0), inserted points (i, t) with 0 < t < 1
    key_e = np.concatenate([np.arange(n), e])
    key_t = np.concatenate([np.zeros(n), t])
    allpt = np.concatenate([ring, pt])
    order = np.lexsort((key_t, key_e))
    allpt = allpt[order]
    # drop duplicates (the same point found from two segment pairs)
    keep = np.ones(len(allpt), dtype=bool)
    keep[1:] = np.any(allpt[1:] != allpt[:-1], axis=1)
    is_orig = order < n
    keep |= is_orig
    allpt = allpt[keep]
    is_orig = is_orig[keep]
    orig_pos = np.nonzero(is_orig)[0]
    return allpt, orig_pos


# --------------------------------------------------------------------------- caps
class _Faces:
    """Polygons stored back to back: ``pts[start[k]:start[k] + length[k]]`` is face k.

    ``gid`` holds the mesh vertex index of every corner (same layout as ``pts``).
    """

    def __init__(self, pts, start, length, up, gid):
        self.pts, self.start, self.length, self.up, self.gid = pts, start, length, up, gid

    @classmethod
    def empty(cls):
        z = np.zeros(0, dtype=np.int64)
        return cls(np.zeros((0, 2)), z, z, np.zeros(0, dtype=bool), z)

    @classmethod
    def single(cls, ring, up, gid):
        return cls(ring, np.array([0]), np.array([len(ring)]), np.array([up]), gid)


def _cap_faces(ra, rb, ga, gb):
    r"""Faces of the symmetric difference of two noded rings.

    Parameters
    ----------
    ra, rb : ndarray of shape (N, 2) and (M, 2)
        The noded rings of the lower (A) and upper (B) row on their common plane.
    ga, gb : ndarray of shape (N,) and (M,), int
        Mesh vertex index of every ring point.

    Returns
    -------
    _Faces or None
        The faces as counter-clockwise rings in (x, z), each marked as part of A \ B
        (``up`` True: the exposed top of the lower row) or B \ A (False). ``None`` if
        the shared points of the rings are not in the same cyclic order: then the two
        outlines touch along an edge where the union is
        not a manifold (material in diagonally opposite quadrants).
    """
    # shared points are the mesh vertices both rings use (bit-identical coordinates;
    # a simple ring uses every vertex once)
    base = min(int(ga.min()), int(gb.min()))
    pos_b = np.full(max(int(ga.max()), int(gb.max())) - base + 1, -1, dtype=np.int64)
    pos_b[gb - base] = np.arange(len(gb))
    pb_of_a = pos_b[ga - base]
    pa = np.nonzero(pb_of_a >= 0)[0]
    pb = pb_of_a[pa]
    if len(pa) < 2:
        raise GeometryError(
            "two neighbouring rows share fewer than two outline corners: every row must "
            "span the same x extent with its flat top at the same z_top"
        )
    # (pa is in the cyclic order of A; pb holds their positions in B)
    # B's positions must increase cyclically
    k0 = int(np.argmin(pb))
    pb_rot = np.roll(pb, -k0)
    if np.any(np.diff(pb_rot) <= 0):
        return None
    pa_rot = np.roll(pa, -k0)
    na, nb = len(ra), len(rb)
    da = (np.roll(pa_rot, -1) - pa_rot) % na
    db = (np.roll(pb_rot, -1) - pb_rot) % nb
    keep = ~((da == 1) & (db == 1))  # a shared segment bounds no face
    pa0, pb0, da, db = pa_rot[keep], pb_rot[keep], da[keep], db[keep]
    if len(da) == 0:
        return _Faces.empty()
    # face k: A's arc pa0[k] .. pa0[k] + da[k], then B's arc back from pb0[k] + db[k] - 1
    # to pb0[k] + 1; oriented counter-clockwise, zero-area faces dropped (kernel)
    pts, gid, start, length, up = _kt.cap_faces(
        ra, rb, ga.astype(np.int64, copy=False), gb.astype(np.int64, copy=False),
        pa0.astype(np.int64), pb0.astype(np.int64), da.astype(np.int64), db.astype(np.int64))
    return _Faces(pts, start, length, up, gid)


def _turn(a, b, c):
    """Twice the signed area of triangles (a, b, c), arrays (T, 2), relative to a."""
    u, v = b - a, c - a
    return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]


def _ear_clip_batch(pts, start, size, big):
    """Ear-clip the faces ``big`` with manifold3d, all in one call when that is clean.

    One call for all faces of a plane is much cheaper than one per face; it is accepted
    when every triangle's corners come from one face and every face got k - 2 triangles
    (faces that touch at a corner could otherwise be bridged). Otherwise each face is
    triangulated alone.
    """
    import manifold3d

    rings = [pts[start[k] : start[k] + size[k]] for k in big]
    face_of = np.repeat(np.arange(len(big)), size[big])
    idx = np.asarray(manifold3d.triangulate(rings), dtype=np.int64).reshape(-1, 3)
    f = face_of[idx]
    if (
        len(idx) == int(np.sum(size[big] - 2))
        and np.all(f[:, 0] == f[:, 1])
        and np.all(f[:, 0] == f[:, 2])
        and np.array_equal(np.bincount(f[:, 0], minlength=len(big)), size[big] - 2)
    ):
        # position in allpts -> position in pts
        first = np.concatenate([[0], np.cumsum(size[big])[:-1]])
        return idx - first[f] + start[big][f], big[f[:, 0]]
    tris, owners = [], []
    for j, k in enumerate(big):
        ring = rings[j]
        one = np.asarray(manifold3d.triangulate([ring]), dtype=np.int64).reshape(-1, 3)
        if len(one) != size[k] - 2:  # (a corner left out would fail check_solid)
            raise GeometryError("a cap face could not be triangulated on its own corners")
        tris.append(one + start[k])
        owners.append(np.full(len(one), k, dtype=np.int64))
    return np.concatenate(tris), np.concatenate(owners)


def _triangulate_faces(faces):
    """Triangulate counter-clockwise rings without Steiner points.

    Faces are ear-clipped (:func:`anaglyph_caustics._kernels.triangulate.ear_clip_faces`: only
    strictly convex ears with no corner inside or on them, so every triangle is
    counter-clockwise and inside its face); faces it cannot clip or with more than
    ``_EAR_CLIP_MAX`` corners go to manifold3d's ear-clipping triangulator. Both use
    every corner and add none.

    Parameters
    ----------
    faces : _Faces

    Returns
    -------
    ndarray of shape (T, 3), int64
        Counter-clockwise (in x, z) triangles as mesh vertex indices (``faces.gid``).
    ndarray of shape (T,), int
        Index of the face each triangle belongs to.
    """
    pts, start, size = faces.pts, faces.start, faces.length
    if len(size) == 0:
        return np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    # numba ear clipping (clean ears only) of every face up to _EAR_CLIP_MAX corners;
    # what it leaves goes to manifold3d
    every = np.arange(len(size), dtype=np.int64)
    li, own, ok = _kt.ear_clip_faces(pts, start.astype(np.int64), size.astype(np.int64),
                                     every, _EAR_CLIP_MAX)
    rest = every[~ok]
    if len(rest):
        t, o = _ear_clip_batch(pts, start, size, rest)
        tri = pts[t]
        flip = _turn(tri[:, 0], tri[:, 1], tri[:, 2]) < 0
        t[flip] = t[flip][:, ::-1]
        li = np.concatenate([li, t])
        own = np.concatenate([own, o])
    return faces.gid[li], own


# --------------------------------------------------------------------------- solid
def _plane_vertices(y, rings, offset):
    """Find the distinct points of the rings on one y plane, and every ring point's index.

    Points with equal (x, z) (bit-identical after noding and snapping) become one mesh
    vertex; the vertices are sorted by x, then z.

    Returns
    -------
    xyz : ndarray of shape (U, 3)
        The plane's vertices, metres.
    ids : list of ndarray of shape (len(ring),), int64
        Mesh vertex index (``offset`` + position in ``xyz``) of every point of each ring.
    """
    u, inv = _kno.unique_points(np.ascontiguousarray(np.concatenate(rings)), offset)
    xyz = np.column_stack([u[:, 0], np.full(len(u), y), u[:, 1]])
    ids = np.split(inv, np.cumsum([len(r) for r in rings])[:-1])
    return xyz, ids


def lens_solid(geometry: LensGeometry, *, check: bool = True, simple: bool = False):
    """Build the union of all row extrusions as one triangle mesh, metres.

    Parameters
    ----------
    geometry : LensGeometry
        Row outlines ``(x, z)`` (counter-clockwise) and their y ranges, metres.
    check : bool
        Run :func:`check_solid` on the result (default True).
    simple : bool
        The outlines are known to be simple rings (:func:`validate_geometry`).

    Returns
    -------
    SolidMesh
        Vertices (V, 3) in metres ``(x, y, z)``, faces (F, 3) with outward normals
        (:meth:`.solid.SolidMesh.to_trimesh` gives it as a ``trimesh.Trimesh``).

    Raises
    ------
    GeometryError
        If the outlines are invalid or the solid fails the checks.
    """
    rows = validate_geometry(geometry, simple=simple)
    verts = [np.asarray(r.vertices, dtype=np.float64) for r in rows]
    n = len(rows)
    # neighbours: touching[k] is True when rows k and k+1 share a plane
    touching = [abs(rows[k + 1].y_min - rows[k].y_max) <= _PLANE_TOL for k in range(n - 1)]
    # noded rings of every row at its bottom (y_min) and top (y_max) plane
    ring_lo = [None] * n
    ring_hi = [None] * n
    pools = {}  # (row, side) -> mesh vertex index of every point of its noded ring
    all_xyz = []
    offset = 0
    tri_list = []

    def _plane(y, members, rings):
        nonlocal offset
        xyz, ids = _plane_vertices(y, rings, offset)
        for key, i in zip(members, ids, strict=True):
            pools[key] = i
        all_xyz.append(xyz)
        offset += len(xyz)
        return ids

    def _caps(faces):
        # caps: faces[i] is CCW in (x, z); CCW means normal -y, so faces that look +y
        # (True: exposed top of the lower row) are reversed
        idx, own = _triangulate_faces(faces)
        if len(idx):
            up = faces.up[own]
            idx[up] = idx[up][:, ::-1]
            tri_list.append(idx)

    for k in range(n):
        if k == 0 or not touching[k - 1]:
            ring_lo[k] = (verts[k], np.arange(len(verts[k])))
            (g,) = _plane(rows[k].y_min, [(k, "lo")], [verts[k]])
            _caps(_Faces.single(verts[k], False, g))
        if k == n - 1 or not touching[k]:
            ring_hi[k] = (verts[k], np.arange(len(verts[k])))
            (g,) = _plane(rows[k].y_max, [(k, "hi")], [verts[k]])
            _caps(_Faces.single(verts[k], True, g))
        else:
            ra, oa, rb, ob = _kno.node_rings(
                verts[k], _snap(verts[k + 1], verts[k], rows[k + 1]), _ON_SEGMENT_TOL)
            ring_hi[k] = (ra, oa)
            ring_lo[k + 1] = (rb, ob)
            ga, gb = _plane(rows[k].y_max, [(k, "hi"), (k + 1, "lo")], [ra, rb])
            faces = _cap_faces(ra, rb, ga, gb)
            if faces is None:
                raise GeometryError(
                    f"rows {rows[k].row} and {rows[k + 1].row} meet along an edge only (their "
                    "outlines cross in opposite orders, e.g. opposite vertical steps at the "
                    "same x): the union is not a manifold solid; shift one of the steps"
                )
            _caps(faces)

    # walls: original segment i of row k, swept from its lo ring to its hi ring
    for k in range(n):
        rl, ol = ring_lo[k]
        rh, oh = ring_hi[k]
        il = pools[(k, "lo")]
        ih = pools[(k, "hi")]
        sl = np.diff(np.append(ol, len(rl)))  # pieces of each original segment, bottom
        sh = np.diff(np.append(oh, len(rh)))
        # every wall quad as a zipped strip: 2 triangles (b0, t0, b1), (b1, t0, t1) for a
        # plain quad, more where the neighbours' noding put extra points on its edges;
        # outward, since the CCW outline has the interior left of (v_i -> v_i+1)
        tri_list.append(_kt.zip_walls(verts[k], np.arange(len(verts[k]), dtype=np.int64),
                                      rl, ol, sl, il, rh, oh, sh, ih))

    # the per-row arrays freed, their pages given back, then one array at a time
    from ._memory import release_freed_memory

    release_freed_memory()
    vertices = np.concatenate(all_xyz)
    all_xyz.clear()
    faces = np.concatenate(tri_list).astype(np.int64, copy=False)
    tri_list.clear()
    mesh = SolidMesh(vertices, faces)
    if check:
        check_solid(mesh, expected_volume(geometry))
    return mesh


def check_solid(mesh, volume=None, *, rtol=1e-9):
    """Refuse a broken solid.

    Parameters
    ----------
    mesh : SolidMesh or trimesh.Trimesh
        Anything with ``vertices`` (V, 3) and ``faces`` (F, 3).
    volume : float or None
        Expected volume (same unit as the mesh, cubed); checked to ``rtol``.
    rtol : float
        Relative tolerance of the volume check.

    Raises
    ------
    GeometryError
        If the mesh has degenerate faces, is not watertight (every edge shared by exactly
        two faces in opposite directions), has a negative volume (inward normals) or the
        wrong volume.
    """
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    if len(f) == 0:
        raise GeometryError("the solid has no faces")
    # every directed edge once, and its reverse once: each undirected edge is shared by
    # exactly two faces in opposite directions (kernel: outgoing-edge lists per vertex)
    code = _kc.edge_check(f, len(v))
    if code == _kc.CHECK_DEGENERATE:
        raise GeometryError("the solid has degenerate triangles")
    if code != _kc.CHECK_OK:
        raise GeometryError(
            "the solid is not watertight or its winding is inconsistent (an edge is not "
            "shared by exactly two faces in opposite directions)"
        )
    # signed volume Σ p0 · (p1 × p2) / 6, about the bounding-box centre for accuracy
    vol = float(_kc.signed_volume(v, f))
    if not vol > 0:
        raise GeometryError(f"the solid has non-positive volume {vol:.3g} (inward normals)")
    if volume is not None and abs(vol - volume) > rtol * abs(volume):
        raise GeometryError(
            f"the solid's volume {vol:.12g} differs from Σ row area × height {volume:.12g}"
        )
    return vol
