"""The lens solid: union of the row extrusions (exchange.mesh)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import example, given, settings
from hypothesis import strategies as st

from anaglyph_caustics.errors import GeometryError
from anaglyph_caustics.exchange.mesh import check_solid, expected_volume, lens_solid
from anaglyph_caustics.exchange.solid import SolidMesh
from anaglyph_caustics.geometry_types import SEG_OTHER, SEG_SIDE, SEG_TOP, LensGeometry, RowProfile
from anaglyph_caustics.testing.geometry import synthetic_geometry

REL_VOLUME = 1e-9


def _row(verts, row, y0, y1):
    v = np.asarray(verts, dtype=float)
    n = len(v)
    kinds = np.full(n, SEG_OTHER, np.int8)
    kinds[0] = SEG_SIDE
    kinds[-2] = SEG_SIDE
    kinds[-1] = SEG_TOP
    return RowProfile(row=row, vertices=v, segment_kind=kinds,
                      segment_pixel=np.full(n, -1, np.int32), y_min=y0, y_max=y1)


def _assert_solid(mesh, geometry):
    # trimesh's own checks, independent of check_solid
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0
    np.testing.assert_allclose(mesh.volume, expected_volume(geometry), rtol=REL_VOLUME)
    # no degenerate (zero-area) triangles
    assert np.all(mesh.area_faces > 0)


def _cap_areas(mesh, y):
    """Areas of the triangles on plane y facing +y and -y (from the mesh)."""
    v = mesh.vertices[mesh.faces]
    on = np.all(np.abs(v[:, :, 1] - y) < 1e-12, axis=1)
    n = mesh.face_normals[on]
    a = mesh.area_faces[on]
    return a[n[:, 1] > 0.5].sum(), a[n[:, 1] < -0.5].sum()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n_rows=st.integers(1, 5), n_pieces=st.integers(1, 25))
# found by a random search: a corner of one row on a vertical of the next, reached from
# two segments, was inserted twice an ulp apart (a zero-area cap triangle)
@example(seed=303, n_rows=3, n_pieces=2)
def test_random_solid_is_watertight_with_exact_volume(seed, n_rows, n_pieces):
    g = synthetic_geometry(n_rows, n_pieces, seed=seed)
    mesh = lens_solid(g).to_trimesh()
    _assert_solid(mesh, g)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_caps_are_the_symmetric_difference_of_neighbouring_outlines(seed):
    g = synthetic_geometry(3, 15, seed=seed)
    mesh = lens_solid(g).to_trimesh()
    rows = sorted(g.rows, key=lambda r: r.y_min)
    for lo, hi in zip(rows[:-1], rows[1:], strict=True):
        a, b = shapely.Polygon(lo.vertices), shapely.Polygon(hi.vertices)
        up, down = _cap_areas(mesh, lo.y_max)
        np.testing.assert_allclose(up, a.difference(b).area, rtol=1e-7, atol=1e-16)
        np.testing.assert_allclose(down, b.difference(a).area, rtol=1e-7, atol=1e-16)
    # end caps are the whole outline
    up, down = _cap_areas(mesh, rows[-1].y_max)
    np.testing.assert_allclose(up, rows[-1].area, rtol=1e-12)
    up, down = _cap_areas(mesh, rows[0].y_min)
    np.testing.assert_allclose(down, rows[0].area, rtol=1e-12)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_no_steiner_points_every_vertex_lies_on_an_outline(seed):
    g = synthetic_geometry(3, 12, seed=seed)
    mesh = lens_solid(g).to_trimesh()
    rows = sorted(g.rows, key=lambda r: r.y_min)
    for v in mesh.vertices:
        near = [r for r in rows if r.y_min - 1e-12 <= v[1] <= r.y_max + 1e-12]
        d = min(shapely.Polygon(r.vertices).exterior.distance(shapely.Point(v[0], v[2]))
                for r in near)
        assert d < 1e-12


def test_triangle_count_close_to_facet_count():
    # identical rows: the solid is a prism over one outline, 2 triangles per wall and
    # N - 2 per end cap: 2 N + 2 (N - 2) per row stack with walls split per row
    g1 = synthetic_geometry(1, 20, seed=3)
    r = g1.rows[0]
    n = len(r.vertices)
    mesh = lens_solid(g1).to_trimesh()
    assert len(mesh.faces) == 2 * n + 2 * (n - 2)
    rows = tuple(RowProfile(row=k, vertices=r.vertices, segment_kind=r.segment_kind,
                            segment_pixel=r.segment_pixel, y_min=k * 0.004,
                            y_max=(k + 1) * 0.004) for k in range(4))
    g4 = LensGeometry(rows=rows, z_top=g1.z_top)
    mesh4 = lens_solid(g4).to_trimesh()
    _assert_solid(mesh4, g4)
    assert len(mesh4.faces) == 4 * 2 * n + 2 * (n - 2)


def test_rows_meeting_along_an_edge_only_are_refused():
    # A steps down at x = 1 while B steps up over the same stretch: along that segment
    # material fills two diagonally opposite quadrants, which no manifold solid can hold
    a = _row([(0, 4), (0, 3), (1, 3), (1, 1), (2, 1), (2, 4)], 0, 0.0, 1.0)
    b = _row([(0, 4), (0, 1.5), (1, 1.5), (1, 2.5), (2, 2.5), (2, 4)], 1, 1.0, 2.0)
    with pytest.raises(GeometryError, match="along an edge"):
        lens_solid(LensGeometry(rows=(a, b), z_top=4.0))
    # the same steps shifted apart give a proper solid
    b2 = _row([(0, 4), (0, 1.5), (1.2, 1.5), (1.2, 2.5), (2, 2.5), (2, 4)], 1, 1.0, 2.0)
    g = LensGeometry(rows=(a, b2), z_top=4.0)
    mesh = lens_solid(g).to_trimesh()
    _assert_solid(mesh, g)
    assert len(mesh.split(only_watertight=False)) == 1


def test_corners_a_few_ulps_apart_are_welded():
    # the same zigzag corner computed separately for two rows differs in the last bit
    g = synthetic_geometry(2, 12, seed=5)
    lo, hi = sorted(g.rows, key=lambda r: r.y_min)
    v = lo.vertices.copy()
    v[3:-3] = np.nextafter(v[3:-3], np.inf)
    hi2 = RowProfile(row=hi.row, vertices=v, segment_kind=lo.segment_kind,
                     segment_pixel=lo.segment_pixel, y_min=hi.y_min, y_max=hi.y_max)
    g2 = LensGeometry(rows=(lo, hi2), z_top=g.z_top)
    mesh = lens_solid(g2).to_trimesh()
    _assert_solid(mesh, g2)
    # nothing but the two end caps: the outlines coincide
    on_plane = np.all(np.abs(mesh.vertices[mesh.faces][:, :, 1] - lo.y_max) < 1e-12, axis=1)
    assert not np.any(on_plane)


def test_rows_with_a_gap_give_separate_closed_bodies():
    g = synthetic_geometry(2, 10, seed=8)
    lo, hi = sorted(g.rows, key=lambda r: r.y_min)
    hi2 = RowProfile(row=hi.row, vertices=hi.vertices, segment_kind=hi.segment_kind,
                     segment_pixel=hi.segment_pixel, y_min=hi.y_min + 1e-3,
                     y_max=hi.y_max + 1e-3)
    g2 = LensGeometry(rows=(hi2, lo), z_top=g.z_top)
    mesh = lens_solid(g2).to_trimesh()
    _assert_solid(mesh, g2)
    assert len(mesh.split(only_watertight=True)) == 2


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000),
       profile=st.sampled_from(["planar", "single-curved", "double-curved"]),
       alignment=st.sampled_from(["common-height", "threshold", "thick"]),
       empty=st.booleans())
def test_random_designs_through_the_geometry_stage(seed, profile, alignment, empty):
    from geometry_designs import make_design

    from anaglyph_caustics.geometry import GeometryParameters, build_geometry

    des = make_design((4, 10), seed=seed, empty_rows=(1,) if empty else ())
    g = build_geometry(des, GeometryParameters(profile=profile, alignment=alignment))
    mesh = lens_solid(g).to_trimesh()
    _assert_solid(mesh, g)
    np.testing.assert_allclose(mesh.bounds[1, 2], g.z_top)
    assert len(mesh.split(only_watertight=False)) == 1


def test_broken_solids_are_refused():
    g = synthetic_geometry(2, 8, seed=1)
    mesh = lens_solid(g)
    check_solid(mesh, expected_volume(g))
    check_solid(mesh.to_trimesh(), expected_volume(g))  # a trimesh.Trimesh is checked too
    holed = SolidMesh(mesh.vertices, mesh.faces[1:])
    with pytest.raises(GeometryError, match="watertight"):
        check_solid(holed)
    with pytest.raises(GeometryError, match="watertight"):
        check_solid(trimesh.Trimesh(mesh.vertices, mesh.faces[1:], process=False))
    flipped = SolidMesh(mesh.vertices, mesh.faces[:, ::-1])
    with pytest.raises(GeometryError, match="volume"):
        check_solid(flipped)
    one_flipped = mesh.faces.copy()
    one_flipped[0] = one_flipped[0, ::-1]
    with pytest.raises(GeometryError, match="winding"):
        check_solid(SolidMesh(mesh.vertices, one_flipped))
    with pytest.raises(GeometryError, match="volume"):
        check_solid(mesh, 1.01 * expected_volume(g))


def test_the_solid_is_two_arrays_and_trimesh_on_request():
    g = synthetic_geometry(2, 8, seed=1)
    mesh = lens_solid(g)
    assert isinstance(mesh, SolidMesh)
    assert mesh.vertices.dtype == np.float64 and mesh.vertices.flags.c_contiguous
    assert mesh.faces.dtype == np.int64 and mesh.faces.flags.c_contiguous
    assert mesh.vertices.shape[1] == mesh.faces.shape[1] == 3
    with pytest.raises(AttributeError):
        mesh.faces = mesh.faces[1:]  # frozen
    tm = mesh.to_trimesh()
    assert isinstance(tm, trimesh.Trimesh)
    np.testing.assert_array_equal(tm.vertices, mesh.vertices)
    np.testing.assert_array_equal(tm.faces, mesh.faces)
    assert tm.is_watertight and tm.volume == pytest.approx(expected_volume(g), rel=REL_VOLUME)
    # other dtypes are converted once, C-contiguous arrays of the right dtype kept as they are
    f32 = SolidMesh(mesh.vertices.astype(np.float32), mesh.faces.astype(np.int32)[:, ::-1])
    assert f32.vertices.dtype == np.float64 and f32.faces.dtype == np.int64
    assert f32.faces.flags.c_contiguous
    assert SolidMesh(mesh.vertices, mesh.faces).vertices is mesh.vertices


def test_bad_outlines_are_refused():
    bow = _row([(0, 2), (0, 0), (2, 2), (2, 0)], 0, 0.0, 1.0)
    with pytest.raises(GeometryError):
        lens_solid(LensGeometry(rows=(bow,), z_top=2.0))
    cw = _row([(0, 2), (2, 2), (2, 0), (0, 0)], 0, 0.0, 1.0)
    with pytest.raises(GeometryError, match="clockwise"):
        lens_solid(LensGeometry(rows=(cw,), z_top=2.0))
    sq = [(0, 2), (0, 0), (2, 0), (2, 2)]
    overlap = (_row(sq, 0, 0.0, 1.0), _row(sq, 1, 0.5, 1.5))
    with pytest.raises(GeometryError, match="overlap"):
        lens_solid(LensGeometry(rows=overlap, z_top=2.0))
    shifted = (_row(sq, 0, 0.0, 1.0), _row([(3, 2), (3, 0), (5, 0), (5, 2)], 1, 1.0, 2.0))
    with pytest.raises(GeometryError, match="same x extent"):
        lens_solid(LensGeometry(rows=shifted, z_top=2.0))
    with pytest.raises(GeometryError, match="no rows"):
        lens_solid(LensGeometry(rows=(), z_top=2.0))
