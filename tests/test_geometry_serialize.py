"""Round trip of LensGeometry through geometry_to_dict / JSON / geometry_from_dict."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from geometry_designs import make_design

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.geometry import (
    GeometryParameters,
    build_geometry,
    geometry_from_dict,
    geometry_to_dict,
)


def assert_same(a, b):
    """Exact equality of two report/parameter trees (NaN equals NaN)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)  # NaN == NaN here, bit-exact otherwise
    elif isinstance(a, (list, tuple)):
        assert list(a) == list(b)
    else:
        assert a == b and type(a) is type(b)


@pytest.mark.parametrize("alignment", ["common-height", "threshold", "thick"])
def test_round_trip_through_json_is_exact(alignment):
    design = make_design((3, 9), seed=21, empty_rows=(2,))
    geo = build_geometry(design, GeometryParameters(alignment=alignment,
                                                    thickness_threshold=math.inf))
    d = geometry_to_dict(geo)
    text = json.dumps(d, allow_nan=False)  # strict JSON: NaN was written as null
    back = geometry_from_dict(json.loads(text))
    assert back.z_top == geo.z_top
    assert len(back.rows) == len(geo.rows)
    for ra, rb in zip(geo.rows, back.rows, strict=True):
        assert ra.row == rb.row and ra.y_min == rb.y_min and ra.y_max == rb.y_max
        np.testing.assert_array_equal(ra.vertices, rb.vertices)
        assert rb.vertices.dtype == np.float64
        np.testing.assert_array_equal(ra.segment_kind, rb.segment_kind)
        assert rb.segment_kind.dtype == ra.segment_kind.dtype
        np.testing.assert_array_equal(ra.segment_pixel, rb.segment_pixel)
        assert rb.segment_pixel.dtype == ra.segment_pixel.dtype
    assert_same(geo.parameters, back.parameters)
    assert_same(geo.reports, back.reports)
    # deterministic: the same geometry gives the same text, twice
    assert json.dumps(geometry_to_dict(back), allow_nan=False) == text
    assert GeometryParameters.from_dict(d["parameters"]) == GeometryParameters(
        alignment=alignment, thickness_threshold=math.inf)


def test_dict_has_what_lens_json_needs():
    design = make_design((2, 6), seed=22)
    geo = build_geometry(design)
    d = geometry_to_dict(geo)
    for key in ("z_top_m", "lens_width_m", "lens_depth_m", "lens_thickness_m", "x_range_m",
                "rows", "parameters", "reports", "segment_kinds"):
        assert key in d
    assert d["segment_kinds"]["1"] == "facet"
    row = d["rows"][0]
    n = len(row["x_m"])
    assert len(row["z_m"]) == len(row["segment_kind"]) == len(row["segment_pixel"]) == n
    np.testing.assert_array_equal(np.column_stack([row["x_m"], row["z_m"]]), geo.rows[0].vertices)
    fac = d["reports"]["facets"]
    n_fac = sum(np.count_nonzero(np.array(r["segment_kind"]) == 1) for r in d["rows"])
    assert len(fac["landing_x"]) == len(fac["disparity"]) == n_fac
    xr = d["reports"]["pixel_facet_x_range"]
    assert xr["shape"] == [2, 6]
    lo = np.array(xr["x_min_m"], dtype=object).reshape(2, 6)
    # inactive pixels are null, active ones numbers (row-major)
    assert (lo[~design.active] == None).all()  # noqa: E711
    assert all(isinstance(x, float) for x in lo[design.active])
    hi = np.array(xr["x_max_m"], dtype=float).reshape(2, 6)
    act = design.active
    np.testing.assert_allclose(hi[act], (design.prism_x + 0.5 * design.prism_width)[act],
                               atol=1e-12)


def test_bad_dictionaries_are_refused():
    with pytest.raises(InputError, match="format"):
        geometry_from_dict({"rows": []})
    d = geometry_to_dict(build_geometry(make_design((1, 3), seed=1)))
    d["version"] = 99
    with pytest.raises(InputError, match="version"):
        geometry_from_dict(d)
    with pytest.raises(InputError, match="LensGeometry"):
        geometry_to_dict({"rows": []})
