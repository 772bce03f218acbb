"""The tracer's fast paths against brute force (issue 4, "Performance").

* A row's full-width flat top is not in the bin lists; ``_find_hit`` intersects it in
  closed form and ``point_in_row`` counts its crossing analytically. Both are checked
  against a brute-force scan over every segment of the row, top included.
* Directions are renormalised only after bent normals and when recorded: the recorded
  directions must still be unit vectors.
* The binning keeps four numbers of each photon's landing line and one set of label
  moments for all screens (``landing_lines``, ``deposit``, ``screen_moments``): checked
  against intersecting every photon with every screen plane in numpy.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from anaglyph_caustics._kernels import trace as K
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation.tracer import _KERNEL_GEOMETRY_KEYS, prepare_geometry

sys.path.insert(0, str(Path(__file__).parent))
from test_tracer_geometries import PMMA, synthetic_lens, zigzag_strip  # noqa: E402


def _row_segments(geo, r):
    """Global indices of row r's segments (rows sorted by y, as prepare_geometry sorts)."""
    n = len(geo["seg4"])
    ends = np.flatnonzero(geo["seg_next"] != np.arange(n) + 1) + 1  # a row's last segment
    starts = np.concatenate([[0], ends[:-1]])
    return np.arange(starts[r], ends[r])


def _brute_hit(geo, segs, px, pz, dx, dz, last, tmax):
    """Nearest (segment, t) of a 2-D ray among ``segs`` by testing every one."""
    best, best_t = -1, tmax
    for s in segs:
        if s == last:
            continue
        ax, az, ex, ez = geo["seg4"][s]
        den = dx * ez - dz * ex
        if den == 0.0:
            continue
        qx, qz = ax - px, az - pz
        t = (qx * ez - qz * ex) / den
        u = (qx * dz - qz * dx) / den
        if 0.0 <= u <= 1.0 and K._T_EPS < t < best_t:
            best, best_t = s, t
    return best, best_t


def _brute_inside(geo, segs, px, pz):
    """Even-odd rule with a ray towards +z over every segment (the kernel's half-open rule)."""
    inside = False
    for s in segs:
        ax, az, ex, ez = geo["seg4"][s]
        xb = ax + ex
        if (ax <= px < xb) or (xb <= px < ax):
            if az + ez * (px - ax) / ex > pz:
                inside = not inside
    return inside


def _hit_args(geo):
    return (geo["row_nb"], geo["row_x0"], geo["row_bw"], geo["row_inv_bw"], geo["row_cell0"],
            geo["cell_ptr"], geo["cell_seg"], geo["seg4"], geo["row_top_seg"], geo["z_top"],
            geo["row_xmin"], geo["row_xmax"])


@pytest.fixture(scope="module", params=["prisms", "zigzag"])
def geo(request):
    if request.param == "prisms":
        g = synthetic_lens(10, 3, mean_shift=0.1, inactive=0.3, seed=4)
    else:
        g = zigzag_strip(teeth=5)
    return prepare_geometry(g)


def test_flat_tops_are_out_of_the_bin_lists(geo):
    tops = geo["row_top_seg"]
    assert np.all(tops >= 0), "these rows all have a full-width flat top at z_top"
    assert not np.isin(tops, geo["cell_seg"]).any()
    assert np.all(geo["seg_kind"][tops] == K._KIND_TOP)
    # every other segment is still listed
    others = np.setdiff1d(np.arange(len(geo["seg4"])), tops)
    assert np.isin(others, geo["cell_seg"]).all()


def test_find_hit_matches_brute_force(geo):
    rng = np.random.default_rng(11)
    args = _hit_args(geo)
    n_rows = geo["row_y0"].size
    hits_top = hits_other = 0
    for _ in range(1500):
        r = int(rng.integers(n_rows))
        segs = _row_segments(geo, r)
        x0, x1 = geo["row_xmin"][r], geo["row_xmax"][r]
        z0, z1 = geo["row_zmin"][r], geo["z_top"]
        px = rng.uniform(x0 - 0.1 * (x1 - x0), x1 + 0.1 * (x1 - x0))
        pz = rng.uniform(z0 - 0.2 * (z1 - z0), z1 + 0.2 * (z1 - z0))
        a = rng.uniform(0, 2 * math.pi)
        dx, dz = math.cos(a), math.sin(a)
        last = int(rng.choice(segs)) if rng.uniform() < 0.3 else -1
        tmax = math.inf if rng.uniform() < 0.7 else rng.uniform(0, 2 * (z1 - z0))
        s, t, _ = K._find_hit(r, px, pz, dx, dz, last, tmax, *args)
        sb, tb = _brute_hit(geo, segs, px, pz, dx, dz, last, tmax)
        assert s == sb
        if s >= 0:
            assert t == pytest.approx(tb, rel=1e-9, abs=1e-15)
            if s == geo["row_top_seg"][r]:
                hits_top += 1
            else:
                hits_other += 1
    assert hits_top > 50 and hits_other > 50  # both paths exercised


