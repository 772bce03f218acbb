"""The design pipeline: initial prisms (Eqs. 4, 5, 7), relaxation, designed image, errors.

The rays are traced here by plain vector Snell's law, independently of the optics module.
"""

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from anaglyph_caustics import design as dz
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.parameters import DesignParameters, Setup

Z_H = 0.2
P_S = 1e-3


@dataclass(frozen=True)
class FakeTargets:
    """Stand-in for targets.PhysicalTargets."""

    intensity: np.ndarray
    disparity: np.ndarray
    parallax: np.ndarray
    scale: dict = field(default_factory=dict)


def refract(d, normal, n1, n2):
    """Vector Snell's law: direction d (unit) through a surface with unit normal facing d."""
    eta = n1 / n2
    cos_i = np.dot(d, normal)
    k = 1.0 - eta**2 * (1.0 - cos_i**2)
    assert k >= 0, "total internal reflection"
    return eta * d + (math.sqrt(k) - eta * cos_i) * normal


def landing_x(x_facet, width, alpha, n, screen=0.0):
    """Where the ray through the facet centre lands on the plane z = screen (m).

    The facet's lowest point is at z = Z_H, its centre at Z_H + (w/2) tan|α|. The facet's
    outward (downward) unit normal is (-sin α, 0, -cos α): for α > 0 the facet is high on
    the left, and leaving the denser glass the ray bends away from the normal, towards +x.
    """
    z_c = Z_H + 0.5 * width * math.tan(abs(alpha))
    d = np.array([0.0, 0.0, -1.0])
    normal = np.array([-math.sin(alpha), 0.0, -math.cos(alpha)])
    t = refract(d, normal, n, 1.0)
    assert t[2] < 0
    return x_facet + (z_c - screen) * t[0] / -t[2]


def fresnel_ct(alpha, n):
    """Unpolarised Fresnel power transmission glass → air from the amplitude coefficients."""
    a = abs(alpha)
    b = math.asin(n * math.sin(a))
    ts = 2 * n * math.cos(a) / (n * math.cos(a) + math.cos(b))
    tp = 2 * n * math.cos(a) / (math.cos(a) + n * math.cos(b))
    factor = math.cos(b) / (n * math.cos(a))
    return 0.5 * factor * (ts**2 + tp**2)


def _params(**kw):
    kw.setdefault("setup", Setup(screen_distance=Z_H, pixel_size=P_S))
    return DesignParameters(**kw)


def _targets(H=12, W=40, seed=0, spread=0.8, dark=0.1, params=None):
    params = params or _params()
    rng = np.random.default_rng(seed)
    inten = rng.uniform(0.2, 1.0, (H, W))
    inten[rng.uniform(size=(H, W)) < dark] = 0.0
    from anaglyph_caustics import optics

    n_c, n_r, _ = params.indices
    d_max = optics.disparity(params.max_angle, n_c, n_r, Z_H)
    m_max = optics.parallax_motion(params.max_angle, n_c, n_r)
    f = np.cumsum(rng.normal(0, 0.25, (H, W)), axis=1)
    f = (f - f.min()) / max(np.ptp(f), 1e-12) * 2 - 1
    return FakeTargets(inten, spread * d_max * f, spread * m_max * f, {"note": "fake"})


def _trace_all(des):
    n_c, n_r = des.n_cyan, des.n_red
    H, W = des.shape
    out = []
    for r in range(H):
        for c in range(W):
            if not des.active[r, c] or des.prism_width[r, c] == 0:
                continue
            x, w, a = des.prism_x[r, c], des.prism_width[r, c], des.alpha[r, c]
            xr = landing_x(x, w, a, n_r)
            xc = landing_x(x, w, a, n_c)
            out.append((r, c, xr, xc))
    return out


@pytest.mark.parametrize("mode", ["anaglyph", "parallax", "blend"])
def test_each_prism_sends_its_light_to_its_own_pixel_with_its_disparity(mode):
    params = _params(mode=mode, overall_intensity=2.0)
    des = dz.design_from_targets(_targets(params=params), params)
    assert des.history.overlaps[0] > 0  # the relaxation did work
    traced = _trace_all(des)
    assert len(traced) == des.active.sum()
    for r, c, xr, xc in traced:
        assert abs(0.5 * (xr + xc) - des.pixel_x[c]) < 1e-9
        assert abs((xc - xr) - des.designed_disparity[r, c]) < 1e-9
    assert np.all(np.abs(des.alpha[des.active]) <= params.max_angle * (1 + 1e-12))


