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
from collections import OrderedDict

import numpy as np

from ..geometry_types import LensGeometry
from .layout import FabricationParameters, SheetLayout, layout_rows
from .mesh_io import fixed_text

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
    points_class = _fast_points_class(layout.decimals if layout.grid_mm is not None else 6)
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
        _add_closed_polyline(msp, pts, "CUT", points_class)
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
    # ezdxf collects the required CLASS entries from a set, so their order followed the
    # string hash seed of the process; register them now, in sorted order, so that the
    # same lens gives the same bytes in every process
    doc.classes.add_required_classes(doc.dxfversion)
    doc.classes.classes = OrderedDict(sorted(doc.classes.classes.items()))
    buf = io.StringIO()
    doc.write(buf)
    return buf.getvalue()


class _RawTags:
    """Pre-formatted DXF text standing in for a run of tags (text tag writer only)."""

    __slots__ = ("text",)

    def __init__(self, text):
        self.text = text

    def dxfstr(self) -> str:
        """Return the DXF text of the whole run."""
        return self.text


def _fast_points_class(decimals=6):
    """LWPOLYLINE vertex store whose DXF export is formatted in one step.

    ezdxf writes every vertex as two tag objects (about 15 µs each): a lens of 400 rows
    with ~4,000 vertices per row took 20 s. This subclass of ezdxf's own vertex array
    gives the writer one pre-formatted string of group codes 10/20 with 6 decimals (1 nm,
    fixed-point numba formatter)
    instead. It relies on ``LWPolyline.export_entity`` writing ``lwpoints.dxftags()``
    through the text tag writer (ezdxf 1.x); the read-back test catches a change.
    """
    from ezdxf.entities.lwpolyline import LWPolylinePoints

    class _PackedPoints(LWPolylinePoints):
        __slots__ = ()

        def dxftags(self):
            xy = self.values[:, :2]
            if len(xy) == 0:
                return []
            text = fixed_text((" 10\n", "\n 20\n", "\n"), xy, decimals)
            return [_RawTags(text)]

    return _PackedPoints


def _add_closed_polyline(msp, pts, layer, points_class):
    """Add a closed LWPOLYLINE of (N, 2) points (mm) on ``layer``."""
    pl = msp.add_lwpolyline([], close=True, dxfattribs={"layer": layer})
    store = points_class()
    store.values = np.column_stack([pts, np.zeros((len(pts), 3))])
    pl.lwpoints = store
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
