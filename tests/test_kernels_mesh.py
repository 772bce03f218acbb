"""Mesh-check, number-writer, triangulation and noding kernels against numpy/Python."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from anaglyph_caustics._kernels import mesh_check as kc
from anaglyph_caustics._kernels import noding as kno
from anaglyph_caustics._kernels import numfmt as kn
from anaglyph_caustics._kernels import triangulate as kt


def _reference_closed(f):
    """The old numpy test: forward edges sorted == reversed backward edges, no repeats."""
    a = f.ravel()
    b = f[:, [1, 2, 0]].ravel()
    nv = int(f.max()) + 1
    fwd = a < b
    cf = np.sort(a[fwd] * nv + b[fwd])
    cb = np.sort(b[~fwd] * nv + a[~fwd])
    return len(cf) == len(cb) and bool(np.all(cf == cb)) and not np.any(np.diff(cf) == 0)


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def test_edge_check_accepts_closed_and_refuses_broken_meshes(sphere):
    v, f = sphere
    assert kc.edge_check(f, len(v)) == kc.CHECK_OK
    assert kc.edge_check(f[1:], len(v)) == kc.CHECK_OPEN  # a hole
    one = f.copy()
    one[3] = one[3, ::-1]
    assert kc.edge_check(one, len(v)) == kc.CHECK_OPEN  # inconsistent winding
    assert kc.edge_check(np.concatenate([f, f[:1]]), len(v)) == kc.CHECK_OPEN  # repeated
    deg = f.copy()
    deg[5, 1] = deg[5, 0]
    assert kc.edge_check(deg, len(v)) == kc.CHECK_DEGENERATE
    bad = f.copy()
    bad[0, 0] = len(v)
    assert kc.edge_check(bad, len(v)) == kc.CHECK_OPEN


@pytest.mark.parametrize("seed", range(6))
def test_edge_check_agrees_with_sorted_edge_reference(sphere, seed):
    v, f = sphere
    rng = np.random.default_rng(seed)
    g = f.copy()
    # random damage: swap two corners of some faces, or re-point a corner
    for i in rng.choice(len(g), size=rng.integers(0, 3), replace=False):
        if rng.random() < 0.5:
            g[i] = g[i, [1, 0, 2]]
        else:
            g[i, 2] = (g[i, 2] + 1 + rng.integers(len(v) - 1)) % len(v)
    if np.any((g[:, 0] == g[:, 1]) | (g[:, 1] == g[:, 2]) | (g[:, 0] == g[:, 2])):
        assert kc.edge_check(g, len(v)) == kc.CHECK_DEGENERATE
    else:
        assert (kc.edge_check(g, len(v)) == kc.CHECK_OK) == _reference_closed(g)


@pytest.mark.parametrize("seed", range(4))
def test_edge_check_of_a_large_randomly_numbered_mesh_agrees_with_the_reference(seed):
    # 40,962 vertices, numbered at random (a triangle's corners far apart in the lists);
    # damage anywhere in it is found
    m = trimesh.creation.icosphere(subdivisions=6)
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(m.vertices))
    f = perm[np.asarray(m.faces, dtype=np.int64)]
    nv = len(m.vertices)
    assert kc.edge_check(f, nv) == kc.CHECK_OK
    for _ in range(3):
        g = f.copy()
        i = rng.integers(len(g))
        if rng.random() < 0.5:
            g[i] = g[i, [1, 0, 2]]
        else:
            g[i, 2] = perm[(np.flatnonzero(perm == g[i, 2])[0] + 1) % nv]
        if np.any((g[:, 0] == g[:, 1]) | (g[:, 1] == g[:, 2]) | (g[:, 0] == g[:, 2])):
            assert kc.edge_check(g, nv) == kc.CHECK_DEGENERATE
        else:
            assert kc.edge_check(g, nv) == kc.CHECK_OPEN and not _reference_closed(g)
    assert kc.edge_check(f[:-1], nv) == kc.CHECK_OPEN  # a hole


def test_signed_volume_of_boxes_and_spheres(sphere):
    box = trimesh.creation.box(extents=(0.3, 0.002, 0.004))
    box.apply_translation((0.25, 1.0, 0.2))
    vb = kc.signed_volume(np.asarray(box.vertices), np.asarray(box.faces, dtype=np.int64))
    assert vb == pytest.approx(0.3 * 0.002 * 0.004, rel=1e-12)
    v, f = sphere
    assert kc.signed_volume(v, f) == pytest.approx(trimesh.Trimesh(v, f).volume, rel=1e-12)
    assert kc.signed_volume(v, f[:, ::-1].copy()) == pytest.approx(-kc.signed_volume(v, f))


@pytest.mark.parametrize("decimals", [0, 1, 3, 9, 18])
def test_format_fixed_matches_exact_python_formatting(decimals):
    rng = np.random.default_rng(decimals)
    vals = np.concatenate([
        rng.integers(-10**13, 10**13, size=(40, 3)),
        np.array([[0, -1, 1], [10**decimals, -(10**decimals), 7], [2**62 - 1, -(2**62 - 1), 5]]),
    ]).astype(np.int64)
    pieces = ['<v x="', '" y="', '" z="', '"/>\n']

    def fmt(x):
        s = "-" if x < 0 else ""
        u = abs(int(x))
        if decimals == 0:
            return s + str(u)
        return s + str(u // 10**decimals) + "." + str(u % 10**decimals).zfill(decimals)

    expect = "".join(
        pieces[0] + fmt(r[0]) + pieces[1] + fmt(r[1]) + pieces[2] + fmt(r[2]) + pieces[3]
        for r in vals
    )
    enc = [p.encode() for p in pieces]
    lit = np.frombuffer(b"".join(enc), dtype=np.uint8)
    start = np.concatenate([[0], np.cumsum([len(e) for e in enc])]).astype(np.int64)
    got = kn.format_fixed(vals, decimals, lit, start).tobytes().decode()
    assert got == expect


def test_format_fixed_of_rounded_floats_reads_back_within_half_a_unit():
    rng = np.random.default_rng(3)
    x = rng.uniform(-700.0, 700.0, size=(200, 3))
    lit = np.frombuffer(b"v   \n", dtype=np.uint8)
    start = np.array([0, 2, 3, 4, 5], dtype=np.int64)
    text = kn.format_fixed(np.rint(x * 1e9).astype(np.int64), 9, lit, start).tobytes()
    back = np.array([[float(t) for t in ln.split()[1:]] for ln in text.decode().splitlines()])
    np.testing.assert_allclose(back, x, rtol=0, atol=0.5e-9 + 1e-12)
    assert text.decode().splitlines()[0] == "v " + " ".join("%.9f" % t for t in x[0])


def _stl_records_reference(corners):
    """The 50-byte STL records of float64 corners (F, 3, 3), by numpy: the unit normal
    from the same float64 products, then everything rounded to float32."""
    u = corners[:, 1] - corners[:, 0]
    v = corners[:, 2] - corners[:, 0]
    n = np.column_stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
                         u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                         u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]])
    ln = np.sqrt(n[:, 0] * n[:, 0] + n[:, 1] * n[:, 1] + n[:, 2] * n[:, 2])[:, None]
    n = np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
    rec = np.zeros(len(corners), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"] = n
    rec["v"] = corners
    return rec.tobytes()


def test_stl_records_match_numpy(sphere):
    v, f = sphere
    v = v * 123.0 + np.array([10.0, -5.0, 2.0])
    f = np.concatenate([f, np.array([[0, 0, 1]])])  # a zero-area triangle: normal 0
    v32 = v.astype(np.float32)
    got = kn.stl_records_f32(v32, f)
    assert got.tobytes() == _stl_records_reference(v32[f].astype(np.float64))
    rec = np.frombuffer(got.tobytes(),
                        dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
    np.testing.assert_allclose(rec["n"], n.astype(np.float32), rtol=0, atol=1e-6)
    np.testing.assert_array_equal(rec["v"], tri.astype(np.float32))
    assert np.all(rec["a"] == 0)
    assert np.all(rec["n"][-1] == 0)


def _star(rng, k):
    """A random simple counter-clockwise polygon: star-shaped about its centre."""
    ang = (np.arange(k) + rng.uniform(0, 0.9, size=k)) * (2 * np.pi / k)  # gaps < pi
    r = rng.uniform(0.2, 1.0, size=k)
    return np.column_stack([r * np.cos(ang), r * np.sin(ang)]) * 1e-3 + 0.1


@pytest.mark.parametrize("seed", range(4))
def test_ear_clip_tiles_random_simple_polygons(seed):
    import shapely

    rng = np.random.default_rng(seed)
    rings = [_star(rng, k) for k in rng.integers(5, 60, size=25)]
    assert all(shapely.Polygon(r).is_valid for r in rings)
    size = np.array([len(r) for r in rings], dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
    pts = np.concatenate(rings)
    faces = np.arange(len(rings), dtype=np.int64)
    tri, owner, ok = kt.ear_clip_faces(pts, start, size, faces, 256)
    assert ok.all()
    assert np.array_equal(np.bincount(owner, minlength=len(rings)), size - 2)
    for j, ring in enumerate(rings):
        t = pts[tri[owner == j]]
        assert np.all((tri[owner == j] >= start[j]) & (tri[owner == j] < start[j] + size[j]))
        u, v = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
        area = 0.5 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
        assert np.all(area > 0)  # counter-clockwise, not degenerate
        poly = shapely.Polygon(ring)
        union = shapely.unary_union([shapely.Polygon(x) for x in t])
        # the triangles tile the polygon: no overlap (areas add up) and nothing outside
        assert area.sum() == pytest.approx(poly.area, rel=1e-9)
        assert union.area == pytest.approx(poly.area, rel=1e-9)
        assert poly.symmetric_difference(union).area < 1e-9 * poly.area


def test_ear_clip_leaves_degenerate_or_large_polygons_to_the_caller():
    line = np.column_stack([np.arange(6.0), np.zeros(6)])  # all corners collinear
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.5, 1.0], [0.0, 1.0]])
    pts = np.concatenate([line, sq])
    start = np.array([0, 6], dtype=np.int64)
    size = np.array([6, 5], dtype=np.int64)
    tri, owner, ok = kt.ear_clip_faces(pts, start, size, np.array([0, 1]), 256)
    assert ok.tolist() == [False, True]
    assert np.all(owner == 1) and len(tri) == 3
    _, _, ok = kt.ear_clip_faces(pts, start, size, np.array([1]), 4)
    assert ok.tolist() == [False]


def test_zip_walls_cover_each_strip_once():
    # one wall segment from (0, 0) to (1, 0): bottom row with extra points at t = 0.3,
    # 0.5, top row with extra points at 0.5 (a tie) and 0.8; a plain segment back
    outline = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]])
    ring_lo = np.array([[0.0, 0.0], [0.3, 0.0], [0.5, 0.0], [1.0, 0.0], [0.5, 1.0]])
    ring_hi = np.array([[0.0, 0.0], [0.5, 0.0], [0.8, 0.0], [1.0, 0.0], [0.5, 1.0]])
    orig = np.array([0, 3, 4], dtype=np.int64)
    pieces = np.array([3, 1, 1], dtype=np.int64)
    pieces_hi = np.array([3, 1, 1], dtype=np.int64)
    g_lo = np.arange(5, dtype=np.int64)
    g_hi = np.arange(5, 10, dtype=np.int64)
    tri = kt.zip_walls(outline, np.array([0], dtype=np.int64), ring_lo, orig, pieces, g_lo,
                       ring_hi, orig, pieces_hi, g_hi)
    assert len(tri) == 3 + 3 + 2 - 2  # p + q - 2 with p = q = 4
    # unfold the strip: bottom points at (t, 0), top points at (t, 1)
    t = np.concatenate([ring_lo[:, 0], ring_hi[:, 0]])
    h = np.concatenate([np.zeros(5), np.ones(5)])
    p = np.stack([t[tri], h[tri]], axis=-1)
    u, v = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * (u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])
    # (bottom, top, next) turns clockwise in (t, h): all the same sign, total = strip
    assert np.all(area < 0)
    assert -area.sum() == pytest.approx(1.0, rel=1e-12)
    used = set(tri.ravel().tolist())
    assert used == {0, 1, 2, 3, 5, 6, 7, 8}  # every point of the strip, nothing else


def test_cap_faces_orients_each_face_and_marks_its_side():
    # A's bottom dips to (2, 0); B's ends at (2, 0.5): A \ B is the triangle
    # (1, 0), (2, 0), (2, 0.5) of area 1/4, B \ A is empty
    ra = np.array([[0, 1], [0, 0], [1, 0], [2, 0], [2, 0.5], [2, 1]], dtype=float)
    rb = np.array([[0, 1], [0, 0], [1, 0], [2, 0.5], [2, 1]], dtype=float)
    ga = np.array([0, 1, 2, 3, 4, 5])
    gb = np.array([0, 1, 2, 4, 5])
    i64 = lambda *x: np.array(x, dtype=np.int64)  # noqa: E731
    pts, gid, start, length, up = kt.cap_faces(ra, rb, ga, gb, i64(2), i64(2), i64(2), i64(1))
    assert length.tolist() == [3] and up.tolist() == [True]
    assert gid.tolist() == [2, 3, 4]
    # the other way round the same region is B \ A: clockwise, reversed, not "up"
    pts2, gid2, _, length2, up2 = kt.cap_faces(rb, ra, gb, ga, i64(2), i64(2), i64(1), i64(2))
    assert length2.tolist() == [3] and up2.tolist() == [False]
    x, z = pts2[:, 0], pts2[:, 1]
    area = 0.5 * np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z)
    assert area == pytest.approx(0.25, rel=1e-15)  # counter-clockwise after reversal
    assert sorted(gid2.tolist()) == [2, 3, 4]
    # a face of zero area (A and B along the same line) is dropped
    flat_a = np.array([[0, 1], [0, 0], [1, 0], [2, 0], [2, 1]], dtype=float)
    flat_b = np.array([[0, 1], [0, 0], [2, 0], [2, 1]], dtype=float)
    out = kt.cap_faces(flat_a, flat_b, np.arange(5), np.array([0, 1, 3, 4]),
                       i64(1), i64(1), i64(2), i64(1))
    assert len(out[2]) == 0


def test_unique_points_matches_numpy_unique():
    rng = np.random.default_rng(8)
    base = np.round(rng.uniform(0, 1, size=(300, 2)), 2)  # many repeats, equal-x runs
    pts = np.concatenate([base, base[::3], np.array([[0.5, -0.0], [0.5, 0.0]])])
    uniq, inv = kno.unique_points(pts, 7)
    expect, expect_inv = np.unique(pts + 0.0, axis=0, return_inverse=True)  # + 0.0: -0 -> 0
    np.testing.assert_array_equal(uniq, expect)
    np.testing.assert_array_equal(inv - 7, expect_inv.ravel())


@pytest.mark.parametrize("seed", range(5))
def test_node_rings_equals_the_numpy_reference(seed):
    from anaglyph_caustics.exchange import mesh as mesh_mod
    from anaglyph_caustics.testing.geometry import synthetic_geometry

    g = synthetic_geometry(4, 30, seed=seed)
    rows = mesh_mod.validate_geometry(g)
    n_extra = 0
    for lo, hi in zip(rows[:-1], rows[1:], strict=True):
        a = np.asarray(lo.vertices, dtype=np.float64)
        b = mesh_mod._snap(np.asarray(hi.vertices, dtype=np.float64), a, hi)
        (ra, oa), (rb, ob) = mesh_mod._node_pair(a, b)
        ka, koa, kb, kob = kno.node_rings(a, np.ascontiguousarray(b), mesh_mod._ON_SEGMENT_TOL)
        np.testing.assert_array_equal(ka, ra)
        np.testing.assert_array_equal(koa, oa)
        np.testing.assert_array_equal(kb, rb)
        np.testing.assert_array_equal(kob, ob)
        n_extra += len(ka) - len(a) + len(kb) - len(b)
    assert n_extra > 0  # the outlines do cross: the test exercises the insertion


def test_node_rings_inserts_a_crossing_into_both_and_a_touching_corner():
    a = np.array([[0.0, 1.0], [0.0, 0.0], [2.0, 0.0], [2.0, 1.0]])  # square-ish, CCW
    b = np.array([[0.0, 1.0], [0.0, 0.5], [1.0, -0.5], [2.0, 0.5], [2.0, 1.0]])
    ra, oa, rb, ob = kno.node_rings(a, b, 1e-12)
    # b's corners (0, 0.5) and (2, 0.5) lie on a's sides; b crosses a's bottom twice
    np.testing.assert_allclose(ra, [[0, 1], [0, 0.5], [0, 0], [0.5, 0], [1.5, 0], [2, 0],
                                    [2, 0.5], [2, 1]], atol=1e-15)
    assert oa.tolist() == [0, 2, 5, 7]
    np.testing.assert_allclose(rb, [[0, 1], [0, 0.5], [0.5, 0], [1, -0.5], [1.5, 0],
                                    [2, 0.5], [2, 1]], atol=1e-15)
    assert ob.tolist() == [0, 1, 3, 5, 6]
    # the crossings are bit-identical in both rings
    assert {tuple(p) for p in ra} & {tuple(p) for p in rb} >= {tuple(ra[3]), tuple(ra[4])}


def _fan_mesh(n):
    """A closed double cone over an n-gon: two apex vertices with n corners each."""
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(n)])
    v = np.vstack([v, [[0, 0, 1], [0, 0, -1]]])
    i = np.arange(n)
    top = np.column_stack([i, (i + 1) % n, np.full(n, n)])
    bottom = np.column_stack([(i + 1) % n, i, np.full(n, n + 1)])
    return v, np.vstack([top, bottom]).astype(np.int64)


@pytest.mark.parametrize("n", [5, 40, 100])  # a vertex of 5 to 100 corners (both sorts)
def test_edge_check_of_high_degree_vertices_agrees_with_the_reference(n):
    v, f = _fan_mesh(n)
    assert kc.edge_check(f, len(v)) == kc.CHECK_OK and _reference_closed(f)
    rng = np.random.default_rng(n)
    for _ in range(20):
        g = f.copy()
        i = rng.integers(len(g))
        g[i, rng.integers(3)] = rng.integers(len(v))
        if np.any((g[:, 0] == g[:, 1]) | (g[:, 1] == g[:, 2]) | (g[:, 0] == g[:, 2])):
            assert kc.edge_check(g, len(v)) == kc.CHECK_DEGENERATE
        else:
            assert (kc.edge_check(g, len(v)) == kc.CHECK_OK) == _reference_closed(g)
    # the same edge twice in one direction, with its reverse twice as well
    two = np.vstack([f, f[:1], f[:1, ::-1]])
    assert kc.edge_check(two, len(v)) == kc.CHECK_OPEN


def test_volume_and_area_give_the_volume_to_the_bit_and_the_numpy_area(sphere):
    v, f = sphere
    v = v * 0.01 + np.array([0.2, 1.0, 0.3])
    vol, area = kc.volume_and_area(v, f)
    assert vol == kc.signed_volume(v, f)
    tri = v[f]
    ref = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                               axis=1).sum()
    assert area == pytest.approx(ref, rel=1e-12)


def test_volume_and_float32_zero_area_in_one_pass_equal_the_two_kernels():
    rng = np.random.default_rng(4)
    base = 0.2 + rng.integers(0, 4, size=(60, 3)) * 1e-6
    v = base + rng.choice([0.0, 3e-12, 2e-9], size=(60, 3))
    f = np.array([rng.choice(60, 3, replace=False) for _ in range(3000)], dtype=np.int64)
    vol, n_zero = kc.volume_and_zero_area_f32(v, 1e3, f)
    assert vol == kc.signed_volume(v, f)  # to the bit
    assert n_zero == kc.zero_area_faces_f32(v, 1e3, f).sum() > 0
    # on a grid, the faces indexing grid points in another order than the vertices (some
    # points unused, outside the vertices' box): the same two numbers to the bit
    g = 1e-6
    P = rng.integers(-200, 200, size=(80, 3))
    P[::7] = P[0]  # some grid points repeated
    used = np.unique(f)
    perm = rng.permutation(len(used))
    verts = P[used[perm]].astype(np.float64) * g
    where = np.empty(60, dtype=np.int64)
    where[used[perm]] = np.arange(len(used))
    P[60:] = 10**6  # never used
    vol_g, zero_g = kc.volume_and_zero_area_f32_on_grid(P, g, 1e3, f, verts)
    assert (vol_g, zero_g) == kc.volume_and_zero_area_f32(verts, 1e3, where[f])
    assert zero_g > 0


def test_float32_zero_area_kernel_equals_the_rounded_copy():
    rng = np.random.default_rng(3)
    # metres near 0.2 m, some corners a few nanometres apart (collapse in float32 mm)
    base = 0.2 + rng.integers(0, 4, size=(60, 3)) * 1e-6
    v = base + rng.choice([0.0, 3e-12, 2e-9], size=(60, 3))
    f = np.array([rng.choice(60, 3, replace=False) for _ in range(3000)], dtype=np.int64)
    ref = kc.zero_area_faces((v * 1e3).astype(np.float32).astype(np.float64), f)
    assert ref.any() and not ref.all()
    np.testing.assert_array_equal(kc.zero_area_faces_f32(v, 1e3, f), ref)


@pytest.mark.parametrize("n", [0, 1, 7, 5000])
def test_radix_argsort_is_numpys_stable_argsort(n):
    from anaglyph_caustics._kernels import mesh_grid as kg

    rng = np.random.default_rng(n)
    for hi in (3, 2**20, 2**62):  # many ties, some, hardly any; 1 to 6 digit passes
        k = rng.integers(0, hi, size=n, dtype=np.int64)
        np.testing.assert_array_equal(kg.radix_argsort(k), np.argsort(k, kind="stable"))


@pytest.mark.parametrize("nearly", [True, False])
def test_sort_by_x_then_within_x_is_numpys_stable_argsort(nearly):
    from anaglyph_caustics._kernels import mesh_grid as kg

    rng = np.random.default_rng(2)
    x = np.sort(rng.integers(0, 500, size=20000))
    yz = rng.integers(0, 2**12, size=20000)
    if nearly:  # sorted within x but for a few swaps: the insertion sort finishes
        yz = np.sort(yz.reshape(-1, 10), axis=1).reshape(-1)
        i = rng.integers(0, len(yz) - 1, size=50)
        yz[i], yz[i + 1] = yz[i + 1], yz[i]
    else:  # random within x: too many moves, the radix sort of all bits finishes
        x = rng.permutation(x)
    yz[::7] = yz[0]  # ties
    key = (x << 12) | yz
    order, skey = kg._sort_by_x_then_fix(key.copy(), 12)
    ref = np.argsort(key, kind="stable")
    np.testing.assert_array_equal(order, ref)
    np.testing.assert_array_equal(skey, key[ref])


def test_weld_of_points_too_far_apart_for_side_by_side_keys_is_np_unique():
    from anaglyph_caustics._kernels import mesh_grid as kg

    rng = np.random.default_rng(8)
    ig = rng.integers(0, 4, size=(500, 3)) * 2**19  # 21 bits each: 63 > 62
    lo, hi = ig.min(axis=0), ig.max(axis=0)
    nu, first, inv = kg.weld_sorted(ig, lo, hi - lo + 1)
    _, first_ref, inv_ref = np.unique(ig, axis=0, return_index=True, return_inverse=True)
    assert nu == len(first_ref) < len(ig)
    np.testing.assert_array_equal(first, first_ref)
    np.testing.assert_array_equal(inv, inv_ref.reshape(-1))


def test_grid_weld_and_remap_kernels_equal_their_numpy_expressions():
    from anaglyph_caustics._kernels import mesh_grid as kg

    rng = np.random.default_rng(11)
    v = rng.integers(-50, 50, size=(3000, 3)) * 1e-6 + rng.normal(0, 2e-7, size=(3000, 3))
    v[:40, 1:] = rng.normal(0, 2e-7, size=(40, 2))  # 40 points on one grid line
    ig, lo, hi = kg.grid_points(v, 1e-6)
    ref = np.rint(v / 1e-6).astype(np.int64)
    np.testing.assert_array_equal(ig, ref)
    np.testing.assert_array_equal(lo, ref.min(axis=0))
    np.testing.assert_array_equal(hi, ref.max(axis=0))
    span = hi - lo + 1
    key = ((ig[:, 0] - lo[0]) * span[1] + (ig[:, 1] - lo[1])) * span[2] + (ig[:, 2] - lo[2])
    uk, first, inv_ref = np.unique(key, return_index=True, return_inverse=True)
    nu, first_k, inv = kg.weld_sorted(ig, lo, span)
    assert nu == len(uk) < len(ig)  # some points welded
    np.testing.assert_array_equal(first_k, first)
    pts = ig[first]
    np.testing.assert_array_equal(inv, inv_ref.reshape(-1))
    np.testing.assert_array_equal(kg.shared_corner_mask(inv, nu),
                                  np.bincount(inv_ref, minlength=nu) > 1)
    f = rng.integers(0, len(v), size=(4000, 3)).astype(np.int64)
    # and triangles of three points on one grid line (collinear, some welded)
    f[::40] = rng.choice(40, size=(100, 3))
    g = inv_ref[f]
    rep = (g[:, 0] == g[:, 1]) | (g[:, 1] == g[:, 2]) | (g[:, 0] == g[:, 2])
    assert rep.any()
    h = f.copy()
    n, flat = kg.remap_drop_repeated(h, inv, ig)
    np.testing.assert_array_equal(h[:n], g[~rep])
    flat_ref = np.nonzero(kc.zero_area_faces(pts, g[~rep]))[0]
    assert 0 < len(flat_ref) < n  # some kept triangles collinear (small coordinates)
    np.testing.assert_array_equal(flat, flat_ref)
    keep = rng.random(n) < 0.7
    k = h[:n].copy()
    assert kg.compress_rows(k, keep) == keep.sum()
    np.testing.assert_array_equal(k[:keep.sum()], h[:n][keep])
    mask = rng.random(nu) < 0.01
    np.testing.assert_array_equal(kg.faces_touching(g, mask),
                                  np.nonzero(mask[g].any(axis=1))[0])
    # the points some face uses, renumbering, the vertices in metres
    k = g[~rep][:50].copy()
    used_ref = np.zeros(nu, dtype=bool)
    used_ref[k] = True
    np.testing.assert_array_equal(kg.corner_mask(k, nu), used_ref)
    remap = np.cumsum(used_ref) - 1
    k_ref = remap[k]
    kg.renumber(k, remap)
    np.testing.assert_array_equal(k, k_ref)
    pick = np.flatnonzero(used_ref)
    np.testing.assert_array_equal(kg.scale_points(pts, pick, 1e-6),
                                  pts[pick].astype(np.float64) * 1e-6)
    out = kg.first_index(first_k, used_ref, len(ig))
    np.testing.assert_array_equal(out[first_k[used_ref]], remap[used_ref])


def test_scaled_stl_records_equal_the_records_of_the_rounded_corners(sphere):
    v, f = sphere
    v = v * 0.01 + np.array([0.2, 1.0, 0.3])  # metres, 200 mm to 1 m from the origin
    c = (v[f] * 1e3).astype(np.float32).astype(np.float64)
    got = kn.stl_records_f32((v * 1e3).astype(np.float32), f)
    assert got.tobytes() == _stl_records_reference(c)


def _drop_collinear_reference(g):
    """The numpy rounds of the outline kernel: mark, drop the first of each run."""
    while len(g) >= 3:
        prev, nxt = np.roll(g, 1, axis=0), np.roll(g, -1, axis=0)
        u, v = g - prev, nxt - g
        cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        drop = np.all(u == 0, axis=1) | ((cross == 0) & ((u * v).sum(axis=1) > 0))
        if not drop.any():
            break
        idx = np.nonzero(drop)[0]
        keep_drop = np.ones(len(idx), dtype=bool)
        keep_drop[1:] = np.diff(idx) > 1
        if len(idx) > 1 and idx[0] == 0 and idx[-1] == len(g) - 1:
            keep_drop[-1] = False
        mask = np.ones(len(g), dtype=bool)
        mask[idx[keep_drop]] = False
        g = g[mask]
    return g


def _random_ring(rng, n, span):
    """A ring of n integer corners: a star-shaped polygon or, half the time, any points."""
    if rng.random() < 0.5:
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        r = rng.uniform(0.3, 1.0, n) * span
        g = np.rint(np.column_stack([r * np.cos(ang), r * np.sin(ang)])).astype(np.int64)
    else:
        g = rng.integers(-span, span + 1, size=(n, 2)).astype(np.int64)
    return g[::-1].copy() if rng.random() < 0.5 else g


@pytest.mark.parametrize("seed", range(4))
def test_drop_collinear_kernel_equals_the_numpy_rounds(seed):
    from anaglyph_caustics._kernels import outline as ko

    rng = np.random.default_rng(seed)
    for _ in range(300):
        g = _random_ring(rng, int(rng.integers(3, 30)), int(rng.integers(1, 6)))
        # repeated and collinear corners: duplicate some, insert midpoints of others
        if rng.random() < 0.5:
            g = np.repeat(g, rng.integers(1, 3, size=len(g)), axis=0)
        np.testing.assert_array_equal(ko.drop_collinear(g), _drop_collinear_reference(g))


@pytest.mark.parametrize("seed", range(4))
def test_ring_proved_simple_only_where_geos_finds_it_simple(seed):
    """Where the kernel proves a ring simple, GEOS agrees on the ring in metres (the
    grid's coordinates, as snap_outline passes them), its area is positive and the
    orientation is GEOS's; most star-shaped rings are proved, so the fast path is used."""
    import shapely

    from anaglyph_caustics._kernels import outline as ko

    rng = np.random.default_rng(seed)
    proved = 0
    for _ in range(1500):
        n = int(rng.integers(3, 40))
        g = _random_ring(rng, n, int(rng.choice([2, 4, 50, 10**5])))
        code = ko.ring_simple_orientation(g)
        m = g.astype(np.float64) * 1e-6
        if code != 0:
            ring = shapely.LinearRing(m)
            assert ring.is_simple and shapely.Polygon(m).area > 0
            assert ring.is_ccw == (code > 0)
            proved += 1
    assert proved > 300
    # a simple star polygon of distinct corners with turns everywhere is proved
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    r = np.where(np.arange(24) % 2, 40000, 100000)
    star = np.rint(np.column_stack([r * np.cos(ang), r * np.sin(ang)])).astype(np.int64)
    assert ko.ring_simple_orientation(star) == 1
    assert ko.ring_simple_orientation(star[::-1].copy()) == -1
    # teeth of one height: corners on other segments' lines that do not touch them
    comb = np.array([[0, 0], [10, 0], [10, 5], [8, 5], [8, 2], [6, 2], [6, 5], [4, 5],
                     [4, 2], [2, 2], [2, 5], [0, 5]], dtype=np.int64)
    assert ko.ring_simple_orientation(comb) == 1 and shapely.LinearRing(comb).is_simple
    bow = np.array([[0, 0], [10, 10], [10, 0], [0, 10]], dtype=np.int64)  # crosses itself
    assert ko.ring_simple_orientation(bow) == 0 and not shapely.LinearRing(bow).is_simple
    touch = np.array([[0, 0], [10, 0], [10, 10], [5, 0], [0, 10]], dtype=np.int64)
    assert ko.ring_simple_orientation(touch) == 0  # a corner on another segment
    # beyond the coordinates where the float argument holds, GEOS is left to decide
    big = np.array([[0, 0], [2**22, 0], [0, 7]], dtype=np.int64)
    assert ko.ring_simple_orientation(big) == 0
    assert ko.ring_simple_orientation(big - [1, 0]) == 1
