"""The as-fabricated outline: what the laser, the mill or the printer really leaves (§5).

A tool of radius ``r_t`` (laser beam, end mill, nozzle) cuts the outline from the air
side: it cannot enter a notch narrower than its diameter and leaves every concave corner
of the material rounded to at least its radius. The material it leaves is the
morphological *closing* of the designed row polygon by a disc of radius ``r_t``
(dilation of the polygon by the disc, then erosion). Melting (laser) or the bead's
shape (printer) then rounds the convex edges to the radius ``r_e``: an *opening* by a
disc of radius ``r_e`` (erosion, then dilation). :func:`as_fabricated` applies both to
every row, in that order.

Construction. Every row of the lens is a flat top over a bottom chain that runs from the
top-left corner down the left side, left to right along the bottom (never back in x) and
up the right side. The closing of such a row is the outline left by a disc rolled along
the chain from below (:mod:`anaglyph_caustics._kernels.fabricate`): where the chain is
straight or turns away from the disc (a convex corner) the disc follows it; where the
chain turns towards the disc (a concave corner, a notch) the disc stops on two points and
the arc of the disc between them replaces the chain in between. The opening is the same
roll on the material's side (the chain turned by 180°). The flat top and its two corners
are left sharp: the tool's disc never reaches into the top's corners from below, and
the opening's rounding of them (a quarter circle of ``r_e`` at each end of a row, which no
prism light passes) is left out so that every row keeps one full-width top, on which the
tracer enters light in closed form.

Arcs are chords whose vertices lie on the circle, ``ceil(θ/δ)`` of them for an arc of
angle θ, with δ = 2 arccos(1 - tol/r) so that no chord's sagitta exceeds the process's
``segment_tolerance`` ``tol``; then points closer than ``tol`` to the previous kept point
are dropped, so that no segment is shorter than ``tol``. A segment that lies on a designed
segment keeps its kind and pixel; arcs are :data:`~anaglyph_caustics.geometry_types.SEG_OTHER`
with pixel −1 (light that leaves through them reaches the screen unlabelled, as stray
light).
"""

from __future__ import annotations

import time

import numpy as np

from .._kernels import fabricate as _kf
from ..errors import InputError
from ..geometry_types import (
    SEG_FACET,
    SEG_OTHER,
    SEG_TOP,
    SEG_ZIGZAG,
    LensGeometry,
    RowProfile,
)

__all__ = ["as_fabricated", "concave_radii"]

#: Report entries of the designed geometry that the as-fabricated one carries over.
_CARRIED_REPORTS = ("lens_width_m", "lens_depth_m", "lens_thickness_m", "x_range_m")


def _chain(rp: RowProfile):
    """Return the bottom chain of a row: points (n, 2) and the designed segment of each piece.

    The chain runs from the end of the row's single flat top (its left corner) round to
    the top's start (its right corner); ``seg[i]`` is the row's segment index of chain
    piece i (from point i to i + 1). Raises InputError for a row the roll cannot treat.
    """
    v = np.asarray(rp.vertices, dtype=np.float64)
    kind = np.asarray(rp.segment_kind)
    n = len(v)
    tops = np.flatnonzero(kind == SEG_TOP)
    if len(tops) != 1:
        raise InputError(
            f"row {rp.row}: as_fabricated needs one flat-top segment per row, found "
            f"{len(tops)}; build the rows with geometry.build_geometry"
        )
    t = int(tops[0])
    order = (np.arange(n) + t + 1) % n  # the top's end vertex first, its start vertex last
    pts = v[order]
    a, b = v[t], v[(t + 1) % n]
    if not (a[1] == b[1] and a[0] > b[0] and a[0] >= v[:, 0].max() and b[0] <= v[:, 0].min()):
        raise InputError(
            f"row {rp.row}: its top is not one horizontal segment across the whole row "
            "from right to left; build the rows with geometry.build_geometry"
        )
    if np.any(np.diff(pts[:, 0]) < 0):
        raise InputError(
            f"row {rp.row}: its bottom goes back in x; as_fabricated handles rows whose "
            "bottom runs left to right below the top (as geometry.build_geometry makes them)"
        )
    return pts, order[:-1]


def _run_kernel(vx, vz, lab, starts, radius, tol, cap):
    cap_start = np.concatenate([[0], np.cumsum(cap)]).astype(np.int64)
    ox = np.empty(int(cap_start[-1]))
    oz = np.empty_like(ox)
    ol = np.empty(ox.size, np.int64)
    out_n = np.empty(len(cap), np.int64)
    stats = np.zeros((len(cap), 3), np.int64)
    _kf.roll_chains(vx, vz, lab, starts, float(radius), float(tol), -1, cap_start, ox, oz,
                    ol, out_n, stats)
    return ox, oz, ol, cap_start, out_n, stats


