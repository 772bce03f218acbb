"""A printed lens in pieces that fit the printer's bed, with alignment pin holes.

The print process prints the lens standing on its side, its rows stacked in the layer
direction (see :mod:`anaglyph_caustics.process`): the lens's x runs along the bed's X,
its thickness z along the bed's Y and its stacked rows y up the printer's Z. A lens wider
than the bed is cut by planes x = const into pieces; a lens deeper than the printer is
tall is also cut between rows (planes y = const at row boundaries, flat faces that are
glued like the rows of a laser-cut lens).

Where the x cuts go: from left to right, each cut may move inside the window that keeps
the piece before it within the bed and leaves few enough pieces after it; inside it the
cut goes where the fewest rows have a prism facet (the optical surface) at that x, that
is into the zigzag and vertical stretches between prisms, then where the fewest rows have
a corner within a tenth of a millimetre (no short piece at the cut face), then nearest
the even split.

Alignment: blind pin holes across every x cut, drilled into both pieces from the cut
face, for short pins of 1.75 mm filament (hole diameter 1.9 mm). They lie in the solid
band between the flat top and the lowest point of the prisms near the cut (so they never
reach a facet), with the print process's minimum wall around them, spaced along y. A lens
too thin for that band gets no holes and a note; its pieces are then aligned on their flat
tops.

The booleans are manifold3d's (exact and always manifold); every piece is put on the
process's grid again (:func:`.grid.snap_solid`) and checked watertight before it is
written.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import GeometryError
from ..geometry_types import SEG_FACET
from .layout import bottom_floor

__all__ = ["plan_cuts", "split_for_bed", "PIN_HOLE_DIAMETER", "PIN_HOLE_DEPTH"]

#: Diameter of the alignment holes, metres: a 1.75 mm filament pin with 0.15 mm play.
PIN_HOLE_DIAMETER = 1.9e-3
#: Depth of each alignment hole on either side of the cut, metres.
PIN_HOLE_DEPTH = 4e-3
#: Spacing of the alignment holes along the stacked rows (y), metres.
PIN_SPACING = 40e-3
#: No row corner this close to an x cut, metres.
_CORNER_CLEARANCE = 0.1e-3


def _facet_cover(geometry, xs):
    """Per candidate x: rows with a facet there, and rows with a corner within clearance."""
    facets = np.zeros(len(xs), dtype=np.int64)
    corners = np.zeros(len(xs), dtype=np.int64)
    for r in geometry.rows:
        v = np.asarray(r.vertices, dtype=np.float64)
        k = np.asarray(r.segment_kind)
        a, b = v[:, 0], np.roll(v[:, 0], -1)
        sel = k == SEG_FACET
        lo, hi = np.sort(np.minimum(a[sel], b[sel])), np.sort(np.maximum(a[sel], b[sel]))
        facets += np.searchsorted(lo, xs, side="right") - np.searchsorted(hi, xs, side="left")
        cx = np.sort(a)
        near = (np.searchsorted(cx, xs + _CORNER_CLEARANCE, side="right")
                - np.searchsorted(cx, xs - _CORNER_CLEARANCE, side="left"))
        corners += near > 0
    return facets, corners


def plan_cuts(geometry, width_limit: float, grid: float) -> list:
    """Find the x of the cuts that split the lens into pieces at most ``width_limit`` wide.

    Parameters
    ----------
    geometry : LensGeometry
        Row outlines, metres.
    width_limit : float
        Largest piece width, metres.
    grid : float
        The cuts lie on this grid, metres.

    Returns
    -------
    list of float
        Cut positions, increasing, metres (empty when the lens fits).
    """
    x0 = min(float(np.min(r.vertices[:, 0])) for r in geometry.rows)
    x1 = max(float(np.max(r.vertices[:, 0])) for r in geometry.rows)
    width = x1 - x0
    n = math.ceil(width / width_limit * (1 + 1e-12))
    if n <= 1:
        return []
    step = max(grid, 0.05e-3)
    cuts, prev = [], x0
    for k in range(1, n):
        # the piece before the cut fits, and the rest still fits in the pieces left
        lo = max(x1 - (n - k) * width_limit, prev + step)
        hi = min(prev + width_limit, x1 - step)
        ideal = x0 + k * width / n
        xs = np.rint(np.arange(lo, hi + step / 2, step) / grid) * grid
        xs = xs[(xs >= lo - 1e-12) & (xs <= hi + 1e-12)]
        if len(xs) == 0:
            xs = np.array([np.rint(min(max(ideal, lo), hi) / grid) * grid])
        facets, corners = _facet_cover(geometry, xs)
        # fewest facets cut, then fewest corners at the cut, then nearest the even split
        best = np.lexsort((np.abs(xs - ideal), corners, facets))[0]
        prev = float(xs[best])
        cuts.append(prev)
    return cuts


def _row_groups(geometry, depth_limit):
    """Find the y of cuts between rows so that no group is deeper than ``depth_limit``."""
    rows = sorted(geometry.rows, key=lambda r: r.y_min)
    cuts, start = [], rows[0].y_min
    for r in rows:
        if r.y_max - start > depth_limit * (1 + 1e-12):
            if r.y_min <= start:
                raise GeometryError(
                    f"row {r.row} is {r.height * 1e3:.1f} mm deep, more than the printer's "
                    f"{depth_limit * 1e3:.0f} mm build height"
                )
            cuts.append(r.y_min)
            start = r.y_min
    return cuts


def _pin_holes(geometry, cuts, wall):
    """Pin-hole axes ``[(x, y, z)]`` across the x cuts, and notes for cuts without room."""
    notes, holes = [], []
    y0 = min(r.y_min for r in geometry.rows)
    y1 = max(r.y_max for r in geometry.rows)
    d = PIN_HOLE_DIAMETER
    n_y = max(2, int((y1 - y0) // PIN_SPACING) + 1)
    if y1 - y0 < 2 * (d + wall):
        n_y = 1
    ys = (np.linspace(y0 + d / 2 + wall, y1 - d / 2 - wall, n_y) if n_y > 1
          else np.array([(y0 + y1) / 2]))
    for c in cuts:
        z_floor = bottom_floor(geometry, c - PIN_HOLE_DEPTH, c + PIN_HOLE_DEPTH)
        room = geometry.z_top - z_floor
        if room < d + 2 * wall:
            notes.append(
                f"no alignment pin holes at the cut x = {c * 1e3:.2f} mm: the solid band above "
                f"the prisms is {room * 1e3:.2f} mm thick, a {d * 1e3:g} mm hole needs "
                f"{(d + 2 * wall) * 1e3:.2f} mm; align the pieces on their flat tops"
            )
            continue
        zc = (geometry.z_top + z_floor) / 2
        holes += [(c, float(y), zc) for y in ys]
    return holes, notes


def _to_manifold(mesh):
    import manifold3d

    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.uint64)
    m = manifold3d.Manifold(manifold3d.Mesh64(vert_properties=v, tri_verts=f))
    if m.status() != manifold3d.Error.NoError:
        raise GeometryError(f"manifold3d refuses the lens solid: {m.status()}")
    return m


def split_for_bed(mesh, geometry, process, grid: float):
    """Cut the solid into pieces that fit the printer, with alignment pin holes.

    Parameters
    ----------
    mesh : SolidMesh or trimesh.Trimesh
        The whole lens solid, metres, lens frame.
    geometry : LensGeometry
        Its rows (for the cut positions and the pin holes).
    process : FabricationProcess
        With ``bed_size`` ``(x, y, z)``, metres; ``min_wall`` is the wall around a hole.
    grid : float
        The fabrication grid, metres.

    Returns
    -------
    pieces : list of SolidMesh
        In print orientation, metres: X = lens x, Y = the lens's depth below its flat top
        (``z_top - z``), Z = lens y from the lowest row (rows stacked in the layers),
        each starting at 0; empty when the lens fits the bed whole (then nothing is cut).
    info : dict
        JSON-ready: ``x_cuts_m``, ``y_cuts_m``, ``pin_holes`` (count), ``pin_hole_mm``
        ([diameter, depth per side]), ``pieces`` (per piece ``x_range_m``,
        ``y_range_m``, ``size_mm`` in print orientation, ``volume_m3``, ``triangles``),
        ``notes``.
    """
    import manifold3d

    from .grid import snap_solid
    from .mesh import check_solid
    from .solid import SolidMesh

    bx, by, bz = process.bed_size
    v = np.asarray(mesh.vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    thickness = hi[2] - lo[2]
    if thickness > by:
        raise GeometryError(
            f"the lens is {thickness * 1e3:.1f} mm thick, more than the bed's "
            f"{by * 1e3:.0f} mm across; it cannot be printed standing on its side"
        )
    x_cuts = plan_cuts(geometry, bx, grid)
    y_cuts = _row_groups(geometry, bz)
    info = {"x_cuts_m": x_cuts, "y_cuts_m": y_cuts, "pin_holes": 0,
            "pin_hole_mm": [PIN_HOLE_DIAMETER * 1e3, PIN_HOLE_DEPTH * 1e3], "pieces": [],
            "notes": []}
    if not x_cuts and not y_cuts:
        return [], info
    whole = _to_manifold(mesh)
    holes, notes = _pin_holes(geometry, x_cuts, max(process.min_wall, 0.8e-3))
    info["notes"] += notes
    if holes:
        pin = manifold3d.Manifold.cylinder(2 * PIN_HOLE_DEPTH, PIN_HOLE_DIAMETER / 2,
                                           quality=24, center=True)
        pin = pin.rotate((0.0, 90.0, 0.0))  # its axis along x
        drills = [pin.translate(h) for h in holes]
        whole = whole - manifold3d.Manifold.batch_boolean(drills, manifold3d.OpType.Add)
        info["pin_holes"] = len(holes)
    big = 1.0  # metres: larger than any lens
    xs = [lo[0] - big, *x_cuts, hi[0] + big]
    ys = [lo[1] - big, *y_cuts, hi[1] + big]
    pieces = []
    for j in range(len(ys) - 1):
        for i in range(len(xs) - 1):
            box = manifold3d.Manifold.cube((xs[i + 1] - xs[i], ys[j + 1] - ys[j], 2 * big))
            box = box.translate((xs[i], ys[j], lo[2] - big / 2))
            part = whole ^ box
            out = part.to_mesh64()
            pv = np.asarray(out.vert_properties, dtype=np.float64)[:, :3]
            pf = np.asarray(out.tri_verts, dtype=np.int64)
            if len(pf) == 0:
                continue
            tm, _ = snap_solid(SolidMesh(pv, pf), grid)
            check_solid(tm)
            # print orientation: X = x, Y = z_top - z, Z = y - y_low (a proper rotation
            # about x followed by a shift; grid multiples stay grid multiples)
            p = np.asarray(tm.vertices)
            q = np.column_stack([p[:, 0], -p[:, 2], p[:, 1]])
            q -= q.min(axis=0)
            q = np.rint(q / grid) * grid
            # (x, y, z) -> (x, -z, y) is a rotation (determinant +1): the winding stays
            piece = SolidMesh(q, tm.faces)
            vol = check_solid(piece)
            size = q.max(axis=0)
            if np.any(size > np.array([bx, by, bz]) * (1 + 1e-9)):
                raise GeometryError(
                    f"piece {len(pieces) + 1} is {size[0] * 1e3:.1f} × {size[1] * 1e3:.1f} × "
                    f"{size[2] * 1e3:.1f} mm, larger than the bed"
                )
            pieces.append(piece)
            info["pieces"].append({
                "x_range_m": [float(max(xs[i], lo[0])), float(min(xs[i + 1], hi[0]))],
                "y_range_m": [float(max(ys[j], lo[1])), float(min(ys[j + 1], hi[1]))],
                "size_mm": (size * 1e3).tolist(),
                "volume_m3": float(vol),
                "triangles": int(len(piece.faces)),
            })
    return pieces, info
