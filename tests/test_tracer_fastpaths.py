"""The tracer's fast paths against brute force.

* A row's full-width flat top is not in the bin lists; ``_find_hit`` intersects it in
  closed form and ``point_in_row`` counts its crossing analytically. Both are checked
  against a brute-force scan over every segment of the row, top included.
* Rows that are height fields (a full-width flat top over a left-to-right chain) are
  walked along that chain (``_chain_start``, ``_chain_hit``, with whole blocks of it
  skipped): checked against the brute-force scan, and the kernel's fast path for ideal
  sheets over such rows against its general loop, photon by photon.
* The flanks of a zigzag tooth are traced without the chain walk (the glass over a V
  is convex): the pairing of the flanks, and the fast path against the general loop on
  teeth that return everything, that leak (no total reflection) and that send the ray
  out of the tooth's span.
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

from anaglyph_caustics._kernels import binning as kb
from anaglyph_caustics._kernels import hits as kh
from anaglyph_caustics._kernels import photon as kp
from anaglyph_caustics._kernels import rng as kr
from anaglyph_caustics.geometry_types import (
    SEG_FACET,
    SEG_SIDE,
    SEG_TOP,
    SEG_ZIGZAG,
    LensGeometry,
)
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation.tracer import _kernel_tables, prepare_geometry

sys.path.insert(0, str(Path(__file__).parent))
from test_tracer_geometries import (  # noqa: E402
    PMMA,
    _row,
    synthetic_lens,
    zigzag_strip,
)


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
        if 0.0 <= u <= 1.0 and kh._T_EPS < t < best_t:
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
    assert np.all(geo["seg_kind"][tops] == kp._KIND_TOP)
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
        s, t, _ = kh._find_hit(r, px, pz, dx, dz, last, tmax, *args)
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
        s, t, _ = kh._find_hit(r, px, geo["z_top"], 0.01, -1.0, top, math.inf, *args)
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
        got = kh.point_in_row(r, px, pz, geo["row_nb"], geo["row_x0"], geo["row_inv_bw"],
                             geo["row_cell0"], geo["row_xmin"], geo["row_xmax"],
                             geo["cell_ptr"], geo["cell_seg"], geo["seg4"],
                             geo["row_top_seg"], geo["z_top"])
        want = _brute_inside(geo, segs, px, pz) if x0 <= px <= x1 else False
        assert got == want
        n_in += got
    assert 200 < n_in < 1800  # both answers exercised


def test_rows_become_height_fields_with_their_top_first(geo):
    # the outlines are stored from their flat top on, the polygon itself unchanged
    starts = np.concatenate([[0], geo["row_end"][:-1]])
    assert np.all(geo["row_hf"]), "all these rows are height fields"
    np.testing.assert_array_equal(geo["row_top_seg"], starts)
    for r in range(geo["row_y0"].size):
        chain = np.arange(starts[r] + 1, geo["row_end"][r])
        assert np.all(geo["seg4"][chain, 2] >= 0.0)
        # consecutive segments join up, and the chain runs from x_min to x_max
        ends = geo["seg4"][chain, :2] + geo["seg4"][chain, 2:]
        np.testing.assert_allclose(ends[:-1], geo["seg4"][chain[1:], :2], atol=1e-15)
        assert geo["seg4"][chain[0], 0] == geo["row_xmin"][r]
        assert ends[-1, 0] == pytest.approx(geo["row_xmax"][r], abs=1e-15)


def test_rotating_an_outline_to_its_top_keeps_every_segment_and_label():
    g = zigzag_strip(teeth=4)
    row = g.rows[0]
    geo = prepare_geometry(g)
    v = row.vertices
    want = {(tuple(v[i]), tuple(v[(i + 1) % len(v)]), int(row.segment_kind[i]),
             int(row.segment_pixel[i])) for i in range(len(v))}
    a = geo["seg4"][:, :2]
    b = a + geo["seg4"][:, 2:]
    got = {(tuple(a[i]), tuple(np.round(b[i], 15)), int(geo["seg_kind"][i]),
            int(geo["seg_pixel"][i])) for i in range(len(a))}
    want = {(p, tuple(np.round(q, 15)), k, px) for p, q, k, px in want}
    assert got == want


def test_a_row_with_an_overhang_is_not_a_height_field():
    # a bottom that turns back in x (a hook) is left to the general loop and its bins
    verts = [(0.0, 0.2), (1e-3, 0.2), (0.6e-3, 0.2005), (1.2e-3, 0.2008), (1.2e-3, 0.202),
             (0.0, 0.202)]
    kinds = [SEG_FACET, SEG_FACET, SEG_FACET, SEG_SIDE, SEG_TOP, SEG_SIDE]
    g = LensGeometry((_row(0, verts, kinds, [0, 0, 0, -1, -1, -1], 0.0, 1e-3),), 0.202)
    geo = prepare_geometry(g)
    assert not geo["row_hf"][0]
    assert geo["row_top_seg"][0] == 0  # still rotated to its top, still a full-width top


def test_a_full_width_top_is_found_whatever_the_rounding_of_its_edge_vector():
    # x_right + (x_left - x_right) != x_left in binary64 for these two values (they are
    # the ends of a row of the motorcycle designed with its background at the maximum
    # angle): the top must still be recognised as full-width, the row as a height field
    x_l, x_r = -0.2373675899771305, 0.08317309034479663
    assert x_r + (x_l - x_r) != x_l
    zt = 0.203
    verts = [(x_l, 0.2), (0.5 * (x_l + x_r), 0.2001), (x_r, 0.2), (x_r, zt), (x_l, zt)]
    kinds = [SEG_FACET, SEG_FACET, SEG_SIDE, SEG_TOP, SEG_SIDE]
    g = LensGeometry((_row(0, verts, kinds, [0, 1, -1, -1, -1], 0.0, 1e-3),), zt)
    geo = prepare_geometry(g)
    assert geo["row_top_seg"][0] == 0 and geo["row_hf"][0]


def test_bin_lists_are_the_segments_overlapping_each_bin(geo):
    # the CSR lists built by the set-up kernels, against numpy: bin b of row r lists, in
    # segment order, every segment but the full-width top whose x-extent (with 1e-9 bin
    # widths of slack) overlaps it
    starts = np.concatenate([[0], geo["row_end"][:-1]])
    for r in range(geo["row_y0"].size):
        segs = np.arange(starts[r], geo["row_end"][r])
        segs = segs[segs != geo["row_top_seg"][r]]
        a = geo["seg4"][segs, 0]
        b = a + geo["seg4"][segs, 2]
        x0, bw, nb = geo["row_x0"][r], geo["row_bw"][r], geo["row_nb"][r]
        lo = np.clip(np.floor((np.minimum(a, b) - x0) / bw - 1e-9), 0, nb - 1)
        hi = np.clip(np.floor((np.maximum(a, b) - x0) / bw + 1e-9), 0, nb - 1)
        for k in range(nb):
            c = geo["row_cell0"][r] + k
            got = geo["cell_seg"][geo["cell_ptr"][c]:geo["cell_ptr"][c + 1]]
            np.testing.assert_array_equal(got, segs[(lo <= k) & (k <= hi)])
        if geo["row_hf"][r]:
            # hf_first: the first chain segment whose right end reaches the bin's left edge
            chain = segs
            xend = np.maximum.accumulate(b)
            edges = x0 + np.arange(nb) * bw
            want = chain[np.minimum(np.searchsorted(xend, edges), chain.size - 1)]
            np.testing.assert_array_equal(
                geo["hf_first"][geo["row_cell0"][r]:geo["row_cell0"][r] + nb], want)
    # every block's z-range covers its segments
    z = geo["seg4"][:, 1]
    z2 = z + geo["seg4"][:, 3]
    blk = np.arange(z.size) // kh.BLOCK
    assert np.all(geo["blk_z"][blk, 0] == np.minimum.reduceat(np.minimum(z, z2),
                                                             np.arange(0, z.size, kh.BLOCK))[blk])
    assert np.all(geo["blk_z"][blk, 1] == np.maximum.reduceat(np.maximum(z, z2),
                                                             np.arange(0, z.size, kh.BLOCK))[blk])


def test_a_row_whose_labels_do_not_match_its_vertices_is_refused():
    from anaglyph_caustics.errors import InputError

    verts = [(0.0, 0.2), (1e-3, 0.2), (1e-3, 0.202), (0.0, 0.202)]
    g = LensGeometry((_row(0, verts, [SEG_FACET, SEG_SIDE, SEG_TOP], [0, -1, -1, -1], 0.0,
                           1e-3),), 0.202)
    with pytest.raises(InputError, match="4 vertices but 3 segment kinds"):
        prepare_geometry(g)


@pytest.mark.parametrize("case", ["nan", "two vertices", "repeated", "clockwise"])
def test_a_bad_outline_is_refused_with_its_own_reason(case):
    from anaglyph_caustics.errors import InputError

    verts = [(0.0, 0.2), (1e-3, 0.2), (1e-3, 0.202), (0.0, 0.202)]
    kinds, pix = [SEG_FACET, SEG_SIDE, SEG_TOP, SEG_SIDE], [0, -1, -1, -1]
    want = {"nan": "NaN or infinite", "two vertices": "N ≥ 3",
            "repeated": "repeated vertices", "clockwise": "counter-clockwise"}[case]
    if case == "nan":
        verts[1] = (math.nan, 0.2)
    elif case == "two vertices":
        verts, kinds, pix = verts[:2], kinds[:2], pix[:2]
    elif case == "repeated":
        verts.insert(1, verts[0])
        kinds.insert(1, SEG_FACET)
        pix.insert(1, 0)
    else:
        verts = verts[::-1]
    g = LensGeometry((_row(0, verts, kinds, pix, 0.0, 1e-3),), 0.202)
    with pytest.raises(InputError, match=want):
        prepare_geometry(g)


def _chain_hit(geo, r, px, pz, dx, dz, last, tmax):
    """The kernel's chain walk from where the kernel starts it."""
    top = int(geo["row_top_seg"][r])
    k_lo, k_hi = top + 1, int(geo["row_end"][r])
    if k_lo <= last < k_hi:
        kg = last
    else:
        kg = geo["hf_first"][geo["row_cell0"][r] + kh._bin_of(
            px, geo["row_x0"][r], geo["row_inv_bw"][r], geo["row_nb"][r])]
    kg = kh._chain_start(kg, px, dx, k_lo, k_hi, geo["seg4"])
    return kh._chain_hit(kg, k_lo, k_hi, px, pz, dx, dz, last, tmax, geo["seg4"],
                        geo["blk_z"], top, geo["z_top"], geo["row_xmin"][r],
                        geo["row_xmax"][r])


