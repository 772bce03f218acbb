"""Importance-sampled emission (``fill_weight``): the weighted estimate is the uniform one.

Two runs of the same lens, one with uniform emission and one with few photons over the
zigzag fill and as many over every pixel's facets (each carrying the energy that undoes
its importance), must agree within their photon noise: per pixel for the direct light, in
total for the ghosts and for every fate. The noise of a sum of photon energies e·w is
bounded by ``w_max · E · e`` (its variance), which the z-scores use.
"""

import numpy as np
import pytest
from test_tracer import PX, run
from test_tracer_geometries import PMMA, synthetic_lens

from anaglyph_caustics.geometry_types import SEG_FACET, SEG_TOP, SEG_ZIGZAG
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation.tracer import (
    TraceLens,
    emission_cells,
    prepare_geometry,
    trace,
)

W, H = 10, 3
N = 240_000


@pytest.fixture(scope="module")
def pair():
    # strong prisms (ghosts from reflections) and 40 % of the pixels filled with zigzag
    g = synthetic_lens(width_px=W, height_px=H, mean_shift=0.6, inactive=0.4, seed=2)
    uni = run(g, W, H, photons=N, seed=1, batch_size=60_000)
    imp = run(g, W, H, photons=N, seed=2, batch_size=60_000, fill_weight=0.1)
    return g, uni, imp


@pytest.fixture(scope="module")
def w_max():
    """The largest photon weight of the importance-sampled run (the fill's)."""
    g = synthetic_lens(width_px=W, height_px=H, mean_shift=0.6, inactive=0.4, seed=2)
    n_min = float(PMMA.refractive_index(700e-9))  # the run's lowest index
    geo = prepare_geometry(g, fill_weight=0.1, sun_diameter=9.3e-3, n_min=n_min)
    return float(geo["em_weight"].max())


def _z(a, var_a, b, var_b):
    return np.abs(a - b) / np.sqrt(var_a + var_b)


def test_emission_cells_weights_undo_the_importance():
    g = synthetic_lens(width_px=W, height_px=H, mean_shift=0.6, inactive=0.4, seed=2)
    geo = prepare_geometry(g, fill_weight=0.1, sun_diameter=9.3e-3)
    cdf, w = geo["em_cdf"], geo["em_weight"]
    sampled = np.diff(np.concatenate([[0.0], cdf]))  # area × importance of each cell
    # expected energy per unit area is uniform: Σ (sampled_c / W) · w_c = Σ area_c / A = 1
    np.testing.assert_allclose(np.sum(sampled / cdf[-1] * w), 1.0, rtol=1e-12)
    # the fill's cells carry 1/0.1 times the weight of a facet cell of importance 1
    fill = w == w.max()
    assert fill.sum() >= H and np.all(w[~fill] < w.max() / 2)
    uni = prepare_geometry(g)
    np.testing.assert_array_equal(uni["em_weight"], 1.0)
    np.testing.assert_array_equal(uni["em_cdf"], uni["row_cdf"])
    np.testing.assert_array_equal(uni["em_seg_weight"][uni["seg_kind"] == SEG_FACET], 1.0)


def _one_row(facets, x_end=10e-3):
    """One row (y 0..1 mm) over x 0..x_end: a flat top and facets (x0, x1, pixel) between
    zigzag segments. Returns emission_cells' first arguments and the facets' indices."""
    seg, kinds, pix = [(x_end, 1e-3, -x_end, 0.0)], [SEG_TOP], [-1]
    x, fac_idx = 0.0, []
    for a, b, p in facets:
        seg.append((x, 0.0, a - x, 0.0))
        kinds.append(SEG_ZIGZAG)
        pix.append(-1)
        fac_idx.append(len(seg))
        seg.append((a, 0.0, b - a, 0.5e-3))
        kinds.append(SEG_FACET)
        pix.append(p)
        x = b
    seg.append((x, 0.0, x_end - x, 0.0))
    kinds.append(SEG_ZIGZAG)
    pix.append(-1)
    seg4 = np.array(seg, float)
    args = (seg4, np.array(kinds, np.int8), np.array([0, len(seg)]), np.array([0.0]),
            np.array([x_end]), np.array([0.0]), np.array([1e-3]))
    return args, np.array(pix), fac_idx


def test_every_pixel_gets_the_same_sampled_area():
    # facets 1, 2 and 3.5 mm wide (pixels 0, 1, 2) apart; pixel 3's, 0.5 mm wide, and an
    # unlabelled one overlap once widened by the margin: one run of both
    mm, marg = 1e-3, 0.1e-3
    facets = [(0.5 * mm, 1.5 * mm, 0), (2 * mm, 4 * mm, 1), (4.5 * mm, 8 * mm, 2),
              (8.6 * mm, 9.1 * mm, 3), (9.2 * mm, 9.3 * mm, -1)]
    args, pix, fac = _one_row(facets)
    em = emission_cells(*args, 0.05, marg, seg_pixel=pix)
    h = 1e-3
    area = np.array([b - a + 2 * marg for a, b, _ in facets]) * h  # the pixels' a_p
    # 9.1 + 0.1 > 9.2 - 0.1: pixel 3 and the unlabelled facet share a run
    mean_area = area.mean()
    imp = mean_area / area
    sampled = np.diff(np.concatenate([[0.0], em["em_cdf"]]))
    cell_imp = 1.0 / (em["em_inv_h"] * h)
    # cells: fill, 0, fill, 1, fill, 2, fill, (3 + unlabelled), fill
    np.testing.assert_allclose(cell_imp[[0, 2, 4, 6, 8]], 0.05)
    np.testing.assert_allclose(sampled[[1, 3, 5]], mean_area, rtol=1e-12)
    run_imp = (area[3] * imp[3] + area[4] * imp[4]) / (area[3] + area[4])
    np.testing.assert_allclose(cell_imp[[1, 3, 5, 7]], [*imp[:3], run_imp], rtol=1e-12)
    # weights: W / (A · importance), and each facet segment carries its run's weight
    big_w = em["em_cdf"][-1] / (10 * mm * h)
    np.testing.assert_allclose(em["em_weight"], big_w / cell_imp, rtol=1e-12)
    np.testing.assert_allclose(em["em_seg_weight"][fac], em["em_weight"][[1, 3, 5, 7, 7]],
                               rtol=1e-12)
    assert np.all(np.delete(em["em_seg_weight"], fac) == 0.0)
    # without pixel labels each facet is its own pixel: the same cells here
    em2 = emission_cells(*args, 0.05, marg)
    np.testing.assert_allclose(em2["em_cdf"], em["em_cdf"], rtol=1e-12)