def test_find_hit_from_the_top_downwards_skips_it(geo):
    # the path of every photon: from a point of the top (last = top) into the glass
    args = _hit_args(geo)
    r = 0
    top = int(geo["row_top_seg"][r])
    segs = _row_segments(geo, r)
    for px in np.linspace(geo["row_xmin"][r], geo["row_xmax"][r], 41)[1:-1]:
        s, t, _ = K._find_hit(r, px, geo["z_top"], 0.01, -1.0, top, math.inf, *args)
        sb, tb = _brute_hit(geo, segs, px, geo["z_top"], 0.01, -1.0, top, math.inf)
        assert s == sb and s != top and s >= 0
        assert t == pytest.approx(tb, rel=1e-9)


def test_point_in_row_matches_brute_force(geo):
    rng = np.random.default_rng(5)
    n_rows = geo["row_y0"].size
    n_in = 0
    for _ in range(2000):
        r = int(rng.integers(n_rows))
        segs = _row_segments(geo, r)
        x0, x1 = geo["row_xmin"][r], geo["row_xmax"][r]
        z0, z1 = geo["row_zmin"][r], geo["z_top"]
        px = rng.uniform(x0 - 0.05 * (x1 - x0), x1 + 0.05 * (x1 - x0))
        pz = rng.uniform(z0 - 0.1 * (z1 - z0), z1 + 0.1 * (z1 - z0))
        got = K.point_in_row(r, px, pz, geo["row_nb"], geo["row_x0"], geo["row_inv_bw"],
                             geo["row_cell0"], geo["row_xmin"], geo["row_xmax"],
                             geo["cell_ptr"], geo["cell_seg"], geo["seg4"],
                             geo["row_top_seg"], geo["z_top"])
        want = _brute_inside(geo, segs, px, pz) if x0 <= px <= x1 else False
        assert got == want
        n_in += got
    assert 200 < n_in < 1800  # both answers exercised


@pytest.mark.parametrize("edge_radius", [0.0, 30e-6])
def test_recorded_directions_are_unit(edge_radius):
    g = synthetic_lens(10, 3, mean_shift=0.1, inactive=0.3, seed=4)
    geo = prepare_geometry(g, edge_radius)
    params = SimulationParameters()
    grid = np.arange(400, 701) * 1e-9
    n_of_k = np.asarray(PMMA.refractive_index(grid, check=False), float)
    cdf = np.cumsum(np.ones(grid.size))
    n = 20_000
    pos, dirn = np.empty((n, 3)), np.empty((n, 3))
    kk, st = np.empty(n, np.int32), np.empty(n, np.int8)
    lr, lc = np.empty(n, np.int32), np.empty(n, np.int32)
    K.trace_batch(0, n, n, 3, *[geo[k] for k in _KERNEL_GEOMETRY_KEYS],
                  math.cos(0.5 * params.sun_diameter), cdf, K.make_guide(cdf), False, n_of_k,
                  params.max_bounces, False, edge_radius, 0.0, 1.0, geo["seg_pixel"],
                  geo["seg_row_image"], pos, dirn, kk, st, lr, lc)
    norm = np.linalg.norm(dirn, axis=1)
    assert np.max(np.abs(norm - 1.0)) < 1e-14
    assert np.count_nonzero(st == K.STATUS_DIRECT) > n // 4


def test_guided_search_is_the_binary_search():
    # inverse-CDF sampling of rows and wavelengths: guide table + short scans must give
    # numpy's searchsorted(side="right") exactly, at bucket boundaries and cdf values too
    rng = np.random.default_rng(8)
    for size in (1, 7, 301):
        cdf = np.cumsum(rng.uniform(0.0, 2.0, size) ** 3)
        guide = K.make_guide(cdf)
        v = np.concatenate([
            rng.uniform(0.0, cdf[-1], 3000),
            cdf[:-1],  # exactly at a step
            np.nextafter(cdf[:-1], 0.0),
            np.arange(guide.size) * (cdf[-1] / guide.size),  # bucket boundaries
            np.nextafter(np.arange(1, guide.size) * (cdf[-1] / guide.size), 0.0),
        ])
        want = np.minimum(np.searchsorted(cdf, v, side="right"), size - 1)
        got = np.array([K._guided_search(cdf, guide, x) for x in v])
        np.testing.assert_array_equal(got, want)