@pytest.fixture(scope="module", params=["prisms", "zigzag", "wide"])
def hf_geo(request):
    if request.param == "prisms":
        g = synthetic_lens(10, 3, mean_shift=0.1, inactive=0.3, seed=4)
    elif request.param == "zigzag":
        g = zigzag_strip(teeth=5)
    else:  # rows of ~200 segments: long walks cross many blocks
        g = synthetic_lens(60, 2, mean_shift=0.1, inactive=0.4, seed=9)
    return prepare_geometry(g)


def test_chain_walk_matches_brute_force(hf_geo):
    geo = hf_geo
    rng = np.random.default_rng(17)
    n_rows = geo["row_y0"].size
    n_hit = n_top = n_flat = 0
    for i in range(3000):
        r = int(rng.integers(n_rows))
        segs = _row_segments(geo, r)
        x0, x1 = geo["row_xmin"][r], geo["row_xmax"][r]
        z0, z1 = geo["row_zmin"][r], geo["z_top"]
        if i % 3 == 0:  # from a point of a chain segment, as after a hit
            last = int(rng.choice(segs[1:]))
            ax, az, ex, ez = geo["seg4"][last]
            u = rng.uniform()
            px, pz = ax + u * ex, az + u * ez
        else:
            last = -1 if rng.uniform() < 0.8 else int(geo["row_top_seg"][r])
            px = rng.uniform(x0 - 0.1 * (x1 - x0), x1 + 0.1 * (x1 - x0))
            pz = rng.uniform(z0 - 0.2 * (z1 - z0), z1 + 0.2 * (z1 - z0))
            if last >= 0:
                pz = z1
        if i % 4 == 0:  # near-horizontal: long walks, block skipping
            a = rng.choice([0.0, math.pi]) + rng.normal(0.0, 0.02)
            n_flat += 1
        else:
            a = rng.uniform(0, 2 * math.pi)
        dx, dz = math.cos(a), math.sin(a)
        tmax = math.inf if rng.uniform() < 0.7 else rng.uniform(0, 2 * (x1 - x0))
        s, t, _ = _chain_hit(geo, r, px, pz, dx, dz, last, tmax)
        sb, tb = _brute_hit(geo, segs, px, pz, dx, dz, last, tmax)
        assert s == sb, (i, r, px, pz, dx, dz, last, tmax)
        if s >= 0:
            assert t == pytest.approx(tb, rel=1e-9, abs=1e-15)
            n_hit += 1
            n_top += s == geo["row_top_seg"][r]
    assert n_hit > 1000 and n_top > 100 and n_flat > 500


