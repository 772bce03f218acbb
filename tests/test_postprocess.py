"""Tests of the §5 post-processing (Fig. 11a/b) and the dark-pixel merge.

The optics are checked with an independent plain-Snell tracer (vector Snell's law at the
facet, straight line to the screen), not with the package's kernels: the centre ray of a
facet starts at ``z_h + (w/2) tan|α|`` (Fig. 8a), and the mean landing of λ_red and
λ_cyan must be the prism's own pixel centre, their difference its designed disparity.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_designs import make_design
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anaglyph_caustics.design import StoredTargets, design_from_targets
from anaglyph_caustics.design_types import LensDesign, RelaxationHistory
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.parameters import DesignParameters, Setup
from anaglyph_caustics.postprocess import (
    PostprocessParameters,
    close_small_gaps,
    merge_dark_pixels,
    postprocess,
    swap_prisms,
)

Z_H = 0.2
P_S = 1e-3
TOUCH = 1e-12  # m, largest overlap accepted between neighbours
LAND = 1e-9  # m, largest miss of a pixel centre


# --------------------------------------------------------------------------- tracer


def refract(d, normal, n1, n2):
    """Vector Snell's law: direction d (unit) through a surface with unit normal along d."""
    eta = n1 / n2
    cos_i = np.dot(d, normal)
    k = 1.0 - eta**2 * (1.0 - cos_i**2)
    assert k >= 0, "total internal reflection"
    return eta * d + (math.sqrt(k) - eta * cos_i) * normal


def landing_x(x_facet, width, alpha, n, z_h=Z_H):
    """Where the ray through the facet centre lands on the screen z = 0 (m)."""
    z_c = z_h + 0.5 * width * math.tan(abs(alpha))
    d = np.array([0.0, 0.0, -1.0])
    normal = np.array([-math.sin(alpha), 0.0, -math.cos(alpha)])
    t = refract(d, normal, n, 1.0)
    return x_facet + z_c * t[0] / -t[2]


def mean_landing(x, w, a, n_c, n_r):
    return 0.5 * (landing_x(x, w, a, n_c) + landing_x(x, w, a, n_r))


A_MAX = math.radians(40.0)


def solve_alpha(x, w, xp, n_c, n_r, a_max=A_MAX):
    """α (bisection on the traced mean landing) sending the facet's light to ``xp``."""
    s = 1.0 if xp >= x else -1.0
    lo, hi = 0.0, a_max
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if abs(mean_landing(x, w, s * mid, n_c, n_r) - x) < abs(xp - x):
            lo = mid
        else:
            hi = mid
    return s * 0.5 * (lo + hi)


def fresnel_ct(alpha, n):
    """Unpolarised Fresnel power transmission glass → air from the amplitude coefficients."""
    a = abs(alpha)
    b = math.asin(n * math.sin(a))
    ts = 2 * n * math.cos(a) / (n * math.cos(a) + math.cos(b))
    tp = 2 * n * math.cos(a) / (math.cos(a) + n * math.cos(b))
    factor = math.cos(b) / (n * math.cos(a))
    return 0.5 * factor * (ts**2 + tp**2)


def traced(des):
    """Per active prism: (r, c, mean landing - pixel centre, traced disparity)."""
    out = []
    for r, c in zip(*np.nonzero(des.active), strict=True):
        x, w, a = des.prism_x[r, c], des.prism_width[r, c], des.alpha[r, c]
        xr = landing_x(x, w, a, des.n_red, des.screen_distance)
        xc = landing_x(x, w, a, des.n_cyan, des.screen_distance)
        out.append((r, c, 0.5 * (xr + xc) - des.pixel_x[c], xc - xr))
    return out


def max_overlap(des):
    worst = -np.inf
    for r in range(des.shape[0]):
        cols = np.nonzero(des.active[r])[0]
        if cols.size < 2:
            continue
        x, w = des.prism_x[r, cols], des.prism_width[r, cols]
        o = np.argsort(x)
        worst = max(worst, float(np.max((x + w / 2)[o][:-1] - (x - w / 2)[o][1:])))
    return worst


