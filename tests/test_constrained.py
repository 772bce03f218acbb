"""The fabrication-constrained design (paper §5, Fig. 11) and the geometry fitted to a tool."""

import math

import numpy as np
import pytest
import shapely
from geometry_designs import make_design

from anaglyph_caustics import constrained
from anaglyph_caustics.design import design
from anaglyph_caustics.examples import load_example
from anaglyph_caustics.geometry import GeometryParameters, build_geometry
from anaglyph_caustics.geometry_types import SEG_FACET, SEG_VERTICAL
from anaglyph_caustics.parameters import DesignParameters, Setup
from anaglyph_caustics.process import get_process
from anaglyph_caustics.relaxation import overlaps_of_row

LASER = get_process("laser")


@pytest.fixture(scope="module")
def planes_design():
    inten, cue, info = load_example("planes", width=60)
    p = DesignParameters(setup=Setup(0.2, 1e-3, 1e-3))
    return design(inten, cue, p, cue_kind=info["cue_kind"])


def _turn(a, b, c):
    """z of the cross product (b − a) × (c − b): > 0 a left turn (convex for CCW)."""
    return (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])


# ----------------------------------------------------------------------------- the grid


def test_process_grid_rows_are_the_sheet_thickness():
    rows, cols, p_s, row_h = constrained.process_grid((150, 200), LASER, caustic_width=0.2)
    assert (cols, row_h) == (200, pytest.approx(4e-3))
    assert p_s == pytest.approx(1e-3)
    assert rows == round(0.2 * 150 / 200 / 4e-3)  # the caustic keeps its aspect


def test_process_grid_of_a_printer_uses_whole_layers_and_ideal_is_square():
    pr = get_process("print")
    _, _, p_s, row_h = constrained.process_grid((10, 64), pr, caustic_width=0.0333)
    layers = row_h / pr.layer_height
    assert layers == pytest.approx(round(layers)) and abs(row_h - p_s) <= pr.layer_height / 2
    rows, _, p_s, row_h = constrained.process_grid((30, 60), get_process("ideal"),
                                                    caustic_width=0.06)
    assert row_h == p_s == pytest.approx(1e-3) and rows == 30


def test_resampling_keeps_the_mean_light():
    rng = np.random.default_rng(3)
    inten = rng.random((40, 50))
    cue = rng.random((40, 50))
    i2, c2 = constrained.resample_to_grid(inten, cue, 10, 50)
    assert i2.shape == c2.shape == (10, 50)
    assert i2.mean() == pytest.approx(inten.mean(), rel=0.02)
    assert 0 <= i2.min() and i2.max() <= 1


# ------------------------------------------------------------- 1. no narrow lit facets


def test_constrained_design_has_no_facet_narrower_than_the_feature(planes_design):
    min_f = 0.4e-3
    d0 = planes_design
    before = int(np.sum(d0.active & (d0.prism_width < min_f)))
    assert before > 10  # the test means something
    # the tool's clearances are tested below; here the merging alone
    d1, rep = constrained.constrain(d0, get_process("laser", min_feature=min_f,
                                                    tool_radius=0.0))
    w = d1.prism_width[d1.active]
    assert w.min() >= min_f
    assert rep["narrow_before"] == before
    # merging moves light, it does not throw it away: each row keeps most of it
    light0 = np.where(d0.active, d0.designed_intensity, 0).sum(axis=1)
    light1 = np.where(d1.active, d1.designed_intensity, 0).sum(axis=1)
    lit = light0 > 5
    np.testing.assert_allclose(light1[lit], light0[lit], rtol=0.1)
    assert rep["light_kept"] == pytest.approx(light1.sum() / light0.sum())


def test_dithering_conserves_a_rows_light_on_average():
    # a uniformly dark row: every facet is narrower than the feature
    inten = np.full((2, 80), 0.05)
    cue = np.zeros((2, 80))
    d0 = design(inten, cue, DesignParameters(setup=Setup(0.2, 1e-3, 1e-3)))
    assert np.all(d0.prism_width[d0.active] < 0.15e-3)
    d1, rep = constrained.constrain(d0, get_process("laser", tool_radius=0.0))
    assert d1.prism_width[d1.active].min() >= 0.15e-3
    # about one pixel in three lights up, with the light of three
    n = d1.active.sum(axis=1)
    assert np.all((n > 10) & (n < 40))
    assert rep["light_kept"] == pytest.approx(1.0, abs=0.1)


