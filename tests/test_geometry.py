"""Tests of the row outlines (geometry.build_geometry).

Every optical check here is computed independently of the package: the refraction is
plain vector Snell's law on the polygon's own segments, and the occlusion and zigzag
tests trace rays against the outline with a brute-force 2-D ray caster written below.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from geometry_designs import make_design
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.geometry import ALIGNMENTS, PROFILES, GeometryParameters, build_geometry
from anaglyph_caustics.geometry_types import (
    SEG_FACET,
    SEG_OTHER,
    SEG_SIDE,
    SEG_TOP,
    SEG_VERTICAL,
    SEG_ZIGZAG,
)

#: Landing of a facet's centre ray: the pieces are solved to machine precision, the
#: outline's coordinates are the solver's own numbers, so 1e-9 m is a loose bound (the
#: residuals seen are ~1e-15 m). Joins closer than 1e-12 m are snapped, which moves a
#: facet end by at most that, i.e. its centre ray by < 1e-12 m.
LANDING_TOL = 1e-9


# ----------------------------------------------------------------------------- helpers


def segments(row):
    v = np.asarray(row.vertices)
    return v, np.roll(v, -1, axis=0)


def outward_normal(a, b):
    e = b - a
    return np.array([e[1], -e[0]]) / np.hypot(*e)


def refract(d, n_out, eta):
    """Vector Snell's law; ``n_out`` points to the side the ray goes to. None at TIR."""
    nn = -n_out  # towards the incident side
    cos_i = -float(np.dot(d, nn))
    sin2_t = eta * eta * (1.0 - cos_i * cos_i)
    if sin2_t > 1.0:
        return None
    return eta * d + (eta * cos_i - math.sqrt(1.0 - sin2_t)) * nn


def reflect(d, n):
    return d - 2.0 * float(np.dot(d, n)) * n


def first_hit(p, d, a, b, skip=-1):
    """Nearest intersection of the ray p + t d (t > 0) with segments a->b (brute force)."""
    e = b - a
    denom = d[0] * e[:, 1] - d[1] * e[:, 0]
    w = a - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom
        u = (w[:, 0] * d[1] - w[:, 1] * d[0]) / denom
    ok = (np.abs(denom) > 1e-300) & (t > 1e-12) & (u >= -1e-12) & (u <= 1 + 1e-12)
    if skip >= 0:
        ok[skip] = False
    if not np.any(ok):
        return None, None
    i = int(np.argmin(np.where(ok, t, np.inf)))
    return i, float(t[i])


def segments_intersect_bruteforce(v):
    """Independent O(n²) test: do any two non-adjacent edges of the closed polygon touch?"""
    n = len(v)
    a = v
    b = np.roll(v, -1, axis=0)

    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    i, j = np.triu_indices(n, k=1)
    adjacent = (j == i + 1) | ((i == 0) & (j == n - 1))
    i, j = i[~adjacent], j[~adjacent]
    scale = np.max(np.abs(v)) + 1.0
    eps = 1e-18 * scale * scale
    o1 = orient(a[i], b[i], a[j])
    o2 = orient(a[i], b[i], b[j])
    o3 = orient(a[j], b[j], a[i])
    o4 = orient(a[j], b[j], b[i])
    proper = (o1 * o2 < -eps) & (o3 * o4 < -eps)

    # touching / collinear overlaps: an endpoint lying on the other segment
    def on_seg(p, q, r, o):
        return (
            (np.abs(o) <= eps)
            & (np.minimum(p[..., 0], q[..., 0]) - 1e-15 <= r[..., 0])
            & (r[..., 0] <= np.maximum(p[..., 0], q[..., 0]) + 1e-15)
            & (np.minimum(p[..., 1], q[..., 1]) - 1e-15 <= r[..., 1])
            & (r[..., 1] <= np.maximum(p[..., 1], q[..., 1]) + 1e-15)
        )

    touch = (
        on_seg(a[i], b[i], a[j], o1)
        | on_seg(a[i], b[i], b[j], o2)
        | on_seg(a[j], b[j], a[i], o3)
        | on_seg(a[j], b[j], b[i], o4)
    )
    return bool(np.any(proper | touch))