def normaliser(des):
    q = des.disparity_scale.get("disparity_error_normaliser")
    if q is None:
        q = float(np.max(np.abs(des.target_disparity[des.active])))
    return q


def check_invariants(before, after, thr):
    """No overlap, same pixels and widths, light on its own pixel, errors consistent and
    within the threshold for every moved prism (independent tracer)."""
    assert max_overlap(after) <= TOUCH
    np.testing.assert_array_equal(after.active, before.active)
    np.testing.assert_array_equal(after.prism_width, before.prism_width)
    np.testing.assert_array_equal(after.target_disparity, before.target_disparity)
    q = normaliser(before)
    for r, c, miss, d in traced(after):
        assert abs(miss) < LAND, (r, c, miss)
        assert after.designed_disparity[r, c] == pytest.approx(d, rel=1e-9, abs=1e-13)
        e = (d - after.target_disparity[r, c]) / q
        assert after.disparity_error[r, c] == pytest.approx(e, rel=1e-7, abs=1e-9)
        if after.alpha[r, c] != before.alpha[r, c]:
            assert abs(e) <= thr + 1e-9
            # Eq. 7 with the kept width and the new angle's transmission (Eq. 8)
            p = after.params
            i_o = (after.prism_width[r, c] * fresnel_ct(after.alpha[r, c], after.n_mean)
                   / (p.overall_intensity * p.setup.pixel_size))
            assert after.designed_intensity[r, c] == pytest.approx(i_o, rel=1e-9)
            e_i = 1 - i_o / after.target_intensity[r, c]
            assert after.intensity_error[r, c] == pytest.approx(e_i, rel=1e-7, abs=1e-9)


# --------------------------------------------------------------------------- hand-made rows


def row_design(rows, W=200, p_s=P_S):
    """A design from hand-made rows: each a list of (left edge (m), width (m), angle (deg)).

    Each prism's pixel is the pixel nearest to where the traced light of the given angle
    lands; its angle is then re-solved (bisection on the tracer) so that the light lands
    exactly on the pixel centre. Targets equal what the prisms give (zero errors).
    """
    params = DesignParameters(setup=Setup(screen_distance=Z_H, pixel_size=p_s))
    n_c, n_r, n_m = params.indices
    H = len(rows)
    shape = (H, W)
    px, py = params.setup.pixel_centres(shape)
    alpha = np.full(shape, np.nan)
    x = np.full(shape, np.nan)
    w = np.zeros(shape)
    active = np.zeros(shape, bool)
    d = np.zeros(shape)
    for r, prisms in enumerate(rows):
        for left, width, deg in prisms:
            xc = left + 0.5 * width
            land = mean_landing(xc, width, math.radians(deg), n_c, n_r)
            c = int(round(land / p_s + W / 2 - 0.5))
            assert 0 <= c < W and not active[r, c]
            a = solve_alpha(xc, width, px[c], n_c, n_r)
            alpha[r, c], x[r, c], w[r, c], active[r, c] = a, xc, width, True
            d[r, c] = landing_x(xc, width, a, n_c) - landing_x(xc, width, a, n_r)
    zero = np.zeros(shape)
    hist = RelaxationHistory(np.zeros(1, int), np.zeros(1), np.zeros(1), np.zeros(H, int))
    return LensDesign(
        params=params, n_cyan=n_c, n_red=n_r, n_mean=n_m, pixel_x=px, pixel_y=py,
        target_intensity=active.astype(float), target_disparity=d.copy(),
        target_parallax=zero.copy(), active=active, alpha=alpha, prism_x=x,
        prism_width=w, designed_intensity=active.astype(float), designed_disparity=d,
        designed_parallax=zero.copy(), intensity_error=zero.copy(), disparity_error=zero.copy(),
        initial_prism_x=x.copy(), initial_prism_width=w.copy(), initial_alpha=alpha.copy(),
        history=hist,
    )


def _angles_in_x_order(des, r):
    cols = np.nonzero(des.active[r])[0]
    o = np.argsort(des.prism_x[r, cols])
    return cols[o], np.degrees(des.alpha[r, cols[o]])


