"""Tests of anaglyph_caustics.targets: mapping a cue onto physical disparity and parallax."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.parameters import DesignParameters, Setup
from anaglyph_caustics.targets import PhysicalTargets, physical_targets

RTOL = 1e-12


def indices(params):
    """n_cyan, n_red straight from the Sellmeier formula (PMMA, Szczurowski)."""

    def n(lam_m):
        l2 = (lam_m * 1e6) ** 2
        b = (0.99654, 0.18964, 0.00411)
        c = (0.00787, 0.02191, 3.85727)
        return math.sqrt(1 + sum(bi * l2 / (l2 - ci) for bi, ci in zip(b, c, strict=True)))

    g = params.glasses
    return n(g.wavelength_cyan), n(g.wavelength_red)


def snell_disparity(alpha, n_c, n_r, z):
    """Eqs. 1-4 by plain Snell's law: exit angle β = asin(n sin α), shift z tan(β - α)."""
    bc = math.asin(n_c * math.sin(alpha))
    br = math.asin(n_r * math.sin(alpha))
    return z * (math.tan(bc - alpha) - math.tan(br - alpha))


def snell_parallax(alpha, n_c, n_r):
    bc = math.asin(n_c * math.sin(alpha))
    br = math.asin(n_r * math.sin(alpha))
    return 0.5 * (math.tan(bc - alpha) + math.tan(br - alpha))


def eq6_dtm(n_c, n_r, z):
    ac = math.asin(1 / n_c)
    return z * (math.tan(math.pi / 2 - ac) - math.tan(math.asin(n_r / n_c) - ac))


RAMP = np.arange(12, dtype=float).reshape(3, 4)
ONES = np.ones((3, 4))


def test_default_range_is_what_40_degrees_reach():
    p = DesignParameters()
    n_c, n_r = indices(p)
    t = physical_targets(ONES, RAMP, p)
    d_max = snell_disparity(math.radians(40), n_c, n_r, 0.2)
    assert t.scale["max_disparity_m"] == pytest.approx(d_max, rel=1e-9)
    assert t.scale["d_tm_m"] == pytest.approx(eq6_dtm(n_c, n_r, 0.2), rel=1e-12)
    # physical-data.md: α = 40° reaches ≈ 0.130 d_tm in PMMA at 486/656 nm
    assert t.scale["max_disparity_fraction_of_dtm"] == pytest.approx(0.130, abs=0.001)
    assert t.scale["max_disparity_source"] == "max_angle"
    assert t.scale["rescaled"] is False
    # largest value = nearest = -D_max (in front), smallest = farthest = +D_max
    assert t.disparity[2, 3] == pytest.approx(-d_max, rel=1e-9)
    assert t.disparity[0, 0] == pytest.approx(d_max, rel=1e-9)
    # linear in between
    f = (11 - RAMP) / 11
    np.testing.assert_allclose(t.disparity, d_max / 0.5 * (f - 0.5), rtol=1e-9)
    np.testing.assert_allclose(t.depth_fraction, f, rtol=RTOL)
    assert isinstance(t, PhysicalTargets) and t.shape == (3, 4)


def test_nearer_is_negative_for_disparity_and_parallax_kinds():
    p = DesignParameters()
    cue = np.array([[1.0, 2.0, 3.0]])
    for kind in ("disparity", "parallax"):
        t = physical_targets(np.ones((1, 3)), cue, p, cue_kind=kind)
        assert t.disparity[0, 2] < 0 < t.disparity[0, 0]
        assert t.parallax[0, 2] < 0 < t.parallax[0, 0]
        assert t.disparity[0, 1] == pytest.approx(0, abs=1e-18)


def test_depth_cue_uses_inverse_depth():
    depth = np.array([[1.0, 2.0, 4.0]])  # 1 m nearest
    t = physical_targets(np.ones((1, 3)), depth, DesignParameters(), cue_kind="depth")
    q = 1 / depth
    f = (q.max() - q) / (q.max() - q.min())  # [0, 2/3, 1]
    np.testing.assert_allclose(t.depth_fraction, f, rtol=RTOL)
    np.testing.assert_allclose(f, [[0, 2 / 3, 1]])
    d = t.scale["max_disparity_m"]
    np.testing.assert_allclose(t.disparity, d * (f - 0.5) / 0.5, rtol=1e-12)
    assert t.scale["input_min"] == 1.0 and t.scale["input_max"] == 4.0