def check_outline(geo, design, params):
    """Simplicity, orientation, shared extent and kinds of every row outline."""
    h, w = design.shape
    assert len(geo.rows) == h
    x0, x1 = geo.reports["x_range_m"]
    z_h = design.params.setup.screen_distance
    for r, row in enumerate(geo.rows):
        v = row.vertices
        assert row.row == r
        assert v.shape[1] == 2 and len(row.segment_kind) == len(v) == len(row.segment_pixel)
        ring = shapely.LinearRing(v)
        assert ring.is_simple, f"row {r} is not simple"
        poly = shapely.Polygon(v)
        assert poly.is_valid, shapely.validation.explain_validity(poly)
        assert row.area > 0  # counter-clockwise
        np.testing.assert_allclose(row.area, poly.area, rtol=1e-9)  # shoelace cancellation
        a, b = segments(row)
        lengths = np.hypot(*(b - a).T)
        assert np.all(lengths > 0), "zero-length segment"
        # flat top, vertical sides at the common extent
        top = row.segment_kind == SEG_TOP
        assert top.sum() == 1
        assert np.all(a[top][:, 1] == geo.z_top) and np.all(b[top][:, 1] == geo.z_top)
        assert np.count_nonzero(row.segment_kind == SEG_SIDE) == 2
        assert v[:, 0].min() == x0 and v[:, 0].max() == x1
        # bottom: x never decreases, never below the lowest allowed height
        bottom = v[:-2]
        assert np.all(np.diff(bottom[:, 0]) >= 0)
        assert bottom[:, 1].min() >= z_h - 1e-12
        assert bottom[:, 1].max() <= geo.z_top - params.min_thickness + 1e-15
        vert = row.segment_kind == SEG_VERTICAL
        assert np.all(a[vert][:, 0] == b[vert][:, 0])
        zig = row.segment_kind == SEG_ZIGZAG
        e = (b - a)[zig]
        np.testing.assert_allclose(np.abs(e[:, 0]), np.abs(e[:, 1]), rtol=1e-9, atol=1e-15)
        facet = row.segment_kind == SEG_FACET
        assert np.all(row.segment_pixel[facet] >= 0) and np.all(row.segment_pixel[~facet] == -1)
        assert set(np.unique(row.segment_pixel[facet])) == set(np.nonzero(design.active[r])[0])
        assert row.y_max - row.y_min == pytest.approx(design.params.setup.pixel_height)
        assert 0.5 * (row.y_min + row.y_max) == pytest.approx(design.pixel_y[r])
        if len(v) <= 400:
            assert not segments_intersect_bruteforce(v), f"row {r} self-intersects (O(n²) test)"


def trace_facets(geo, design):
    """For every facet segment: red and cyan centre rays by vector Snell's law.

    Returns per facet (row, column, x_red, x_cyan, blocked) where ``blocked`` says if the
    refracted ray meets the outline again before reaching the screen.
    """
    n_r, n_c = design.n_red, design.n_cyan
    out = []
    down = np.array([0.0, -1.0])
    for row in geo.rows:
        a, b = segments(row)
        for i in np.nonzero(row.segment_kind == SEG_FACET)[0]:
            m = 0.5 * (a[i] + b[i])
            n_out = outward_normal(a[i], b[i])
            xs = []
            blocked = False
            for n in (n_r, n_c):
                t = refract(down, n_out, n)
                assert t is not None
                assert t[1] < 0
                xs.append(m[0] + t[0] * (m[1] / -t[1]))
                j, s = first_hit(m, t, a, b, skip=i)
                if j is not None and m[1] + s * t[1] > 0:
                    blocked = True
            out.append((row.row, row.segment_pixel[i], xs[0], xs[1], blocked))
    return out


# ----------------------------------------------------------------------------- tests


