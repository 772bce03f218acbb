"""Row parts in millimetres and their placement on laser-cutter sheets.

Every lens row becomes one flat part: its outline (x, z) is converted to millimetres
relative to the row's bounding box, with x to the right and the flat top (light side) up,
optionally offset outward by half the kerf, given bolt holes in its end margins and an
engraved label. The parts are then packed on sheets by a shelf (strip) packing in row
order, so that the rows come off the cutter in assembly order.

Sheet coordinates are SVG-like: millimetres, origin at the sheet's top-left corner, u to
the right and v downwards. All sheets of a lens lie side by side in one drawing, sheet
``s`` (0-based) at ``u in [s (W + gap), s (W + gap) + W]``. The DXF writer flips v to the
DXF's upward y (``y = H - v``) so both files show the same picture.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import shapely

from .._choices import DEFAULT_FORMATS, FORMATS
from ..errors import InputError
from ..geometry_types import SEG_FACET, LensGeometry

__all__ = ["FabricationParameters", "DEFAULT_FORMATS", "FORMATS", "Part", "SheetLayout",
           "layout_rows", "bottom_floor", "optical_x_range"]

#: Widest kerf accepted, mm: laser cuts in acrylic are 0.1-0.5 mm wide.
MAX_KERF_MM = 2.0


def _positive(name, value, *, zero_ok=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not zero_ok):
        need = "zero or a positive" if zero_ok else "a positive"
        raise InputError(f"{name} must be {need} number of millimetres, got {value!r}")


@dataclass(frozen=True)
class FabricationParameters:
    """How the fabrication files are laid out (all lengths in millimetres).

    Parameters
    ----------
    sheet_width_mm, sheet_height_mm : float
        Size of one laser-cutter sheet (default 600 × 400 mm).
    spacing_mm : float
        Gap between neighbouring parts on a sheet (default 2 mm).
    sheet_margin_mm : float
        Empty border kept along the sheet's edges (default 5 mm).
    sheet_gap_mm : float
        Gap between consecutive sheets drawn side by side in ``rows.svg`` / ``rows.dxf``
        (default 20 mm).
    kerf_mm : float or None
        Width of the cut. ``None`` (default) takes the fabrication process's kerf (the
        laser preset's 0.3 mm beam diameter; 0 without a process); 0 writes the outlines
        as designed; > 0 offsets every outline outward by ``kerf_mm / 2`` (mitred
        corners) and shrinks hole radii by the same amount, so the cut parts come out at
        their designed size.
    bolt_diameter_mm : float
        Diameter of the holes for the bolts that hold the stacked rows together, e.g.
        3.2 mm (clearance for M3); 0 (default) for no holes, because the default geometry
        (about 3 mm thick, 5 mm end margins) has no room for them. One hole in each end
        margin, at the same place in every row, centred between the row's end and the
        optical area (the x-range of all prism facets).
    bolt_depth_mm : float or None
        Depth of the hole centres below the flat top; ``None`` (default) centres them
        between the top and the highest bottom point of any row at the hole.
    bolt_clearance_mm : float
        Least material kept between a hole and the optical area, the row's end or its
        bottom (default 0.75 mm).
    engrave_labels : bool
        Engrave the row number and an orientation mark into the left end margin
        (default True).
    label_height_mm : float
        Largest cap height of the engraved numbers (default 2 mm; made smaller to fit
        the margin).
    formats : tuple of str
        Files to write, from :data:`FORMATS` (default :data:`DEFAULT_FORMATS`: svg, dxf,
        stl and 3mf; ply and obj on request).

    Examples
    --------
    >>> from anaglyph_caustics import FabricationParameters
    >>> FabricationParameters(sheet_width_mm=1000.0, sheet_height_mm=600.0).sheet_width_mm
    1000.0
    """

    sheet_width_mm: float = 600.0
    sheet_height_mm: float = 400.0
    spacing_mm: float = 2.0
    sheet_margin_mm: float = 5.0
    sheet_gap_mm: float = 20.0
    kerf_mm: float | None = None
    bolt_diameter_mm: float = 0.0
    bolt_depth_mm: float | None = None
    bolt_clearance_mm: float = 0.75
    engrave_labels: bool = True
    label_height_mm: float = 2.0
    formats: tuple = DEFAULT_FORMATS

    def __post_init__(self):
        _positive("sheet width", self.sheet_width_mm)
        _positive("sheet height", self.sheet_height_mm)
        _positive("part spacing", self.spacing_mm, zero_ok=True)
        _positive("sheet margin", self.sheet_margin_mm, zero_ok=True)
        _positive("sheet gap", self.sheet_gap_mm, zero_ok=True)
        if self.kerf_mm is not None:
            _positive("kerf", self.kerf_mm, zero_ok=True)
            if self.kerf_mm > MAX_KERF_MM:
                raise InputError(
                    f"kerf {self.kerf_mm} mm is wider than any laser cut (0.1-0.5 mm is usual); "
                    f"give the width of the cut in millimetres, at most {MAX_KERF_MM:g}"
                )
        _positive("bolt hole diameter", self.bolt_diameter_mm, zero_ok=True)
        if self.bolt_depth_mm is not None:
            _positive("bolt hole depth", self.bolt_depth_mm)
        _positive("bolt hole clearance", self.bolt_clearance_mm, zero_ok=True)
        _positive("label height", self.label_height_mm)
        if not isinstance(self.engrave_labels, bool):
            raise InputError("engrave_labels must be True or False")
        if 2 * self.sheet_margin_mm >= min(self.sheet_width_mm, self.sheet_height_mm):
            raise InputError(
                f"sheet margin {self.sheet_margin_mm} mm leaves no room on a "
                f"{self.sheet_width_mm} × {self.sheet_height_mm} mm sheet; use a smaller margin"
            )
        fm = self.formats
        if isinstance(fm, str) or not all(isinstance(f, str) for f in fm):
            raise InputError(f"formats must be a tuple of names from {FORMATS}, got {fm!r}")
        bad = [f for f in fm if f.lower() not in FORMATS]
        if bad:
            raise InputError(f"unknown fabrication format(s) {bad}; choose from {FORMATS}")
        object.__setattr__(self, "formats", tuple(dict.fromkeys(f.lower() for f in fm)))

    def to_dict(self) -> dict:
        """JSON-ready description (millimetres)."""
        d = asdict(self)
        d["formats"] = list(self.formats)
        return d


@dataclass
class Part:
    """One row on a sheet, in sheet millimetres (u right, v down).

    Attributes
    ----------
    row : int
        Image row index.
    sheet : int
        Sheet number, 0-based.
    outline : ndarray of shape (N, 2)
        The cut outline (closed ring, last vertex joins the first), mm.
    holes : list of (u, v, radius)
        Circles to cut, mm (radius already reduced by half the kerf).
    label : tuple or None
        ``(u, v, height, text)``: baseline start and cap height of the engraved number.
    mark : ndarray of shape (3, 2) or None
        Closed triangle pointing to the flat top, engraved at the left end.
    bbox : tuple
        ``(u0, v0, u1, v1)`` of the cut outline on the sheet, mm.
    """

    row: int
    sheet: int
    outline: np.ndarray
    holes: list = field(default_factory=list)
    label: tuple | None = None
    mark: np.ndarray | None = None
    bbox: tuple = (0.0, 0.0, 0.0, 0.0)


@dataclass
class SheetLayout:
    """All parts and the sheets they lie on."""

    parts: list
    n_sheets: int
    sheet_width_mm: float
    sheet_height_mm: float
    sheet_gap_mm: float
    notes: list = field(default_factory=list)
    grid_mm: float | None = None

    @property
    def decimals(self) -> int:
        """Digits after the point of the written millimetres (4 without a grid)."""
        if self.grid_mm is None:
            return 4
        from .grid import grid_decimals

        return grid_decimals(self.grid_mm)

    @property
    def width_mm(self) -> float:
        """Width of the drawing with all sheets side by side, mm."""
        return self.n_sheets * self.sheet_width_mm + (self.n_sheets - 1) * self.sheet_gap_mm

    def sheet_origin(self, s) -> float:
        """Return the u of sheet ``s``'s left edge in the drawing, mm."""
        return s * (self.sheet_width_mm + self.sheet_gap_mm)