@pytest.mark.parametrize("s", [0.0, 0.2, 0.5, 0.8, 1.0])
def test_screen_depth(s):
    p = DesignParameters(screen_depth=s)
    cue = np.array([[10.0, 7.5, 5.0, 2.5, 0.0]])  # f = 0, 0.25, 0.5, 0.75, 1
    t = physical_targets(np.ones((1, 5)), cue, p)
    d_max = t.scale["max_disparity_m"]
    k = d_max / max(s, 1 - s)
    np.testing.assert_allclose(
        t.disparity[0], k * (np.array([0, 0.25, 0.5, 0.75, 1]) - s), atol=1e-18
    )
    assert np.abs(t.disparity).max() == pytest.approx(d_max, rel=1e-12)
    m_max = t.scale["max_parallax"]
    assert np.abs(t.parallax).max() == pytest.approx(m_max, rel=1e-12)
    if s == 0.0:
        assert t.disparity.min() == 0.0  # the nearest point lies on the screen
    if s == 1.0:
        assert t.disparity.max() == 0.0


def test_constant_cue_lies_on_the_screen():
    t = physical_targets(ONES, np.full((3, 4), 42.0), DesignParameters(screen_depth=0.3))
    assert t.scale["constant_cue"] is True
    np.testing.assert_array_equal(t.disparity, 0.0)
    np.testing.assert_array_equal(t.parallax, 0.0)
    np.testing.assert_array_equal(t.depth_fraction, 0.3)


def test_inactive_pixels_do_not_set_the_range():
    inten = np.array([[1.0, 1.0, 0.0, 0.5]])
    cue = np.array([[0.0, 10.0, 1000.0, 5.0]])
    t = physical_targets(inten, cue, DesignParameters())
    d_max = t.scale["max_disparity_m"]
    np.testing.assert_allclose(t.disparity[0, [0, 1, 3]], [d_max, -d_max, 0.0], atol=1e-18)
    # the dark pixel is clipped to the nearest end, never beyond the range
    assert t.disparity[0, 2] == pytest.approx(-d_max)
    assert t.scale["active_pixels"] == 3
    assert t.scale["input_max"] == 10.0
    np.testing.assert_array_equal(t.active, inten > 0)


def test_explicit_max_disparity_in_metres_and_as_fraction():
    p = DesignParameters(max_disparity=2e-3)
    t = physical_targets(ONES, RAMP, p)
    assert np.abs(t.disparity).max() == pytest.approx(2e-3, rel=1e-12)
    assert t.scale["max_disparity_source"] == "max_disparity"
    n_c, n_r = indices(p)
    dtm = eq6_dtm(n_c, n_r, 0.2)
    t = physical_targets(ONES, RAMP, p.replace(max_disparity=None, max_disparity_fraction=0.05))
    assert np.abs(t.disparity).max() == pytest.approx(0.05 * dtm, rel=1e-9)
    assert t.scale["max_disparity_fraction_of_dtm"] == pytest.approx(0.05, rel=1e-12)


def test_parallax_range_matches_the_angle_of_the_disparity_range():
    p = DesignParameters()
    n_c, n_r = indices(p)
    t = physical_targets(ONES, RAMP, p)
    assert t.scale["max_parallax"] == pytest.approx(
        snell_parallax(math.radians(40), n_c, n_r), rel=1e-9
    )
    # physical-data.md: Δx/z_p = 0.664 at 40°
    assert t.scale["max_parallax"] == pytest.approx(0.664, abs=0.001)
    t = physical_targets(ONES, RAMP, p.replace(max_disparity=2e-3))
    a = t.scale["alpha_at_max_rad"]
    assert a < math.radians(40)
    assert snell_disparity(a, n_c, n_r, 0.2) == pytest.approx(2e-3, rel=1e-9)
    assert t.scale["max_parallax"] == pytest.approx(snell_parallax(a, n_c, n_r), rel=1e-9)
    np.testing.assert_allclose(t.parallax / t.scale["max_parallax"], t.disparity / 2e-3, rtol=1e-9)


def test_unreachable_range_is_an_error_with_the_reachable_values():
    p = DesignParameters(max_disparity=10e-3)  # 10 mm > 5.55 mm at z_h = 0.2 m
    cue = np.zeros((3, 4))
    cue[1, 2] = 5.0  # nearest (-10 mm)
    with pytest.raises(InputError) as e:
        physical_targets(ONES, cue, p)
    msg = str(e.value)
    assert "\n" not in msg
    assert "10.000 mm" in msg and "5.551 mm" in msg and "0.130 d_tm" in msg
    # the 11 far pixels map to +10 mm and the near one to -10 mm: all 12 exceed
    assert "12 pixels exceed it" in msg and "(0, 0)" in msg
    assert "allow rescaling" in msg


def test_rescale_shrinks_to_the_reachable_range():
    p = DesignParameters(max_disparity_fraction=0.3, rescale=True)
    t = physical_targets(ONES, RAMP, p)
    n_c, n_r = indices(p)
    reach = snell_disparity(math.radians(40), n_c, n_r, 0.2)
    assert t.scale["rescaled"] is True
    assert t.scale["max_disparity_m"] == pytest.approx(reach, rel=1e-9)
    assert t.scale["requested_max_disparity_m"] == pytest.approx(
        0.3 * eq6_dtm(n_c, n_r, 0.2), rel=1e-9
    )
    assert np.abs(t.disparity).max() == pytest.approx(reach, rel=1e-9)


