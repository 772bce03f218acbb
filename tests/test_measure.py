"""Measured intensity / disparity / parallax from labelled moments (simulation.measure)."""

from types import SimpleNamespace

import numpy as np
import pytest

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.parameters import DesignParameters
from anaglyph_caustics.simulation import measure as M

E_PHOTON = 1e-6  # joules per photon in the fake runs


def moments_from_points(points):
    """[Σw, Σwx, Σwy, Σwx²] of weighted points (x, y, w) — the reference computation."""
    x, y, w = points
    return np.array([w.sum(), (w * x).sum(), (w * y).sum(), (w * x * x).sum()])


def fake_moments(rng, screens, xr, xc, n_photons, parallax):
    """Sample photons of energy E_PHOTON per pixel: n red and n cyan photons in Gaussian
    spots that move with the screen."""
    S = len(screens)
    H, W = xr.shape
    m = np.zeros((S, H, W, 3, 4))
    pts = {}
    for r in range(H):
        for c in range(W):
            n = int(n_photons[r, c])
            if n == 0:
                continue
            ur = rng.normal(0, 1e-4, n)
            uc = rng.normal(0, 1e-4, n)
            yy = rng.normal(0, 1e-4, n)
            for s, z in enumerate(screens):
                x_red = xr[r, c] + parallax[r, c] * z + ur
                x_cyan = xc[r, c] + parallax[r, c] * z + uc
                w = np.full(n, E_PHOTON)
                # half the photons are red (T_red = 1, T_cyan = 0), half cyan
                red = moments_from_points((x_red, yy, w))
                cyan = moments_from_points((x_cyan, yy, w))
                m[s, r, c, M.WEIGHT_ENERGY] = red + cyan
                m[s, r, c, M.WEIGHT_RED] = red
                m[s, r, c, M.WEIGHT_CYAN] = cyan
                pts[(s, r, c)] = (x_red, x_cyan)
    return m, pts


@pytest.fixture()
def setup():
    rng = np.random.default_rng(1)
    H, W = 3, 4
    screens = np.array([0.18, 0.2, 0.22])
    xr = rng.uniform(-0.01, 0.01, (H, W))
    d = rng.uniform(-0.003, 0.003, (H, W))
    xc = xr + d
    n = rng.integers(200, 800, (H, W))
    n[0, 0] = 0  # an inactive pixel: no light
    energy = 2 * n * E_PHOTON
    par = rng.uniform(-0.3, 0.3, (H, W))
    m, pts = fake_moments(rng, screens, xr, xc, n, par)
    return SimpleNamespace(
        m=m, pts=pts, screens=screens, xr=xr, xc=xc, d=d, n=n, energy=energy, par=par
    )


def test_centroids_and_disparity_match_sample_means(setup):
    patch = 1.7e-3
    meas = M.measure(
        setup.m,
        screen_distances=setup.screens,
        design_distance=0.2,
        patch_energy=patch,
        energy_per_photon=E_PHOTON,
        overall_intensity=2.0,
    )
    assert meas.design_screen == 1
    H, W = setup.xr.shape
    for r in range(H):
        for c in range(W):
            if setup.energy[r, c] == 0:
                assert not meas.valid[r, c] and np.isnan(meas.disparity[r, c])
                continue
            x_red, x_cyan = setup.pts[(1, r, c)]
            np.testing.assert_allclose(
                meas.disparity[r, c], x_cyan.mean() - x_red.mean(), rtol=0, atol=1e-12
            )
            n = setup.n[r, c]
            se = np.sqrt(x_cyan.var(ddof=1) / n + x_red.var(ddof=1) / n)  # Bessel
            # T is 0 or 1 here, so the filtered count is the true count of each spot
            np.testing.assert_allclose(meas.disparity_stderr[r, c], se, rtol=1e-6)
    # the intensity: energy / patch energy / S
    np.testing.assert_allclose(meas.intensity, setup.energy / patch / 2.0, rtol=1e-12)
    # the disparity differs from the spot positions' difference only by photon noise
    ok = meas.valid
    assert np.all(np.abs(meas.disparity[ok] - setup.d[ok]) < 5 * meas.disparity_stderr[ok])
    # Kish's effective count: half of all photons pass each filter, k = E[T]^2/E[T^2] = 1/2
    kish = M.measure(
        setup.m,
        screen_distances=setup.screens,
        design_distance=0.2,
        patch_energy=patch,
        energy_per_photon=E_PHOTON,
        filter_sample_fraction=(0.5, 0.5),
    )
    np.testing.assert_allclose(kish.disparity_stderr[ok], meas.disparity_stderr[ok], rtol=1e-6)


