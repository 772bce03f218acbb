"""rows.svg and rows.dxf: outlines, sheet layout, holes, labels (exchange.layout/svg/dxf)."""

from __future__ import annotations

import io
import itertools

import ezdxf
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from lxml import etree

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.exchange.dxf import export_dxf
from anaglyph_caustics.exchange.layout import (
    FabricationParameters,
    layout_rows,
    optical_x_range,
)
from anaglyph_caustics.exchange.svg import export_svg
from anaglyph_caustics.testing.geometry import synthetic_geometry

UM = 1e-3  # one micrometre in millimetres
SVG = "{http://www.w3.org/2000/svg}"


def _parse_path(d):
    tok = d.replace("M", " ").replace("L", " ").replace("Z", " ").split()
    return np.array(tok, dtype=float).reshape(-1, 2)


def _expected_mm(row):
    """Row outline in mm, x right and z up, relative to its bounding box corner."""
    v = np.asarray(row.vertices) * 1e3
    return v - v.min(axis=0)


def _svg_outlines(text):
    root = etree.fromstring(text.encode())
    out = {}
    for p in root.iter(SVG + "path"):
        pid = p.get("id")
        if pid.startswith("row") and pid[3:].isdigit():
            uv = _parse_path(p.get("d"))
            # SVG's v grows downwards: z = -v
            xz = np.column_stack([uv[:, 0], -uv[:, 1]])
            out[int(pid[3:])] = xz - xz.min(axis=0)
    return root, out


def _dxf_outlines(text):
    doc = ezdxf.read(io.StringIO(text))
    out = []
    for e in doc.modelspace().query("LWPOLYLINE[layer=='CUT']"):
        assert e.closed
        xy = np.array([(p[0], p[1]) for p in e.get_points("xy")])
        out.append(xy - xy.min(axis=0))
    return doc, out


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n_rows=st.integers(1, 12))
def test_svg_and_dxf_give_the_geometry_outlines_within_a_micrometre(seed, n_rows):
    g = synthetic_geometry(n_rows, 12, seed=seed)
    text = export_svg(g)
    root, svg = _svg_outlines(text)
    assert sorted(svg) == sorted(r.row for r in g.rows)
    for r in g.rows:
        exp = _expected_mm(r)
        assert svg[r.row].shape == exp.shape
        np.testing.assert_allclose(svg[r.row], exp, atol=UM)
    doc, dxf = _dxf_outlines(export_dxf(g))
    assert len(dxf) == len(g.rows)
    rows = sorted(g.rows, key=lambda r: r.row)  # the layout keeps row order
    for r, got in zip(rows, dxf, strict=True):
        np.testing.assert_allclose(got, _expected_mm(r), atol=UM)


def test_svg_units_are_true_millimetres():
    g = synthetic_geometry(3, 5, seed=1)
    root = etree.fromstring(export_svg(g, FabricationParameters(sheet_width_mm=500,
                                                                sheet_height_mm=300)).encode())
    assert root.get("width") == "500.0000mm"
    assert root.get("height") == "300.0000mm"
    assert [float(x) for x in root.get("viewBox").split()] == [0, 0, 500, 300]
    for p in root.iter(SVG + "path", SVG + "circle"):
        style = p.getparent()
        assert style.get("fill") == "none"
        assert float(style.get("stroke-width")) <= 0.025


def test_dxf_header_units_and_layers():
    g = synthetic_geometry(3, 5, seed=1)
    doc, _ = _dxf_outlines(export_dxf(g, FabricationParameters(bolt_diameter_mm=3.2)))
    assert not doc.audit().has_errors
    assert doc.header["$INSUNITS"] == 4
    assert doc.header["$MEASUREMENT"] == 1
    layers = {e.dxf.layer for e in doc.modelspace()}
    assert {"CUT", "ENGRAVE"} <= layers
    assert len(doc.modelspace().query("CIRCLE[layer=='CUT']")) == 2 * len(g.rows)
    texts = sorted(e.dxf.text for e in doc.modelspace().query("TEXT"))
    assert texts == sorted(str(r.row) for r in g.rows)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n_rows=st.integers(2, 60),
       w=st.floats(120, 700), h=st.floats(40, 400), spacing=st.floats(0, 5))