def _trace(geo, n, seed=3, edge_radius=0.0, glued=False):
    params = SimulationParameters()
    grid = np.arange(400, 701) * 1e-9
    n_of_k = np.asarray(PMMA.refractive_index(grid, check=False), float)
    cdf = np.cumsum(np.ones(grid.size))
    source = kp.Source(geo["em_cdf"], geo["em_guide"], geo["em_row"], geo["em_x0"],
                       geo["em_inv_h"], geo["em_weight"],
                       cos_sun=math.cos(0.5 * params.sun_diameter), sun_tilt=0.0,
                       wl_cdf=cdf, wl_guide=kr.make_guide(cdf), mono=False)
    model = kp.Model(n_of_k, max_bounces=params.max_bounces, glued=glued,
                     edge_radius=edge_radius, ripple_slope=0.0, ripple_k=1.0)
    out = kp.Outputs(*(np.full(shape, _UNSET, dtype) for shape, dtype in (
        ((n, 3), float), ((n, 3), float), (n, np.int32), (n, np.int8), (n, np.int32),
        (n, np.int32), (n, float))))
    kp.trace_batch(0, n, n, seed, _kernel_tables(geo), source, model, out)
    return out


#: What the outputs hold before the kernel writes them (no photon gets this value).
_UNSET = -7


