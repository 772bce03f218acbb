"""``rows.svg``: the row outlines on laser-cutter sheets, in true millimetres.

One ``<svg>`` with ``width="…mm" height="…mm"`` and a matching ``viewBox`` in millimetres,
so Inkscape and laser software import it at true size. Sheets lie side by side (see
:mod:`.layout`); every sheet is an Inkscape layer ``<g id="sheet01">`` holding a
``<g id="sheet01-cut">`` group (red #FF0000 hairlines: one closed ``<path>`` per row
outline, one ``<circle>`` per bolt hole) and a ``<g id="sheet01-engrave">`` group (blue
#0000FF: row number as ``<text>`` and a closed triangular orientation mark). Strokes are
0.01 mm wide, fill none.
"""

from __future__ import annotations

from ..geometry_types import LensGeometry
from .layout import FabricationParameters, SheetLayout, layout_rows
from .mesh_io import fixed_text

__all__ = ["export_svg", "svg_from_layout"]

CUT = "#FF0000"
ENGRAVE = "#0000FF"
STROKE_MM = 0.01


def _path_d(ring, decimals=4) -> str:
    """``M x y L x y ... Z`` of a closed ring (mm; 4 decimals, 0.1 µm, unless on a grid)."""
    text = fixed_text((" L", " ", ""), ring, decimals)
    return "M" + text[2:] + " Z"


def svg_from_layout(layout: SheetLayout, *, sheet: int | None = None) -> str:
    """SVG text of a layout: all sheets side by side, or only ``sheet`` (0-based).

    Parameters
    ----------
    layout : SheetLayout
    sheet : int, optional
        Write only this sheet, with the drawing's origin at its left edge.

    Returns
    -------
    str
    """
    sheets = range(layout.n_sheets) if sheet is None else [sheet]
    if sheet is None:
        width, u_shift = layout.width_mm, 0.0
    else:
        width, u_shift = layout.sheet_width_mm, layout.sheet_origin(sheet)
    height = layout.sheet_height_mm
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>\n',
        '<svg xmlns="http://www.w3.org/2000/svg" '
        'xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape" version="1.1" '
        f'width="{width:.4f}mm" height="{height:.4f}mm" '
        f'viewBox="0 0 {width:.4f} {height:.4f}">\n',
        "<!-- anaglyph-caustics lens rows; units: millimetres; red = cut, blue = engrave; "
        "flat top (light side) up, the triangle marks the left end -->\n",
    ]
    by_sheet = {}
    for pt in layout.parts:
        by_sheet.setdefault(pt.sheet, []).append(pt)
    style_cut = f'fill="none" stroke="{CUT}" stroke-width="{STROKE_MM}"'
    style_eng = f'fill="none" stroke="{ENGRAVE}" stroke-width="{STROKE_MM}"'
    for s in sheets:
        name = f"sheet{s + 1:02d}"
        out.append(f'<g id="{name}" inkscape:groupmode="layer" inkscape:label="{name}"'
                   + (f' transform="translate({-u_shift:.4f} 0)"' if u_shift else "") + ">\n")
        parts = by_sheet.get(s, [])
        out.append(f'<g id="{name}-cut" {style_cut}>\n')
        for pt in parts:
            out.append(f'<path id="row{pt.row:04d}" d="{_path_d(pt.outline, layout.decimals)}"/>\n')
            for k, (u, v, r) in enumerate(pt.holes):
                out.append(f'<circle id="row{pt.row:04d}-hole{k}" cx="{u:.4f}" cy="{v:.4f}" '
                           f'r="{r:.4f}"/>\n')
        out.append("</g>\n")
        out.append(f'<g id="{name}-engrave" {style_eng}>\n')
        for pt in parts:
            if pt.mark is not None:
                out.append(f'<path id="row{pt.row:04d}-mark" d="{_path_d(pt.mark)}"/>\n')
            if pt.label is not None:
                u, v, h, text = pt.label
                out.append(
                    f'<text id="row{pt.row:04d}-label" x="{u:.4f}" y="{v:.4f}" '
                    f'font-family="sans-serif" font-size="{h / 0.7:.4f}" fill="{ENGRAVE}" '
                    f'stroke="none">{text}</text>\n'
                )
        out.append("</g>\n</g>\n")
    out.append("</svg>\n")
    return "".join(out)


def export_svg(geometry: LensGeometry, params: FabricationParameters | None = None, *,
               sheet: int | None = None) -> str:
    """``rows.svg`` of a lens as text (millimetres).

    Parameters
    ----------
    geometry : LensGeometry
    params : FabricationParameters, optional
    sheet : int, optional
        Only this sheet (0-based); default all sheets side by side.

    Returns
    -------
    str
    """
    return svg_from_layout(layout_rows(geometry, params), sheet=sheet)
