"""Importance-sampled emission (``fill_weight``): the weighted estimate is the uniform one.

Two runs of the same lens, one with uniform emission and one with few photons over the
zigzag fill (each carrying more energy), must agree within their photon noise: per pixel
for the direct light, in total for the ghosts and for every fate. The noise of a sum of
photon energies e·w is bounded by ``w_max · E · e`` (its variance), which the z-scores use.
"""

import numpy as np
import pytest
from test_tracer import run
from test_tracer_geometries import synthetic_lens

from anaglyph_caustics.simulation.tracer import prepare_geometry

W, H = 10, 3
N = 240_000


@pytest.fixture(scope="module")
def pair():
    # strong prisms (ghosts from reflections) and 40 % of the pixels filled with zigzag
    g = synthetic_lens(width_px=W, height_px=H, mean_shift=0.6, inactive=0.4, seed=2)
    uni = run(g, W, H, photons=N, seed=1, batch_size=60_000)
    imp = run(g, W, H, photons=N, seed=2, batch_size=60_000, fill_weight=0.1)
    return g, uni, imp


def _z(a, var_a, b, var_b):
    return np.abs(a - b) / np.sqrt(var_a + var_b)


def test_emission_cells_weights_undo_the_importance():
    g = synthetic_lens(width_px=W, height_px=H, mean_shift=0.6, inactive=0.4, seed=2)
    geo = prepare_geometry(g, fill_weight=0.1, sun_diameter=9.3e-3)
    cdf, w = geo["em_cdf"], geo["em_weight"]
    sampled = np.diff(np.concatenate([[0.0], cdf]))  # area × importance of each cell
    # expected energy per unit area is uniform: Σ (sampled_c / W) · w_c = Σ area_c / A = 1
    np.testing.assert_allclose(np.sum(sampled / cdf[-1] * w), 1.0, rtol=1e-12)
    assert set(np.round(w / w.min(), 9)) == {1.0, 10.0}  # facets and fill
    uni = prepare_geometry(g)
    np.testing.assert_array_equal(uni["em_weight"], 1.0)
    np.testing.assert_array_equal(uni["em_cdf"], uni["row_cdf"])


def test_more_photons_reach_the_screen_directly(pair):
    _, uni, imp = pair
    assert imp.to_screen_direct > 1.15 * uni.to_screen_direct
    assert uni.weighted_fates["to_screen_direct"] == uni.to_screen_direct
    # the weights add up to the photons emitted (stratified: up to a few weights)
    total = sum(imp.weighted_fates.values())
    assert abs(total - N) < 20 * max(1.0, 1 / imp.facet_weight)


def test_weighted_fates_equal_the_uniform_counts_within_noise(pair):
    _, uni, imp = pair
    w_max = imp.facet_weight / 0.1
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
    lit = (a > 50 * e) & (b > 50 * e * imp.facet_weight)
    assert lit.sum() >= 10
    w_max = imp.facet_weight / 0.1
    z = _z(a[lit], a[lit] * e, b[lit], b[lit] * e * w_max)
    assert z.max() < 5.0
    # and the centroids (the disparity's ingredients) agree too
    ca = uni.label_moments[s, ..., 0, 1][lit] / a[lit]
    cb = imp.label_moments[s, ..., 0, 1][lit] / b[lit]
    assert np.max(np.abs(ca - cb)) < 0.2e-3  # a fifth of a pixel, far below its width


def test_screen_images_equal_within_noise_ghosts_included(pair):
    _, uni, imp = pair
    e = uni.energy_per_photon
    w_max = imp.facet_weight / 0.1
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
    from anaglyph_caustics.simulation import SimulationParameters

    for bad in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(InputError, match="fill weight"):
            SimulationParameters(fill_weight=bad)
    p = SimulationParameters(fill_weight=0.25)
    assert SimulationParameters.from_dict(p.to_dict()) == p