def test_the_kernel_writes_every_output_of_every_photon():
    geo = prepare_geometry(synthetic_lens(12, 3, mean_shift=0.1, inactive=0.3, seed=4))
    n = 5000
    out = _trace(geo, n)
    for name, a in zip(out._fields, out, strict=True):
        assert not np.any(a == _UNSET), name
    assert np.all((out.fate >= kp.STATUS_DIRECT) & (out.fate <= kp.STATUS_STRAY))
    assert np.all((out.wl_index >= 0) & (out.wl_index < 301))
    assert np.all((out.lab_row >= -1) & (out.lab_row < 3))
    assert np.all(out.weight == 1.0)  # uniform emission
    direct = out.fate == kp.STATUS_DIRECT
    assert direct.any() and np.all(out.lab_col[direct] >= 0)


@pytest.mark.parametrize("which", ["prisms", "zigzag", "tilted"])
def test_fast_path_traces_exactly_what_the_general_loop_traces(which):
    if which == "prisms":
        g = synthetic_lens(12, 3, mean_shift=0.1, inactive=0.3, seed=4)
    elif which == "zigzag":
        g = zigzag_strip(teeth=5)
    else:  # strong prisms: more ghosts, reflections and photons leaving sideways
        g = synthetic_lens(8, 3, mean_shift=0.6, inactive=0.1, seed=2)
    geo = prepare_geometry(g)
    assert np.all(geo["row_hf"])
    n = 30_000
    fast = _trace(geo, n)[:6]
    general = _trace({**geo, "row_hf": np.zeros_like(geo["row_hf"])}, n)[:6]
    for a, b in zip(fast[2:], general[2:], strict=True):  # wavelengths, fates, labels
        np.testing.assert_array_equal(a, b)
    st = fast[3]
    if which == "zigzag":
        assert np.all(st == kp.STATUS_RETURNED)  # the fill sends everything back up
        return
    fates = np.bincount(st, minlength=5)
    assert fates[kp.STATUS_DIRECT] > n // 10 and fates[kp.STATUS_GHOST] > 0
    land = st <= kp.STATUS_GHOST
    # positions: y is folded once instead of at every side face (rounding only)
    np.testing.assert_allclose(fast[0][land], general[0][land], rtol=0, atol=1e-13)
    np.testing.assert_allclose(fast[1][land], general[1][land], rtol=0, atol=1e-13)


