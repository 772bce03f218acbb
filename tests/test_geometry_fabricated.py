"""The as-fabricated outline: the rolled-disc closing/opening against shapely's buffers."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from geometry_designs import make_design
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.geometry import GeometryParameters, as_fabricated, build_geometry
from anaglyph_caustics.geometry.fabricated import concave_radii, sharp_concave
from anaglyph_caustics.geometry_types import (
    SEG_OTHER,
    SEG_TOP,
    LensGeometry,
    RowProfile,
)
from anaglyph_caustics.process import get_process
from anaglyph_caustics.simulation.tracer import prepare_geometry

TOL = 1e-6  # the processes' segment tolerance (1 µm)
#: quad_segs of the shapely reference: sagitta R (1 - cos(π/4/q)) ≈ 3e-4 R at q = 32
REF_QUAD_SEGS = 32


def _geometry(seed, shape=(2, 8), **kw):
    return build_geometry(make_design(shape, seed=seed), GeometryParameters(**kw))


def _reference(rp, z_top, r_tool, r_edge):
    """Shapely's closing by the tool, then opening by the edge radius, below the top.

    The construction keeps the top's two corners sharp, so both outlines are compared
    below ``z_top - 3 r_edge``, where the opening's rounding of those corners ends.
    """
    p = shapely.Polygon(rp.vertices)
    if r_tool > 0:
        p = p.buffer(r_tool, quad_segs=REF_QUAD_SEGS).buffer(-r_tool, quad_segs=REF_QUAD_SEGS)
    if r_edge > 0:
        p = p.buffer(-r_edge, quad_segs=REF_QUAD_SEGS).buffer(r_edge, quad_segs=REF_QUAD_SEGS)
    return p


def _below(poly, z):
    x0, z0, x1, _ = poly.bounds
    return poly.intersection(shapely.box(x0 - 1.0, z0 - 1.0, x1 + 1.0, z))


def _within(a, b, d):
    """Hausdorff distance of a and b at most d: each lies in the other grown by d."""
    return b.buffer(d, quad_segs=4).covers(a) and a.buffer(d, quad_segs=4).covers(b)


def _compare(geom, fab, r_tool, r_edge, d):
    """(all rows within d of the reference, worst symmetric difference per metre)."""
    ok, worst_a = True, 0.0
    for rp, fp in zip(geom.rows, fab.rows, strict=True):
        cut = geom.z_top - 3 * r_edge - 1e-9
        ref = _below(_reference(rp, geom.z_top, r_tool, r_edge), cut)
        got = _below(shapely.Polygon(fp.vertices), cut)
        ok = ok and _within(got, ref, d)
        worst_a = max(worst_a, got.symmetric_difference(ref).area / ref.length)
    return ok, worst_a


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("r_tool, r_edge", [(0.15e-3, 0.0), (0.15e-3, 0.05e-3),
                                            (0.5e-3, 0.0), (0.05e-3, 0.02e-3)])
def test_closing_matches_shapely(seed, r_tool, r_edge):
    """The rolled disc gives shapely's buffer(r).buffer(-r) (then the opening) within 2 µm.

    Both approximate arcs by chords: ours within the 1 µm segment tolerance (vertices on
    the circle), the reference within 2e-5 r; a point dropped next to a sub-tolerance
    segment moves the outline by less than 1 µm more. The mean gap (symmetric difference
    per metre of outline) stays below the tolerance.
    """
    geom = _geometry(seed)
    proc = get_process("mill", tool_radius=r_tool, edge_radius=r_edge,
                       min_feature=max(r_tool, 2 * r_edge))
    fab = as_fabricated(geom, proc)
    near, a = _compare(geom, fab, r_tool, r_edge, 2 * TOL)
    assert near
    assert a <= TOL
    # and not within a tenth of that of the designed outline: the tool changed it
    assert not _compare(geom, geom, r_tool, r_edge, 0.1 * TOL)[0]


def test_fillet_of_one_corner_has_the_closed_form_tangent_length():
    """A step's concave corner of 90° gets an arc tangent at r / tan(θ/2) = r from it."""
    r = 0.2e-3
    z_top = 5e-3
    # top right→left, side down, bottom: flat, step down 1 mm, flat; side up
    v = np.array([[10e-3, z_top], [0.0, z_top], [0.0, 2e-3], [5e-3, 2e-3], [5e-3, 1e-3],
                  [10e-3, 1e-3]])
    kinds = np.array([SEG_TOP, 4, 1, 2, 1, 4], np.int8)
    pix = np.array([-1, -1, 3, -1, 4, -1], np.int32)
    geom = LensGeometry(rows=(RowProfile(0, v, kinds, pix, 0.0, 1e-3),), z_top=z_top)
    fab = as_fabricated(geom, get_process("mill", tool_radius=r, edge_radius=0.0,
                                          min_feature=r))
    fv = fab.rows[0].vertices
    k = fab.rows[0].segment_kind
    # the step's concave corner is at its top (5 mm, 2 mm): the fillet's ends lie
    # r / tan(90°/2) = r from it, on the flat to its left and on the step below it
    arc = np.flatnonzero(k == SEG_OTHER)
    ends = np.concatenate([fv[arc], fv[(arc + 1) % len(fv)]])
    assert np.min(np.hypot(*(ends - [5e-3 - r, 2e-3]).T)) < 1e-12
    assert np.min(np.hypot(*(ends - [5e-3, 2e-3 - r]).T)) < 1e-12
    # and every arc vertex is r from the fillet's centre (5 mm - r, 2 mm - r)
    d = np.hypot(*(ends - [5e-3 - r, 2e-3 - r]).T)
    np.testing.assert_allclose(d, r, rtol=1e-9)
    # the facets keep their pixels; the one on the left lost r of its length
    fac = np.flatnonzero(k == 1)
    assert sorted(fab.rows[0].segment_pixel[fac].tolist()) == [3, 4]
    for pixel, length in ((3, 5e-3 - r), (4, 5e-3)):
        i = fac[fab.rows[0].segment_pixel[fac] == pixel][0]
        # (to 1e-9 r: the disc is shrunk by that much when it tests for contact)
        np.testing.assert_allclose(np.hypot(*(fv[(i + 1) % len(fv)] - fv[i])), length,
                                   rtol=0, atol=1e-9 * r)
    assert fab.reports["as_fabricated"]["tool_fillets"] == 1