def test_parts_never_overlap_and_stay_on_their_sheet(seed, n_rows, w, h, spacing):
    g = synthetic_geometry(n_rows, 6, seed=seed)
    p = FabricationParameters(sheet_width_mm=w, sheet_height_mm=h, spacing_mm=spacing,
                              sheet_margin_mm=3.0)
    lay = layout_rows(g, p)
    polys = [shapely.Polygon(pt.outline) for pt in lay.parts]
    for pt, poly in zip(lay.parts, polys, strict=True):
        u0 = lay.sheet_origin(pt.sheet)
        sheet = shapely.box(u0 + 3.0, 3.0, u0 + w - 3.0, h - 3.0)
        assert sheet.buffer(1e-9).contains(poly)
    for a, b in itertools.combinations(polys, 2):
        assert a.distance(b) >= spacing - 1e-9


def test_bolt_holes_stay_in_material_outside_the_optical_area():
    g = synthetic_geometry(6, 15, seed=4)
    p = FabricationParameters(bolt_diameter_mm=3.2, bolt_clearance_mm=0.75)
    lay = layout_rows(g, p)
    lo, hi = optical_x_range(g)
    for pt, r in zip(lay.parts, sorted(g.rows, key=lambda r: r.row), strict=True):
        poly = shapely.Polygon(pt.outline)
        x_min = float(r.vertices[:, 0].min()) * 1e3
        u_shift = pt.bbox[0] - 0.0
        assert len(pt.holes) == 2
        for u, v, rad in pt.holes:
            assert rad == pytest.approx(1.6)
            circle = shapely.Point(u, v).buffer(rad + 0.75 - 1e-6, quad_segs=64)
            assert poly.contains(circle)
            x_mm = u - u_shift + x_min  # back to lens x in mm
            assert x_mm + rad <= lo * 1e3 - 0.75 + 1e-9 or x_mm - rad >= hi * 1e3 + 0.75 - 1e-9


def test_holes_that_do_not_fit_say_how_wide_the_margin_must_be():
    g = synthetic_geometry(2, 8, seed=0, margin=0.003)
    with pytest.raises(InputError, match=r"at least 4\.70 mm wide"):
        layout_rows(g, FabricationParameters(bolt_diameter_mm=3.2))
    g = synthetic_geometry(2, 8, seed=0)
    with pytest.raises(InputError, match="do not fit"):
        layout_rows(g, FabricationParameters(bolt_diameter_mm=3.2, bolt_depth_mm=0.5))


def test_kerf_offsets_outlines_outward_by_half_the_kerf():
    g = synthetic_geometry(2, 10, seed=5)
    plain = layout_rows(g)
    kerf = layout_rows(g, FabricationParameters(kerf_mm=0.2))
    for a, b in zip(plain.parts, kerf.parts, strict=True):
        pa, pb = shapely.Polygon(a.outline), shapely.Polygon(b.outline)
        # same part frame: align the bounding boxes' corners, shifted by half the kerf
        pa = shapely.affinity.translate(pa, b.bbox[0] - a.bbox[0] + 0.1,
                                        b.bbox[1] - a.bbox[1] + 0.1)
        assert pb.contains(pa)
        # every outline point of the kerf part lies 0.1 mm from the designed outline
        # (mitred corners lie farther, never nearer)
        d = [pa.exterior.distance(shapely.Point(q)) for q in b.outline]
        assert min(d) == pytest.approx(0.1, abs=1e-9)
        # area grows by about perimeter × kerf / 2
        assert pb.area - pa.area == pytest.approx(pa.length * 0.1, rel=0.05)