design_settings = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@design_settings
@given(
    seed=st.integers(0, 10_000),
    h=st.integers(1, 3),
    w=st.integers(2, 10),
    profile=st.sampled_from(PROFILES),
    alignment=st.sampled_from(ALIGNMENTS),
    gap_probability=st.floats(0.0, 1.0),
    threshold=st.floats(0.2e-3, 10e-3),
    tooth=st.floats(0.25e-3, 2e-3),
)
def test_outlines_are_simple_ccw_and_light_lands_on_its_pixel(
    seed, h, w, profile, alignment, gap_probability, threshold, tooth
):
    design = make_design((h, w), seed=seed, gap_probability=gap_probability,
                         empty_rows=(1,) if h == 3 else ())
    params = GeometryParameters(profile=profile, alignment=alignment,
                                thickness_threshold=threshold, zigzag_tooth=tooth)
    geo = build_geometry(design, params)
    check_outline(geo, design, params)
    rays = trace_facets(geo, design)
    fac = geo.reports["facets"]
    assert len(rays) == len(fac["row"])
    for k, (r, c, x_red, x_cyan, blocked) in enumerate(rays):
        assert not blocked, f"light of pixel ({r}, {c}) is blocked by the outline"
        assert fac["row"][k] == r and fac["pixel_column"][k] == c
        assert abs(0.5 * (x_red + x_cyan) - fac["landing_x"][k]) < LANDING_TOL
        assert abs((x_cyan - x_red) - fac["disparity"][k]) < LANDING_TOL
        if profile != "double-curved":
            assert abs(0.5 * (x_red + x_cyan) - design.pixel_x[c]) < LANDING_TOL


@pytest.mark.parametrize("alignment", ALIGNMENTS)
def test_planar_common_height_reproduces_the_design_exactly(alignment):
    design = make_design((3, 10), seed=3)
    geo = build_geometry(design, GeometryParameters(profile="planar", alignment=alignment))
    rays = trace_facets(geo, design)
    for r, c, x_red, x_cyan, _ in rays:
        assert abs(0.5 * (x_red + x_cyan) - design.pixel_x[c]) < LANDING_TOL
        if alignment == "common-height":
            # the design's own prism: Eqs. 1-5 at z_h, facet width w_p
            assert abs((x_cyan - x_red) - design.designed_disparity[r, c]) < LANDING_TOL
    if alignment == "common-height":
        assert geo.reports["subdivision_disparity_error"]["max"] < 1e-9
        assert geo.reports["disparity_error"]["max"] < 1e-9


def _prism_segments(row):
    """Per pixel column: (indices of its facet segments)."""
    out = {}
    for i in np.nonzero(row.segment_kind == SEG_FACET)[0]:
        out.setdefault(int(row.segment_pixel[i]), []).append(i)
    return out


def test_common_height_puts_every_prism_lowest_point_at_z_h():
    design = make_design((3, 12), seed=5)
    z_h = design.params.setup.screen_distance
    for profile in PROFILES:
        geo = build_geometry(design, GeometryParameters(profile=profile))
        for row in geo.rows:
            a, b = segments(row)
            for idx in _prism_segments(row).values():
                zmin = min(a[idx][:, 1].min(), b[idx][:, 1].min())
                assert abs(zmin - z_h) < 1e-12


def test_thick_alignment_has_no_vertical_step_between_touching_prisms():
    design = make_design((3, 12), seed=6, gap_probability=0.3)
    z_h = design.params.setup.screen_distance
    for profile in ("planar", "single-curved"):
        geo = build_geometry(design, GeometryParameters(profile=profile, alignment="thick"))
        for row in geo.rows:
            k = row.segment_kind
            nxt = np.roll(k, -1)
            prv = np.roll(k, 1)
            # no vertical segment with a facet on both sides
            assert not np.any((k == SEG_VERTICAL) & (nxt == SEG_FACET) & (prv == SEG_FACET))
            if np.any(k == SEG_FACET):
                a, _ = segments(row)
                fz = a[k == SEG_FACET][:, 1]
                assert fz.min() >= z_h - 1e-12
        # the whole row is one group: its lowest point is at z_h
        lows = [min(segments(r)[0][r.segment_kind == SEG_FACET][:, 1].min(),
                    segments(r)[1][r.segment_kind == SEG_FACET][:, 1].min())
                for r in geo.rows if np.any(r.segment_kind == SEG_FACET)]
        np.testing.assert_allclose(lows, z_h, atol=1e-12)