def optical_x_range(geometry: LensGeometry):
    """x-range of all prism facet segments over all rows, metres (or None).

    Light that reaches the screen leaves through the facets; the zigzag between and
    beyond them sends light back, so the end margins outside this range carry no image.
    """
    lo, hi = math.inf, -math.inf
    for r in geometry.rows:
        v = np.asarray(r.vertices, dtype=np.float64)
        k = np.asarray(r.segment_kind)
        sel = np.nonzero(k == SEG_FACET)[0]
        if len(sel):
            xs = np.concatenate([v[sel, 0], v[(sel + 1) % len(v), 0]])
            lo, hi = min(lo, float(xs.min())), max(hi, float(xs.max()))
    return None if lo > hi else (lo, hi)


def bottom_floor(geometry, x_lo: float, x_hi: float) -> float:
    """Highest point of any row's bottom over ``[x_lo, x_hi]``, metres.

    Above it every row is solid across the whole stretch (room for a hole or a pin); the
    column's part below each row's material tops out at that row's bottom.
    """
    column = shapely.box(x_lo, -1e3, x_hi, geometry.z_top)
    z_bot = -math.inf
    for r in geometry.rows:
        below = column.difference(shapely.Polygon(r.vertices))
        for piece in shapely.get_parts(below):
            if piece.area > 0:
                z_bot = max(z_bot, piece.bounds[3])
    return z_bot