def v_strip(teeth, left_deg, right_deg, pitch=1e-3, z_valley=0.21, thickness=2e-3,
            height=1e-3, kind=SEG_ZIGZAG):
    """A strip whose bottom is V teeth (segments of ``kind``) with flanks at the given angles.

    The descending flank of each tooth makes ``left_deg`` with the horizontal and the
    ascending one ``right_deg`` (45°/45°: the light-blocking fill).
    """
    tl, tr = math.tan(math.radians(left_deg)), math.tan(math.radians(right_deg))
    depth = pitch / (1.0 / tl + 1.0 / tr)
    x0 = -teeth * pitch / 2
    verts, kinds = [], []
    for t in range(teeth):
        verts.append((x0 + t * pitch, z_valley))
        verts.append((x0 + t * pitch + depth / tl, z_valley - depth))
        kinds += [kind, kind]
    zt = z_valley + thickness
    verts += [(-x0, z_valley), (-x0, zt), (x0, zt)]
    kinds += [SEG_SIDE, SEG_TOP, SEG_SIDE]
    return LensGeometry((_row(0, verts, kinds, [-1] * len(verts), -height / 2, height / 2),),
                        zt)


def test_tooth_flanks_are_paired():
    geo = prepare_geometry(zigzag_strip(teeth=5))
    pair = geo["seg_tooth"]
    kind = geo["seg_kind"]
    ez = geo["seg4"][:, 3]
    teeth = np.flatnonzero(kind == SEG_ZIGZAG)
    assert teeth.size == 10
    assert np.all(pair[teeth] >= 0) and np.all(pair[kind != SEG_ZIGZAG] == -1)
    np.testing.assert_array_equal(pair[pair[teeth]], teeth)  # a partner's partner
    down = teeth[ez[teeth] < 0]
    np.testing.assert_array_equal(pair[down], down + 1)  # down flank, then its up flank
    assert np.all(ez[pair[down]] > 0)
    # prism facets never pair, even where they form a V; nor do a lens's facets and steps
    geo = prepare_geometry(v_strip(5, 45.0, 45.0, kind=SEG_FACET))
    assert np.count_nonzero(geo["seg_kind"] == SEG_FACET) == 10
    assert np.all(geo["seg_tooth"] == -1)
    geo = prepare_geometry(synthetic_lens(12, 3, mean_shift=0.1, inactive=0.0, seed=4))
    assert np.all(geo["seg_tooth"] == -1)


@pytest.mark.parametrize("shape", [(45.0, 45.0), (15.0, 15.0), (70.0, 25.0), (30.0, 60.0)])
def test_tooth_shortcut_traces_exactly_what_the_general_loop_traces(shape):
    # 45°/45°: two total reflections and back up (the shortcut taken whole); 15°: no
    # total reflection, light leaks through the teeth (the shortcut hands over at once);
    # asymmetric teeth: after the two reflections the ray leaves the tooth's span or
    # goes down (handed over to the chain walk)
    geo = prepare_geometry(v_strip(7, *shape))
    assert np.count_nonzero(geo["seg_tooth"] >= 0) == 14
    n = 20_000
    fast = _trace(geo, n, seed=11)
    general = _trace({**geo, "row_hf": np.zeros_like(geo["row_hf"])}, n, seed=11)
    for a, b in zip(fast[2:], general[2:], strict=True):  # wavelengths, fates, labels
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(fast[0], general[0], rtol=0, atol=1e-13)
    np.testing.assert_allclose(fast[1], general[1], rtol=0, atol=1e-13)
    fates = np.bincount(fast[3], minlength=5)
    if shape == (45.0, 45.0):
        assert fates[kp.STATUS_RETURNED] == n
    if shape == (15.0, 15.0):
        assert fates[kp.STATUS_GHOST] + fates[kp.STATUS_DIRECT] > n // 2


@pytest.mark.parametrize("edge_radius", [0.0, 30e-6])
def test_recorded_directions_are_unit(edge_radius):
    g = synthetic_lens(10, 3, mean_shift=0.1, inactive=0.3, seed=4)
    geo = prepare_geometry(g, edge_radius)
    n = 20_000
    out = _trace(geo, n, seed=3, edge_radius=edge_radius)
    dirn, st = out.dirn, out.fate
    norm = np.linalg.norm(dirn, axis=1)
    assert np.max(np.abs(norm - 1.0)) < 1e-14
    assert np.count_nonzero(st == kp.STATUS_DIRECT) > n // 4


