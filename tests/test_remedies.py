"""Tests of anaglyph_caustics.remedies (§6.3) and their use in physical_targets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from anaglyph_caustics import remedies
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.parameters import DesignParameters, Setup
from anaglyph_caustics.targets import physical_targets


@given(st.sampled_from(remedies.DEPTH_MAPPINGS), st.floats(0.05, 10.0))
def test_depth_curves_are_odd_monotonic_and_keep_the_ends(method, k):
    t = np.linspace(-1, 1, 2001)
    y = remedies.depth_curve(t, method, k)
    np.testing.assert_allclose(y[[0, -1]], [-1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(y, -y[::-1], atol=1e-12)
    assert (np.diff(y) > 0).all()


@pytest.mark.parametrize("k", [0.5, 2.0, 4.0])
def test_compress_slopes_closed_form(k):
    h = 1e-6
    slope0 = (remedies.depth_curve(h, "compress", k)
              - remedies.depth_curve(-h, "compress", k)) / (2 * h)
    slope1 = (remedies.depth_curve(1.0, "compress", k)
              - remedies.depth_curve(1.0 - h, "compress", k)) / h
    assert slope0 == pytest.approx(k / math.tanh(k), rel=1e-6)
    assert slope1 == pytest.approx(k * (1 - math.tanh(k) ** 2) / math.tanh(k), rel=1e-4)
    assert slope0 > 1 > slope1
    lg0 = (remedies.depth_curve(h, "log", k) - remedies.depth_curve(-h, "log", k)) / (2 * h)
    assert lg0 == pytest.approx(k / math.log1p(k), rel=1e-5)  # one-sided error k h / 2


def test_map_depth_keeps_the_screen_and_range():
    f = np.linspace(0, 1, 11)
    for s in (0.3, 0.5, 0.8):
        g = remedies.map_depth(f, method="compress", strength=3.0, screen_depth=s)
        fixed = remedies.map_depth(np.array([s]), method="compress", screen_depth=s)[0]
        assert fixed == pytest.approx(s)
        assert g.min() >= 0 and g.max() <= 1 and (np.diff(g) > 0).all()


def _planes_targets(**kw):
    from anaglyph_caustics.examples import load_example

    inten, cue, info = load_example("planes", width=60)
    params = DesignParameters(setup=Setup(0.2, 0.2 / 60), **kw)
    return physical_targets(inten, cue, params, cue_kind=info["cue_kind"])


def test_compression_spends_less_disparity_on_the_extremes():
    lin = _planes_targets()
    com = _planes_targets(depth_mapping="compress", depth_strength=3.0)
    act = lin.active
    d0, d1 = lin.disparity[act], com.disparity[act]
    assert np.abs(d1).max() == pytest.approx(np.abs(d0).max(), rel=1e-12)  # D_max kept
    # the order of depths is kept
    o = np.argsort(d0, kind="stable")
    assert (np.diff(d1[o]) >= -1e-15).all()
    # the 10 % of pixels nearest the ends are squeezed together, the middle spread out
    t0 = d0 / np.abs(d0).max()
    t1 = d1 / np.abs(d1).max()
    far = np.abs(t0) > 0.8
    assert (1 - np.abs(t1[far])).mean() < (1 - np.abs(t0[far])).mean()
    mid = np.abs(t0) < 0.3
    assert np.abs(t1[mid]).mean() > np.abs(t0[mid]).mean()
    assert com.scale["depth_mapping"] == "compress"


def test_offset_warp_toy_row():
    # background (nearness 0) with values 1..10, a near block (nearness 1) at columns 4-6
    near = np.zeros((1, 10))
    near[0, 4:7] = 1
    val = np.arange(1.0, 11.0)[None, :]
    shift = np.where(near > 0, -2.0, 0.0)
    (n2, v2), holes = remedies.offset_occlusions(shift, near, val)
    # the block lands on columns 2-4, over the background there (nearer wins)
    np.testing.assert_array_equal(n2[0], [0, 0, 1, 1, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(v2[0, 2:5], [5, 6, 7])
    # columns 5 and 6 are holes, filled from the farther neighbour (background at 8)
    np.testing.assert_array_equal(holes[0], [0, 0, 0, 0, 0, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(v2[0, 5:7], [8, 8])
    np.testing.assert_array_equal(v2[0, [0, 1, 7, 8, 9]], [1, 2, 8, 9, 10])


def test_offset_zero_shift_is_identity():
    rng = np.random.default_rng(2)
    a, n = rng.random((5, 7)), rng.random((5, 7))
    (n2, a2), holes = remedies.offset_occlusions(np.zeros((5, 7)), n, a)
    assert not holes.any()
    np.testing.assert_array_equal(a2, a)


def test_occlusion_offset_in_targets():
    none = _planes_targets()
    zero = _planes_targets(occlusion="offset", occlusion_amount=0.0)
    np.testing.assert_array_equal(zero.disparity, none.disparity)
    off = _planes_targets(occlusion="offset")
    assert not np.array_equal(off.disparity, none.disparity)
    # every value is moved, none invented: the set of disparities is a subset
    assert np.isin(off.disparity, none.disparity).all()
    assert off.scale["occlusion_filled_pixels"] > 0
    # near pixels move left: the mean column of the nearest disparity level decreases
    dmin = none.disparity.min()
    c0 = np.nonzero(np.isclose(none.disparity, dmin))[1].mean()
    c1 = np.nonzero(np.isclose(off.disparity, dmin))[1].mean()
    assert c1 < c0


def test_texture_only_on_flat_areas():
    flat = np.full((20, 20), 0.5)
    checker = np.where((np.indices((20, 20)).sum(0) % 2) == 0, 0.2, 0.8)
    t = remedies.add_texture(flat, 0.2, seed=3)
    np.testing.assert_allclose(np.abs(t - 0.5), 0.5 * 0.2, rtol=1e-12)  # I (1 ± A) when flat
    np.testing.assert_allclose(remedies.add_texture(checker, 0.2), checker, atol=1e-12)
    np.testing.assert_array_equal(remedies.add_texture(np.zeros((5, 5)), 0.5), 0.0)
    np.testing.assert_array_equal(remedies.add_texture(flat, 0.2, seed=3), t)
    assert not np.array_equal(remedies.add_texture(flat, 0.2, seed=4), t)


def test_bad_remedy_parameters():
    with pytest.raises(InputError, match="depth mapping"):
        DesignParameters(depth_mapping="cubic")
    with pytest.raises(InputError, match="strength"):
        DesignParameters(depth_strength=0.0)
    with pytest.raises(InputError, match="occlusion"):
        DesignParameters(occlusion="magic")
    with pytest.raises(InputError, match="texture"):
        DesignParameters(texture=1.5)
    with pytest.raises(InputError, match="occlusion amount"):
        DesignParameters(occlusion_amount=-0.1)


def test_parameters_round_trip():
    p = DesignParameters(depth_mapping="log", depth_strength=3.0, occlusion="offset",
                         occlusion_amount=0.5, texture=0.1, texture_seed=7)
    q = DesignParameters.from_dict(p.to_dict())
    assert q.to_dict() == p.to_dict()
    assert (q.depth_mapping, q.occlusion, q.texture_seed) == ("log", "offset", 7)


@given(st.integers(0, 2**32 - 1))
def test_offset_warp_nearest_source_wins(seed):
    rng = np.random.default_rng(seed)
    h, w = 3, 12
    near = rng.integers(0, 4, (h, w)).astype(float)
    shift = rng.integers(-3, 4, (h, w)).astype(float)
    ident = np.arange(h * w, dtype=float).reshape(h, w)
    (n2, src), holes = remedies.offset_occlusions(shift, near, ident)
    tgt = np.clip(np.arange(w)[None, :] + shift.astype(int), 0, w - 1)
    for r in range(h):
        for c in range(w):
            landed = [near[r, k] for k in range(w) if tgt[r, k] == c]
            assert holes[r, c] == (not landed)
            if landed:
                assert n2[r, c] == max(landed)  # the nearer pixel wins
    # every value comes from a pixel of the same row
    assert ((src // w) == np.arange(h)[:, None]).all()


# --------------------------------------------------------------------------- background layer


def _bar(d_far=4.0, d_near=-6.0, w=40, lo=14, hi=24):
    """One row: a near bar (columns lo..hi-1) in front of a background, disparity in px."""
    d = np.full((1, w), d_far)
    d[0, lo:hi] = d_near
    inten = np.full((1, w), 0.5)
    inten[0, lo:hi] = 0.9
    return inten, d


def test_background_layer_places_the_hidden_background_beside_each_edge():
    inten, d = _bar()
    src, placed = remedies.background_layer(d)
    n = round((4.0 - -6.0) / 2)  # the gap Δ/2 = 5 px of each edge
    cols = np.nonzero(placed[0])[0]
    # left edge (background left): the n columns right of it copy column 13; right edge
    # (background right): the n columns left of it copy column 24
    np.testing.assert_array_equal(cols, np.r_[14:14 + n, 24 - n:24])
    np.testing.assert_array_equal(src[0, 14:14 + n], 13)
    np.testing.assert_array_equal(src[0, 24 - n:24], 24)
    half, _ = remedies.background_layer(d, amount=0.4)
    assert (half >= 0).sum() == 2 * round(0.4 * 10 / 2)
    none, placed0 = remedies.background_layer(d, amount=0.0)
    assert not placed0.any() and (none == -1).all()


def test_background_layer_fills_the_gaps_of_both_eyes():
    """The paper's gap (§6.3) in the eye views, closed form: Δ/2 px, filled by the layer."""
    inten, d = _bar()
    red, cyan = remedies.eye_views(inten, d)
    # without the layer: the red view has a gap of Δ/2 = 5 px right of the left background
    # (x - d/2: background ends at 13 - 2 = 11, the bar starts at 14 + 3 = 17) and the cyan
    # view one left of the right background (bar ends at 23 - 3 = 20, background starts at
    # 24 + 2 = 26)
    np.testing.assert_array_equal(np.nonzero(red[0, 5:35] == 0)[0] + 5, np.arange(12, 17))
    np.testing.assert_array_equal(np.nonzero(cyan[0, 5:35] == 0)[0] + 5, np.arange(21, 26))
    src, placed = remedies.background_layer(d)
    layer = np.where(placed, inten.ravel()[np.maximum(src, 0)], 0.0)
    layer_d = np.where(placed, d.ravel()[np.maximum(src, 0)], d)
    lr, lc = remedies.eye_views(layer, layer_d)
    # the layer's light lands exactly in the gaps, with the background's intensity
    np.testing.assert_allclose(lr[0, 12:17], 0.5)
    np.testing.assert_allclose(lc[0, 21:26], 0.5)
    assert ((red + lr)[0, 5:35] > 0).all() and ((cyan + lc)[0, 5:35] > 0).all()
    # its other view lands on the bar's edge (the price of one intensity for both eyes)
    assert lr[0, 17:35].sum() == pytest.approx(0.5 * 5) and lr[0, 17:22].min() > 0


