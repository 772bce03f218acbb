"""The Pillow-drawn error figure and its colour maps, against matplotlib."""

import numpy as np
import pytest

from anaglyph_caustics.simulation.figures import colour_map, error_figure


@pytest.mark.parametrize("name", ["RdBu_r", "PuOr_r", "RdBu", "PuOr"])
def test_colour_maps_equal_matplotlibs(name):
    matplotlib = pytest.importorskip("matplotlib")
    ref = matplotlib.colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3]
    np.testing.assert_allclose(colour_map(name), ref, atol=1e-6)


def test_error_figure_shows_each_map_with_its_sign_and_nan():
    v = np.array([[-1.0, 0.0, 2.0], [np.nan, 0.5, -2.0]])
    img = error_figure([(v, "a", "RdBu_r"), (v * 0.01, "b", "PuOr_r"), (v, "c", "RdBu_r")],
                       panel_width=30)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    # two columns of tiles, two rows: wider than one tile, taller than one
    assert img.shape[1] > 2 * 30 and img.shape[0] > 2 * 20
    # the first panel starts at the padding below its title; pixel (0, 2) is +2 = the top
    # of the range (dark red in RdBu_r), pixel (1, 0) NaN (light grey), (1, 2) -2 (dark blue)
    top = img[12 + 22:, 12:]
    k = 10  # 30 px / 3 columns
    red, nan, blue = top[k // 2, 2 * k + k // 2], top[k + k // 2, k // 2], top[k + k // 2,
                                                                                2 * k + k // 2]
    np.testing.assert_array_equal(red, np.round(colour_map("RdBu_r")[-1] * 255))
    np.testing.assert_array_equal(blue, np.round(colour_map("RdBu_r")[0] * 255))
    np.testing.assert_array_equal(nan, [235, 235, 235])