# --------------------------------------------- 2. the tool's clearance (second relaxation)


def test_second_relaxation_leaves_no_overlap_and_keeps_every_clearance(planes_design):
    d1, rep = constrained.constrain(planes_design, LASER)
    assert rep["second_relaxation"]["rows_relaxed_again"] > 0
    assert rep["second_relaxation"]["largest_missing_clearance_m"] > 1e-4
    assert constrained.clearance_shortfall(d1, LASER.tool_radius) <= 1e-9
    assert rep["clearance_shortfall_m"] <= 1e-9
    for r in range(d1.shape[0]):
        ov = overlaps_of_row(d1.prism_x[r], d1.prism_width[r], d1.active[r])
        assert ov.size == 0 or ov.max() <= 1e-12
    # every prism's light still lands on its pixel: the angle follows the position (Eq. 5)
    from anaglyph_caustics import optics

    act = d1.active
    dx = optics.mean_shift(np.abs(d1.alpha[act]), d1.n_cyan, d1.n_red, 0.2,
                           d1.prism_width[act]) * np.sign(d1.alpha[act])
    land = d1.prism_x[act] + dx
    cols = np.nonzero(act)[1]
    np.testing.assert_allclose(land, d1.pixel_x[cols], atol=1e-9)


def _closed(poly, r):
    return poly.buffer(r, quad_segs=64).buffer(-r, quad_segs=64)


def _facet_tops(row):
    """Corners where a facet's high end meets a vertical step down from it.

    Yields ``(facet index, corner index, concave)``: the right end of a rising facet
    followed by a step down, or the left end of a falling facet after a step up.
    """
    v, k = row.vertices, row.segment_kind
    n = len(v)
    for j in range(n):
        i, nx = (j - 1) % n, (j + 1) % n
        if k[i] == SEG_FACET and k[j] == SEG_VERTICAL and v[j][1] > v[i][1] \
                and v[nx][1] < v[j][1]:
            yield i, j, _turn(v[i], v[j], v[nx]) < 0
        elif k[j] == SEG_FACET and k[i] == SEG_VERTICAL and v[j][1] > v[nx][1] \
                and v[i][1] < v[j][1]:
            yield j, j, _turn(v[i], v[j], v[nx]) < 0


def test_tool_fillet_at_a_steps_top_eats_the_closed_form_length():
    """Closing by the tool at a facet's top followed by a step down: the fillet's tangent
    point lies r / tan((90° − α)/2) from the corner (checked against shapely's buffer)."""
    des = make_design((1, 40), seed=4, gap_probability=0.0, width_range=(1.5, 3.0))
    geo = build_geometry(des, GeometryParameters(profile="planar"))
    row = geo.rows[0]
    poly = shapely.Polygon(row.vertices)
    r = 0.1e-3
    closed = _closed(poly, r)
    checked = 0
    for i, j, concave in _facet_tops(row):
        if not concave or j != i + 1:  # a rising facet's top, followed by a step down
            continue
        a, b = row.vertices[i], row.vertices[i + 1]
        c = row.vertices[i + 2]
        alpha = math.atan2(b[1] - a[1], b[0] - a[0])
        t = r / math.tan(0.5 * (0.5 * math.pi - alpha))
        length = math.hypot(*(b - a))
        if not (t < 0.8 * length and t < 0.8 * (b[1] - c[1])):
            continue
        u = (a - b) / length
        # just beyond the tangent point the facet is intact; just before it, filled
        d_out = closed.exterior.distance(shapely.Point(b + u * (t + 2e-6)))
        d_in = closed.exterior.distance(shapely.Point(b + u * (t - 5e-6)))
        assert d_out < 1e-8
        assert d_in > 1e-9
        checked += 1
    assert checked >= 3


def test_after_the_second_relaxation_no_facet_top_is_a_concave_corner(planes_design):
    d1, _ = constrained.constrain(planes_design, LASER)
    gp = GeometryParameters().for_process(LASER)
    geo = build_geometry(d1, gp)
    concave = sum(c for row in geo.rows for _, _, c in _facet_tops(row))
    assert concave == 0
    # and without it, many are
    g0 = build_geometry(planes_design, gp)
    assert sum(c for row in g0.rows for _, _, c in _facet_tops(row)) >= 10


