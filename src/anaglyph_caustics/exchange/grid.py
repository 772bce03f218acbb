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

__all__ = ["grid_decimals", "snap_outline", "snap_solid", "snap_arrays", "float32_degenerate"]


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

    from .._kernels import outline as _ko

    v = np.asarray(vertices, dtype=np.float64)
    # plain rounding first: it keeps most outlines simple, and is much cheaper than GEOS;
    # the exact test on the grid proves most rings simple (the same answer as GEOS's, see
    # ring_simple_orientation), GEOS decides the rest
    g = _ko.drop_collinear(np.rint(v / grid).astype(np.int64))
    fast = g.astype(np.float64) * grid
    if len(fast) >= 3:
        orientation = _ko.ring_simple_orientation(g)
        if orientation != 0:
            return fast if orientation > 0 else fast[::-1]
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
    from .._kernels import outline as _ko

    g = _ko.drop_collinear(np.rint(np.asarray(ring) / grid).astype(np.int64))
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


def _compress_in_place(f, keep):
    """``f[keep]`` compacted to the front of ``f`` (a kernel, in place); its first rows."""
    if not f.flags.writeable:
        return f[keep]
    from .._kernels import mesh_grid as _kg

    return f[:_kg.compress_rows(f, keep)]


def _weld(ig, lo, hi):
    """Find the unique grid points of (V, 3) int64 ``ig``: (first, inverse index).

    ``lo``, ``hi``: per-axis minimum and maximum of ``ig``. ``first`` holds the index
    in ``ig`` of every distinct point's first occurrence, in the order of ``np.unique``
    on their linear keys (all of ``ig`` in its order, ``np.arange``, when no two are
    equal); ``inverse`` the position in ``first`` of every point's distinct point.
    """
    from .._kernels import mesh_grid as _kg

    span = hi - lo + 1
    if float(span[0]) * float(span[1]) * float(span[2]) < 2.0**62:
        nu, first, inv = _kg.weld_sorted(ig, lo, span)
        if nu == len(ig):
            return np.arange(len(ig)), np.arange(len(ig))
        return first, inv
    _, first, inv = np.unique(ig, axis=0, return_index=True,  # pragma: no cover - huge
                              return_inverse=True)
    return first, inv.reshape(-1)  # pragma: no cover


def _drop_fins(f, merged):
    """Remove pairs of triangles on the same three corners with opposite orientation.

    Only triangles with a corner in ``merged`` (vertex mask: several corners welded
    into it) can have become such a pair, so only those are compared. Returns the faces,
    the number removed and the mask of the rows kept (None when none was removed).
    """
    from .._kernels import mesh_grid as _kg

    cand = _kg.faces_touching(f, merged)
    if len(cand) < 2:
        return f, 0, None
    keep_all = np.ones(len(f), dtype=bool)
    sub, removed = _drop_fins_all(f[cand])
    if removed == 0:
        return f, 0, None
    keep_all[cand[~sub]] = False
    return _compress_in_place(f, keep_all), removed, keep_all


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


def _split_collinear(P, f, flat):
    """Remove the zero-area triangles of ``f`` (integer corners ``P``) by splitting.

    ``flat``: the rows of ``f`` whose corners are collinear (int64, increasing). See the
    module notes, step 2. Returns the new faces and the number of splits.
    """
    if len(flat) == 0:
        return f, 0
    from .._kernels import mesh_grid as _kg

    touched = np.zeros(len(P), dtype=bool)
    touched[f[flat]] = True
    cand = _kg.faces_touching(f, touched)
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
    # the faces left untouched, then the candidates kept, then the new ones: a split
    # replaces two triangles by two, so they fill f exactly (written in place, the kept
    # candidates read first)
    tail = [f[np.asarray(sorted(old_kept), dtype=np.int64)]] if old_kept else []
    if new:
        tail.append(np.asarray(new, dtype=np.int64))
    if not f.flags.writeable:
        return np.concatenate([f[keep], *tail]), splits
    n = len(_compress_in_place(f, keep))
    for t in tail:
        f[n:n + len(t)] = t
        n += len(t)
    if n != len(f):  # pragma: no cover - a split replaces two triangles by two
        raise GeometryError("splitting the zero-area triangles changed the triangle count")
    return f, splits


