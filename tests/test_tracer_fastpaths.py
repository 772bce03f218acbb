"""The tracer's fast paths against brute force (issue 4, "Performance").

* A row's full-width flat top is not in the bin lists; ``_find_hit`` intersects it in
  closed form and ``point_in_row`` counts its crossing analytically. Both are checked
  against a brute-force scan over every segment of the row, top included.
* Directions are renormalised only after bent normals and when recorded: the recorded
  directions must still be unit vectors.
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