def test_swap_moves_the_odd_prism_out_of_a_similar_pair():
    # angles 10°, 30°, 11° on touching 1 mm prisms; row 1: nothing to do (similar angles)
    des = row_design([
        [(0.0, 1e-3, 10.0), (1e-3, 1e-3, 30.0), (2e-3, 1e-3, 11.0)],
        [(0.0, 1e-3, 10.0), (1e-3, 1e-3, 12.0), (2e-3, 1e-3, 14.0)],
    ])
    cols0, a0 = _angles_in_x_order(des, 0)
    assert np.allclose(a0, [10, 30, 11], atol=1.0)
    out = swap_prisms(des, PostprocessParameters())
    cols1, a1 = _angles_in_x_order(out, 0)
    # the 30° prism (pixel cols0[1]) is no longer between the other two
    assert cols1[1] != cols0[1]
    assert set(cols1) == set(cols0)
    tv0 = np.sum(np.abs(np.diff(a0)))
    tv1 = np.sum(np.abs(np.diff(a1)))
    assert tv1 < tv0 - 10.0
    # the similar pair now touches: their angles differ by less than 5°
    pair = a1[1:] if cols1[0] == cols0[1] else a1[:2]
    assert abs(pair[0] - pair[1]) < 5.0
    check_invariants(des, out, 0.2)
    # the packed interval is the same
    def span(d):
        c = np.nonzero(d.active[0])[0]
        return (np.min(d.prism_x[0, c] - d.prism_width[0, c] / 2),
                np.max(d.prism_x[0, c] + d.prism_width[0, c] / 2))
    np.testing.assert_allclose(span(out), span(des), rtol=0, atol=1e-15)
    # row 1 untouched, exactly
    for name in ("alpha", "prism_x", "designed_disparity", "disparity_error"):
        np.testing.assert_array_equal(getattr(out, name)[1], getattr(des, name)[1])


def test_swap_takes_the_side_with_the_lower_disparity_error():
    des = row_design([[(0.0, 1e-3, 10.0), (1e-3, 1e-3, 30.0), (2e-3, 1e-3, 11.0)]])
    n_c, n_r = des.n_cyan, des.n_red
    cols, _ = _angles_in_x_order(des, 0)
    x = des.prism_x[0, cols]
    w = des.prism_width[0, cols]
    q = normaliser(des)

    def cost(p, qq):
        # swap positions p < qq (neighbours) and return the worse |e_d| (tracer)
        lo, hi = x[p] - w[p] / 2, x[qq] + w[qq] / 2
        worst = 0.0
        for k, xn in ((qq, lo + w[qq] / 2), (p, hi - w[p] / 2)):
            a = solve_alpha(xn, w[k], des.pixel_x[cols[k]], n_c, n_r)
            dd = landing_x(xn, w[k], a, n_c) - landing_x(xn, w[k], a, n_r)
            worst = max(worst, abs(dd - des.target_disparity[0, cols[k]]) / q)
        return worst

    left, right = cost(0, 1), cost(1, 2)
    assert left != pytest.approx(right, rel=1e-3)
    out = swap_prisms(des)
    cols1, _ = _angles_in_x_order(out, 0)
    expected = [cols[1], cols[0], cols[2]] if left < right else [cols[0], cols[2], cols[1]]
    assert list(cols1) == expected


def test_swap_respects_the_disparity_error_threshold():
    des = row_design([[(0.0, 1e-3, 10.0), (1e-3, 1e-3, 30.0), (2e-3, 1e-3, 11.0)]])
    moved = swap_prisms(des, PostprocessParameters(max_disparity_error=0.2))
    err = np.max(np.abs(moved.disparity_error[moved.active]))
    assert err > 0
    strict = PostprocessParameters(max_disparity_error=0.5 * err)
    # a threshold below the smaller side's error forbids both sides
    out = swap_prisms(des, strict)
    assert out is des