def test_pixel_weight_counts_the_direct_photons(pair):
    _, uni, imp = pair
    np.testing.assert_array_equal(uni.pixel_weight, 1.0)
    s = int(np.argmin(np.abs(imp.screen_distances - 0.2)))
    n = imp.label_moments[s, ..., 0, 0] / (imp.energy_per_photon * imp.pixel_weight)
    # the photons of a pixel's facets all carry its weight: energy / weight counts them
    np.testing.assert_allclose(n.sum(), imp.to_screen_direct, rtol=1e-9)
    np.testing.assert_allclose(n[n > 0], np.round(n[n > 0]), atol=1e-6)


def test_more_photons_reach_the_screen_directly(pair):
    _, uni, imp = pair
    assert imp.to_screen_direct > 1.15 * uni.to_screen_direct
    assert uni.weighted_fates["to_screen_direct"] == uni.to_screen_direct
    # the weights add up to the photons emitted (stratified: up to a few weights)
    total = sum(imp.weighted_fates.values())
    assert abs(total - N) < 20 * max(1.0, 1 / imp.facet_weight)


def test_weighted_fates_equal_the_uniform_counts_within_noise(pair, w_max):
    _, uni, imp = pair
    for name in ("to_screen_direct", "to_screen_ghost", "returned_up"):
        n_u = getattr(uni, name)
        n_i = imp.weighted_fates[name]
        assert n_u > 100, name
        assert _z(n_u, n_u, n_i, w_max * n_i) < 4.5, name


def test_direct_light_per_pixel_equals_within_noise(pair):
    _, uni, imp = pair
    s = int(np.argmin(np.abs(uni.screen_distances - 0.2)))
    e = uni.energy_per_photon
    assert imp.energy_per_photon == e  # same lens, same photon count
    a = uni.label_moments[s, ..., 0, 0]
    b = imp.label_moments[s, ..., 0, 0]
    w_pix = imp.pixel_weight
    lit = (a > 50 * e) & (b > 50 * e * w_pix)
    assert lit.sum() >= 10
    # a pixel's direct photons all carry its facets' weight
    z = _z(a[lit], a[lit] * e, b[lit], b[lit] * e * w_pix[lit])
    assert z.max() < 5.0
    # and the centroids (the disparity's ingredients) agree too
    ca = uni.label_moments[s, ..., 0, 1][lit] / a[lit]
    cb = imp.label_moments[s, ..., 0, 1][lit] / b[lit]
    assert np.max(np.abs(ca - cb)) < 0.2e-3  # a fifth of a pixel, far below its width


def test_screen_images_equal_within_noise_ghosts_included(pair, w_max):
    _, uni, imp = pair
    e = uni.energy_per_photon
    for s in range(uni.images.shape[0]):
        a = uni.images[s, ..., 0]
        b = imp.images[s, ..., 0]
        # the whole screen and its darker parts (where only ghosts and stray light land)
        assert _z(a.sum(), a.sum() * e, b.sum(), b.sum() * e * w_max) < 4.5
        dark = (a < np.percentile(a, 60)) & (b < np.percentile(b, 60))
        ga, gb = a[dark].sum(), b[dark].sum()
        assert ga > 0
        assert _z(ga, ga * e, gb, gb * e * w_max) < 4.5


def test_fill_weight_is_validated_and_recorded():
    from anaglyph_caustics.errors import InputError

    for bad in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(InputError, match="fill weight"):
            SimulationParameters(fill_weight=bad)
    p = SimulationParameters(fill_weight=0.25)
    assert SimulationParameters.from_dict(p.to_dict()) == p


def test_quasi_random_runs_split_into_photon_ranges_that_add_up():
    """Each photon's quasi-random numbers depend on (seed, index) alone: two halves of a
    run (as the cluster's units trace them) add up to the whole run."""
    g = synthetic_lens(width_px=W, height_px=H, mean_shift=0.6, inactive=0.4, seed=2)
    px = (np.arange(W) + 0.5 - W / 2) * PX
    py = (H / 2 - np.arange(H) - 0.5) * PX
    lens = TraceLens(g, PMMA, px, py, PX, PX, 0.2)
    p = SimulationParameters(photons=40_000, seed=5, fill_weight=0.1, batch_size=7_000)
    whole = trace(lens, p)
    a = trace(lens, p, photon_range=(0, 17_000))
    b = trace(lens, p, photon_range=(17_000, 40_000))
    for name in ("to_screen_direct", "to_screen_ghost", "returned_up"):
        assert getattr(a, name) + getattr(b, name) == getattr(whole, name), name
    np.testing.assert_allclose(a.images + b.images, whole.images, rtol=1e-12, atol=1e-30)
    # another seed shifts the sequence: another run
    other = trace(lens, SimulationParameters(photons=40_000, seed=6, fill_weight=0.1))
    assert not np.array_equal(other.images, whole.images)
