"""Screen-space metrics: ideal views, the stereo matcher, what a viewer sees (simulation.screen)."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter, map_coordinates

from anaglyph_caustics.design import design
from anaglyph_caustics.examples import load_example
from anaglyph_caustics.parameters import DesignParameters, Setup
from anaglyph_caustics.simulation import measure as M
from anaglyph_caustics.simulation import screen as SC

SUN = np.radians(0.533)


def _texture(shape, seed=0):
    t = gaussian_filter(np.random.default_rng(seed).random(shape), 1.5)
    return (t - t.min()) / np.ptp(t)


def _pair(disparity_of_x, h=100, w=160, seed=0):
    """Left view = texture; right view shifted so that x_right = x_left + d(x_left)."""
    tex = _texture((h, w + 100), seed)
    rows, cols = np.indices((h, w), dtype=float)
    left = map_coordinates(tex, [rows, cols + 50], order=3)
    xs = cols.copy()  # invert x = x' + d(x') for the right view's sample positions
    for _ in range(30):
        xs = cols - disparity_of_x(xs)
    right = map_coordinates(tex, [rows, xs + 50], order=3)
    return left, right, disparity_of_x(cols)


@pytest.mark.parametrize("d", [3.3, -5.7, 0.25, -0.5])
def test_matcher_recovers_a_constant_subpixel_disparity(d):
    left, right, truth = _pair(lambda x: np.full_like(x, d))
    got = SC.match_disparity(left, right, max_disparity=8)
    inner = np.s_[5:-5, 15:-15]
    ok = np.isfinite(got[inner])
    assert ok.mean() > 0.98
    err = np.abs(got[inner][ok] - truth[inner][ok])
    assert err.mean() < 0.1 and np.percentile(err, 95) < 0.1


def test_matcher_recovers_a_slanted_plane_and_its_sign():
    left, right, truth = _pair(lambda x: -4.0 + 8.0 * x / 160.0)
    got = SC.match_disparity(left, right, max_disparity=8)
    inner = np.s_[5:-5, 15:-15]
    ok = np.isfinite(got[inner])
    err = np.abs(got[inner][ok] - truth[inner][ok])
    assert ok.mean() > 0.98 and err.mean() < 0.1
    # without the Lucas-Kanade steps SGBM's parabola alone is biased by about 1/4 bin
    raw = SC.match_disparity(left, right, max_disparity=8, refine_iterations=0)
    assert np.nanmean(np.abs(raw[inner] - truth[inner])) > err.mean()


def test_matcher_leaves_a_blank_view_unresolved():
    blank = np.zeros((40, 60))
    assert np.all(np.isnan(SC.match_disparity(blank, blank, max_disparity=4)))


def _tiny_design():
    """A 3 × 4 design with known intensity and disparity, pixel 1 mm."""
    inten = np.array([[0.0, 0.5, 1.0, 0.2], [0.3, 0.0, 0.7, 0.9], [1.0, 0.4, 0.0, 0.6]])
    disp = np.linspace(-2e-3, 2e-3, 12).reshape(3, 4)
    setup = Setup(0.2, 1e-3)
    px, py = setup.pixel_centres(inten.shape)
    return SimpleNamespace(
        params=SimpleNamespace(setup=setup, overall_intensity=1.5), screen_distance=0.2,
        target_intensity=inten, target_disparity=disp, active=inten > 0,
        pixel_x=px, pixel_y=py,
    )


def test_ideal_views_against_point_sampling_and_energy():
    des = _tiny_design()
    ss, margin = 4, 5
    extent = (-0.002 - margin * 1e-3, 0.002 + margin * 1e-3, -0.0015 - 1e-3, 0.0015 + 1e-3)
    shape = (ss * 5, ss * 14)
    red, cyan, d_red = SC.ideal_views(des, extent, shape, blur_diameter=0.0)
    # reference: sample each bin at 20 × 20 points and add up the boxes they fall in
    x0, x1, y0, y1 = extent
    k = 20
    xs = x0 + (np.arange(shape[1] * k) + 0.5) * (x1 - x0) / (shape[1] * k)
    ys = y1 - (np.arange(shape[0] * k) + 0.5) * (y1 - y0) / (shape[0] * k)
    for sign, view in ((-1, red), (1, cyan)):
        ref = np.zeros((ys.size, xs.size))
        for r in range(3):
            for c in range(4):
                if des.active[r, c]:
                    xc = des.pixel_x[c] + sign * 0.5 * des.target_disparity[r, c]
                    inx = np.abs(xs - xc) < 0.5e-3
                    iny = np.abs(ys - des.pixel_y[r]) < 0.5e-3
                    ref += 1.5 * des.target_intensity[r, c] * np.outer(iny, inx)
        ref = ref.reshape(shape[0], k, shape[1], k).mean(axis=(1, 3))
        np.testing.assert_allclose(view, ref, atol=0.08)  # point sampling of box edges
        assert view.sum() == pytest.approx(ref.sum(), rel=1e-3)
    # the sun's blur keeps the energy, and the disparity map is that of the lit pixels
    # the spread of the target disparity in each bin of the red view, from the same points
    _, _, d_s, spread = SC.ideal_views(des, extent, shape, blur_diameter=0.0, spread=True)
    s0, s1, s2 = (np.zeros((ys.size, xs.size)) for _ in range(3))
    for r in range(3):
        for c in range(4):
            if des.active[r, c]:
                xc = des.pixel_x[c] - 0.5 * des.target_disparity[r, c]
                box = np.outer(np.abs(ys - des.pixel_y[r]) < 0.5e-3, np.abs(xs - xc) < 0.5e-3)
                w = des.target_intensity[r, c] * box
                s0, s1, s2 = s0 + w, s1 + w * des.target_disparity[r, c], \
                    s2 + w * des.target_disparity[r, c] ** 2
    s0, s1, s2 = (v.reshape(shape[0], k, shape[1], k).sum(axis=(1, 3)) for v in (s0, s1, s2))
    lit = s0 > 0.05 * s0.max()
    ref_sd = np.sqrt(np.maximum(s2[lit] / s0[lit] - (s1[lit] / s0[lit]) ** 2, 0))
    np.testing.assert_allclose(d_s[lit], s1[lit] / s0[lit], atol=2e-4)
    np.testing.assert_allclose(spread[lit], ref_sd, atol=2e-4)
    one_pixel = np.isclose(d_s, d_red, equal_nan=True) & (spread < 1e-12)
    assert one_pixel.sum() > 0 and (spread[lit] > 1e-4).sum() > 0  # overlaps exist
    red_b, _, _ = SC.ideal_views(des, extent, shape, blur_diameter=1.86e-3)
    assert red_b.sum() == pytest.approx(red.sum(), rel=1e-9)
    lit = np.isfinite(d_red)
    assert np.nanmin(d_red) >= -2e-3 - 1e-12 and np.nanmax(d_red) <= 2e-3 + 1e-12
    assert lit.sum() > 0


def _circle_design():
    inten, cue, info = load_example("circle", width=32)
    p = DesignParameters(setup=Setup(0.2, 0.2 / 32))
    return design(inten, cue, p, cue_kind=info["cue_kind"])


def _perfect_facet_moments(des):
    """Label moments whose every facet delivers I_o S and spots at x ∓ D_o/2, exactly."""
    h, w = des.shape
    m = np.zeros((1, h, w, 3, 4))
    sp = des.params.setup
    patch = sp.pixel_size * sp.pixel_height
    e = np.where(des.active, des.designed_intensity * des.params.overall_intensity * patch, 0)
    x = np.broadcast_to(des.pixel_x, (h, w))
    d = np.where(des.active, des.designed_disparity, 0.0)
    for k, xx, frac in ((M.WEIGHT_RED, x - d / 2, 0.5), (M.WEIGHT_CYAN, x + d / 2, 0.5)):
        m[0, ..., k, 0] = frac * e
        m[0, ..., k, 1] = frac * e * xx
        m[0, ..., k, 3] = frac * e * xx * xx
    m[0, ..., M.WEIGHT_ENERGY, :] = m[0, ..., M.WEIGHT_RED, :] + m[0, ..., M.WEIGHT_CYAN, :]
    return m, patch


def test_screen_metrics_catch_light_that_lands_wrong_where_facet_metrics_are_perfect():
    des = _circle_design()
    moments, patch = _perfect_facet_moments(des)
    meas = M.measure(moments, screen_distances=[0.2], design_distance=0.2, patch_energy=patch,
                     energy_per_photon=patch * 1e-6,
                     overall_intensity=des.params.overall_intensity)
    _, facet = M.compare_with_design(meas, des)
    assert facet["disparity_error_design"]["max"] < 1e-9
    assert facet["intensity_error_design"]["max"] < 1e-9
    # the screen: the views the target asks for, and the same light landing wrong (the
    # red and cyan spots swapped, i.e. every disparity reversed) — the labels cannot tell
    ss, mg = 2, 6
    h, w = des.shape
    p = des.params.setup.pixel_size
    x0 = float(des.pixel_x.min() - 0.5 * p - mg * p)
    y1 = float(des.pixel_y.max() + 0.5 * p + mg * p)
    extent = (x0, x0 + (w + 2 * mg) * p, y1 - (h + 2 * mg) * p, y1)
    shape = ((h + 2 * mg) * ss, (w + 2 * mg) * ss)
    blur = SC.sun_blur_diameter(0.2, SUN)
    red, cyan, _ = SC.ideal_views(des, extent, shape, blur_diameter=blur)
    good, maps = SC.screen_metrics(red, cyan, des, extent, sun_diameter=SUN)
    bad, _ = SC.screen_metrics(cyan, red, des, extent, sun_diameter=SUN)
    assert good["view_correlation"]["red"] == pytest.approx(1.0, abs=1e-9)
    # the ideal views measured against themselves: exactly the matcher's floor
    assert good["disparity_error_fraction_of_range"] == good["matcher_floor_fraction_of_range"]
    assert bad["view_correlation"]["red"] < good["view_correlation"]["red"] - 0.05
    assert bad["disparity_error_fraction_of_range"]["mean"] > \
        5 * good["disparity_error_fraction_of_range"]["mean"] + 0.1
    assert set(maps) >= {"perceived_disparity", "target_disparity", "ideal_disparity"}
    for key in ("mean", "p95", "max", "count"):
        assert key in good["disparity_error_fraction_of_range"]


def _spot_views(des, extent, shape, blur):
    """Views of a lens that is right in the sense of Eq. 3 and 7 but casts each pixel's
    light in a spot narrower than the pixel: width I p_s at x ∓ D/2, same energy."""
    from scipy.ndimage import convolve

    x0, x1, y0, y1 = extent
    hs, ws = shape
    sp = des.params.setup
    S = des.params.overall_intensity
    inten = np.where(des.active, des.target_intensity, 0.0)
    disp = np.where(des.active, des.target_disparity, 0.0)
    xe = np.linspace(x0, x1, ws + 1)
    ye = np.linspace(y1, y0, hs + 1)
    cy = np.stack([SC._box_coverage(-ye, np.array([-(y + sp.pixel_height / 2)]),
                                    np.array([-(y - sp.pixel_height / 2)]), np.ones(1))
                   for y in des.pixel_y], axis=1)
    views = []
    for sign in (-1, 1):
        v = np.empty((inten.shape[0], ws))
        for r in range(inten.shape[0]):
            w = sp.pixel_size * np.clip(inten[r], 0.05, 1.0)
            c = des.pixel_x + sign * 0.5 * disp[r]
            v[r] = SC._box_coverage(xe, c - w / 2, c + w / 2, S * inten[r] * sp.pixel_size / w)
        views.append(convolve(cy @ v, SC._disc_kernel(blur / ((x1 - x0) / ws)),
                              mode="constant"))
    return views


@pytest.mark.parametrize("bins", [2, 4])
def test_a_right_lens_with_narrow_spots_is_measured_at_the_floor_when_sampled_finely(bins):
    """Spots narrower than a pixel alias on a grid of 2 bins per pixel; 4 resolve them."""
    des = _circle_design()
    h, w = des.shape
    p = des.params.setup.pixel_size
    mg = 4
    x0 = float(des.pixel_x.min() - 0.5 * p - mg * p)
    y1 = float(des.pixel_y.max() + 0.5 * p + mg * p)
    extent = (x0, x0 + (w + 2 * mg) * p, y1 - (h + 2 * mg) * p, y1)
    shape = ((h + 2 * mg) * bins, (w + 2 * mg) * bins)
    red, cyan = _spot_views(des, extent, shape, SC.sun_blur_diameter(0.2, SUN))
    got, _ = SC.screen_metrics(red, cyan, des, extent, sun_diameter=SUN)
    err = got["disparity_error_fraction_of_range"]["mean"]
    floor = got["matcher_floor_fraction_of_range"]["mean"]
    assert got["bins_per_pixel"] == pytest.approx(bins)
    if bins >= SC.MIN_BINS_PER_PIXEL:
        assert err <= floor + 0.005 and "sampling_warning" not in got
    else:
        # aliased: the typical bin's error is several times the floor's
        med = got["disparity_error_fraction_of_range"]["median"]
        assert med > 2 * got["matcher_floor_fraction_of_range"]["median"] + 0.02
        assert "supersample" in got["sampling_warning"]


def test_matcher_with_a_wide_refinement_window_keeps_subpixel_precision():
    left, right, truth = _pair(lambda x: np.full_like(x, 2.6))
    got = SC.match_disparity(left, right, max_disparity=4, block_size=9, window_sigma=4.0)
    inner = np.s_[10:-10, 20:-20]
    ok = np.isfinite(got[inner])
    err = np.abs(got[inner][ok] - truth[inner][ok])
    assert ok.mean() > 0.98 and err.mean() < 0.1 and np.percentile(err, 95) < 0.1


def test_screen_metrics_in_threads_equal_those_of_one_thread(request):
    # the two stereo pairs are matched side by side: the numbers must be those of one
    # thread, bit for bit (traced views: the ideal ones with a shift and noise)
    des = _circle_design()
    ss, mg = 2, 6
    h, w = des.shape
    p = des.params.setup.pixel_size
    x0 = float(des.pixel_x.min() - 0.5 * p - mg * p)
    y1 = float(des.pixel_y.max() + 0.5 * p + mg * p)
    extent = (x0, x0 + (w + 2 * mg) * p, y1 - (h + 2 * mg) * p, y1)
    shape = ((h + 2 * mg) * ss, (w + 2 * mg) * ss)
    red, cyan, _ = SC.ideal_views(des, extent, shape, blur_diameter=SC.sun_blur_diameter(0.2, SUN))
    rng = np.random.default_rng(3)
    m_red = np.roll(red, 1, axis=1) * (1 + 0.2 * rng.standard_normal(red.shape))
    m_cyan = cyan * (1 + 0.2 * rng.standard_normal(cyan.shape))
    threaded, t_maps = SC.screen_metrics(m_red, m_cyan, des, extent, sun_diameter=SUN)
    request.getfixturevalue("one_thread")
    serial, s_maps = SC.screen_metrics(m_red, m_cyan, des, extent, sun_diameter=SUN)
    assert np.isfinite(t_maps["ideal_disparity"]).any()
    assert np.isfinite(t_maps["perceived_disparity"]).any()
    assert not np.array_equal(t_maps["ideal_disparity"], t_maps["perceived_disparity"],
                              equal_nan=True)
    np.testing.assert_equal(threaded, serial)
    assert t_maps.keys() == s_maps.keys()
    for k in t_maps:
        np.testing.assert_array_equal(t_maps[k], s_maps[k])