def _bottom_span(row):
    v = row.vertices[:-2]
    return v[:, 1].max() - v[:, 1].min()


def test_threshold_alignment_lies_between_common_height_and_thick():
    design = make_design((4, 14), seed=7, gap_probability=0.2)
    spans = {}
    for alignment in ALIGNMENTS:
        geo = build_geometry(design, GeometryParameters(profile="planar", alignment=alignment,
                                                        thickness_threshold=2e-3))
        spans[alignment] = np.array([_bottom_span(r) for r in geo.rows])
        n_vert = geo.reports["vertical_segments"]
        spans[alignment + "-vert"] = n_vert
    assert np.all(spans["threshold"] <= spans["thick"] + 1e-12)
    assert spans["common-height-vert"] >= spans["threshold-vert"] >= spans["thick-vert"]
    assert spans["thick"].max() > spans["threshold"].max()  # the threshold does something
    # groups: one per prism in (a), one per row with prisms in (c), in between for (b)
    n_rows = int(np.count_nonzero(design.active.any(axis=1)))
    groups = {}
    for alignment in ALIGNMENTS:
        geo = build_geometry(design, GeometryParameters(profile="planar", alignment=alignment,
                                                        thickness_threshold=2e-3))
        groups[alignment] = geo.reports["groups"]
        # independent: the span of every group is at most the span of its row's bottom
        assert geo.reports["group_span_m"]["max"] <= max(_bottom_span(r) for r in geo.rows)
        if alignment == "thick":
            # one group per row: its span is that of the row's facet end points
            spans_rows = []
            for r in geo.rows:
                f = r.segment_kind == SEG_FACET
                if np.any(f):
                    a, b = segments(r)
                    z = np.concatenate([a[f][:, 1], b[f][:, 1]])
                    spans_rows.append(np.ptp(z))
            np.testing.assert_allclose(geo.reports["group_span_m"]["max"], max(spans_rows),
                                       rtol=1e-9)
    assert groups["common-height"] == int(design.active.sum())
    assert groups["common-height"] > groups["threshold"] > groups["thick"] == n_rows
    # an infinite threshold is the thick lens, exactly
    g_inf = build_geometry(design, GeometryParameters(profile="planar", alignment="threshold",
                                                      thickness_threshold=math.inf))
    g_thick = build_geometry(design, GeometryParameters(profile="planar", alignment="thick"))
    for ra, rb in zip(g_inf.rows, g_thick.rows, strict=True):
        np.testing.assert_array_equal(ra.vertices, rb.vertices)


def test_single_curved_prisms_are_convex():
    """Fig. 6: no concave area inside a prism (the polygon turns left along it)."""
    design = make_design((3, 12), seed=8, width_range=(1.0, 2.0))
    for alignment in ALIGNMENTS:
        geo = build_geometry(design, GeometryParameters(alignment=alignment))
        n_multi = 0
        for row in geo.rows:
            a, b = segments(row)
            for idx in _prism_segments(row).values():
                if len(idx) < 2:
                    continue
                n_multi += 1
                e = (b - a)[idx]
                cross = e[:-1, 0] * e[1:, 1] - e[:-1, 1] * e[1:, 0]
                assert np.all(cross > 0), "concave corner inside a curved prism"
        assert n_multi > 10