def _bolt_holes(geometry, params):
    """Hole centres ``[(x, z), ...]`` (metres) shared by all rows, or [] for none."""
    d = params.bolt_diameter_mm * 1e-3
    if d == 0:
        return []
    c = params.bolt_clearance_mm * 1e-3
    x0 = min(float(np.min(r.vertices[:, 0])) for r in geometry.rows)
    x1 = max(float(np.max(r.vertices[:, 0])) for r in geometry.rows)
    opt = optical_x_range(geometry) or ((x0 + x1) / 2, (x0 + x1) / 2)
    need = d + 2 * c
    left, right = opt[0] - x0, x1 - opt[1]
    if min(left, right) < need:
        raise InputError(
            f"bolt holes of {params.bolt_diameter_mm:g} mm need end margins at least "
            f"{need * 1e3:.2f} mm wide outside the optical area; this lens has "
            f"{left * 1e3:.2f} mm (left) and {right * 1e3:.2f} mm (right): widen the end "
            "margin of the geometry, use smaller bolts or bolt_diameter_mm=0"
        )
    holes = []
    z_top = geometry.z_top
    for xc in ((x0 + opt[0]) / 2, (opt[1] + x1) / 2):
        z_bot = bottom_floor(geometry, xc - d / 2 - c, xc + d / 2 + c)
        if params.bolt_depth_mm is None:
            zc = (z_top + z_bot) / 2
        else:
            zc = z_top - params.bolt_depth_mm * 1e-3
        if zc + d / 2 + c > z_top or zc - d / 2 - c < z_bot:
            have = (z_top - z_bot) * 1e3
            raise InputError(
                f"bolt holes of {params.bolt_diameter_mm:g} mm at depth "
                f"{(z_top - zc) * 1e3:.2f} mm do not fit in the {have:.2f} mm of material "
                f"above the row bottoms at x = {xc * 1e3:.1f} mm (each needs "
                f"{need * 1e3:.2f} mm): use smaller bolts, another bolt_depth_mm or 0"
            )
        holes.append((xc, zc))
    return holes


def _to_mm(vertices, x_min, z_max):
    """Row (x, z) metres → part (u, v) mm, u right from x_min, v down from z_max."""
    v = np.asarray(vertices, dtype=np.float64)
    return np.column_stack([(v[:, 0] - x_min) * 1e3, (z_max - v[:, 1]) * 1e3])