def test_binning_by_landing_lines_is_screen_by_screen_binning():
    rng = np.random.default_rng(21)
    n, h, w, n_k = 5000, 3, 4, 7
    pos = np.column_stack([rng.uniform(-2e-3, 2e-3, n), rng.uniform(-1.5e-3, 1.5e-3, n),
                           rng.uniform(0.19, 0.2, n)])
    d = np.column_stack([rng.normal(0, 0.02, n), rng.normal(0, 0.02, n), -np.ones(n)])
    d[:50, 2] = 0.3  # going up: never on a screen
    d /= np.linalg.norm(d, axis=1)[:, None]
    k = rng.integers(0, n_k, n).astype(np.int32)
    status = rng.choice([K.STATUS_DIRECT, K.STATUS_GHOST, K.STATUS_RETURNED, K.STATUS_SIDE,
                         K.STATUS_STRAY], n, p=[0.6, 0.2, 0.1, 0.05, 0.05]).astype(np.int8)
    lab_r = rng.integers(-1, h, n).astype(np.int32)
    lab_c = np.where(lab_r >= 0, rng.integers(0, w, n), -1).astype(np.int32)
    screen_z = np.array([0.03, 0.0, -0.04])
    chan_e = rng.uniform(0.5, 1.0, (n_k, 2))
    label_e = rng.uniform(0.5, 1.0, (n_k, 3))
    x0, y1, bx, by = -3e-3, 2.5e-3, 0.5e-3, 0.5e-3
    hs, ws = 10, 12

    line = np.empty((n, 4))
    lk, lr, lc = (np.empty(n, np.int32) for _ in range(3))
    tally = np.zeros(5, np.int64)
    m = K.landing_lines(pos, d, k, status, lab_r, lab_c, 3, line, lk, lr, lc, tally)
    np.testing.assert_array_equal(tally, np.bincount(status, minlength=5))
    images = np.zeros((3, hs, ws, 2))
    lm = np.zeros((h, w, 3, 8))
    K.deposit(line, lk, lr, lc, m, screen_z, x0, y1, 1 / bx, 1 / by, chan_e, label_e, 2, 2,
              images, lm)
    moments = np.empty((3, h, w, 3, 4))
    K.screen_moments(lm, screen_z, moments)

    keep = (status <= K.STATUS_GHOST) & (d[:, 2] < 0)
    assert m == np.count_nonzero(keep)
    want_img = np.zeros_like(images)
    want_mom = np.zeros_like(moments)
    for s, zs in enumerate(screen_z):
        t = (zs - pos[:, 2]) / d[:, 2]
        xs = pos[:, 0] + t * d[:, 0]
        ys = pos[:, 1] + t * d[:, 1]
        gi = np.floor((y1 - ys) / by).astype(int)
        gj = np.floor((xs - x0) / bx).astype(int)
        on = keep & (gi >= 0) & (gi < hs) & (gj >= 0) & (gj < ws)
        np.add.at(want_img[s], (gi[on], gj[on]), chan_e[k[on]])
        lab = keep & (status == K.STATUS_DIRECT) & (lab_r >= 0)
        for wt in range(3):
            e = label_e[k[lab], wt]
            at = (s, lab_r[lab], lab_c[lab], wt)
            np.add.at(want_mom, at + (0,), e)
            np.add.at(want_mom, at + (1,), e * xs[lab])
            np.add.at(want_mom, at + (2,), e * ys[lab])
            np.add.at(want_mom, at + (3,), e * xs[lab] ** 2)
    assert want_img.sum() > 0 and np.count_nonzero(want_img[0] != want_img[2])
    np.testing.assert_allclose(images, want_img, rtol=1e-12, atol=0)
    np.testing.assert_allclose(moments, want_mom, rtol=1e-9, atol=1e-18)


def test_csr_scatter_is_a_stable_sort_by_key():
    rng = np.random.default_rng(3)
    keys = rng.integers(0, 50, 4000)
    values = rng.permutation(4000).astype(np.int32)
    ptr = np.concatenate([[0], np.cumsum(np.bincount(keys, minlength=53))]).astype(np.int64)
    got = K.csr_scatter(keys, values, ptr)
    np.testing.assert_array_equal(got, values[np.argsort(keys, kind="stable")])
    assert got.dtype == np.int32


def test_zeroed_buffers_are_zero_and_leave_numpys_huge_page_setting_alone():
    from anaglyph_caustics.simulation.tracer import _SET_MADVISE_HUGEPAGE as setter
    from anaglyph_caustics.simulation.tracer import _zeroed

    a = _zeroed((300, 1000), dtype=np.int32)
    assert a.dtype == np.int32 and a.shape == (300, 1000) and not a.any()
    if setter is not None:
        original = setter(True)
        try:
            for state in (True, False):
                setter(state)
                _zeroed((4, 1 << 20))
                assert setter(state) is state  # returns the setting _zeroed left behind
        finally:
            setter(original)
