"""The row outlines of the built-in examples, designed by design.design (integration)."""

from __future__ import annotations

import numpy as np
import pytest
from test_geometry import LANDING_TOL, check_outline, trace_facets

from anaglyph_caustics import design as design_mod
from anaglyph_caustics import examples
from anaglyph_caustics.geometry import GeometryParameters, build_geometry
from anaglyph_caustics.parameters import DesignParameters, Setup


def _example_design(name, width):
    inten, cue, info = examples.load_example(name, width=width)
    s = info["suggested_setup"]
    params = DesignParameters(setup=Setup(s["screen_distance_m"], s["pixel_size_m"],
                                          s["row_height_m"]))
    return design_mod.design(inten, cue, params, cue_kind=info["cue_kind"])


@pytest.fixture(scope="module")
def planes():
    return _example_design("planes", None)  # default 120 × 80, p_s ≈ 1.7 mm


def test_subdivision_error_of_built_in_examples(planes):
    """The paper's bound (< 1.1 % of the disparity range) on examples with ~1-2 mm pixels."""
    moto = _example_design("motorcycle", 100)  # p_s = 2 mm
    for design in (planes, moto):
        geo = build_geometry(design, GeometryParameters(profile="single-curved"))
        err = geo.reports["subdivision_disparity_error"]
        assert 0 < err["max"] < 0.011
        assert geo.reports["landing_error_m"]["max"] < LANDING_TOL
        # planar prisms reproduce the design's own disparity
        flat = build_geometry(design, GeometryParameters(profile="planar"))
        assert flat.reports["subdivision_disparity_error"]["max"] < 1e-9


@pytest.mark.parametrize("alignment", ["common-height", "threshold", "thick"])
def test_example_outlines_are_valid_and_light_reaches_its_pixel(planes, alignment):
    params = GeometryParameters(alignment=alignment)
    geo = build_geometry(planes, params)
    sub = planes  # check a few rows fully (the O(n²) test is skipped for long rows)
    check_outline(geo, sub, params)
    rows = set(range(0, planes.shape[0], 16))
    few = type(geo)(tuple(r for r in geo.rows if r.row in rows), geo.z_top)
    for _, c, x_red, x_cyan, blocked in trace_facets(few, planes):
        assert not blocked
        assert abs(0.5 * (x_red + x_cyan) - planes.pixel_x[c]) < LANDING_TOL
    assert np.isfinite(geo.reports["lens_thickness_m"])
