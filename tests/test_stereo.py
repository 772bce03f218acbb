"""Tests of anaglyph_caustics.stereo: disparity from a stereo pair, on Middlebury's motorcycle."""

from __future__ import annotations

import numpy as np
import pytest
from skimage import data

from anaglyph_caustics import stereo
from anaglyph_caustics.errors import InputError

#: Bounds on the Middlebury 2014 motorcycle (scikit-image's quarter-size pair, 741 × 500),
#: over every pixel with ground truth; the estimate gives bad-2.0 ≈ 0.11, rank ≈ 0.94.
BAD2_BOUND = 0.14
RANK_BOUND = 0.92
#: On the pixels that pass the left-right check alone (≈ 0.055).
BAD2_CONSISTENT_BOUND = 0.08


@pytest.fixture(scope="module")
def motorcycle():
    left, right, truth = data.stereo_motorcycle()
    return left, right, np.asarray(truth, float), stereo.estimate_disparity(left, right)


def test_motorcycle_meets_its_bounds(motorcycle):
    _, _, truth, res = motorcycle
    bad2 = stereo.bad_pixel_rate(res.disparity, truth, 2.0)
    rank = stereo.rank_correlation(res.disparity, truth)
    consistent = np.isfinite(res.raw_disparity)
    bad2_c = stereo.bad_pixel_rate(res.raw_disparity, truth, 2.0, mask=consistent)
    print(f"motorcycle: bad-2.0 {bad2:.4f}, Spearman {rank:.4f}, bad-2.0 of consistent pixels "
          f"{bad2_c:.4f} ({100 * consistent.mean():.1f} % consistent)")
    assert bad2 < BAD2_BOUND
    assert rank > RANK_BOUND
    assert bad2_c < BAD2_CONSISTENT_BOUND
    # the filling improves on leaving the rejected pixels out (counted as bad)
    assert bad2 < stereo.bad_pixel_rate(res.raw_disparity, truth, 2.0)


def test_motorcycle_outputs(motorcycle):
    left, _, truth, res = motorcycle
    assert res.left.shape == res.disparity.shape == res.confidence.shape == truth.shape
    assert np.isfinite(res.disparity).all()
    assert 0.0 <= res.confidence.min() and res.confidence.max() <= 1.0
    assert (res.confidence[~np.isfinite(res.raw_disparity)] == 0).all()
    lo, hi = res.info["search_range_px"]
    known = truth[np.isfinite(truth)]
    assert lo <= known.min() and known.max() <= hi  # the range found covers the truth
    assert abs(res.info["vertical_offset_px"]) < 0.5
    np.testing.assert_allclose(res.left.max(), left.max() / 255.0, atol=0.02)


def test_crop_drops_the_columns_the_right_view_misses(motorcycle):
    left, right, _, full = motorcycle
    res = stereo.estimate_disparity(left, right, stereo.StereoParameters(crop=True))
    crop = res.info["cropped_columns"]
    assert 40 <= crop <= full.info["search_range_px"][1]
    assert res.left.shape == (full.left.shape[0], full.left.shape[1] - crop)
    np.testing.assert_array_equal(res.left, full.left[:, crop:])


def test_guided_filter_closed_forms():
    rng = np.random.default_rng(1)
    g = rng.random((30, 40))
    # a constant is kept; the guide filtered by itself with eps → 0 is the guide (a = 1, b = 0)
    np.testing.assert_allclose(stereo.guided_filter(g, np.full_like(g, 3.0), 2, 1e-3), 3.0,
                               atol=1e-12)
    np.testing.assert_allclose(stereo.guided_filter(g, g, 2, 1e-12), g, atol=1e-6)
    # an affine function of the guide is reproduced exactly as eps → 0
    np.testing.assert_allclose(stereo.guided_filter(g, 2 * g + 1, 3, 1e-12), 2 * g + 1, atol=1e-5)


def test_error_measures_by_hand():
    truth = np.array([[1.0, 2.0, np.inf], [4.0, 5.0, 6.0]])
    est = np.array([[1.5, 5.0, 0.0], [4.0, np.nan, 9.0]])
    # finite truth: 5 pixels; off by > 2: (0,1) 3, (1,1) NaN, (1,2) 3
    assert stereo.bad_pixel_rate(est, truth, 2.0) == pytest.approx(3 / 5)
    assert stereo.rank_correlation(np.arange(6.0).reshape(2, 3) ** 3,
                                   np.arange(6.0).reshape(2, 3)) == pytest.approx(1.0)


# --------------------------------------------------------------------------- bad pairs


def _textured(shape=(120, 160), seed=0):
    rng = np.random.default_rng(seed)
    from scipy.ndimage import gaussian_filter

    return np.clip(gaussian_filter(rng.random(shape), 1.0) * 2 - 0.5, 0, 1)


def test_different_sizes():
    with pytest.raises(InputError, match="same size"):
        stereo.estimate_disparity(np.zeros((40, 50)), np.zeros((40, 60)))


def test_too_little_texture():
    flat = np.full((100, 120), 0.5)
    with pytest.raises(InputError, match="too little texture"):
        stereo.estimate_disparity(flat, flat)


def test_no_overlap():
    with pytest.raises(InputError, match="no overlap|overlap"):
        stereo.estimate_disparity(_textured(seed=1), _textured(seed=2))


def test_vertical_misalignment_and_rectify(motorcycle):
    left, right, truth, _ = motorcycle
    shifted = np.roll(right, 6, axis=0)
    with pytest.raises(InputError, match="vertically misaligned by -6"):
        stereo.estimate_disparity(left, shifted)
    res = stereo.estimate_disparity(left, shifted, stereo.StereoParameters(rectify=True))
    assert res.info["rectified"]
    assert abs(res.info["vertical_offset_px"]) < 1.5
    # the rectified views match again (their pixels are no longer the truth's pixels)
    assert res.info["consistent_fraction"] > 0.5


def test_swapped_views(motorcycle):
    left, right, _, _ = motorcycle
    with pytest.raises(InputError, match="swapped"):
        stereo.estimate_disparity(right, left)


def test_bad_parameters():
    with pytest.raises(InputError, match="odd"):
        stereo.StereoParameters(block_size=4)
    with pytest.raises(InputError, match="both"):
        stereo.StereoParameters(min_disparity=0)


def test_random_dot_pair_with_a_known_step():
    """A textured plane at 6 px with a square at 14 px in front: both levels recovered."""
    base = _textured((140, 200), seed=5)
    truth = np.full(base.shape, 6.0)
    truth[40:100, 70:130] = 14.0
    # the right view: every left pixel x appears at x - d (nearer pixels overwrite farther)
    right = np.zeros_like(base)
    cols = np.arange(base.shape[1])
    for level in (6.0, 14.0):
        for r in range(base.shape[0]):
            m = truth[r] == level
            xr = cols[m] - int(level)
            ok = xr >= 0
            right[r, xr[ok]] = base[r, cols[m][ok]]
    res = stereo.estimate_disparity(base, right)
    inner_far = res.disparity[10:30, 40:180]
    inner_near = res.disparity[50:90, 80:120]
    np.testing.assert_allclose(np.median(inner_far), 6.0, atol=0.25)
    np.testing.assert_allclose(np.median(inner_near), 14.0, atol=0.25)
    assert stereo.bad_pixel_rate(res.disparity[:, 30:], truth[:, 30:], 1.0) < 0.05