def test_subdivision_error_on_realistic_designs_is_below_paper_bound():
    """z_h = 0.2 m, p_s = 1 mm, widths up to 2 px, |α| up to 40°: the paper's < 1.1 %."""
    design = make_design((6, 40), seed=11, width_range=(0.3, 2.0), offset=0.08,
                         offset_spread=0.06)
    a = np.abs(design.alpha[design.active])
    assert math.degrees(a.max()) > 35  # the design really uses steep prisms
    geo = build_geometry(design, GeometryParameters(profile="single-curved", subdivisions=8))
    rep = geo.reports["subdivision_disparity_error"]
    # independent: disparity of every piece from vector Snell vs the design's disparity
    d_range = np.ptp(design.target_disparity[design.active])
    err = {}
    for r, c, x_red, x_cyan, _ in trace_facets(geo, design):
        e = abs((x_cyan - x_red) - design.designed_disparity[r, c]) / d_range
        err[(r, c)] = max(err.get((r, c), 0.0), e)
    e = np.array(list(err.values()))
    assert rep["max"] == pytest.approx(e.max(), abs=1e-9)
    assert rep["mean"] == pytest.approx(e.mean(), abs=1e-9)
    per_pixel = geo.reports["pixel_subdivision_error"]
    for (r, c), v in err.items():
        assert per_pixel[r, c] == pytest.approx(v, abs=1e-9)
    assert np.all(np.isnan(per_pixel[~design.active]))
    assert 0 < rep["max"] < 0.011
    # finer pieces cannot make the curved prism's error vanish (it is the curvature's),
    # but every subdivision stays below the bound
    for k in (2, 4, 16):
        g = build_geometry(design, GeometryParameters(subdivisions=k))
        assert g.reports["subdivision_disparity_error"]["max"] < 0.011


def test_double_curved_focuses_at_least_as_well_as_single_curved():
    design = make_design((3, 14), seed=12, width_range=(1.0, 2.0))
    fs = build_geometry(design, GeometryParameters(profile="single-curved")).reports
    fd = build_geometry(design, GeometryParameters(profile="double-curved")).reports
    # double-curved minimises the RMS red/cyan landing error per piece; single-curved is
    # one admissible choice of the same angle, so it cannot be better
    assert fd["focusing_error_m"]["max"] <= fs["focusing_error_m"]["max"] * (1 + 1e-9)
    assert fd["focusing_error_m"]["mean"] <= fs["focusing_error_m"]["mean"] * (1 + 1e-9)


def trace_in_glass(row, p, d, n, max_bounces=10):
    """Follow a ray inside the glass of one row; return (events, exit_kind, exit_dir)."""
    a, b = segments(row)
    events = []
    skip = -1
    for _ in range(max_bounces):
        i, t = first_hit(p, d, a, b, skip)
        assert i is not None
        p = p + t * d
        n_out = outward_normal(a[i], b[i])
        out = refract(d, n_out, n)
        if out is None:
            d = reflect(d, n_out)
            events.append(("tir", int(row.segment_kind[i])))
            skip = i
            continue
        return events, int(row.segment_kind[i]), out
    raise AssertionError("ray did not leave the glass")


@pytest.mark.parametrize("alignment", ALIGNMENTS)
def test_zigzag_fill_returns_light_upwards(alignment):
    design = make_design((3, 10), seed=13, gap_probability=0.8, gap_range=(0.5, 3.0),
                         empty_rows=(2,))
    geo = build_geometry(design, GeometryParameters(alignment=alignment))
    n_tested = 0
    for row in geo.rows:
        a, b = segments(row)
        zig = np.nonzero(row.segment_kind == SEG_ZIGZAG)[0]
        for i in zig:
            # a ray straight down onto the middle of each flank
            x = 0.5 * (a[i, 0] + b[i, 0])
            for n in (design.n_red, design.n_cyan):
                events, kind, out = trace_in_glass(row, np.array([x, geo.z_top - 1e-6]),
                                                   np.array([0.0, -1.0]), n)
                assert events == [("tir", SEG_ZIGZAG), ("tir", SEG_ZIGZAG)]
                assert kind == SEG_TOP and out[1] > 0  # back up: never reaches the screen
                n_tested += 1
    assert n_tested > 50