def test_a_dark_pixel_is_measured_with_an_honest_standard_error():
    """Three photons per filter give a centroid; their spot variance is not trusted."""
    rng = np.random.default_rng(4)
    screens = np.array([0.2])
    xr = np.zeros((1, 6))
    xc = np.full((1, 6), 2e-3)
    n = np.array([[400, 500, 600, 700, 3, 3]])
    m, pts = fake_moments(rng, screens, xr, xc, n, np.zeros((1, 6)))
    # pixel 5: its three photons per filter land on one point (sample variance 0)
    for k in (M.WEIGHT_RED, M.WEIGHT_CYAN):
        x = 0.0 if k == M.WEIGHT_RED else 2e-3
        m[0, 0, 5, k] = moments_from_points((np.full(3, x), np.zeros(3), np.full(3, E_PHOTON)))
    m[0, 0, 5, M.WEIGHT_ENERGY] = m[0, 0, 5, M.WEIGHT_RED] + m[0, 0, 5, M.WEIGHT_CYAN]
    kw = dict(screen_distances=screens, design_distance=0.2, patch_energy=1.0,
              energy_per_photon=E_PHOTON)
    meas = M.measure(m, **kw)
    assert meas.valid.all()  # the default gate: 3 photons' worth behind each filter
    assert meas.disparity[0, 5] == pytest.approx(2e-3, abs=1e-15)
    # the bright spots' variances (Bessel) and the 5th percentile that floors the dark ones
    var = {k: [pts[(0, 0, c)][k].var(ddof=1) for c in range(4)] for k in (0, 1)}
    floor = [np.percentile(var[k], 5) for k in (0, 1)]
    assert meas.disparity_stderr[0, 5] == pytest.approx(np.sqrt(floor[0] / 3 + floor[1] / 3),
                                                        rel=1e-9)
    x_red, x_cyan = pts[(0, 0, 4)]
    own = np.sqrt(x_red.var(ddof=1) / 3 + x_cyan.var(ddof=1) / 3)
    expect = np.sqrt(max(x_red.var(ddof=1), floor[0]) / 3 + max(x_cyan.var(ddof=1), floor[1]) / 3)
    assert meas.disparity_stderr[0, 4] == pytest.approx(expect, rel=1e-9)
    assert meas.disparity_stderr[0, 4] >= own
    # about 1e-4 / sqrt(3) per filter: the noise the dark pixel really has
    assert 0.5e-4 < meas.disparity_stderr[0, 5] < 2e-4
    # the old count gate leaves the dark pixels out; two photons are the least allowed
    assert not M.measure(m, min_photons=20.0, **kw).valid[0, 4:].any()
    with pytest.raises(InputError, match="min_photons"):
        M.measure(m, min_photons=1.0, **kw)


def test_parallax_slope_is_exact_for_linear_motion():
    z = np.array([0.16, 0.18, 0.2, 0.22, 0.24])
    p = np.array([[0.1, -0.2], [0.0, 0.35]])
    x0 = np.array([[1e-3, 2e-3], [-4e-3, 0.0]])
    cx = x0[None] + p[None] * z[:, None, None]
    np.testing.assert_allclose(M.parallax_slope(cx, z), p, atol=1e-12)
    assert np.all(np.isnan(M.parallax_slope(cx[:1], z[:1])))


def test_measured_parallax_from_moments(setup):
    meas = M.measure(
        setup.m,
        screen_distances=setup.screens,
        design_distance=0.2,
        patch_energy=1.0,
        energy_per_photon=E_PHOTON,
    )
    act = setup.energy > 0
    # the same photons land on every screen, so the slope is exact
    np.testing.assert_allclose(meas.parallax[act], setup.par[act], atol=1e-9)


def test_too_few_photons_is_invalid(setup):
    meas = M.measure(
        setup.m,
        screen_distances=setup.screens,
        design_distance=0.2,
        patch_energy=1.0,
        energy_per_photon=E_PHOTON,
        min_photons=10_000,
    )
    assert not meas.valid.any() and np.all(np.isnan(meas.disparity))


def test_error_stats_and_pearson_against_numpy():
    rng = np.random.default_rng(3)
    e = rng.normal(size=(20, 30))
    e[0, 0] = np.nan
    mask = rng.random((20, 30)) > 0.3
    st = M.error_stats(e, mask)
    v = np.abs(e[mask & np.isfinite(e)])
    assert st["count"] == v.size
    np.testing.assert_allclose(
        [st["mean"], st["p95"], st["max"]], [v.mean(), np.percentile(v, 95), v.max()]
    )
    a, b = rng.normal(size=100), rng.normal(size=100)
    np.testing.assert_allclose(M.pearson(a, b), np.corrcoef(a, b)[0, 1], rtol=1e-12)
    assert np.isnan(M.pearson(np.ones(5), b[:5]))


