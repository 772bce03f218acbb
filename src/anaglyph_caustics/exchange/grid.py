"""Fabrication coordinates on the process's grid, and a solid free of degenerate facets.

A tool does not resolve detail finer than its process's segment tolerance
(:attr:`~anaglyph_caustics.process.FabricationProcess.segment_tolerance`, at most 1 µm),
so every coordinate the fabrication files hold is a whole multiple of it. That has two
purposes:

* the files hold no detail the tool cannot make, so they shrink with the tolerance:
  a coarser grid merges more near-coincident corners;
* mesh files stay valid when their readers round the coordinates. Binary STL keeps
  float32, whose spacing is 15 nm at 200 mm from the origin: two corners a few
  nanometres apart (neighbouring rows whose zigzag teeth differ by rounding errors
  cross each other in nanometre slivers) collapse into one, and the facet between them
  has zero area. On a grid of 1 µm all distinct corners stay distinct in float32 up to
  16 m from the origin, and a triangle of three grid points that are not collinear has
  an area of at least half a grid cell.

:func:`snap_outline` puts a row outline on the grid (shapely's precision reduction,
which keeps the polygon valid where a notch narrower than the grid closes);
:func:`snap_geometry` puts all rows on it so that neighbouring rows stay a manifold
union (near corners merged, opposite steps kept a cell apart); the solid is built from
them in grid units (exact noding, see ``exchange.fabrication``); :func:`snap_solid` puts
a closed triangle mesh on the grid and repairs what that does to it, keeping it closed
and consistently oriented:

1. corners that fall on one grid point are welded; triangles left with a repeated corner
   (an edge collapsed) are dropped, and pairs of triangles that became each other's
   reverse (a fin of zero volume) too;
2. a triangle whose three corners became collinear (zero area) is removed by splitting
   its neighbour across the long edge at the middle corner: triangles (a, b, c) with c
   on the segment ab and (b, a, d) become (b, c, d) and (c, a, d), which pairs every
   edge again and keeps the volume exactly.

The result is checked again (every edge shared by two triangles in opposite
directions, no zero-area triangle in float32 millimetres, the volume close to the one
before); a mesh that cannot be repaired raises :class:`~anaglyph_caustics.errors.GeometryError`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import GeometryError

__all__ = ["grid_decimals", "snap_outline", "snap_solid", "float32_degenerate"]


def grid_decimals(grid_mm: float) -> int:
    """Decimals that write every multiple of ``grid_mm`` exactly (at most 9).

    Parameters
    ----------
    grid_mm : float
        Grid spacing, millimetres (e.g. 0.001 for 1 µm).

    Returns
    -------
    int
        The smallest ``d`` for which ``grid_mm * 10**d`` is a whole number (3 for 1 µm,
        4 for 0.5 µm), capped at 9.
    """
    for d in range(10):
        s = grid_mm * 10.0**d
        if abs(s - round(s)) <= 1e-6 * max(1.0, s):
            return d
    return 9


def snap_outline(vertices, grid: float):
    """Put a row outline's corners on the grid, keeping a simple counter-clockwise ring.

    Parameters
    ----------
    vertices : ndarray of shape (N, 2)
        ``(x, z)`` of a simple counter-clockwise polygon (not closed), any unit.
    grid : float
        Grid spacing, same unit.

    Returns
    -------
    ndarray of shape (M, 2), float64
        The corners, each a whole multiple of ``grid``, counter-clockwise, with no two
        consecutive ones equal and no corner on the straight line through its
        neighbours. Where a notch or slit narrower than the grid closes, the polygon is
        kept valid (GEOS's precision reduction); if that splits it, the largest piece is
        kept.

    Raises
    ------
    GeometryError
        If nothing of the polygon is left on the grid.
    """
    import shapely

    v = np.asarray(vertices, dtype=np.float64)
    # plain rounding first: it keeps most outlines simple, and is much cheaper than GEOS
    fast = _drop_collinear(np.rint(v / grid) * grid, grid)
    if len(fast) >= 3:
        ring = shapely.LinearRing(fast)
        if ring.is_simple and shapely.Polygon(fast).area > 0:
            return fast if ring.is_ccw else fast[::-1]
    poly = shapely.Polygon(v)
    snapped = shapely.set_precision(poly, grid)
    parts = [g for g in shapely.get_parts(snapped) if g.geom_type == "Polygon" and g.area > 0]
    if not parts:
        raise GeometryError(
            f"an outline vanishes on a grid of {grid:g}: it is thinner than the process's "
            "segment tolerance"
        )
    best = max(parts, key=lambda g: g.area)
    ring = shapely.get_coordinates(best.exterior)[:-1]
    ring = np.rint(ring / grid) * grid  # exact multiples (GEOS keeps them up to rounding)
    if shapely.LinearRing(ring).is_ccw is False:
        ring = ring[::-1]
    return _drop_collinear(ring, grid)


def _drop_collinear(ring, grid):
    """Remove repeated corners and corners on the line through their neighbours."""
    g = np.rint(ring / grid).astype(np.int64)
    while len(g) >= 3:
        prev, nxt = np.roll(g, 1, axis=0), np.roll(g, -1, axis=0)
        u, v = g - prev, nxt - g
        cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        dup = np.all(u == 0, axis=1)
        # collinear and going on in the same direction (a spike back would be a cross of
        # zero too, but with a negative dot product; precision reduction leaves none)
        straight = (cross == 0) & ((u * v).sum(axis=1) > 0)
        drop = dup | straight
        if not drop.any():
            break
        # never drop two neighbours at once (each test used the other)
        idx = np.nonzero(drop)[0]
        keep_drop = np.ones(len(idx), dtype=bool)
        keep_drop[1:] = np.diff(idx) > 1
        if len(idx) > 1 and idx[0] == 0 and idx[-1] == len(g) - 1:
            keep_drop[-1] = False
        mask = np.ones(len(g), dtype=bool)
        mask[idx[keep_drop]] = False
        g = g[mask]
    return g.astype(np.float64) * grid


def float32_degenerate(vertices_mm, faces) -> np.ndarray:
    """Mask of the triangles that have zero area once the corners are float32.

    Parameters
    ----------
    vertices_mm : ndarray of shape (V, 3)
        Corners, millimetres (what an STL holds).
    faces : ndarray of shape (F, 3), int

    Returns
    -------
    ndarray of shape (F,), bool
        True where two corners are equal in float32 or the three are collinear there
        (cross product of the float32 edge vectors, computed exactly in float64, zero).
    """
    from .._kernels import mesh_check as _kc

    v32 = np.asarray(vertices_mm, dtype=np.float64).astype(np.float32).astype(np.float64)
    return _kc.zero_area_faces(np.ascontiguousarray(v32),
                               np.ascontiguousarray(faces, dtype=np.int64))


def _weld(ig):
    """Find the unique grid points of (V, 3) int64 ``ig``: (points, inverse index)."""
    lo = ig.min(axis=0)
    span = ig.max(axis=0) - lo + 1
    if float(span[0]) * float(span[1]) * float(span[2]) < 2.0**62:
        key = ((ig[:, 0] - lo[0]) * span[1] + (ig[:, 1] - lo[1])) * span[2] + (ig[:, 2] - lo[2])
        uk, first, inv = np.unique(key, return_index=True, return_inverse=True)
        if len(uk) == len(ig):
            return ig, np.arange(len(ig))
        return ig[first], inv.reshape(-1)
    u, inv = np.unique(ig, axis=0, return_inverse=True)  # pragma: no cover - huge lenses
    return u, inv.reshape(-1)


def _drop_fins(f, merged):
    """Remove pairs of triangles on the same three corners with opposite orientation.

    Only triangles with a corner in ``merged`` (vertex mask: several corners welded
    into it) can have become such a pair, so only those are compared.
    """
    cand = np.nonzero(merged[f].any(axis=1))[0]
    if len(cand) < 2:
        return f, 0
    keep_all = np.ones(len(f), dtype=bool)
    sub, removed = _drop_fins_all(f[cand])
    if removed == 0:
        return f, 0
    keep_all[cand[~sub]] = False
    return f[keep_all], removed


def _drop_fins_all(f):
    """Mask of the triangles of ``f`` to keep and the number of fin triangles removed."""
    s = np.sort(f, axis=1)
    # orientation parity: an even rotation of the sorted triple or an odd one
    order = np.argsort(f, axis=1)
    parity = ((order[:, 0] < order[:, 1]).astype(int) + (order[:, 1] < order[:, 2])
              + (order[:, 0] < order[:, 2])) % 2
    _, inv, cnt = np.unique(s, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    rep = cnt[inv] > 1
    keep = np.ones(len(f), dtype=bool)
    if not rep.any():
        return keep, 0
    idx = np.nonzero(rep)[0]
    groups = {}
    for i in idx:
        groups.setdefault(int(inv[i]), []).append(int(i))
    removed = 0
    for members in groups.values():
        pos = [i for i in members if parity[i] == 0]
        neg = [i for i in members if parity[i] == 1]
        for a, b in zip(pos, neg, strict=False):  # cancel opposite pairs
            keep[a] = keep[b] = False
            removed += 2
    return keep, removed


def _split_collinear(P, f):
    """Remove the zero-area triangles of ``f`` (integer corners ``P``) by splitting.

    See the module notes, step 2. Returns the new faces and the number of splits.
    """
    from .._kernels import mesh_check as _kc

    flat = np.nonzero(_kc.zero_area_faces(np.ascontiguousarray(P, dtype=np.int64),
                                          np.ascontiguousarray(f, dtype=np.int64)))[0]
    if len(flat) == 0:
        return f, 0
    touched = np.unique(f[flat])
    cand = np.nonzero(np.isin(f, touched).any(axis=1))[0]
    faces = {int(i): tuple(int(x) for x in f[i]) for i in cand}
    edge = {}
    for i, (a, b, c) in faces.items():
        edge[(a, b)] = i
        edge[(b, c)] = i
        edge[(c, a)] = i
    next_id = len(f)
    todo = [int(i) for i in flat]
    splits = 0
    limit = 20 * len(todo) + 100
    while todo:
        i = todo.pop()
        if i not in faces:
            continue
        tri = faces[i]
        pts = P[list(tri)]
        if np.any(np.cross(pts[1] - pts[0], pts[2] - pts[0]) != 0):
            continue
        # the middle corner: its parameter along the other two lies strictly inside
        for k in range(3):
            c, a, b = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
            d_ab = P[b] - P[a]
            t = float(np.dot(P[c] - P[a], d_ab))
            if 0 < t < float(np.dot(d_ab, d_ab)):
                break
        else:
            raise GeometryError("a zero-area triangle has no corner between the other two")
        j = edge.get((b, a))
        if j is None or j not in faces:
            raise GeometryError("the solid is open next to a zero-area triangle")
        nb = faces[j]
        m = nb.index(b)
        if nb[(m + 1) % 3] != a:
            raise GeometryError("the solid's winding is inconsistent next to a zero-area triangle")
        d = nb[(m + 2) % 3]
        for x, y in ((a, b), (b, c), (c, a)):
            edge.pop((x, y), None)
        for x, y in ((b, a), (a, d), (d, b)):
            edge.pop((x, y), None)
        del faces[i], faces[j]
        for new in ((b, c, d), (c, a, d)):
            faces[next_id] = new
            for x, y in ((new[0], new[1]), (new[1], new[2]), (new[2], new[0])):
                edge[(x, y)] = next_id
            todo.append(next_id)
            next_id += 1
        splits += 1
        if splits > limit:
            raise GeometryError("zero-area triangles of the solid could not be removed on the grid")
    keep = np.ones(len(f), dtype=bool)
    keep[cand] = False
    old_kept = [fid for fid in faces if fid < len(f)]
    new = [faces[fid] for fid in sorted(faces) if fid >= len(f)]
    out = [f[keep]]
    if old_kept:
        out.append(f[np.asarray(sorted(old_kept), dtype=np.int64)])
    if new:
        out.append(np.asarray(new, dtype=np.int64))
    return np.concatenate(out), splits


def snap_solid(mesh, grid: float, *, volume_rtol: float | None = None):
    """Put a closed triangle mesh's corners on the grid and repair it (module notes).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        A closed, consistently oriented solid, metres.
    grid : float
        Grid spacing, metres (the process's segment tolerance, at most 1 µm).
    volume_rtol : float, optional
        Largest relative change of the volume allowed; default the grid spacing times the
        surface area over the volume (every corner moves by at most half a grid diagonal).

    Returns
    -------
    mesh : trimesh.Trimesh
        The solid on the grid, metres (vertices are whole multiples of ``grid``), with
        no repeated corner, no zero-area triangle (also in float32 millimetres) and every
        edge shared by two triangles in opposite directions.
    stats : dict
        JSON-ready: ``grid_m``, ``vertices_welded``, ``triangles_collapsed``,
        ``fins_removed``, ``collinear_split``, ``volume_m3`` (of the result).

    Raises
    ------
    GeometryError
        If the repaired mesh is not closed, has zero-area triangles or changed its
        volume by more than ``volume_rtol``.
    """
    import trimesh

    from .._kernels import mesh_check as _kc

    if not (isinstance(grid, float) and math.isfinite(grid) and grid > 0):
        raise GeometryError(f"the grid spacing must be a positive number of metres, got {grid!r}")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    vol0 = float(_kc.signed_volume(v, np.ascontiguousarray(f)))
    ig = np.rint(v / grid).astype(np.int64)
    P, inv = _weld(ig)
    welded = len(ig) - len(P)
    f = inv[f]
    rep = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    collapsed = int(rep.sum())
    f = f[~rep]
    merged = np.bincount(inv, minlength=len(P)) > 1
    f, fins = _drop_fins(f, merged) if collapsed else (f, 0)
    f, splits = _split_collinear(P, f)
    # vertices no face uses any more (welded edges leave none, but a removed fin can)
    used = np.zeros(len(P), dtype=bool)
    used[f] = True
    if not used.all():
        remap = np.cumsum(used) - 1
        P, f = P[used], remap[f]
    f = np.ascontiguousarray(f, dtype=np.int64)
    verts = P.astype(np.float64) * grid
    code = _kc.edge_check(f, len(verts))
    if code != _kc.CHECK_OK:
        raise GeometryError(
            f"the solid does not stay closed on the fabrication grid of {grid * 1e6:g} µm; "
            "a feature of the outline is finer than the grid: use a smaller segment tolerance"
        )
    bad = float32_degenerate(verts * 1e3, f)
    if bad.any():
        raise GeometryError(
            f"{int(bad.sum())} triangles of the solid have zero area in float32 millimetres "
            f"on the {grid * 1e6:g} µm grid"
        )
    vol = float(_kc.signed_volume(verts, f))
    if not vol > 0:
        raise GeometryError(f"the solid on the grid has non-positive volume {vol:.3g} m³")
    if volume_rtol is None:
        area = float(_kc.surface_area(v, np.ascontiguousarray(mesh.faces, dtype=np.int64)))
        volume_rtol = grid * area / abs(vol0)
    if abs(vol - vol0) > volume_rtol * abs(vol0):
        raise GeometryError(
            f"the solid's volume changed by {abs(vol - vol0) / abs(vol0):.3g} (relative) on "
            f"the fabrication grid, more than the {volume_rtol:.3g} its corners' moves allow"
        )
    out = trimesh.Trimesh(vertices=verts, faces=f, process=False, validate=False)
    stats = {"grid_m": grid, "vertices_welded": int(welded), "triangles_collapsed": collapsed,
             "fins_removed": int(fins), "collinear_split": int(splits), "volume_m3": vol}
    return out, stats


def _snap_to(b, a, tol):
    """Move every corner of ``b`` within ``tol`` of a corner of ``a`` onto the nearest one."""
    from scipy.spatial import cKDTree

    d, j = cKDTree(a).query(b, distance_upper_bound=tol)
    near = np.isfinite(d)
    if near.any():
        b = b.copy()
        b[near] = a[j[near]]
    return b


def snap_geometry(geometry, grid: float):
    """Put every row outline on the grid, with neighbours' near corners made identical.

    Row by row upwards in y, every corner closer than half a grid spacing to a corner
    of the row below is moved onto it (neighbouring rows computed separately hold the
    "same" corner a few nanometres apart, which rounding alone would put on different
    grid points half the time); then the outline goes on the grid (:func:`snap_outline`),
    and a vertical step that the grid put onto an opposite step of the row below is moved
    one cell back to its side (:func:`_keep_steps_apart`).

    Parameters
    ----------
    geometry : LensGeometry
        Row outlines, metres.
    grid : float
        Grid spacing, metres.

    Returns
    -------
    LensGeometry
        The same rows with snapped outlines; every segment's kind and pixel are reset
        (``SEG_OTHER``, -1), since corners merge: use it only for the solid.
    """
    import dataclasses

    from ..geometry_types import SEG_OTHER

    rows = sorted(geometry.rows, key=lambda r: r.y_min)
    out, prev, prev_orig = [], None, None
    for r in rows:
        orig = np.asarray(r.vertices, dtype=np.float64)
        v = orig if prev is None else _snap_to(orig, prev, 0.5 * grid)
        v = snap_outline(v, grid)
        if prev is not None:
            v = _keep_steps_apart(v, orig, prev, prev_orig, grid)
        out.append(dataclasses.replace(
            r, vertices=v, segment_kind=np.full(len(v), SEG_OTHER, dtype=np.int8),
            segment_pixel=np.full(len(v), -1, dtype=np.int32)))
        prev, prev_orig = v, orig
    return dataclasses.replace(geometry, rows=tuple(out))


def _vertical_steps(ring, orig, grid):
    """Vertical segments of a snapped ring: (index, x, z_lo, z_hi, up, x before snapping)."""
    from scipy.spatial import cKDTree

    nxt = np.roll(ring, -1, axis=0)
    idx = np.nonzero((ring[:, 0] == nxt[:, 0]) & (ring[:, 1] != nxt[:, 1]))[0]
    if len(idx) == 0:
        return idx, np.zeros((0, 5))
    _, j = cKDTree(orig).query(np.concatenate([ring[idx], nxt[idx]]))
    j0, j1 = j[:len(idx)], j[len(idx):]
    xo = (orig[j0, 0] + orig[j1, 0]) / 2
    z0, z1 = ring[idx, 1], nxt[idx, 1]
    return idx, np.column_stack([ring[idx, 0], np.minimum(z0, z1), np.maximum(z0, z1),
                                 z1 > z0, xo])


def _keep_steps_apart(ring, orig, below, below_orig, grid):
    """Move vertical steps that the grid put onto an opposite step of the row below.

    Two neighbouring rows with opposite vertical steps (one up, one down, overlapping in
    z) a fraction of the grid apart in x are a manifold solid (a thin strip joins them),
    but on the grid the steps coincide and the rows meet along an edge only. The step of
    this row is then moved by one grid cell to the side it was on before snapping.
    """
    # cheap first: only steps of this row at an x where the row below has a step (the
    # row ends, where every row has its sides, never conflict: same directions)
    nxt = np.roll(ring, -1, axis=0)
    inner = (ring[:, 0] > ring[:, 0].min()) & (ring[:, 0] < ring[:, 0].max())
    vert_b = (ring[:, 0] == nxt[:, 0]) & (ring[:, 1] != nxt[:, 1]) & inner
    nb = np.roll(below, -1, axis=0)
    xa_steps = below[(below[:, 0] == nb[:, 0]) & (below[:, 1] != nb[:, 1]), 0]
    if not (vert_b.any() and len(xa_steps)) or not np.isin(ring[vert_b, 0], xa_steps).any():
        return ring
    idx_b, sb = _vertical_steps(ring, orig, grid)
    _, sa = _vertical_steps(below, below_orig, grid)
    moved = False
    ring = ring.copy()
    n = len(ring)
    order = np.argsort(sa[:, 0], kind="stable")
    sa = sa[order]
    lo = np.searchsorted(sa[:, 0], sb[:, 0], side="left")
    hi = np.searchsorted(sa[:, 0], sb[:, 0], side="right")
    for k, (x, zlo, zhi, up, xo), i0, i1 in zip(idx_b, sb, lo, hi, strict=True):
        for _, zlo_a, zhi_a, up_a, xa in sa[i0:i1]:
            # opposite directions, overlapping in z, apart before snapping
            if up_a != up and min(zhi_a, zhi) > max(zlo_a, zlo) and xo != xa:
                shift = grid if xo > xa else -grid
                ring[k, 0] = ring[(k + 1) % n, 0] = x + shift
                moved = True
                break
    if not moved:
        return ring
    return snap_outline(ring, grid)