def test_zigzag_teeth_fit_gaps_and_respect_min_feature():
    design = make_design((4, 12), seed=14, gap_probability=1.0, gap_range=(0.0, 1.5))
    params = GeometryParameters(zigzag_tooth=0.5e-3, min_feature=0.15e-3)
    geo = build_geometry(design, params)
    flats = 0
    for row in geo.rows:
        a, b = segments(row)
        k = row.segment_kind
        zig = k == SEG_ZIGZAG
        # a tooth is two flanks, each half the tooth's width wide
        width = np.abs(b[zig, 0] - a[zig, 0])
        assert np.all(width <= 0.5 * params.zigzag_tooth * (1 + 1e-9))
        assert np.all(width >= 0.5 * params.min_feature * (1 - 1e-9))
        other = k == SEG_OTHER
        flats += int(other.sum())
        assert np.all(np.abs(b[other, 0] - a[other, 0]) < params.min_feature)
        assert np.all(a[other, 1] == b[other, 1])
        # every stretch between two facets is either teeth fitted exactly into it or a flat
        fac = np.nonzero(k == SEG_FACET)[0]
        for i0, i1 in zip(fac[:-1], fac[1:], strict=True):
            if i1 == i0 + 1:
                continue
            mid = k[i0 + 1:i1]
            gap = a[i1, 0] - b[i0, 0]
            if gap == 0:
                assert set(mid) == {SEG_VERTICAL}
            elif gap < params.min_feature:
                assert SEG_OTHER in set(mid) and SEG_ZIGZAG not in set(mid)
            else:
                n_teeth = np.count_nonzero(mid == SEG_ZIGZAG) // 2
                assert n_teeth == max(1, math.ceil(gap / params.zigzag_tooth * (1 - 1e-12)))
                np.testing.assert_allclose(np.abs(b[i0 + 1:i1, 0] - a[i0 + 1:i1, 0]).sum(), gap,
                                           rtol=1e-12)
    rep = geo.reports
    assert rep["flat_segments"] == flats
    assert flats > 0  # the design has narrow gaps
    # independent count of short segments
    lengths = np.concatenate([np.hypot(*(segments(r)[1] - segments(r)[0]).T) for r in geo.rows])
    assert rep["short_segments"] == int(np.count_nonzero(lengths < params.min_feature))
    assert rep["smallest_segment_m"] == lengths.min()


def test_reports_thickness_extent_and_facet_ranges():
    design = make_design((3, 8), seed=15)
    params = GeometryParameters(min_thickness=3e-3, end_margin=4e-3)
    geo = build_geometry(design, params)
    rep = geo.reports
    xl = design.prism_x - 0.5 * design.prism_width
    xr = design.prism_x + 0.5 * design.prism_width
    act = design.active
    assert rep["x_range_m"][0] == pytest.approx(xl[act].min() - 4e-3, abs=1e-15)
    assert rep["x_range_m"][1] == pytest.approx(xr[act].max() + 4e-3, abs=1e-15)
    assert rep["lens_width_m"] == pytest.approx(np.ptp(rep["x_range_m"]))
    assert rep["lens_depth_m"] == pytest.approx(3 * design.params.setup.pixel_height)
    allv = np.concatenate([r.vertices[:-2] for r in geo.rows])
    assert geo.z_top == allv[:, 1].max() + 3e-3
    assert rep["lens_thickness_m"] == pytest.approx(geo.z_top - allv[:, 1].min())
    fr = rep["pixel_facet_x_range"]
    assert fr.shape == (3, 8, 2)
    np.testing.assert_allclose(fr[act][:, 0], xl[act], atol=1e-12)
    np.testing.assert_allclose(fr[act][:, 1], xr[act], atol=1e-12)
    assert np.all(np.isnan(fr[~act]))
    # the facets of each pixel lie inside its x-range
    for row in geo.rows:
        a, b = segments(row)
        for c, idx in _prism_segments(row).items():
            lo, hi = fr[row.row, c]
            assert a[idx][:, 0].min() >= lo - 1e-12 and b[idx][:, 0].max() <= hi + 1e-12


def test_rows_without_prisms_are_filled_blocks():
    design = make_design((3, 6), seed=16, empty_rows=(0, 2))
    geo = build_geometry(design)
    empty = geo.rows[0]
    assert not np.any(empty.segment_kind == SEG_FACET)
    assert np.count_nonzero(empty.segment_kind == SEG_ZIGZAG) > 10
    assert geo.rows[0].vertices[:, 0].min() == geo.rows[1].vertices[:, 0].min()
    # a design with no prism at all still gives a block over the image
    none = make_design((2, 4), seed=1, empty_rows=(0, 1))
    g = build_geometry(none)
    assert all(r.area > 0 for r in g.rows)
    assert g.reports["prisms"] == 0