def test_labels_and_marks_are_engraved_in_the_left_margin():
    g = synthetic_geometry(4, 10, seed=2)
    lay = layout_rows(g)
    lo, _ = optical_x_range(g)
    for pt, r in zip(lay.parts, sorted(g.rows, key=lambda r: r.row), strict=True):
        assert pt.label is not None and pt.label[3] == str(r.row)
        margin_u = pt.bbox[0] + (lo - r.vertices[:, 0].min()) * 1e3
        assert np.all(pt.mark[:, 0] < margin_u)
        # the mark points up, to the flat top (smaller v)
        assert pt.mark[2, 1] < pt.mark[0, 1]
        assert shapely.Polygon(pt.outline).contains(shapely.Polygon(pt.mark))
    text = export_svg(g, FabricationParameters(engrave_labels=False))
    assert "<text" not in text and "-mark" not in text


def test_row_longer_than_the_sheet_is_refused():
    g = synthetic_geometry(2, 5, seed=0, width=0.7)
    with pytest.raises(InputError, match=r"row 0 is 720\.0 × .* 600 × 400 mm"):
        export_svg(g)


def test_several_sheets_side_by_side_and_one_per_file():
    g = synthetic_geometry(40, 4, seed=0)
    p = FabricationParameters(sheet_width_mm=100, sheet_height_mm=60, sheet_gap_mm=10)
    lay = layout_rows(g, p)
    assert lay.n_sheets > 1
    root = etree.fromstring(export_svg(g, p).encode())
    w = lay.n_sheets * 100 + (lay.n_sheets - 1) * 10
    assert root.get("width") == f"{w:.4f}mm"
    layers = [e for e in root if e.tag == SVG + "g"]
    assert len(layers) == lay.n_sheets
    one = etree.fromstring(export_svg(g, p, sheet=1).encode())
    assert one.get("width") == "100.0000mm"
    n1 = sum(1 for pt in lay.parts if pt.sheet == 1)
    assert len([e for e in one.iter(SVG + "path") if e.get("id")[3:].isdigit()]) == n1


@pytest.mark.parametrize("kw", [
    {"sheet_width_mm": 0}, {"sheet_height_mm": -1}, {"kerf_mm": float("nan")},
    {"bolt_diameter_mm": -3}, {"spacing_mm": "2"}, {"formats": ("svg", "step")},
    {"formats": "svg"}, {"sheet_margin_mm": 300}, {"label_height_mm": 0},
    {"bolt_depth_mm": 0}, {"engrave_labels": 1},
])
def test_bad_parameters_raise_input_error(kw):
    with pytest.raises(InputError):
        FabricationParameters(**kw)


def test_parameters_to_dict_and_outputs_are_deterministic():
    p = FabricationParameters(formats=("STL", "svg", "stl"))
    assert p.formats == ("stl", "svg")
    d = p.to_dict()
    assert d["sheet_width_mm"] == 600 and d["formats"] == ["stl", "svg"]
    g = synthetic_geometry(3, 8, seed=9)
    assert export_svg(g) == export_svg(g)
    assert export_dxf(g) == export_dxf(g)


def test_dxf_bytes_do_not_depend_on_the_hash_seed():
    # ezdxf gathers its CLASS entries in a set: without sorting them the order (and so
    # the bytes) changed with PYTHONHASHSEED from one process to the next
    import hashlib
    import os
    import subprocess
    import sys

    code = ("import hashlib, sys\n"
            "from anaglyph_caustics.exchange.dxf import export_dxf\n"
            "from anaglyph_caustics.testing.geometry import synthetic_geometry\n"
            "sys.stdout.write(hashlib.sha256(export_dxf(synthetic_geometry(2, 4, seed=5))"
            ".encode()).hexdigest())\n")
    digests = set()
    for seed in ("1", "5", "6", "7"):  # 1 and 6 vs 5 and 7 differed before the fix
        env = dict(os.environ, PYTHONHASHSEED=seed)
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, check=True)
        digests.add(out.stdout.strip())
    assert len(digests) == 1
    assert len(next(iter(digests))) == len(hashlib.sha256().hexdigest())