def test_a_row_with_nothing_to_do_is_unchanged_exactly():
    des = row_design([[(0.0, 1e-3, 10.0), (1e-3, 1e-3, 12.0), (2e-3, 2e-3, 14.0)]])
    out, report = postprocess(des, PostprocessParameters(min_prism_width=0.3e-3))
    assert report["swaps"] == 0 and report["gaps_closed"] == 0
    for name in ("alpha", "prism_x", "prism_width", "designed_disparity",
                 "designed_intensity", "disparity_error", "intensity_error"):
        np.testing.assert_array_equal(getattr(out, name), getattr(des, name))


def test_small_gap_is_closed_and_large_gap_kept():
    # gaps 0.1 mm (closed) and 2 mm (kept, both groups wider than 0.3 mm)
    des = row_design([[(0.0, 1e-3, 10.0), (1.1e-3, 1e-3, 11.0), (4.1e-3, 1e-3, 12.0)]])
    out = close_small_gaps(des, PostprocessParameters(min_prism_width=0.3e-3))
    cols, _ = _angles_in_x_order(out, 0)
    xl = out.prism_x[0, cols] - out.prism_width[0, cols] / 2
    xr = out.prism_x[0, cols] + out.prism_width[0, cols] / 2
    assert abs(xl[1] - xr[0]) <= TOUCH
    assert xl[2] - xr[1] == pytest.approx(2e-3, abs=0.11e-3)
    check_invariants(des, out, 0.2)
    # a threshold below what the move needs keeps the gap
    err = np.max(np.abs(out.disparity_error[out.active]))
    kept = close_small_gaps(des, PostprocessParameters(max_disparity_error=0.5 * err))
    assert kept is des


def test_small_isolated_prism_joins_a_neighbour():
    # a 0.2 mm prism 0.5 mm away from its neighbours: the gap is wider than
    # min_prism_width but the prism is narrower, so it is moved to touch one side
    des = row_design([[(0.0, 1e-3, 10.0), (1.5e-3, 0.2e-3, 10.5), (2.2e-3, 1e-3, 11.0)]])
    out = close_small_gaps(des, PostprocessParameters(min_prism_width=0.3e-3))
    cols, _ = _angles_in_x_order(out, 0)
    xl = out.prism_x[0, cols] - out.prism_width[0, cols] / 2
    xr = out.prism_x[0, cols] + out.prism_width[0, cols] / 2
    gaps = xl[1:] - xr[:-1]
    assert np.sum(np.abs(gaps) <= TOUCH) >= 1
    check_invariants(des, out, 0.2)


# --------------------------------------------------------------------------- random designs


def _relaxed(seed, H=4, W=24, mode="anaglyph"):
    from anaglyph_caustics import optics

    params = DesignParameters(setup=Setup(screen_distance=Z_H, pixel_size=P_S), mode=mode)
    rng = np.random.default_rng(seed)
    inten = rng.uniform(0.05, 1.0, (H, W))
    inten[rng.uniform(size=(H, W)) < 0.1] = 0.0
    n_c, n_r, _ = params.indices
    d_max = optics.disparity(params.max_angle, n_c, n_r, Z_H)
    m_max = optics.parallax_motion(params.max_angle, n_c, n_r)
    f = np.cumsum(rng.normal(0, 0.25, (H, W)), axis=1)
    f = (f - f.min()) / max(np.ptp(f), 1e-12) * 2 - 1
    t = StoredTargets(inten, 0.8 * d_max * f, 0.8 * m_max * f, {})
    return design_from_targets(t, params)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), thr=st.sampled_from([0.005, 0.05, 0.2]))
def test_steps_keep_the_invariants_on_random_designs(seed, thr):
    des = make_design((3, 16), seed=seed)
    p = PostprocessParameters(max_disparity_error=thr, min_prism_width=0.5e-3)
    s = swap_prisms(des, p)
    check_invariants(des, s, thr)
    g = close_small_gaps(s, p)
    check_invariants(s, g, thr)