def _carried_ok(geom, fab):
    """Every labelled as-fabricated segment lies on a designed one of its kind and pixel."""
    for rp, fp in zip(geom.rows, fab.rows, strict=True):
        v = np.asarray(rp.vertices)
        a, b = v, np.roll(v, -1, axis=0)
        fv = np.asarray(fp.vertices)
        fa, fb = fv, np.roll(fv, -1, axis=0)
        for i in np.flatnonzero(fp.segment_kind != SEG_OTHER):
            same = (rp.segment_kind == fp.segment_kind[i]) & (
                rp.segment_pixel == fp.segment_pixel[i])
            e = b[same] - a[same]
            ln = np.hypot(e[:, 0], e[:, 1])
            ok = False
            for p in (fa[i], fb[i]):
                t = np.clip(((p - a[same]) * e).sum(1) / ln**2, 0, 1)
                dist = np.hypot(*(a[same] + t[:, None] * e - p).T)
                ok_p = dist < 1.01 * TOL
                ok = ok_p if ok is False else ok & ok_p
            if not ok.any():
                return False
    return True


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), r_tool=st.floats(0.02e-3, 0.8e-3),
       edge_fraction=st.sampled_from([0.0, 0.2, 0.5]))
def test_fabricated_outline_properties(seed, r_tool, edge_fraction):
    """On random designs and tool radii: no concave corner sharper than the tool.

    Checked twice: per vertex, no concave corner lies farther than twice the tolerance
    from the tool's arc tangent to its segments (:func:`sharp_concave`), and the local
    radius inside every concave arc (:func:`concave_radii`) is the tool's within the
    chords' sagitta; and as a whole, shapely's closing of the as-fabricated outline by
    the tool radius less 2 % moves it by at most the tolerance (a disc that small fits
    in every concave corner). Also: simple counter-clockwise outlines, one top at z_top,
    no segment shorter than the tolerance, kinds and pixels carried, the tracer accepts.
    """
    r_edge = edge_fraction * r_tool
    geom = _geometry(seed, shape=(2, 6))
    proc = get_process("mill", tool_radius=r_tool, edge_radius=r_edge,
                       min_feature=max(r_tool, 2 * r_edge))
    fab = as_fabricated(geom, proc)
    sag = r_tool * (1 - np.cos(0.5 * 2 * np.arccos(1 - TOL / r_tool)))
    for fp in fab.rows:
        v = np.asarray(fp.vertices)
        poly = shapely.Polygon(v)
        assert poly.is_valid and fp.area > 0
        e = np.roll(v, -1, axis=0) - v
        assert np.hypot(e[:, 0], e[:, 1]).min() >= TOL
        top = np.flatnonzero(fp.segment_kind == SEG_TOP)
        assert len(top) == 1 and v[top[0], 1] == geom.z_top
        rad, turn, _, inner = concave_radii(v)
        sharp = sharp_concave(turn, r_tool, 2 * TOL)
        assert not sharp.any()
        # inside the arcs: the tool's radius, less the chords' sagitta where all three
        # points lie on the circle, less 1 % where a point dropped next to a segment
        # shorter than the tolerance moved one of them by up to the tolerance
        assert np.all(rad[inner] >= 0.99 * r_tool - 2 * sag)
        assert np.median(rad[inner]) == pytest.approx(r_tool, rel=1e-6)
        closed = poly.buffer(0.98 * r_tool, quad_segs=64).buffer(-0.98 * r_tool, quad_segs=64)
        assert poly.buffer(2 * TOL, quad_segs=4).covers(closed)
    assert fab.reports["as_fabricated"]["sharp_concave_corners"] == 0
    assert fab.reports["as_fabricated"]["min_segment_m"] >= TOL
    assert _carried_ok(geom, fab)
    prepare_geometry(fab)  # raises InputError on an outline the tracer cannot trace


