"""``rows.dxf``: the row outlines as closed LWPOLYLINEs, in millimetres (ezdxf).

Same layout as ``rows.svg`` (all sheets side by side) with the y axis upwards as DXF
expects: a point at sheet position (u, v) of the SVG is at ``(u, H - v)`` here, so both
files show the same picture. Header ``$INSUNITS = 4`` (mm) and ``$MEASUREMENT = 1``
(metric). Layers: ``CUT`` (red, ACI 1: outlines as closed LWPOLYLINEs, bolt holes as
CIRCLEs), ``ENGRAVE`` (blue, ACI 5: row numbers as TEXT, orientation marks as closed
LWPOLYLINEs) and ``SHEETS`` (grey, ACI 8, not to be cut: the sheet borders, for
orientation only; switch the layer off in the laser software).
"""

from __future__ import annotations

import io

from ..geometry_types import LensGeometry
from .layout import FabricationParameters, SheetLayout, layout_rows

__all__ = ["export_dxf", "dxf_from_layout"]


def dxf_from_layout(layout: SheetLayout) -> str:
    """DXF (R2010) text of a layout, millimetres.

    Parameters
    ----------
    layout : SheetLayout

    Returns
    -------
    str
    """
    import ezdxf

    # fixed time stamps and GUIDs: the same lens gives the same bytes
    old = ezdxf.options.write_fixed_meta_data_for_testing
    ezdxf.options.write_fixed_meta_data_for_testing = True
    try:
        return _build(ezdxf.new("R2010", setup=False), layout)
    finally:
        ezdxf.options.write_fixed_meta_data_for_testing = old


def _build(doc, layout):
    doc.header["$INSUNITS"] = 4
    doc.header["$MEASUREMENT"] = 1
    doc.layers.add("CUT", color=1)
    doc.layers.add("ENGRAVE", color=5)
    doc.layers.add("SHEETS", color=8)
    msp = doc.modelspace()
    H = layout.sheet_height_mm
    for s in range(layout.n_sheets):
        u0 = layout.sheet_origin(s)
        msp.add_lwpolyline(
            [(u0, 0), (u0 + layout.sheet_width_mm, 0), (u0 + layout.sheet_width_mm, H), (u0, H)],
            close=True, dxfattribs={"layer": "SHEETS"},
        )
    for pt in layout.parts:
        pts = pt.outline.copy()
        pts[:, 1] = H - pts[:, 1]
        _add_closed_polyline(msp, pts, "CUT")
        for u, v, r in pt.holes:
            msp.add_circle((u, H - v), r, dxfattribs={"layer": "CUT"})
        if pt.mark is not None:
            m = pt.mark.copy()
            m[:, 1] = H - m[:, 1]
            msp.add_lwpolyline(m.tolist(), format="xy", close=True,
                               dxfattribs={"layer": "ENGRAVE"})
        if pt.label is not None:
            u, v, h, text = pt.label
            msp.add_text(text, height=h, dxfattribs={"layer": "ENGRAVE", "insert": (u, H - v)})
    buf = io.StringIO()
    doc.write(buf)
    return buf.getvalue()


def _add_closed_polyline(msp, pts, layer):
    """Closed LWPOLYLINE of (N, 2) points; the vertex array is filled in one step."""
    import numpy as np

    pl = msp.add_lwpolyline([], close=True, dxfattribs={"layer": layer})
    pl.lwpoints.values = np.column_stack([pts, np.zeros((len(pts), 3))])
    return pl


def export_dxf(geometry: LensGeometry, params: FabricationParameters | None = None) -> str:
    """``rows.dxf`` of a lens as text (millimetres).

    Parameters
    ----------
    geometry : LensGeometry
    params : FabricationParameters, optional

    Returns
    -------
    str
    """
    return dxf_from_layout(layout_rows(geometry, params))