def test_bad_inputs_raise_input_error():
    design = make_design((2, 6), seed=17, gap_probability=0.0)
    r, cols = 0, np.nonzero(design.active[0])[0]
    order = np.argsort(design.prism_x[0, cols])
    c0, c1 = cols[order[0]], cols[order[1]]
    px = design.prism_x.copy()
    px[r, c1] = px[r, c0]  # two prisms on top of each other
    with pytest.raises(InputError, match="overlap"):
        build_geometry(dataclasses.replace(design, prism_x=px))
    with pytest.raises(InputError, match="√2"):
        build_geometry(dataclasses.replace(design, n_red=1.40, n_cyan=1.41))
    with pytest.raises(InputError, match="LensDesign"):
        build_geometry("not a design")
    with pytest.raises(InputError, match="GeometryParameters"):
        build_geometry(design, {"profile": "planar"})
    with pytest.raises(InputError, match="shape"):
        build_geometry(dataclasses.replace(design, alpha=design.alpha[:, :3]))


def test_ray_caster_detects_a_blocking_wall():
    """The occlusion check above can fail: a wall right of a +x facet blocks its light."""
    from anaglyph_caustics.geometry_types import LensGeometry, RowProfile

    design = make_design((1, 2), seed=0)
    v = np.array([[0.0, 0.2017], [0.002, 0.2], [0.002, 0.19], [0.01, 0.19], [0.01, 0.21],
                  [0.0, 0.21]])
    kind = np.array([SEG_FACET, SEG_VERTICAL, SEG_OTHER, SEG_SIDE, SEG_TOP, SEG_SIDE], np.int8)
    pix = np.array([1, -1, -1, -1, -1, -1], np.int32)
    row = RowProfile(0, v, kind, pix, -5e-4, 5e-4)
    (_, _, _, _, blocked), = trace_facets(LensGeometry((row,), 0.21), design)
    assert blocked
    ok = RowProfile(0, v[[0, 1, 4, 5]], kind[[0, 3, 4, 5]], pix[[0, 3, 4, 5]], -5e-4, 5e-4)
    (_, _, _, _, blocked), = trace_facets(LensGeometry((ok,), 0.21), design)
    assert not blocked


def test_steps_between_groups_are_lifted_out_of_the_light():
    """chain_levels: a step that would stand in the light of a +x prism is lifted."""
    from anaglyph_caustics._kernels.geometry import chain_levels

    # group A: descends 2, rises 1.5, descends 0.5 (ends 1.0 above its lowest point);
    # group B: one prism deflecting to +x, 0.3 high at its left end
    rise_l = np.array([2.0, 0.0, 0.5, 0.3])
    rise_r = np.array([0.0, 1.5, 0.0, 0.0])
    s_left = np.array([1.0, -1.0, 1.0, 1.0])
    s_right = s_left.copy()
    has_gap = np.zeros(4, bool)
    group = np.array([0, 0, 0, 1], np.int64)
    z_low = np.empty(4)
    chain_levels(np.array([0, 4], np.int64), rise_l, rise_r, s_left, s_right, has_gap,
                 math.inf, 10.0, False, group, z_low)
    np.testing.assert_allclose(z_low, [10.0, 10.0, 11.0, 10.7])  # B lifted by 0.7
    # the mirror case: B's first prism deflects to -x and starts above A's end -> A lifted
    rise_l = np.array([0.0, 0.0, 1.5])
    rise_r = np.array([0.2, 1.0, 0.0])
    s_left = np.array([-1.0, -1.0, 1.0])
    s_right = np.array([-1.0, -1.0, 1.0])
    group = np.array([0, 1, 1], np.int64)
    z_low = np.empty(3)
    chain_levels(np.array([0, 3], np.int64), rise_l, rise_r, s_left, s_right,
                 np.zeros(3, bool), math.inf, 10.0, False, group, z_low)
    # B: low of prism 1 at rel 0, prism 2 low at 1.0 - 1.5 = -0.5 -> B shifted to 10.5;
    # B starts at 10.5 > A's end 10.2: A lifted by 0.3
    np.testing.assert_allclose(z_low, [10.3, 10.5, 10.0])