@pytest.mark.parametrize("seed", [0, 1])
def test_driver_on_relaxed_designs(seed):
    des = _relaxed(seed)
    p = PostprocessParameters(max_disparity_error=0.05)
    out, report = postprocess(des, p)
    assert report["swaps"] + report["gaps_closed"] > 0
    check_invariants(des, out, 0.05)
    assert report["max_disparity_error_introduced"] <= 0.05 + 1e-12
    moved = out.alpha != des.alpha
    assert report["changed_prisms"] == int(np.sum(moved & des.active))
    assert report["max_overlap_m"] <= TOUCH and report["max_landing_miss_m"] <= LAND
    dei = np.abs(out.intensity_error) - np.abs(des.intensity_error)
    assert report["max_intensity_error_increase"] == pytest.approx(
        float(dei[moved & des.active].max()), abs=1e-15)
    # a looser threshold allows at least as many moves, and here more
    _, loose = postprocess(des, PostprocessParameters(max_disparity_error=0.2))
    _, tight = postprocess(des, PostprocessParameters(max_disparity_error=1e-4))
    assert loose["swaps"] + loose["gaps_closed"] > tight["swaps"] + tight["gaps_closed"]
    # the geometry stage accepts the result
    from anaglyph_caustics.geometry import GeometryParameters, build_geometry

    build_geometry(out, GeometryParameters())


def test_parallax_mode_errors_are_on_the_parallax():
    des = _relaxed(3, mode="parallax")
    out, report = postprocess(des, PostprocessParameters(max_disparity_error=0.05))
    q = des.disparity_scale["disparity_error_normaliser"]
    e = (out.designed_parallax - out.target_parallax) / q
    np.testing.assert_allclose(out.disparity_error[out.active], e[out.active], atol=1e-12)
    moved = (out.alpha != des.alpha) & des.active
    assert np.all(np.abs(out.disparity_error[moved]) <= 0.05 + 1e-12)
    assert max_overlap(out) <= TOUCH


def test_disabled_steps_do_nothing():
    des = _relaxed(0)
    out, report = postprocess(des, PostprocessParameters(swap=False, close_gaps=False))
    assert report["swaps"] == report["gaps_closed"] == report["merged_pixels"] == 0
    np.testing.assert_array_equal(out.alpha, des.alpha)
    np.testing.assert_array_equal(out.prism_x, des.prism_x)


# --------------------------------------------------------------------------- merge


def test_merge_of_a_hand_made_row():
    inten = np.array([[0.1, 0.1, 0.1, 0.8, 0.05, 0.05, 0.2, 0.02, 0.02]])
    disp = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.5, 0.5]]) * 1e-3
    i2, d2, mask = merge_dark_pixels(inten, disp, PostprocessParameters())
    # run 0-2 → column 1 with 0.3; 4/5 differ in depth; 6-8 → weighted centre column 6
    expect = np.array([[0.0, 0.3, 0.0, 0.8, 0.05, 0.05, 0.24, 0.0, 0.0]])
    np.testing.assert_allclose(i2, expect, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(mask[0], [1, 0, 1, 0, 0, 0, 0, 1, 1])
    np.testing.assert_allclose(d2[0, [1, 6]], [0.0, 0.5e-3], rtol=0, atol=1e-18)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 100_000),
    thr=st.floats(0.05, 1.0),
    tol=st.floats(0.0, 0.5),
    run=st.integers(2, 6),
)
def test_merge_conserves_row_energy_and_avoids_small_pixels(seed, thr, tol, run):
    rng = np.random.default_rng(seed)
    inten = rng.uniform(0, 1, (4, 20)) ** 3
    inten[rng.uniform(size=inten.shape) < 0.2] = 0.0
    disp = np.round(rng.normal(0, 1, inten.shape), 1) * 1e-3
    p = PostprocessParameters(dark_threshold=thr, merge_disparity_tolerance=tol,
                              merge_max_pixels=run)
    i2, d2, mask = merge_dark_pixels(inten, disp, p)
    for r in range(inten.shape[0]):
        assert math.fsum(i2[r]) == pytest.approx(math.fsum(inten[r]), rel=1e-14, abs=1e-15)
    assert i2.min() >= 0 and i2.max() <= 1.0 + 1e-15
    assert np.all(i2[mask] == 0) and np.all(inten[mask] > 0)
    assert np.all(inten[mask] < thr)
    changed = i2 != inten
    # pixels that got brighter gained the intensity of merged neighbours in their row
    assert np.all((i2 > inten)[changed] | mask[changed])
    # no lit pixel appears where there was none
    assert np.all((i2 > 0) <= (inten > 0))
    np.testing.assert_array_equal(d2[~changed], disp[~changed])