def test_reachability_scales_with_max_angle_and_screen_distance():
    p = DesignParameters(max_angle=math.radians(35), setup=Setup(screen_distance=0.5))
    n_c, n_r = indices(p)
    t = physical_targets(ONES, RAMP, p)
    assert t.scale["max_disparity_m"] == pytest.approx(
        snell_disparity(math.radians(35), n_c, n_r, 0.5), rel=1e-9
    )
    with pytest.raises(InputError, match="α ≤ 35.0°"):
        physical_targets(ONES, RAMP, p.replace(max_disparity=0.02))


def test_unreachable_but_constant_cue_is_fine():
    t = physical_targets(ONES, np.ones((3, 4)), DesignParameters(max_disparity=0.05))
    np.testing.assert_array_equal(t.disparity, 0.0)


def test_scale_is_json_ready():
    t = physical_targets(ONES, RAMP, DesignParameters(max_disparity=1e-3))
    back = json.loads(json.dumps(t.to_dict()))
    assert back["shape"] == [3, 4]
    assert back["max_disparity_m"] == 1e-3 and back["cue_kind"] == "disparity"


@pytest.mark.parametrize(
    "inten, cue, kwargs, message",
    [
        (np.ones((3, 4)), np.ones((4, 3)), {}, r"3 × 4 \(H × W\) but the cue is 4 × 3; resize"),
        (
            np.array([[np.nan, 1, np.nan]]),
            np.ones((1, 3)),
            {},
            r"intensity image has 2 NaN and 0 infinite values, the first at \(row 0, col 0\)",
        ),
        (
            np.ones((2, 2)),
            np.array([[1, 2], [np.inf, -np.inf]]),
            {},
            r"cue image has 0 NaN and 2 infinite values, the first at \(row 1, col 0\); "
            "fill invalid",
        ),
        (np.array([[0.5, 1.2]]), np.ones((1, 2)), {}, r"1 values outside \[0, 1\]"),
        (np.array([[-0.1, 0.5]]), np.ones((1, 2)), {}, r"outside \[0, 1\]"),
        (np.zeros((2, 2)), np.ones((2, 2)), {}, "0 everywhere"),
        (np.ones((2, 2)), np.ones((2, 2)), {"cue_kind": "height"}, "cue kind 'height' is unknown"),
        (
            np.ones((1, 3)),
            np.array([[1.0, 0.0, 2.0]]),
            {"cue_kind": "depth"},
            r"1 values ≤ 0 on lit pixels, the first at \(0, 1\)",
        ),
        (np.ones((2, 2, 3)), np.ones((2, 2, 3)), {}, "must be 2-D"),
        (np.ones((0, 2)), np.ones((0, 2)), {}, "no pixels"),
        ([["a", "b"]], np.ones((1, 2)), {}, "not numeric"),
    ],
)
def test_bad_inputs(inten, cue, kwargs, message):
    with pytest.raises(InputError, match=message) as e:
        physical_targets(inten, cue, DesignParameters(), **kwargs)
    assert "\n" not in str(e.value)


def test_params_must_be_design_parameters():
    with pytest.raises(InputError, match="params must be DesignParameters"):
        physical_targets(ONES, RAMP, {"max_angle": 0.5})


def test_depth_zero_on_dark_pixels_is_allowed():
    t = physical_targets(
        np.array([[1.0, 0.0, 1.0]]),
        np.array([[1.0, 0.0, 2.0]]),
        DesignParameters(),
        cue_kind="depth",
    )
    assert np.isfinite(t.disparity).all()
    assert t.disparity[0, 1] == pytest.approx(t.scale["max_disparity_m"])  # farthest end


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.floats(0.0, 1.0),
    st.sampled_from(["disparity", "depth", "parallax"]),
)
def test_mapping_properties(seed, s, kind):
    rng = np.random.default_rng(seed)
    cue = rng.uniform(0.5, 30.0, size=(4, 6))
    inten = rng.uniform(0, 1, size=(4, 6)) * (rng.random((4, 6)) > 0.3)
    if not (inten > 0).any():
        inten[0, 0] = 1.0
    t = physical_targets(inten, cue, DesignParameters(screen_depth=s), cue_kind=kind)
    a = inten > 0
    d_max = t.scale["max_disparity_m"]
    assert np.abs(t.disparity).max() <= d_max * (1 + 1e-12)
    if not t.scale["constant_cue"]:
        assert np.abs(t.disparity[a]).max() == pytest.approx(d_max, rel=1e-12)
    # ordering: nearer (larger disparity / smaller depth) never lies behind a farther pixel
    near_key = -cue[a] if kind == "depth" else cue[a]
    order = np.argsort(near_key, kind="stable")
    assert np.all(np.diff(t.disparity[a][order]) <= 1e-15)
    np.testing.assert_allclose(
        t.parallax * d_max, t.disparity * t.scale["max_parallax"], atol=1e-15
    )