def layout_rows(geometry: LensGeometry, params: FabricationParameters | None = None, *,
                grid_mm: float | None = None):
    """Convert every row to a millimetre part and pack the parts on sheets.

    Parameters
    ----------
    geometry : LensGeometry
        Row outlines, metres.
    params : FabricationParameters, optional
        ``kerf_mm=None`` counts as 0 here (the dispatcher resolves it from the process).
    grid_mm : float, optional
        Put every cut outline's corners on this grid, millimetres (the process's segment
        tolerance; see :mod:`.grid`), before the parts are placed; ``None`` keeps them.

    Returns
    -------
    SheetLayout

    Raises
    ------
    InputError
        If a row does not fit on a sheet or the bolt holes do not fit.
    """
    p = params if params is not None else FabricationParameters()
    if len(geometry.rows) == 0:
        raise InputError("the lens has no rows; build the geometry from a design first")
    holes_m = _bolt_holes(geometry, p)
    rows = sorted(geometry.rows, key=lambda r: r.row)
    half_kerf = (p.kerf_mm or 0.0) / 2
    opt = optical_x_range(geometry)
    parts = []
    notes = []
    for r in rows:
        v = np.asarray(r.vertices, dtype=np.float64)
        x_min, z_max = float(v[:, 0].min()), float(v[:, 1].max())
        ring = _to_mm(v, x_min, z_max)
        if half_kerf > 0:
            poly = shapely.Polygon(ring).buffer(half_kerf, join_style="mitre", mitre_limit=10.0)
            ring = np.asarray(shapely.get_coordinates(poly.exterior))[:-1]
        if grid_mm is not None:
            # corners on the grid; repeated ones dropped (a cutter needs no more: a slit
            # that closes is cut as a line)
            ring = np.rint(ring / grid_mm) * grid_mm
            ring = ring[np.any(ring != np.roll(ring, -1, axis=0), axis=1)]
        holes = [((xc - x_min) * 1e3, (z_max - zc) * 1e3, p.bolt_diameter_mm / 2 - half_kerf)
                 for xc, zc in holes_m]
        label = mark = None
        if p.engrave_labels:
            # the left end margin, from the row's end to the optical area (or a hole)
            room = ((opt[0] if opt else float(v[:, 0].max())) - x_min) * 1e3
            if holes_m:
                room = min(room, holes[0][0] - holes[0][2] - p.bolt_clearance_mm)
            text = str(r.row)
            # mark (an up-pointing triangle of side h) + gap + digits 0.6 h wide each
            h = min(p.label_height_mm, (room - 0.6) / (1.2 + 0.6 * len(text)))
            if h >= 0.5:
                u0, v0 = 0.3 + half_kerf, 0.3 + half_kerf + h
                mark = np.array([[u0, v0], [u0 + h, v0], [u0 + h / 2, v0 - h]])
                label = (u0 + 1.2 * h, v0, h, text)
            else:
                notes.append(f"row {r.row}: no room for an engraved label in the left margin")
        parts.append(Part(row=r.row, sheet=0, outline=ring, holes=holes, label=label,
                          mark=mark))
    _pack(parts, p)
    n_sheets = 1 + max(pt.sheet for pt in parts)
    return SheetLayout(parts=parts, n_sheets=n_sheets, sheet_width_mm=p.sheet_width_mm,
                       sheet_height_mm=p.sheet_height_mm, sheet_gap_mm=p.sheet_gap_mm,
                       notes=notes, grid_mm=grid_mm)


def _pack(parts, p):
    """Shelf packing in row order; moves every part's coordinates onto its sheet."""
    W, H, m, gap = p.sheet_width_mm, p.sheet_height_mm, p.sheet_margin_mm, p.spacing_mm
    sheet, u, v, shelf_h = 0, m, m, 0.0
    for pt in parts:
        lo = pt.outline.min(axis=0)
        hi = pt.outline.max(axis=0)
        w, h = hi - lo
        if w > W - 2 * m or h > H - 2 * m:
            raise InputError(
                f"row {pt.row} is {w:.1f} × {h:.1f} mm, larger than the {W:g} × {H:g} mm "
                f"sheet less its {m:g} mm margins: use a larger sheet"
            )
        if u + w > W - m:  # next shelf
            u, v, shelf_h = m, v + shelf_h + gap, 0.0
        if v + h > H - m:  # next sheet
            sheet, u, v, shelf_h = sheet + 1, m, m, 0.0
        du = sheet * (W + p.sheet_gap_mm) + u - lo[0]
        dv = v - lo[1]
        shift = np.array([du, dv])
        pt.outline = pt.outline + shift
        pt.holes = [(a + du, b + dv, rr) for a, b, rr in pt.holes]
        if pt.label is not None:
            a, b, hh, t = pt.label
            pt.label = (a + du, b + dv, hh, t)
        if pt.mark is not None:
            pt.mark = pt.mark + shift
        pt.sheet = sheet
        pt.bbox = (lo[0] + du, lo[1] + dv, hi[0] + du, hi[1] + dv)
        u += w + gap
        shelf_h = max(shelf_h, h)