@given(st.integers(0, 2**32 - 1))
def test_background_layer_copies_only_farther_pixels(seed):
    rng = np.random.default_rng(seed)
    d = rng.choice(np.array([-6.0, -1.0, 3.0, 8.0]), size=(3, 16))
    src, placed = remedies.background_layer(d)
    s = src[placed]
    assert (d.ravel()[s] > d[placed]).all()  # the background it shows is farther
    # and at most round(Δ/2) columns from the edge pixel it copies
    rows, cols = np.nonzero(placed)
    assert (np.abs(s % 16 - cols) <= np.ceil((d.max() - d.min()) / 2)).all()
    assert (s // 16 == rows).all()


def test_background_layer_targets_and_design():
    from anaglyph_caustics import design as design_mod
    from anaglyph_caustics.targets import with_background_layer

    inten = np.tile(_bar()[0], (4, 1))
    cue = np.zeros((4, 40))
    cue[:, 14:24] = 1.0  # the bar nearer
    p = DesignParameters(occlusion="background")
    t = physical_targets(inten, cue, p)
    lt, p2 = with_background_layer(t, p)
    assert lt.intensity.shape == (8, 40)
    assert p2.setup.pixel_height == pytest.approx(p.setup.pixel_height / 2)
    np.testing.assert_array_equal(lt.intensity[0::2], t.intensity)
    np.testing.assert_array_equal(lt.disparity[0::2], t.disparity)
    lit = lt.intensity[1::2] > 0
    assert lt.scale["occlusion_layer_pixels"] == lit.sum() > 0
    # the layer's pixels carry the background's intensity and disparity
    np.testing.assert_allclose(lt.intensity[1::2][lit], 0.5)
    np.testing.assert_allclose(lt.disparity[1::2][lit], t.disparity.max())
    des = design_mod.design(inten, cue, p)
    assert des.target_intensity.shape == (8, 40) and des.params.setup.pixel_height == \
        p2.setup.pixel_height
    # the design reaches the layer's disparities as it does the image's
    act = des.active
    np.testing.assert_allclose(des.designed_disparity[act], des.target_disparity[act],
                               atol=0.02 * np.abs(t.disparity).max())
    # the layer keeps the caustic's size: the lens is as tall as without it
    plain = design_mod.design(inten, cue, DesignParameters())
    assert np.ptp(des.pixel_y) + p2.setup.pixel_height == pytest.approx(
        np.ptp(plain.pixel_y) + p.setup.pixel_height)


def test_bad_background_layer_input():
    with pytest.raises(InputError, match="occlusion amount must lie in"):
        remedies.background_layer(np.zeros((2, 5)), amount=1.5)
    with pytest.raises(InputError, match="2-D"):
        remedies.background_layer(np.zeros(5))
    with pytest.raises(InputError, match="occlusion-amount"):
        DesignParameters(occlusion="background", occlusion_amount=2.0)
    from anaglyph_caustics import design as design_mod

    # a half row below the smallest pixel: the layer's rows would diffract
    p = DesignParameters(occlusion="background", setup=Setup(0.2, 1e-3, 15e-6))
    with pytest.raises(InputError, match="background layer halves the row height"):
        design_mod.design(*_bar(), p)