def test_with_the_clearance_the_tool_leaves_the_facets_whole(planes_design):
    """Shapely's closing of the fabricated rows keeps each lit facet's length, but for the
    obtuse fillet at its top, r tan(α/2) (module notes of constrained)."""
    d1, _ = constrained.constrain(planes_design, LASER)
    geo = build_geometry(d1, GeometryParameters().for_process(LASER))
    r = LASER.tool_radius
    worst = 0.0
    for row in geo.rows[::6]:
        closed = _closed(shapely.Polygon(row.vertices), r).exterior
        v, k = row.vertices, row.segment_kind
        for i in np.nonzero(k == SEG_FACET)[0]:
            a, b = v[i], v[(i + 1) % len(v)]
            length = math.hypot(*(b - a))
            alpha = abs(math.atan2(b[1] - a[1], b[0] - a[0]))
            s = np.linspace(0, 1, 41)[1:-1]
            pts = a[None] + s[:, None] * (b - a)[None]
            off = shapely.distance(closed, shapely.points(pts)) > 1e-8
            lost = off.mean() * length
            worst = max(worst, lost - r * math.tan(0.5 * alpha) - length / 40)
    assert worst <= 1e-9


# ------------------------------------------------------------ Fig. 11 (d): thin fins


def _fins(geo, min_wall):
    """Prisms hanging down between the steps to two higher prisms, narrower than min_wall
    and longer than wide."""
    count = 0
    for row in geo.rows:
        v, k, pix = row.vertices, row.segment_kind, row.segment_pixel
        n = len(v)
        i = 0
        while i < n:
            if (k[i] == SEG_FACET and k[i - 1] == SEG_VERTICAL and v[i - 1][1] > v[i][1]
                    and k[i - 2] == SEG_FACET):
                j = i
                while k[j % n] == SEG_FACET and pix[j % n] == pix[i]:
                    j += 1
                end = v[j % n]
                width = end[0] - v[i][0]
                nxt = v[(j + 1) % n]
                if (k[j % n] == SEG_VERTICAL and nxt[1] > end[1]
                        and k[(j + 1) % n] == SEG_FACET):
                    step = min(v[i - 1][1] - v[i][1], nxt[1] - end[1])
                    if width < min_wall and step > width:
                        count += 1
                i = j
            i += 1
    return count


def test_long_thin_fins_are_removed():
    des = make_design((40, 80), seed=2, gap_probability=0.0, width_range=(0.1, 2.0))
    wall = 0.5e-3
    g0 = build_geometry(des, GeometryParameters(profile="planar"))
    g1 = build_geometry(des, GeometryParameters(profile="planar", min_wall=wall))
    assert _fins(g0, wall) >= 3
    assert _fins(g1, wall) == 0
    assert g1.reports["thin_fins_removed"] >= _fins(g0, wall)
    # the raised prisms still send their light to their pixels
    assert g1.reports["landing_error_m"]["max"] < 1e-9


# ---------------------------------------------------------------- segment tolerance


@pytest.mark.parametrize("example", ["circle", "planes"])
def test_no_segment_shorter_than_the_tolerance(example):
    inten, cue, info = load_example(example, width=64)
    d = design(inten, cue, DesignParameters(setup=Setup(0.2, 0.2 / 64, None)),
               cue_kind=info["cue_kind"])
    d1, _ = constrained.constrain(d, LASER)
    geo = build_geometry(d1, GeometryParameters().for_process(LASER))
    for row in geo.rows:
        v = row.vertices
        seg = np.hypot(*(np.roll(v, -1, axis=0) - v).T)
        assert seg.min() >= LASER.segment_tolerance
    assert geo.reports["smallest_segment_m"] >= LASER.segment_tolerance
    assert geo.reports["narrow_prisms"] == 0


def test_teeth_are_sized_for_the_tool():
    gp = GeometryParameters().for_process(LASER)
    assert gp.zigzag_tooth >= 10 * (LASER.tool_radius + LASER.edge_radius)
    assert gp.min_feature == LASER.min_feature and gp.min_wall == LASER.min_wall
    assert GeometryParameters().for_process(get_process("ideal")) == GeometryParameters()