def _roll(vx, vz, lab, starts, radius, tol):
    """Run the rolling kernel with enough output room; returns (x, z, lab, starts, stats).

    Chains whose output outgrows the first guess of its size are rolled again alone.
    """
    counts = np.diff(starts)
    step = _kf.arc_step(radius, tol)
    cap = 4 * counts + int(np.ceil(2 * np.pi / step)) + 16
    ox, oz, ol, cap_start, out_n, stats = _run_kernel(vx, vz, lab, starts, radius, tol, cap)
    parts = [None] * len(counts)
    over = np.flatnonzero(out_n > cap)
    if over.size:
        sub = np.concatenate([np.arange(starts[c], starts[c + 1]) for c in over])
        sub_starts = np.concatenate([[0], np.cumsum(counts[over])]).astype(np.int64)
        rx, rz, rl, rcs, rn, rst = _run_kernel(vx[sub], vz[sub], lab[sub], sub_starts,
                                               radius, tol, out_n[over])
        for k, c in enumerate(over):
            sl = slice(rcs[k], rcs[k] + rn[k])
            parts[c] = (rx[sl], rz[sl], rl[sl])
            out_n[c] = rn[k]
            stats[c] = rst[k]
    if over.size:
        pieces_x, pieces_z, pieces_l = [], [], []
        for c in range(len(counts)):
            if parts[c] is None:
                sl = slice(cap_start[c], cap_start[c] + out_n[c])
                pieces_x.append(ox[sl])
                pieces_z.append(oz[sl])
                pieces_l.append(ol[sl])
            else:
                pieces_x.append(parts[c][0])
                pieces_z.append(parts[c][1])
                pieces_l.append(parts[c][2])
        x, z, lend = (np.concatenate(pieces_x), np.concatenate(pieces_z),
                      np.concatenate(pieces_l))
    new_starts = np.concatenate([[0], np.cumsum(out_n)]).astype(np.int64)
    if not over.size:
        keep = np.repeat(cap_start[:-1] - new_starts[:-1], out_n) + np.arange(new_starts[-1])
        x, z, lend = ox[keep], oz[keep], ol[keep]
    # the kernel's labels belong to the segment ending at each point; as input of the
    # next pass they belong to the segment starting there
    lab_start = np.empty_like(lend)
    lab_start[:-1] = lend[1:]
    lab_start[new_starts[1:] - 1] = -1
    return x, z, lab_start, new_starts, stats


def _rotate(x, z, lab, starts):
    """Every chain turned by 180° and reversed (the roll then runs on the other side)."""
    out_x = np.empty_like(x)
    out_z = np.empty_like(z)
    out_l = np.empty_like(lab)
    for i in range(len(starts) - 1):
        a, b = starts[i], starts[i + 1]
        out_x[a:b] = -x[a:b][::-1]
        out_z[a:b] = -z[a:b][::-1]
        seg = lab[a:b - 1][::-1]
        out_l[a:b - 1] = seg
        out_l[b - 1] = -1
    return out_x, out_z, out_l