def fake_design(meas_like, d_target, d_design, i_target, i_design, p_design, active):
    # params and indices: for the normaliser's fallback when the target disparity is zero
    return SimpleNamespace(
        params=DesignParameters(),
        n_cyan=1.49,
        n_red=1.48,
        target_intensity=i_target,
        designed_intensity=i_design,
        target_disparity=d_target,
        designed_disparity=d_design,
        designed_parallax=p_design,
        active=active,
    )


def test_compare_with_design_maps_and_stats(setup):
    meas = M.measure(
        setup.m,
        screen_distances=setup.screens,
        design_distance=0.2,
        patch_energy=setup.energy.max(),
        energy_per_photon=E_PHOTON,
    )
    active = setup.energy > 0
    d_t = np.where(active, setup.d, 0.0)
    d_o = d_t + 1e-4
    i_t = np.where(active, 0.8, 0.0)
    i_o = np.where(active, setup.energy / setup.energy.max(), 0.0)
    des = fake_design(meas, d_t, d_o, i_t, i_o, setup.par, active)
    maps, stats = M.compare_with_design(meas, des)
    rng_ = np.abs(d_t[active]).max()
    assert stats["disparity_range_m"] == pytest.approx(rng_)
    np.testing.assert_allclose(
        maps["disparity_error_design"][active], (meas.disparity[active] - d_o[active]) / rng_
    )
    np.testing.assert_allclose(maps["intensity_error_target"], meas.intensity - i_t)
    # measured intensity equals the designed one here: correlation 1, error 0
    assert stats["intensity_correlation"] == pytest.approx(1.0, abs=1e-12)
    assert stats["intensity_error_design"]["max"] < 1e-12
    assert stats["valid_fraction"] == 1.0
    assert stats["parallax_designed_vs_measured_slope"] == pytest.approx(1.0, abs=1e-6)
    ok = active
    slope = np.sum(d_o[ok] * meas.disparity[ok]) / np.sum(d_o[ok] ** 2)
    assert stats["disparity_designed_vs_measured_slope"] == pytest.approx(slope)
    assert stats["disparity_stderr_mean_percent_of_range"] == pytest.approx(
        100 * np.mean(meas.disparity_stderr[ok]) / rng_
    )
    expected = 100 * np.mean(np.abs((meas.disparity[active] - d_o[active]) / rng_))
    assert stats["disparity_error_mean_percent_of_range"] == pytest.approx(expected)


def test_bad_moments_raise_input_error():
    with pytest.raises(InputError, match="shape"):
        M.measure(
            np.zeros((2, 3, 4)),
            screen_distances=[0.2],
            design_distance=0.2,
            patch_energy=1.0,
            energy_per_photon=1.0,
        )
    with pytest.raises(InputError, match="screen distances"):
        M.measure(
            np.zeros((2, 3, 4, 3, 4)),
            screen_distances=[0.2],
            design_distance=0.2,
            patch_energy=1.0,
            energy_per_photon=1.0,
        )
    with pytest.raises(InputError, match="patch energy"):
        M.measure(
            np.zeros((1, 3, 4, 3, 4)),
            screen_distances=[0.2],
            design_distance=0.2,
            patch_energy=0.0,
            energy_per_photon=1.0,
        )


def test_a_photon_energy_per_pixel_counts_weighted_photons(setup):
    """Photons of importance-sampled emission carry their pixel's weight: doubling a
    pixel's photon energy (its moments ×2) with the energy per photon doubled there
    leaves its counts, validity and standard error as they were."""
    w = np.ones(setup.xr.shape)
    w[1:, ::2] = 2.0
    kw = dict(screen_distances=setup.screens, design_distance=0.2, patch_energy=1.7e-3)
    ref = M.measure(setup.m, energy_per_photon=E_PHOTON, **kw)
    scaled = setup.m * w[None, :, :, None, None]
    got = M.measure(scaled, energy_per_photon=E_PHOTON * w, **kw)
    np.testing.assert_array_equal(got.valid, ref.valid)
    np.testing.assert_allclose(got.photons_red, ref.photons_red, rtol=1e-12)
    ok = ref.valid
    np.testing.assert_allclose(got.disparity_stderr[ok], ref.disparity_stderr[ok], rtol=1e-9)
    # a scalar energy would count the doubled pixels' photons twice: a √2 smaller error
    naive = M.measure(scaled, energy_per_photon=E_PHOTON, **kw)
    sel = ok & (w == 2.0)
    assert sel.any()
    assert np.all(naive.disparity_stderr[sel] < 0.75 * ref.disparity_stderr[sel])
    with pytest.raises(InputError, match="energy per photon"):
        M.measure(setup.m, energy_per_photon=np.full((2, 2), E_PHOTON), **kw)
    with pytest.raises(InputError, match="energy per photon"):
        M.measure(setup.m, energy_per_photon=-E_PHOTON * w, **kw)