def snap_solid(mesh, grid: float, *, volume_rtol: float | None = None):
    """Put a closed triangle mesh's corners on the grid and repair it (module notes).

    Parameters
    ----------
    mesh : SolidMesh or trimesh.Trimesh
        A closed, consistently oriented solid, metres (anything with ``vertices`` and
        ``faces``).
    grid : float
        Grid spacing, metres (the process's segment tolerance, at most 1 µm).
    volume_rtol : float, optional
        Largest relative change of the volume allowed; default the grid spacing times the
        surface area over the volume (every corner moves by at most half a grid diagonal).

    Returns
    -------
    mesh : SolidMesh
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
    from .solid import SolidMesh

    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.array(mesh.faces, dtype=np.int64)  # (a copy: snap_arrays overwrites it)
    del mesh
    verts, f, stats = snap_arrays([v, f], grid, volume_rtol=volume_rtol)
    return SolidMesh(verts, f), stats


def snap_arrays(arrays: list, grid: float, *, volume_rtol: float | None = None):
    """:func:`snap_solid` on the arrays of the mesh: ``(vertices, faces, stats)``.

    For the caller that can give up its arrays (a 740-pixel lens's are 0.4 GB): the
    list is emptied, every array let go as soon as it is no longer needed and the
    faces array overwritten (when writeable), so the mesh before and the mesh after
    are never held at once. The vertices array is not modified.

    Parameters
    ----------
    arrays : list [vertices, faces]
        ``vertices``, ndarray of shape (V, 3), float64, corners in metres; ``faces``,
        ndarray of shape (F, 3), int64, overwritten. Emptied.
    grid, volume_rtol : float
        As :func:`snap_solid`.

    Returns
    -------
    vertices : ndarray of shape (V', 3), float64
        Whole multiples of ``grid``, metres.
    faces : ndarray of shape (F', 3), int64
    stats : dict
        As :func:`snap_solid`.
    """
    from .._kernels import mesh_check as _kc

    if not (isinstance(grid, float) and math.isfinite(grid) and grid > 0):
        raise GeometryError(f"the grid spacing must be a positive number of metres, got {grid!r}")
    from .._kernels import mesh_grid as _kg

    f = np.ascontiguousarray(arrays.pop(), dtype=np.int64)
    if not f.flags.writeable:
        f = f.copy()
    v = np.ascontiguousarray(arrays.pop(), dtype=np.float64)
    vol0, area0 = _kc.volume_and_area(v, f)
    vol0 = float(vol0)
    if volume_rtol is None:
        volume_rtol = grid * float(area0) / abs(vol0)
    ig, lo, hi = _kg.grid_points(v, grid)
    del v
    # the faces go on indexing ig (the order in which they were built, so that every
    # pass reads nearby corners): every welded point by its first occurrence there; the
    # vertices, in np.unique's order, only at the end
    first, inv = _weld(ig, lo, hi)
    welded = len(ig) - len(first)
    # f = first[inv][f], the triangles with a repeated corner (an edge collapsed) dropped
    # and the zero-area ones found
    n_kept, flat = _kg.remap_drop_repeated(f, first[inv], ig)
    collapsed = len(f) - n_kept
    f = f[:n_kept]
    if collapsed:
        merged = np.zeros(len(ig), dtype=bool)
        merged[first[_kg.shared_corner_mask(inv, len(first))]] = True
        f, fins, kept = _drop_fins(f, merged)
        del merged
        if kept is not None:  # the zero-area rows' indices after the fins went
            gone = np.flatnonzero(~kept)
            flat = flat[kept[flat]]
            flat = flat - np.searchsorted(gone, flat)
        del kept
    else:
        fins = 0
    del inv
    f, splits = _split_collinear(ig, f, flat)
    f = np.ascontiguousarray(f, dtype=np.int64)
    # the vertices: the distinct points some face uses (welded edges leave none unused,
    # but a removed fin can), in np.unique's order
    used = _kg.corner_mask(f, len(ig))[first]
    verts = _kg.scale_points(ig, first[used], grid)
    # (one after the other: in a second thread the closure check would save about 0.3 s
    # on a 400-pixel lens but raise the 740-pixel command's peak memory by about 0.05 GB)
    code = _kc.edge_check(f, len(ig))
    vol, bad = _kc.volume_and_zero_area_f32_on_grid(ig, grid, 1e3, f, verts)
    vol, bad = float(vol), int(bad)
    n_points = len(ig)
    del ig
    # the faces in the vertices' indices (they hold first occurrences only)
    new_index = _kg.first_index(first, used, n_points)
    del first, used
    _kg.renumber(f, new_index)
    del new_index
    if code != _kc.CHECK_OK:
        raise GeometryError(
            f"the solid does not stay closed on the fabrication grid of {grid * 1e6:g} µm; "
            "a feature of the outline is finer than the grid: use a smaller segment tolerance"
        )
    if bad:
        raise GeometryError(
            f"{bad} triangles of the solid have zero area in float32 millimetres "
            f"on the {grid * 1e6:g} µm grid"
        )
    if not vol > 0:
        raise GeometryError(f"the solid on the grid has non-positive volume {vol:.3g} m³")
    if abs(vol - vol0) > volume_rtol * abs(vol0):
        raise GeometryError(
            f"the solid's volume changed by {abs(vol - vol0) / abs(vol0):.3g} (relative) on "
            f"the fabrication grid, more than the {volume_rtol:.3g} its corners' moves allow"
        )
    stats = {"grid_m": grid, "vertices_welded": int(welded), "triangles_collapsed": collapsed,
             "fins_removed": int(fins), "collinear_split": int(splits), "volume_m3": vol}
    return verts, f, stats


def _snap_to(b, a, tol):
    """Move every corner of ``b`` closer than ``tol`` to a corner of ``a`` onto the nearest.

    A sort on x and a window of ``tol`` either side (the corners of one outline are far
    apart against ``tol``, so a window holds a corner or two): the answer of a k-d tree
    query, at a fraction of its cost on outlines of thousands of corners.
    """
    order = np.argsort(a[:, 0], kind="stable")
    ax = a[order, 0]
    lo = np.searchsorted(ax, b[:, 0] - tol, side="left")
    hi = np.searchsorted(ax, b[:, 0] + tol, side="right")
    cnt = hi - lo
    if not cnt.any():
        return b
    jb = np.repeat(np.arange(len(b)), cnt)
    ja = order[np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(lo, cnt)]
    d = np.hypot(b[jb, 0] - a[ja, 0], b[jb, 1] - a[ja, 1])
    near = d < tol
    if not near.any():
        return b
    jb, ja, d = jb[near], ja[near], d[near]
    # the nearest corner of a for every corner of b (ties: the first of a in x order)
    best = np.lexsort((d, jb))
    first = np.ones(len(best), dtype=bool)
    first[1:] = jb[best][1:] != jb[best][:-1]
    pick = best[first]
    b = b.copy()
    b[jb[pick]] = a[ja[pick]]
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
    out, prev, prev_orig, prev_steps = [], None, None, None
    for r in rows:
        orig = np.asarray(r.vertices, dtype=np.float64)
        v = orig if prev is None else _snap_to(orig, prev, 0.5 * grid)
        v = snap_outline(v, grid)
        steps = None
        if prev is not None:
            v, steps = _keep_steps_apart(v, orig, prev, prev_orig, grid, prev_steps)
        out.append(dataclasses.replace(
            r, vertices=v, segment_kind=np.full(len(v), SEG_OTHER, dtype=np.int8),
            segment_pixel=np.full(len(v), -1, dtype=np.int32)))
        prev, prev_orig, prev_steps = v, orig, steps
    return dataclasses.replace(geometry, rows=tuple(out))


def _nearest(a, q, radius):
    """Index of the corner of ``a`` nearest to every point of ``q`` (2-D, Euclidean).

    The answer of ``cKDTree(a).query(q)``: a sort on x and a window of ``radius`` either
    side (:func:`~anaglyph_caustics._kernels.outline.nearest_in_window`), which holds the
    nearest corner when one lies within ``radius``; points with none there, or with two
    nearly equally near, are given to the k-d tree.
    """
    from .._kernels import outline as _ko

    order = np.argsort(a[:, 0], kind="stable")
    best, sure = _ko.nearest_in_window(a, order, np.ascontiguousarray(a[order, 0]),
                                       np.ascontiguousarray(q), float(radius))
    if not sure.all():
        from scipy.spatial import cKDTree

        best[~sure] = cKDTree(a).query(q[~sure])[1]
    return best


def _vertical_steps(ring, orig, grid):
    """Vertical segments of a snapped ring: (index, x, z_lo, z_hi, up, x before snapping)."""
    nxt = np.roll(ring, -1, axis=0)
    idx = np.nonzero((ring[:, 0] == nxt[:, 0]) & (ring[:, 1] != nxt[:, 1]))[0]
    if len(idx) == 0:
        return idx, np.zeros((0, 5))
    j = _nearest(orig, np.concatenate([ring[idx], nxt[idx]]), 2.0 * grid)
    j0, j1 = j[:len(idx)], j[len(idx):]
    xo = (orig[j0, 0] + orig[j1, 0]) / 2
    z0, z1 = ring[idx, 1], nxt[idx, 1]
    return idx, np.column_stack([ring[idx, 0], np.minimum(z0, z1), np.maximum(z0, z1),
                                 z1 > z0, xo])


def _keep_steps_apart(ring, orig, below, below_orig, grid, below_steps=None):
    """Move vertical steps that the grid put onto an opposite step of the row below.

    Two neighbouring rows with opposite vertical steps (one up, one down, overlapping in
    z) a fraction of the grid apart in x are a manifold solid (a thin strip joins them),
    but on the grid the steps coincide and the rows meet along an edge only. The step of
    this row is then moved by one grid cell to the side it was on before snapping.

    ``below_steps``: :func:`_vertical_steps` of ``below`` when known (what this function
    returned for the row below). Returns the ring and its :func:`_vertical_steps` (None
    when not computed or the ring changed).
    """
    # cheap first: only steps of this row at an x where the row below has a step (the
    # row ends, where every row has its sides, never conflict: same directions)
    nxt = np.roll(ring, -1, axis=0)
    inner = (ring[:, 0] > ring[:, 0].min()) & (ring[:, 0] < ring[:, 0].max())
    vert_b = (ring[:, 0] == nxt[:, 0]) & (ring[:, 1] != nxt[:, 1]) & inner
    nb = np.roll(below, -1, axis=0)
    xa_steps = below[(below[:, 0] == nb[:, 0]) & (below[:, 1] != nb[:, 1]), 0]
    if not (vert_b.any() and len(xa_steps)) or not np.isin(ring[vert_b, 0], xa_steps).any():
        return ring, None
    steps = _vertical_steps(ring, orig, grid)
    idx_b, sb = steps
    _, sa = below_steps if below_steps is not None else _vertical_steps(below, below_orig, grid)
    order = np.argsort(sa[:, 0], kind="stable")
    sa = sa[order]
    lo = np.searchsorted(sa[:, 0], sb[:, 0], side="left")
    hi = np.searchsorted(sa[:, 0], sb[:, 0], side="right")
    # every (step of this row, step of the row below at the same x) pair, in the order
    # of this row's steps and, for each, of the row below's
    cnt = hi - lo
    kb = np.repeat(np.arange(len(sb)), cnt)
    ka = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(lo, cnt)
    b_, a_ = sb[kb], sa[ka]
    # opposite directions, overlapping in z, apart before snapping
    overlap = np.minimum(a_[:, 2], b_[:, 2]) > np.maximum(a_[:, 1], b_[:, 1])
    clash = (a_[:, 3] != b_[:, 3]) & overlap & (b_[:, 4] != a_[:, 4])
    if not clash.any():
        return ring, steps
    kb, ka = kb[clash], ka[clash]
    first = np.ones(len(kb), dtype=bool)
    first[1:] = kb[1:] != kb[:-1]  # the first step below that clashes, for each step
    ring = ring.copy()
    n = len(ring)
    for k, j in zip(kb[first], ka[first], strict=True):
        x, xo, xa = sb[k, 0], sb[k, 4], sa[j, 4]
        shift = grid if xo > xa else -grid
        i = idx_b[k]
        ring[i, 0] = ring[(i + 1) % n, 0] = x + shift
    return snap_outline(ring, grid), None