def test_guided_search_is_the_binary_search():
    # inverse-CDF sampling of rows and wavelengths: guide table + short scans must give
    # numpy's searchsorted(side="right") exactly, at bucket boundaries and cdf values too
    rng = np.random.default_rng(8)
    for size in (1, 7, 301):
        cdf = np.cumsum(rng.uniform(0.0, 2.0, size) ** 3)
        guide = kr.make_guide(cdf)
        v = np.concatenate([
            rng.uniform(0.0, cdf[-1], 3000),
            cdf[:-1],  # exactly at a step
            np.nextafter(cdf[:-1], 0.0),
            np.arange(guide.size) * (cdf[-1] / guide.size),  # bucket boundaries
            np.nextafter(np.arange(1, guide.size) * (cdf[-1] / guide.size), 0.0),
        ])
        want = np.minimum(np.searchsorted(cdf, v, side="right"), size - 1)
        got = np.array([kr._guided_search(cdf, guide, x, guide.size / cdf[-1]) for x in v])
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
    status = rng.choice([kp.STATUS_DIRECT, kp.STATUS_GHOST, kp.STATUS_RETURNED, kp.STATUS_SIDE,
                         kp.STATUS_STRAY], n, p=[0.6, 0.2, 0.1, 0.05, 0.05]).astype(np.int8)
    lab_r = rng.integers(-1, h, n).astype(np.int32)
    lab_c = np.where(lab_r >= 0, rng.integers(0, w, n), -1).astype(np.int32)
    screen_z = np.array([0.03, 0.0, -0.04])
    chan_e = rng.uniform(0.5, 1.0, (n_k, 2))
    label_e = rng.uniform(0.5, 1.0, (n_k, 3))
    x0, y1, bx, by = -3e-3, 2.5e-3, 0.5e-3, 0.5e-3
    hs, ws = 10, 12

    line = np.empty((n, 4))
    lk, lr, lc = (np.empty(n, np.int32) for _ in range(3))
    wgt = rng.choice([0.5, 4.0], n)  # photon weights of importance-sampled emission
    lw = np.empty(n)
    tally = np.zeros(5, np.int64)
    tally_w = np.zeros(5)
    m = kb.landing_lines(pos, d, k, status, lab_r, lab_c, wgt, 3, line, lk, lr, lc, lw, tally,
                        tally_w)
    np.testing.assert_array_equal(tally, np.bincount(status, minlength=5))
    np.testing.assert_allclose(tally_w, np.bincount(status, weights=wgt, minlength=5))
    images = np.zeros((3, hs, ws, 2))
    lm = np.zeros((h, w, 3, 8))
    kb.deposit(line, lk, lr, lc, lw, m, screen_z, x0, y1, 1 / bx, 1 / by, chan_e, label_e, 2, 2,
              images, lm)
    moments = np.empty((3, h, w, 3, 4))
    kb.screen_moments(lm, screen_z, moments)

    keep = (status <= kp.STATUS_GHOST) & (d[:, 2] < 0)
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
        np.add.at(want_img[s], (gi[on], gj[on]), wgt[on, None] * chan_e[k[on]])
        lab = keep & (status == kp.STATUS_DIRECT) & (lab_r >= 0)
        for wt in range(3):
            e = wgt[lab] * label_e[k[lab], wt]
            at = (s, lab_r[lab], lab_c[lab], wt)
            np.add.at(want_mom, at + (0,), e)
            np.add.at(want_mom, at + (1,), e * xs[lab])
            np.add.at(want_mom, at + (2,), e * ys[lab])
            np.add.at(want_mom, at + (3,), e * xs[lab] ** 2)
    assert want_img.sum() > 0 and np.count_nonzero(want_img[0] != want_img[2])
    np.testing.assert_allclose(images, want_img, rtol=1e-12, atol=0)
    np.testing.assert_allclose(moments, want_mom, rtol=1e-9, atol=1e-18)


def test_zeroed_buffers_are_zero_and_leave_numpys_huge_page_setting_alone():
    from anaglyph_caustics.simulation.tracer import _SET_MADVISE_HUGEPAGE as setter
    from anaglyph_caustics.simulation.tracer import _zeroed

    a = _zeroed((300, 1000), dtype=np.int32)
    assert a.dtype == np.int32 and a.shape == (300, 1000) and not a.any()
    big = _zeroed((5, 1 << 20))  # 40 MiB: zeroed by the threads, in parts
    assert big.shape == (5, 1 << 20) and not big.any()
    if setter is not None:
        original = setter(True)
        try:
            for state in (True, False):
                setter(state)
                _zeroed((4, 1 << 20))
                assert setter(state) is state  # returns the setting _zeroed left behind
        finally:
            setter(original)