def _flat(rows):
    """All rows' vertices (M, 2), segment vectors, lengths, turns, kinds and row starts."""
    counts = np.array([len(r.vertices) for r in rows], np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    v = np.concatenate([np.asarray(r.vertices, np.float64) for r in rows])
    kind = np.concatenate([np.asarray(r.segment_kind, np.int64) for r in rows])
    idx = np.arange(len(v))
    nxt = idx + 1
    nxt[starts[1:] - 1] = starts[:-1]
    prv = idx - 1
    prv[starts[:-1]] = starts[1:] - 1
    e = v[nxt] - v
    ln = np.hypot(e[:, 0], e[:, 1])
    ep = e[prv]
    turn = np.arctan2(ep[:, 0] * e[:, 1] - ep[:, 1] * e[:, 0], (ep * e).sum(axis=1))
    return v, e, ln, ln[prv], turn, kind, starts, prv, nxt


def concave_radii(vertices):
    """Turn and local radius at every concave corner of a counter-clockwise outline.

    At a vertex ``p_i`` where the outline turns clockwise (a concave corner of the
    material) by φ, the local radius is that of the circle through ``p_{i-1}``, ``p_i``
    and ``p_{i+1}``: ``r = |p_{i+1} - p_{i-1}| / (2 sin φ)``. Inside a polygonal arc of
    radius R (vertices on the circle) it is R exactly; at the arc's ends, where a
    neighbour lies on a straight segment or on a chord that another rounding shortened,
    it is no measure of the arc (it can be as low as R/2 there), so :func:`as_fabricated`
    reports the radius only at vertices whose neighbours are concave too. A corner is
    *sharp* for a radius R when it lies farther than a tolerance from the arc of radius
    R tangent to its two segments, which it does by the arc's sagitta
    ``R (1 - cos(φ/2))`` (:func:`sharp_concave`); :func:`as_fabricated`'s arcs pass with
    twice the segment tolerance (the chords' sagitta, plus the shift of a point dropped
    next to a segment shorter than the tolerance).

    Parameters
    ----------
    vertices : ndarray of shape (N, 2)
        Counter-clockwise polygon, metres.

    Returns
    -------
    radius : ndarray of shape (K,)
        Local radius of each concave corner, metres.
    turn : ndarray of shape (K,)
        Its turn φ, radians (> 0).
    index : ndarray of shape (K,)
        Vertex index of each.
    inner : ndarray of shape (K,), bool
        Whether both neighbours of the vertex are concave corners too.
    """
    v = np.asarray(vertices, dtype=np.float64)
    e = np.roll(v, -1, axis=0) - v
    ep = np.roll(e, 1, axis=0)
    phi = -np.arctan2(ep[:, 0] * e[:, 1] - ep[:, 1] * e[:, 0], (ep * e).sum(axis=1))
    conc = phi > 0.0
    sel = np.flatnonzero(conc)
    span = np.roll(v, -1, axis=0) - np.roll(v, 1, axis=0)
    r = np.hypot(span[sel, 0], span[sel, 1]) / (2.0 * np.sin(np.minimum(phi[sel], 0.5 * np.pi)))
    inner = np.roll(conc, 1)[sel] & np.roll(conc, -1)[sel]
    return r, phi[sel], sel, inner


def sharp_concave(turn, radius, tol):
    """Tell where a concave corner of turn φ (rad) is sharp for ``radius`` (see above)."""
    return radius * (1.0 - np.cos(0.5 * np.minimum(np.asarray(turn), np.pi))) > tol * (1 + 1e-9)


def as_fabricated(geometry: LensGeometry, process) -> LensGeometry:
    """Return the row outlines the process's tool really leaves (closing, then opening).

    Parameters
    ----------
    geometry : LensGeometry
        The designed rows (one flat top each, the bottom running left to right, as
        :func:`~anaglyph_caustics.geometry.build_geometry` makes them).
    process : FabricationProcess
        Its ``tool_radius`` (closing), ``edge_radius`` (opening) and
        ``segment_tolerance`` (chord sagitta and shortest segment), metres. An ideal
        process (both radii 0) returns the rows as designed.

    Returns
    -------
    LensGeometry
        Same rows, ``z_top`` and y-extents. ``parameters``: the designed geometry's
        parameters plus ``"process"`` (:meth:`FabricationProcess.to_dict`). ``reports``:
        the lens's extent (``lens_width_m`` ...) and ``"as_fabricated"``: a dict with the
        tool and edge radii, the facet length as designed and as made (m) and the
        fraction the tool took, the segments of each kind, the tool's fillets and the
        edge roundings (arcs), the net change of the outlines' area (m², the tool adds,
        the rounding removes), the number of concave corners sharper than the tool
        (:func:`sharp_concave`, 0 by construction), the smallest local radius inside the
        concave arcs (m, :func:`concave_radii`), the shortest segment (m) and the time
        taken (s).

    Raises
    ------
    InputError
        A row that is not a flat top over a left-to-right bottom, or no process.
    """
    from ..process import FabricationProcess

    if not isinstance(geometry, LensGeometry) or not geometry.rows:
        raise InputError("as_fabricated needs a LensGeometry with rows; build the geometry first")
    if not isinstance(process, FabricationProcess):
        raise InputError(
            f"as_fabricated needs a FabricationProcess, got {type(process).__name__}; "
            "use process.get_process(name)"
        )
    t0 = time.perf_counter()
    r_t, r_e, tol = process.tool_radius, process.edge_radius, process.segment_tolerance
    rows = geometry.rows
    kinds = [np.asarray(rp.segment_kind, np.int8) for rp in rows]
    pixels = [np.asarray(rp.segment_pixel, np.int32) for rp in rows]
    if process.is_ideal:
        fab_rows = rows
    else:
        chains = [_chain(rp) for rp in rows]
        counts = np.array([len(c[0]) for c in chains], np.int64)
        starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        pts = np.concatenate([c[0] for c in chains])
        x = np.ascontiguousarray(pts[:, 0])
        z = np.ascontiguousarray(pts[:, 1])
        lab = np.concatenate([np.append(c[1], -1) for c in chains]).astype(np.int64)
        fillets = edges = 0
        if r_t > 0:
            x, z, lab, starts, st = _roll(x, z, lab, starts, r_t, tol)
            fillets = int(st[:, 0].sum())
        if r_e > 0:
            x, z, lab = _rotate(x, z, lab, starts)
            x, z, lab, starts, st = _roll(x, z, lab, starts, r_e, tol)
            x, z, lab = _rotate(x, z, lab, starts)
            edges = int(st[:, 0].sum())
        # labels of the segment ending at each point, then drop points closer than tol
        lend = np.empty_like(lab)
        lend[1:] = lab[:-1]
        lend[starts[:-1]] = -1
        out_n = np.empty(len(rows), np.int64)
        x, z = x.copy(), z.copy()
        _kf.merge_short(x, z, lend, starts, float(tol), out_n)
        fab_rows = []
        for i, rp in enumerate(rows):
            a = starts[i]
            m = int(out_n[i])
            v = np.column_stack([x[a:a + m], z[a:a + m]])
            seg = np.empty(m, np.int64)
            seg[:-1] = lend[a + 1:a + m]
            seg[-1] = int(np.flatnonzero(kinds[i] == SEG_TOP)[0])
            on = seg >= 0
            kind = np.full(m, SEG_OTHER, np.int8)
            pix = np.full(m, -1, np.int32)
            kind[on] = kinds[i][seg[on]]
            pix[on] = pixels[i][seg[on]]
            fab_rows.append(RowProfile(row=rp.row, vertices=v, segment_kind=kind,
                                       segment_pixel=pix, y_min=rp.y_min, y_max=rp.y_max))
        fab_rows = tuple(fab_rows)
    elapsed = time.perf_counter() - t0
    reports = {k: geometry.reports[k] for k in _CARRIED_REPORTS if k in geometry.reports}
    reports["as_fabricated"] = _report(rows, fab_rows, process,
                                       0 if process.is_ideal else fillets,
                                       0 if process.is_ideal else edges, elapsed)
    params = dict(geometry.parameters)
    params["process"] = process.to_dict()
    return LensGeometry(rows=fab_rows, z_top=geometry.z_top, parameters=params,
                        reports=reports)


def _report(rows, fab_rows, process, fillets, edges, elapsed):
    from ..geometry_types import SEGMENT_KIND_NAMES

    _, _, l0, _, _, k0, _, _, _ = _flat(rows)
    v1, _, l1, _, t1, k1, st1, prv, nxt = _flat(fab_rows)
    phi = -t1  # > 0: concave (see concave_radii)
    conc = phi > 0.0
    span = v1[nxt] - v1[prv]
    sel = np.flatnonzero(conc)
    rad = np.hypot(span[sel, 0], span[sel, 1]) / (2.0 * np.sin(np.minimum(phi[sel],
                                                                          0.5 * np.pi)))
    sh = sharp_concave(phi[sel], process.tool_radius, 2.0 * process.segment_tolerance)
    sharp = int(sh.sum())
    rad = rad[conc[prv[sel]] & conc[nxt[sel]] & ~sh]
    f0, f1 = float(l0[k0 == SEG_FACET].sum()), float(l1[k1 == SEG_FACET].sum())
    z0, z1 = float(l0[k0 == SEG_ZIGZAG].sum()), float(l1[k1 == SEG_ZIGZAG].sum())
    a0 = sum(r.area for r in rows)
    x, z = v1[:, 0], v1[:, 1]
    a1 = 0.5 * float(np.dot(x, z[nxt]) - np.dot(x[nxt], z))
    counts = np.bincount(k1, minlength=len(SEGMENT_KIND_NAMES))
    return {
        "process": process.name,
        "tool_radius_m": process.tool_radius,
        "edge_radius_m": process.edge_radius,
        "segment_tolerance_m": process.segment_tolerance,
        "facet_length_designed_m": f0,
        "facet_length_fabricated_m": f1,
        "facet_length_removed_fraction": (f0 - f1) / f0 if f0 > 0 else 0.0,
        "zigzag_length_designed_m": z0,
        "zigzag_length_fabricated_m": z1,
        "tool_fillets": int(fillets),
        "edge_roundings": int(edges),
        "segments_designed": int(len(l0)),
        "segments_fabricated": int(len(l1)),
        "segments_by_kind": {SEGMENT_KIND_NAMES[k]: int(counts[k]) for k in SEGMENT_KIND_NAMES},
        "outline_area_change_m2": float(a1 - a0),
        "sharp_concave_corners": int(sharp) if process.tool_radius > 0 else None,
        "min_concave_radius_m": float(rad.min()) if rad.size else None,
        "min_segment_m": float(l1.min()),
        "seconds": float(elapsed),
    }