def test_initial_prisms_meet_the_targets_exactly():
    params = _params(overall_intensity=1.3)
    t = _targets(params=params)
    des = dz.design_from_targets(t, params)
    a = des.initial_alpha
    w = des.initial_prism_width
    x = des.initial_prism_x
    act = des.active
    n_c, n_r, n_m = des.n_cyan, des.n_red, des.n_mean
    for r, c in zip(*np.nonzero(act), strict=True):
        xr = landing_x(x[r, c], w[r, c], a[r, c], n_r)
        xc = landing_x(x[r, c], w[r, c], a[r, c], n_c)
        assert abs(0.5 * (xr + xc) - des.pixel_x[c]) < 1e-9  # Eq. 5
        assert abs((xc - xr) - t.disparity[r, c]) < 1e-9  # Eqs. 1-4
        # Eq. 7 with Eq. 8: w = I S p_s / c_t
        ct = fresnel_ct(a[r, c], n_m)
        assert w[r, c] == pytest.approx(t.intensity[r, c] * 1.3 * P_S / ct, rel=1e-12)
    assert np.all(np.isnan(a[~act])) and np.all(w[~act] == 0) and np.all(np.isnan(x[~act]))
    assert np.all(np.isnan(des.alpha[~act])) and np.all(des.prism_width[~act] == 0)


def test_designed_image_and_errors_are_consistent():
    params = _params(overall_intensity=2.0)
    t = _targets(params=params, seed=3)
    des = dz.design_from_targets(t, params)
    act = des.active
    n_m = des.n_mean
    for r, c in zip(*np.nonzero(act), strict=True):
        ct = fresnel_ct(des.alpha[r, c], n_m)
        i_o = des.prism_width[r, c] * ct / (2.0 * P_S)
        assert des.designed_intensity[r, c] == pytest.approx(i_o, rel=1e-12, abs=1e-15)
    e_i = 1 - des.designed_intensity[act] / t.intensity[act]
    np.testing.assert_allclose(des.intensity_error[act], e_i, atol=1e-12)
    d_scale = np.abs(t.disparity[act]).max()
    e_d = (des.designed_disparity[act] - t.disparity[act]) / d_scale
    np.testing.assert_allclose(des.disparity_error[act], e_d, atol=1e-12)
    assert np.all(des.intensity_error[~act] == 0) and np.all(des.disparity_error[~act] == 0)
    # prisms are only ever shrunk: designed intensity never above the target
    assert des.intensity_error[act].min() > -1e-12
    # the history ends with the final design's mean errors
    h = des.history
    assert h.intensity_error_mean[-1] == pytest.approx(np.abs(e_i).mean(), rel=1e-9)
    assert h.disparity_error_mean[-1] == pytest.approx(np.abs(e_d).mean(), rel=1e-9)
    assert h.overlaps[-1] == 0
    np.testing.assert_array_equal(des.target_intensity, t.intensity)
    assert des.disparity_scale["note"] == "fake"


def test_parallax_mode_moves_the_light_by_the_target_parallax():
    params = _params(mode="parallax", overall_intensity=0.5)
    t = _targets(params=params, seed=5, spread=0.5)
    des = dz.design_from_targets(t, params)
    act = des.active
    n_c, n_r = des.n_cyan, des.n_red
    dz_screen = 0.01
    for r, c in zip(*np.nonzero(act), strict=True):
        if des.intensity_error[r, c] != 0 or des.disparity_error[r, c] != 0:
            continue  # a relaxed prism
        x, w, a = des.prism_x[r, c], des.prism_width[r, c], des.alpha[r, c]
        # moving the screen away by Δz moves the pixel's centre by Δz · parallax (§3.1)
        m0 = 0.5 * (landing_x(x, w, a, n_c) + landing_x(x, w, a, n_r))
        m1 = 0.5 * (landing_x(x, w, a, n_c, -dz_screen) + landing_x(x, w, a, n_r, -dz_screen))
        assert (m1 - m0) / dz_screen == pytest.approx(t.parallax[r, c], rel=1e-9, abs=1e-12)
    np.testing.assert_array_equal(des.target_parallax[act], t.parallax[act])
    assert des.disparity_scale["disparity_error_quantity"] == "parallax"
    # unrelaxed prisms have no parallax error
    unrelaxed = act & (des.prism_width == des.initial_prism_width)
    assert unrelaxed.sum() > act.sum() // 2
    assert np.abs(des.disparity_error[unrelaxed]).max() < 1e-12


def test_blend_mode_averages_the_two_angles():
    from anaglyph_caustics import optics

    params = _params(mode="blend", blend_weight=0.3, overall_intensity=0.8)
    t = _targets(params=params, seed=9, spread=0.6)
    des = dz.design_from_targets(t, params)
    act = des.active
    n_c, n_r, _ = params.indices
    a_an = optics.alpha_for_disparity(
        t.disparity, n_c, n_r, Z_H, des.initial_prism_width, params.max_angle
    )
    a_pa = optics.alpha_for_parallax(t.parallax, n_c, n_r, params.max_angle)
    expect = optics.blend_alpha(a_an, a_pa, 0.3)
    np.testing.assert_allclose(des.initial_alpha[act], expect[act], rtol=0, atol=1e-10)
    # neither pure target is met, both are approached
    assert np.abs(des.designed_disparity[act] - t.disparity[act]).max() > 0