def test_laser_preset_on_a_built_design_reports_what_the_tool_took():
    geom = _geometry(5, shape=(3, 10), min_feature=0.15e-3)
    fab = as_fabricated(geom, get_process("laser"))
    rep = fab.reports["as_fabricated"]
    assert rep["tool_radius_m"] == 0.15e-3 and rep["edge_radius_m"] == 0.05e-3
    assert 0 < rep["facet_length_removed_fraction"] < 1
    assert rep["facet_length_fabricated_m"] < rep["facet_length_designed_m"]
    assert rep["tool_fillets"] > 0 and rep["edge_roundings"] > 0
    assert rep["min_concave_radius_m"] == pytest.approx(0.15e-3, rel=0.01)
    assert fab.parameters["process"]["name"] == "laser"
    assert [r.row for r in fab.rows] == [r.row for r in geom.rows]
    assert all(f.y_min == g.y_min and f.y_max == g.y_max
               for f, g in zip(fab.rows, geom.rows, strict=True))


def test_ideal_process_leaves_the_rows_as_designed():
    geom = _geometry(0)
    fab = as_fabricated(geom, get_process("ideal"))
    assert fab.rows is geom.rows
    assert fab.reports["as_fabricated"]["facet_length_removed_fraction"] == 0.0


def test_bad_inputs_are_refused():
    geom = _geometry(0)
    with pytest.raises(InputError, match="FabricationProcess"):
        as_fabricated(geom, "laser")
    rp = geom.rows[0]
    # a bottom that goes back in x (an overhang)
    v = np.array([[4e-3, 3e-3], [0.0, 3e-3], [0.0, 1e-3], [3e-3, 1e-3], [2e-3, 0.5e-3],
                  [4e-3, 0.5e-3]])
    bad = RowProfile(rp.row, v, np.array([0, 4, 1, 1, 1, 4], np.int8),
                     np.full(6, -1, np.int32), rp.y_min, rp.y_max)
    with pytest.raises(InputError, match="goes back in x"):
        as_fabricated(LensGeometry(rows=(bad,), z_top=3e-3), get_process("laser"))
    two_tops = RowProfile(rp.row, v, np.array([0, 0, 1, 1, 1, 4], np.int8),
                          np.full(6, -1, np.int32), rp.y_min, rp.y_max)
    with pytest.raises(InputError, match="one flat-top segment"):
        as_fabricated(LensGeometry(rows=(two_tops,), z_top=3e-3), get_process("laser"))
