"""Screen-space metrics: ideal views, the stereo matcher, what a viewer sees (simulation.screen)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter, map_coordinates

from anaglyph_caustics.design import design
from anaglyph_caustics.errors import InputError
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


def test_rows_mix_sums_the_covering_rows_in_their_order():
    from anaglyph_caustics._kernels.spline import rows_mix

    rng = np.random.default_rng(3)
    h, hs, w = 9, 31, 17
    # a banded coverage: each grid row covered by one to three image rows, with the
    # round-off residues of a real coverage matrix
    cy = np.zeros((hs, h))
    for i in range(hs):
        j = i * h // hs
        cy[i, j] = rng.random()
        if j + 1 < h and i % 3:
            cy[i, j + 1] = 1.0 - cy[i, j]
        cy[i, (j + 4) % h] = 1e-15 * rng.standard_normal()
    v = rng.standard_normal((h, w))
    ref = np.zeros((hs, w))
    for j in range(h):  # the image rows one after the other, as the kernel sums them
        m = cy[:, j] != 0
        ref[m] += cy[m, j, None] * v[j]
    out = rows_mix(cy, v)
    np.testing.assert_array_equal(out, ref)
    np.testing.assert_allclose(out, cy @ v, rtol=0, atol=1e-14)


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (2, 3), (5, 2), (23, 41)])
def test_row_samples_are_the_bits_of_scipy_map_coordinates(shape):
    # the refinement's spline samples: SciPy's numbers, edges (mirrored coefficients,
    # 0 outside the row) and NaN shifts included; its terms and step: numpy's
    from scipy.ndimage import spline_filter

    from anaglyph_caustics._kernels.spline import refine_step, refine_terms, row_samples

    rng = np.random.default_rng(sum(shape))
    view = rng.random(shape) * (rng.random(shape) > 0.3)
    coef = spline_filter(view, 3, output=np.float64, mode="constant")
    d = rng.normal(0.0, 0.4 * shape[1], shape)
    d.flat[:: 3] = np.round(d.flat[:: 3])  # whole bins: knots exactly
    d.flat[0] = np.nan
    rows, cols = np.indices(shape, dtype=float)
    x = cols + d

    def mc(at):
        return map_coordinates(coef, [rows, at], order=3, mode="constant", prefilter=False)

    value, slope = np.empty(shape), np.empty(shape)
    row_samples(coef, d, 0.1, value, slope)
    assert np.array_equal(value, mc(x), equal_nan=True)
    assert value.flat[0] == 0.0
    np.testing.assert_array_equal(slope.view(np.int64),
                                  ((mc(x + 0.1) - mc(x - 0.1)) / 0.2).view(np.int64))
    # the refinement's terms and step: the numbers of the numpy expressions
    left = rng.random(shape)
    num, den = np.empty(shape), np.empty(shape)
    refine_terms(coef, left, d, 0.1, num, den)
    np.testing.assert_array_equal(num.view(np.int64), ((left - value) * slope).view(np.int64))
    np.testing.assert_array_equal(den.view(np.int64), (slope * slope).view(np.int64))
    num_w, den_w = rng.normal(0.0, 1.0, shape), rng.random(shape) * 2e-8
    shift, ok = rng.normal(0.0, 1.0, shape), rng.random(shape) < 0.8
    flat = den_w <= 1e-8
    want = shift + np.clip(np.where(flat, 0.0, num_w / np.where(flat, 1.0, den_w)), -0.5, 0.5)
    want_ok = ok & ~flat
    refine_step(num_w, den_w, 1e-8, 0.5, shift, ok)
    np.testing.assert_array_equal(shift.view(np.int64), want.view(np.int64))
    np.testing.assert_array_equal(ok, want_ok)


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


def _grid(des, *, bins, margin):
    """Extent and shape of a screen grid over the design's pixels and ``margin`` pixels
    around them, ``bins`` bins per pixel each way."""
    h, w = des.shape
    p = des.params.setup.pixel_size
    x0 = float(des.pixel_x.min() - 0.5 * p - margin * p)
    y1 = float(des.pixel_y.max() + 0.5 * p + margin * p)
    extent = (x0, x0 + (w + 2 * margin) * p, y1 - (h + 2 * margin) * p, y1)
    return extent, ((h + 2 * margin) * bins, (w + 2 * margin) * bins)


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
    extent, shape = _grid(des, bins=2, margin=6)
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
    extent, shape = _grid(des, bins=bins, margin=4)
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
    extent, shape = _grid(des, bins=2, margin=6)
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


# ---- the material's floor: dispersed ideal views ---------------------------------------

def _one_prism_design(alpha_deg=38.0, intensity=0.8):
    """One active pixel (row 1, column 2 of 3 × 5) whose prism has the given facet angle."""
    from anaglyph_caustics.materials import get_material

    setup = Setup(0.2, 1e-3)
    shape = (3, 5)
    px, py = setup.pixel_centres(shape)
    active = np.zeros(shape, bool)
    active[1, 2] = True
    alpha = np.where(active, math.radians(alpha_deg), np.nan)
    width = np.where(active, 0.6e-3, 0.0)
    return SimpleNamespace(
        params=SimpleNamespace(setup=setup, overall_intensity=1.0,
                               material=get_material("pmma")),
        screen_distance=0.2, target_intensity=np.where(active, intensity, 0.0),
        target_disparity=np.where(active, 2.5e-3, 0.0), active=active,
        pixel_x=px, pixel_y=py, alpha=alpha, prism_width=width,
    )


def test_dispersed_ideal_view_has_the_closed_form_centroid_and_spread():
    """A pixel's dispersed view: its centroid at x ∓ D/2 and its variance the box's plus
    the dispersion's, Σ_λ w_λ (Δx_λ − Δx̄)², with Δx_λ from optics.mean_shift (Eq. 5 at
    n_cyan = n_red = n(λ)) on the full 1-nm grid."""
    from anaglyph_caustics import optics
    from anaglyph_caustics.simulation import spectra

    des = _one_prism_design()
    mat = des.params.material
    wl = np.arange(400e-9, 700.5e-9, 1e-9)
    sun = spectra.solar_spectrum("astm-g173", wl)
    ss, mg = 40, 6e-3
    extent = (des.pixel_x[0] - mg, des.pixel_x[-1] + mg, -2e-3, 2e-3)
    shape = (4 * 4, int(round((extent[1] - extent[0]) / 1e-3)) * ss)
    curves = {"red": spectra.DEFAULT_FILTER_RED, "cyan": spectra.DEFAULT_FILTER_CYAN}
    samples = {k: SC.spectral_samples(wl, sun * f(wl)) for k, f in curves.items()}
    red, cyan, spread = SC.dispersed_ideal_views(des, extent, shape, blur_diameter=0.0,
                                                 spectra=samples)
    xc = extent[0] + (np.arange(shape[1]) + 0.5) * (extent[1] - extent[0]) / shape[1]
    x_pix = des.pixel_x[2]
    for name, view, sign in (("red", red, -1), ("cyan", cyan, 1)):
        w = sun * curves[name](wl)
        n = np.asarray(mat.refractive_index(wl, check=False))
        dx = np.array([optics.mean_shift(des.alpha[1, 2], v, v, 0.2, des.prism_width[1, 2])
                       for v in n])
        mean = np.sum(w * dx) / np.sum(w)
        var_disp = np.sum(w * (dx - mean) ** 2) / np.sum(w)
        prof = view.sum(axis=0)
        c = np.sum(prof * xc) / prof.sum()
        var = np.sum(prof * (xc - c) ** 2) / prof.sum()
        # centre where the design aims it; spread = box (p_s²/12) + dispersion
        assert c == pytest.approx(x_pix + sign * 0.5 * 2.5e-3, abs=2e-6)
        assert var == pytest.approx(1e-6 / 12 + var_disp, rel=0.02)
        assert spread[name][1, 2] ** 2 == pytest.approx(var_disp, rel=0.02)
    # the cyan band spreads a pixel more than the red (the index falls faster in the blue)
    assert spread["cyan"][1, 2] > 2 * spread["red"][1, 2] > 0
    # energy: S I p_s h_row of light behind each filter, none lost at 38° (below TIR)
    bin_area = (extent[1] - extent[0]) / shape[1] * (extent[3] - extent[2]) / shape[0]
    for view in (red, cyan):
        assert view.sum() * bin_area == pytest.approx(0.8 * 1e-6, rel=1e-9)


def test_spectral_samples_keep_discrete_passes_and_quantiles_of_a_spectrum():
    wl = np.array([486e-9, 500e-9, 656e-9])
    got_wl, got_w = SC.spectral_samples(wl, np.array([1.0, 0.0, 3.0]))
    np.testing.assert_allclose(got_wl, [486e-9, 656e-9])
    np.testing.assert_allclose(got_w, [0.25, 0.75])
    grid = np.arange(400e-9, 700.5e-9, 1e-9)
    flat_wl, flat_w = SC.spectral_samples(grid, np.ones_like(grid), samples=10)
    # a flat spectrum on 399.5-700.5 nm: midpoint quantiles are evenly spaced
    np.testing.assert_allclose(flat_wl, 399.5e-9 + (np.arange(10) + 0.5) * 30.1e-9, rtol=1e-9)
    assert flat_w.sum() == pytest.approx(1.0)
    assert SC.spectral_samples(grid, np.zeros_like(grid))[0].size == 0  # passes nothing
    with pytest.raises(InputError, match="spectral weights"):
        SC.spectral_samples(grid, np.ones(3))


@pytest.fixture(scope="module")
def traced_circle():
    """A 24-px circle traced under the sun and, as a baseline, at its two design
    wavelengths only (each filter then sees one wavelength: no dispersion)."""
    from anaglyph_caustics.geometry import GeometryParameters, build_geometry
    from anaglyph_caustics.simulation import SimulationParameters, spectra
    from anaglyph_caustics.simulation.tracer import TraceLens, trace

    inten, cue, info = load_example("circle", width=24)
    p = DesignParameters(setup=Setup(0.2, 0.2 / 24),
                         glasses=spectra.glasses_from_filters("pmma"))
    des = design(inten, cue, p, cue_kind=info["cue_kind"])
    lens = TraceLens.from_design(des, build_geometry(des, GeometryParameters()))
    sim = SimulationParameters(photons=3_000_000, seed=4, screen_distances=(0.2,))
    g = p.glasses
    full = trace(lens, sim)
    mono = trace(lens, sim.replace(wavelengths=(g.wavelength_cyan, g.wavelength_red)))
    return des, full, mono


@pytest.mark.slow
def test_dispersed_spots_match_the_tracer_per_pixel(traced_circle):
    """Per pixel and filter, the tracer's filtered spot (label moments) against the closed
    form: its centroid at prism_x + Σ w Δx_λ, and its variance grown over the
    monochromatic spot's by the dispersion's Σ w (Δx_λ − Δx̄)² (on average over the
    pixels: one pixel's variance is too noisy at this photon count)."""
    from anaglyph_caustics.simulation.run import filter_spectra

    des, full, mono = traced_circle
    spec = filter_spectra(full.params, wavelength_grid=full.wavelength_grid,
                          channels=full.channels, names=full.channel_names)
    px = des.params.setup.pixel_size
    for name, k in (("red", M.WEIGHT_RED), ("cyan", M.WEIGHT_CYAN)):
        _, _, centroid, var_disp = SC.spectral_landing(des, *spec[name])
        m, m0 = full.label_moments[0, :, :, k], mono.label_moments[0, :, :, k]
        ok = des.active & (m[..., 0] > 0) & (m0[..., 0] > 0)
        x = m[..., 1] / np.where(ok, m[..., 0], 1)
        var = m[..., 3] / np.where(ok, m[..., 0], 1) - x * x
        x0 = m0[..., 1] / np.where(ok, m0[..., 0], 1)
        var0 = m0[..., 3] / np.where(ok, m0[..., 0], 1) - x0 * x0
        pred = des.prism_x + centroid
        # centroids: within a few hundredths of a pixel (photon noise and the facet's
        # finite width around its centre ray)
        dc = (x - pred)[ok] / px
        assert ok.sum() > 300 and abs(np.mean(dc)) < 0.02 and np.percentile(np.abs(dc), 90) < 0.1
        # the growth of the spot's variance is the dispersion's, pixel by pixel
        grow = (var - var0)[ok]
        ref = var_disp[ok]
        noise = np.std(grow) / np.sqrt(grow.size)  # the photon noise of the mean
        assert abs(np.mean(grow) - np.mean(ref)) < 4 * noise + 0.02 * np.mean(ref)


# ---- the sun's image through a prism ---------------------------------------------------

def _refract(d, nrm, eta):
    """Vector Snell: the unit direction ``d`` through a surface of unit normal ``nrm`` (on
    the incoming side), index ratio ``eta`` = n_in / n_out."""
    cos_i = -float(np.dot(nrm, d))
    cos_t = math.sqrt(1.0 - eta * eta * (1.0 - cos_i * cos_i))
    return eta * d + (eta * cos_i - cos_t) * nrm


@pytest.mark.parametrize("alpha_deg", [0.0, 15.0, 30.0, 38.0, 41.5])
def test_sun_image_magnification_is_the_derivative_of_vector_snell(alpha_deg):
    """m_x and m_y against finite differences of a ray refracted by vector Snell's law at
    the flat top and at the facet (tilted by α about y), landing z below the facet."""
    n, z, h = 1.49, 0.2, 1e-7
    a = math.radians(alpha_deg)
    facet = np.array([math.sin(a), 0.0, math.cos(a)])  # the facet's normal, glass side

    def land(ux, uy):
        d = np.array([ux, uy, -1.0])
        d = _refract(d / np.linalg.norm(d), np.array([0.0, 0.0, 1.0]), 1.0 / n)
        t = _refract(d, facet, n)
        return z * t[0] / -t[2], z * t[1] / -t[2]

    mx = (land(h, 0)[0] - land(-h, 0)[0]) / (2 * h * z)
    my = (land(0, h)[1] - land(0, -h)[1]) / (2 * h * z)
    got_x, got_y = SC.sun_image_magnification(a, n)
    assert float(got_x) == pytest.approx(mx, rel=1e-6)
    assert float(got_y) == pytest.approx(my, rel=1e-6)
    # beyond the critical angle no light leaves
    assert np.isnan(SC.sun_image_magnification(math.radians(43.0), n)[0])


@pytest.mark.parametrize("alpha_deg", [0.0, 25.0, 38.0, 41.0])
def test_the_tracers_spot_is_the_sun_disc_magnified_by_the_prism(alpha_deg):
    """A thin, narrow prism at one wavelength: the spread of its direct light on the
    screen (label moments) is the sun's disc, x-variance (z ρ)²/4 for angular radius ρ,
    times m_x² (the facet's own 40 µm add 0.01 % of that); and the sun's image that the
    ideal views use, refracted ray by ray, has the tracer's centroid and spread."""
    from test_tracer_geometries import PMMA, prism

    from anaglyph_caustics.simulation import SimulationParameters
    from anaglyph_caustics.simulation.tracer import TraceLens, trace

    a = math.radians(alpha_deg)
    w = 40e-6
    g = prism(a, width=w, thickness=0.2e-3, height=w)
    sim = SimulationParameters(photons=200_000, seed=5, wavelengths=(589.3e-9,),
                               screen_distances=(0.2,))
    res = trace(TraceLens(g, PMMA, np.array([0.0]), np.array([0.0]), 1e-3, 1e-3, 0.2), sim)
    m = res.label_moments[0, 0, 0, 0]
    x = m[1] / m[0]
    var = m[3] / m[0] - x * x
    n = float(PMMA.refractive_index(589.3e-9))
    z_f = 0.2 + 0.5 * w * math.tan(a)  # the facet's centre
    rho = 0.5 * sim.sun_diameter
    m_x, _ = SC.sun_image_magnification(a, n)
    assert math.sqrt(var) == pytest.approx(0.5 * z_f * rho * float(m_x), rel=0.01)
    # the kernel of the ideal views, on 20 µm bins, against the tracer's spot about the
    # centre ray's landing (the spot of a vertical ray through the facet's centre)
    bx = 20e-6
    k = SC._sun_image_kernel(a, n, sim.sun_diameter, z_f, bx, bx)
    xs = (np.arange(k.shape[1]) - (k.shape[1] - 1) / 2) * bx
    prof = k.sum(axis=0)
    mean = float(np.sum(prof * xs))
    assert math.sqrt(np.sum(prof * (xs - mean) ** 2)) == pytest.approx(math.sqrt(var), rel=0.01)
    centre = 0.5 * w + z_f * math.tan(math.asin(n * math.sin(a)) - a)  # from the left end
    assert mean == pytest.approx(x - (-0.5 * w + centre), abs=0.05 * math.sqrt(var))


@pytest.mark.slow
def test_each_pixels_spot_is_the_sun_image_through_its_prism(traced_circle):
    """The circle's curved prisms, traced at the two design wavelengths (no dispersion):
    each pixel's spot behind each filter (label moments) has the x-spread of the sun's
    disc magnified by m_x at its facet angle and that filter's index."""
    des, _, mono = traced_circle
    rho = 0.5 * mono.params.sun_diameter
    for k, n in ((M.WEIGHT_RED, des.n_red), (M.WEIGHT_CYAN, des.n_cyan)):
        m = mono.label_moments[0, :, :, k]
        ok = des.active & (m[..., 0] > 0)
        x = m[..., 1] / np.where(ok, m[..., 0], 1)
        sd = np.sqrt(np.maximum(m[..., 3] / np.where(ok, m[..., 0], 1) - x * x, 0.0))
        m_x, _ = SC.sun_image_magnification(np.where(des.active, des.alpha, 0.0), n)
        ratio = (sd / (0.5 * 0.2 * rho * m_x))[ok & np.isfinite(m_x)]
        assert ratio.size > 300
        assert np.median(ratio) == pytest.approx(1.0, abs=0.02)


def test_ideal_views_of_a_focusing_lens_keep_energy_and_centre_and_widen_in_x():
    """A pixel's light focused across the row and blurred by the sun's image: flat, that
    is the disc, x-variance (D/4)² (no box); through a 38° prism (either way round) the
    x-variance is (D/4)² m_x², the y-variance the row's box plus (D/4)² m_y², the energy
    that of the target's box and the centroid within 20 µm of it."""
    des = _one_prism_design()
    ss, mg = 20, 8e-3
    extent = (des.pixel_x[0] - mg, des.pixel_x[-1] + mg, -6e-3, 6e-3)
    nb_x = int(round((extent[1] - extent[0]) / 1e-3)) * ss
    shape = (12 * ss, nb_x)
    blur = 1.86e-3
    flat = np.zeros(des.active.shape)
    steep = np.full(des.active.shape, math.radians(38.0))
    n = 1.49
    m_x, m_y = (float(v) for v in SC.sun_image_magnification(steep[0, 0], n))
    base = SC.ideal_views(des, extent, shape, blur_diameter=blur, views_only=True)
    same = SC.ideal_views(des, extent, shape, blur_diameter=blur, views_only=True,
                          sun_image={"red": (flat, n), "cyan": (flat, n)})
    wide = SC.ideal_views(des, extent, shape, blur_diameter=blur, views_only=True,
                          sun_image={"red": (steep, n), "cyan": (-steep, n)})
    xc = extent[0] + (np.arange(shape[1]) + 0.5) * (extent[1] - extent[0]) / shape[1]
    yc = extent[3] - (np.arange(shape[0]) + 0.5) * (extent[3] - extent[2]) / shape[0]

    def moments(v):
        px_, py_ = v.sum(axis=0), v.sum(axis=1)
        cx, cy = np.sum(px_ * xc) / px_.sum(), np.sum(py_ * yc) / py_.sum()
        return (v.sum(), cx, np.sum(px_ * (xc - cx) ** 2) / px_.sum(),
                np.sum(py_ * (yc - cy) ** 2) / py_.sum())

    box = 1e-6 / 12  # a 1 mm pixel's box, each way
    for b, s_, w_ in zip(base, same, wide, strict=True):
        e0, c0, vx0, vy0 = moments(b)
        e1, c1, vx1, vy1 = moments(s_)
        e2, c2, vx2, vy2 = moments(w_)
        assert e1 == pytest.approx(e0, rel=1e-9) and e2 == pytest.approx(e0, rel=1e-9)
        # the centre ray lands at x ∓ D/2; the skewed image's centroid lies a little off
        assert c1 == pytest.approx(c0, abs=1e-7) and c2 == pytest.approx(c0, abs=2e-5)
        bin_x = (extent[1] - extent[0]) / shape[1]
        # the target's box and the disc, each way; focused, the box is gone across
        assert vx0 - box == pytest.approx(blur ** 2 / 16, rel=0.02, abs=bin_x ** 2)
        assert vx1 == pytest.approx(blur ** 2 / 16, rel=0.02, abs=bin_x ** 2)
        assert vy1 == pytest.approx(vy0, rel=0.01)
        assert vx2 == pytest.approx(m_x ** 2 * blur ** 2 / 16, rel=0.02, abs=bin_x ** 2)
        assert vy2 - box == pytest.approx(m_y ** 2 * blur ** 2 / 16, rel=0.02, abs=bin_x ** 2)