def test_a_conflict_free_design_has_no_error():
    params = _params(overall_intensity=0.5)
    H, W = 6, 30
    inten = np.full((H, W), 0.8)
    D = np.full((H, W), 1e-3)
    des = dz.design_from_targets(FakeTargets(inten, D, np.zeros_like(D)), params)
    assert des.history.overlaps[0] == 0
    assert np.abs(des.intensity_error).max() < 1e-12
    assert np.abs(des.disparity_error).max() < 1e-12
    np.testing.assert_array_equal(des.prism_x, des.initial_prism_x)


def test_unreachable_targets_are_refused_with_pixels_and_range():
    params = _params()
    t = _targets(params=params)
    D = t.disparity.copy()
    D[2, 5] = 0.02
    D[3, 7] = -0.03
    inten = t.intensity.copy()
    inten[2, 5] = inten[3, 7] = 0.5
    with pytest.raises(
        InputError, match=r"2 pixels .*\(2, 5\), \(3, 7\).*reachable range is \|disparity\| <= "
    ):
        dz.design_from_targets(FakeTargets(inten, D, t.parallax), params)
    pp = _params(mode="parallax")
    P = t.parallax.copy()
    P[0, 0] = 5.0
    inten[0, 0] = 1.0
    with pytest.raises(InputError, match=r"1 pixels .*\(0, 0\).*\|parallax\| <="):
        dz.design_from_targets(FakeTargets(inten, t.disparity, P), pp)


def test_bad_targets_are_refused():
    params = _params()
    t = _targets(params=params, H=3, W=4)
    with pytest.raises(InputError, match="shape"):
        dz.design_from_targets(FakeTargets(t.intensity, t.disparity[:2], t.parallax), params)
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        dz.design_from_targets(FakeTargets(t.intensity * 2, t.disparity, t.parallax), params)
    D = t.disparity.copy()
    D[t.intensity > 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        dz.design_from_targets(FakeTargets(t.intensity, D, t.parallax), params)
    with pytest.raises(InputError, match="DesignParameters"):
        dz.design_from_targets(t, {"mode": "anaglyph"})


def test_relax_again_equals_a_fresh_design_with_the_new_parameters():
    params = _params(overall_intensity=1.0)
    t = _targets(params=params, seed=4)
    des = dz.design_from_targets(t, params)
    again = dz.relax_again(des, overall_intensity=1.8, error_balance=0.6)
    fresh = dz.design_from_targets(t, params.replace(overall_intensity=1.8, error_balance=0.6))
    assert again.params == fresh.params
    for name in ("alpha", "prism_x", "prism_width", "designed_intensity", "disparity_error"):
        np.testing.assert_array_equal(getattr(again, name), getattr(fresh, name))
    assert again.history.overlaps[0] > des.history.overlaps[0]
    same = dz.relax_again(des)
    np.testing.assert_array_equal(same.prism_x, des.prism_x)


def test_design_from_images_through_physical_targets():
    from anaglyph_caustics import examples

    intensity, cue, info = examples.load_example("circle", width=24)
    params = _params()
    des = dz.design(intensity, cue, params, cue_kind=info["cue_kind"])
    assert des.shape == intensity.shape
    assert des.history.overlaps[-1] == 0
    assert "max_disparity_m" in des.disparity_scale


def test_disparity_error_normaliser_is_max_target_or_the_reach_at_max_angle():
    from anaglyph_caustics import optics

    t = np.array([[0.002, -0.004, 0.009]])
    kw = dict(max_angle=0.6, screen_distance=Z_H, n_cyan=1.49, n_red=1.48)
    # max|target| over the active pixels only (the 9 mm pixel is inactive)
    assert dz.disparity_error_normaliser(t, t < 0.005, "disparity", **kw) == 0.004
    # a target zero everywhere: the disparity at α_max by Snell's law, sin β = n sin α,
    # |d| = z_h (tan(β_c - α) - tan(β_r - α)) for a facet of no width
    a = 0.6
    reach = Z_H * (math.tan(math.asin(1.49 * math.sin(a)) - a)
                   - math.tan(math.asin(1.48 * math.sin(a)) - a))
    zero = np.zeros((1, 3))
    got = dz.disparity_error_normaliser(zero, zero == 0, "disparity", **kw)
    assert got == pytest.approx(reach, rel=1e-12)
    got_p = dz.disparity_error_normaliser(zero, zero == 0, "parallax", **kw)
    assert got_p == pytest.approx(abs(optics.parallax_motion(a, 1.49, 1.48)), rel=1e-12)