def test_merge_in_the_driver_designs_again():
    des = _relaxed(5, H=4, W=24)
    p = PostprocessParameters(merge_dark=True, dark_threshold=0.5, swap=False, close_gaps=False)
    out, report = postprocess(des, p)
    assert report["merged_pixels"] > 0
    assert int(des.active.sum() - out.active.sum()) == report["merged_pixels"]
    np.testing.assert_allclose(out.target_intensity.sum(axis=1),
                               des.target_intensity.sum(axis=1), rtol=1e-13)
    assert max_overlap(out) <= TOUCH
    for _, _, miss, _ in traced(out):
        assert abs(miss) < LAND


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("kw", [
    {"swap_angle_deg": 0.0},
    {"swap_angle_deg": float("nan")},
    {"max_disparity_error": -0.1},
    {"min_prism_width": -1e-3},
    {"dark_threshold": 0.0},
    {"dark_threshold": 1.5},
    {"merge_disparity_tolerance": -1.0},
    {"merge_max_pixels": 1},
    {"max_passes": 0},
    {"swap": "yes"},
    {"min_prism_width": "0.3"},
])
def test_bad_parameters_raise(kw):
    with pytest.raises(InputError):
        PostprocessParameters(**kw)


def test_bad_inputs_raise():
    with pytest.raises(InputError, match="LensDesign"):
        swap_prisms(np.zeros((2, 2)))
    with pytest.raises(InputError, match="PostprocessParameters"):
        postprocess(_relaxed(0, H=1, W=4), {"swap": True})
    with pytest.raises(InputError, match="shape"):
        merge_dark_pixels(np.zeros((2, 3)), np.zeros((3, 2)))
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        merge_dark_pixels(np.full((2, 2), 2.0), np.zeros((2, 2)))


def test_parameters_round_trip():
    p = PostprocessParameters(swap_angle_deg=4.0, min_prism_width=0.2e-3, merge_dark=True)
    assert PostprocessParameters.from_dict(p.to_dict()) == p
    assert p.swap_angle == pytest.approx(math.radians(4.0))


def test_report_counts_groups_gaps_and_angle_variation():
    # row 0: 10°, 30°, 11° touching (one swap); row 1: a 0.1 mm gap (closed) and a 2 mm gap
    des = row_design([
        [(0.0, 1e-3, 10.0), (1e-3, 1e-3, 30.0), (2e-3, 1e-3, 11.0)],
        [(0.0, 1e-3, 10.0), (1.1e-3, 1e-3, 11.0), (4.1e-3, 1e-3, 12.0)],
    ])
    out, rep = postprocess(des, PostprocessParameters(min_prism_width=0.3e-3))
    assert rep["swaps"] == 1 and rep["gaps_closed"] == 1
    assert rep["before"]["groups"] == 1 + 3 and rep["after"]["groups"] == 1 + 2
    assert rep["before"]["small_gaps"] == 1 and rep["after"]["small_gaps"] == 0

    def variation(d):
        total = 0.0
        for r in range(d.shape[0]):
            _, a = _angles_in_x_order(d, r)
            total += np.sum(np.abs(np.diff(np.radians(a))))
        return total

    assert rep["before"]["angle_variation_rad"] == pytest.approx(variation(des), rel=1e-9)
    assert rep["after"]["angle_variation_rad"] == pytest.approx(variation(out), rel=1e-9)
    assert rep["after"]["angle_variation_rad"] < rep["before"]["angle_variation_rad"]
    assert rep["changed_prisms"] >= 2 + 1
