"""Prism optics (Eqs. 1-9) against independent computations and the reference data."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anaglyph_caustics import optics
from anaglyph_caustics.materials import MATERIALS, Glasses

A_MAX = math.radians(40.0)


def indices(name, cyan=486.1e-9, red=656.3e-9):
    return Glasses(cyan, red).indices(MATERIALS[name])


N_C, N_R, N_M = indices("pmma")


def dtm_by_hand(n_c, n_r):
    """Eq. 6 written out (n_air = 1), per unit z_p."""
    ac = math.asin(1 / n_c)
    return math.tan(math.pi / 2 - ac) - math.tan(math.asin(n_r / n_c) - ac)


# ----------------------------------------------------------------- independent Snell tracer


def refract(d, normal, n1, n2):
    """Vector Snell's law; ``normal`` is the unit normal on the side the ray leaves to."""
    eta = n1 / n2
    cos_i = float(np.dot(d, normal))
    k = 1 - eta**2 * (1 - cos_i**2)
    if k < 0:
        return None
    return eta * d + (math.sqrt(k) - eta * cos_i) * normal


def landing(alpha, n, z_h, width, screen=0.0):
    """x on the plane z = screen of the vertical ray through the facet centre (prism at x = 0).

    The facet's lowest point is at z_h, its centre at z_h + (w/2) tan|α|; outward normal
    (-sin α, 0, -cos α), i.e. for α > 0 the facet is high on the left.
    """
    z_c = z_h + 0.5 * width * math.tan(abs(alpha))
    t = refract(
        np.array([0.0, 0.0, -1.0]), np.array([-math.sin(alpha), 0.0, -math.cos(alpha)]), n, 1.0
    )
    return (z_c - screen) * t[0] / -t[2]


# ----------------------------------------------------------------- reference values


@pytest.mark.parametrize(
    "name, expected",
    [("pmma", 0.214), ("pmma-sultanova", 0.222), ("polycarbonate", 0.348), ("n-bk7", 0.214)],
)
def test_max_theoretical_disparity_at_fraunhofer_lines(name, expected):
    n_c, n_r, _ = indices(name, 486.13e-9, 656.27e-9)
    d = optics.max_theoretical_disparity(n_c, n_r, 1.0)
    assert d == pytest.approx(dtm_by_hand(n_c, n_r), rel=1e-14)
    assert round(d, 3) == expected
    # at the rounded wavelengths of the task (486.1 / 656.3 nm) the same to 3 decimals
    n_c, n_r, _ = indices(name)
    assert round(optics.max_theoretical_disparity(n_c, n_r, 0.2) / 0.2, 3) == expected


@pytest.mark.parametrize(
    "cyan, red, expected",
    [
        (
            490e-9,
            620e-9,
            {"pmma": 0.195, "pmma-sultanova": 0.203, "polycarbonate": 0.320, "n-bk7": 0.195},
        ),
        (
            470e-9,
            630e-9,
            {"pmma": 0.219, "pmma-sultanova": 0.228, "polycarbonate": 0.358, "n-bk7": 0.219},
        ),
    ],
)
def test_max_theoretical_disparity_other_glasses(cyan, red, expected):
    for name, v in expected.items():
        n_c, n_r, _ = indices(name, cyan, red)
        # the reference rounds to 3 decimals; polycarbonate at 470/630 nm is 0.35748,
        # printed there as 0.358, so allow a little more than half a unit
        assert abs(optics.max_theoretical_disparity(n_c, n_r) - v) <= 0.6e-3, name


def test_critical_angle_of_cyan_in_pmma():
    crit = math.degrees(optics.critical_angle(N_C))
    assert round(crit, 1) == 41.9
    assert crit == pytest.approx(math.degrees(math.asin(1 / N_C)), rel=1e-15)
    # just beyond it the ray is totally reflected: no refracted direction
    a = math.radians(crit + 0.01)
    assert (
        refract(np.array([0.0, 0.0, -1.0]), np.array([-math.sin(a), 0.0, -math.cos(a)]), N_C, 1.0)
        is None
    )


@pytest.mark.parametrize(
    "deg, d_zp, d_dtm, dx_zp",
    [
        (30, 0.0070, 0.033, 0.330),
        (35, 0.0112, 0.053, 0.442),
        (38, 0.0172, 0.080, 0.549),
        (40, 0.0278, 0.130, 0.664),
        (41, 0.0431, 0.202, 0.761),
    ],
)
def test_orders_of_magnitude_table(deg, d_zp, d_dtm, dx_zp):
    z_p = 0.2
    a = math.radians(deg)
    d = optics.disparity(a, N_C, N_R, z_p)
    dx = optics.mean_shift(a, N_C, N_R, z_p)
    assert abs(d / z_p - d_zp) <= 0.5e-4
    assert abs(d / optics.max_theoretical_disparity(N_C, N_R, z_p) - d_dtm) <= 0.5e-3
    assert abs(dx / z_p - dx_zp) <= 0.5e-3


# ----------------------------------------------------------------- Snell's law, independently


@settings(max_examples=60, deadline=None)
@given(alpha=st.floats(-A_MAX, A_MAX), width=st.floats(0.0, 5e-3), z_h=st.floats(0.05, 0.5))
def test_disparity_and_shift_match_plain_snell(alpha, width, z_h):
    x_red = landing(alpha, N_R, z_h, width)
    x_cyan = landing(alpha, N_C, z_h, width)
    assert optics.disparity(alpha, N_C, N_R, z_h, width) == pytest.approx(
        x_cyan - x_red, rel=1e-9, abs=1e-15
    )
    assert optics.mean_shift(alpha, N_C, N_R, z_h, width) == pytest.approx(
        0.5 * (x_red + x_cyan), rel=1e-12, abs=1e-15
    )
    # sign convention: α > 0 sends light towards +x, and cyan further than red (d > 0)
    if alpha > 1e-6:
        assert x_cyan > x_red > 0


@settings(max_examples=40, deadline=None)
@given(alpha=st.floats(-A_MAX, A_MAX), dz=st.floats(1e-3, 0.1))
def test_parallax_motion_matches_moving_the_screen(alpha, dz):
    # Eq. 9 corrected: moving the screen by Δz moves the light by Δz tan(asin(n sin α) - α)
    m = (
        0.5
        * (
            (landing(alpha, N_C, 0.2, 0.0, -dz) - landing(alpha, N_C, 0.2, 0.0))
            + (landing(alpha, N_R, 0.2, 0.0, -dz) - landing(alpha, N_R, 0.2, 0.0))
        )
        / dz
    )
    assert optics.parallax_motion(alpha, N_C, N_R) == pytest.approx(m, rel=1e-9, abs=1e-14)


# ----------------------------------------------------------------- inverses (hypothesis)


@settings(max_examples=100, deadline=None)
@given(alpha=st.floats(-A_MAX, A_MAX), width=st.floats(0.0, 5e-3))
def test_alpha_for_disparity_inverts_exactly(alpha, width):
    d = optics.disparity(alpha, N_C, N_R, 0.2, width)
    back = optics.alpha_for_disparity(d, N_C, N_R, 0.2, width, A_MAX)
    assert abs(back - alpha) < 1e-10


@settings(max_examples=100, deadline=None)
@given(alpha=st.floats(-A_MAX, A_MAX), width=st.floats(0.0, 5e-3))
def test_alpha_for_shift_and_parallax_invert_exactly(alpha, width):
    s = optics.mean_shift(alpha, N_C, N_R, 0.2, width)
    assert abs(optics.alpha_for_shift(s, N_C, N_R, 0.2, width, A_MAX) - alpha) < 1e-10
    m = optics.parallax_motion(alpha, N_C, N_R)
    assert abs(optics.alpha_for_parallax(m, N_C, N_R, A_MAX) - alpha) < 1e-10


@settings(max_examples=60, deadline=None)
@given(f1=st.floats(0.0, 1.0), f2=st.floats(0.0, 1.0), width=st.floats(0.0, 5e-3))
def test_alpha_of_disparity_is_monotone(f1, f2, width):
    d_max = optics.disparity(A_MAX, N_C, N_R, 0.2, width)
    lo, hi = sorted((f1, f2))
    a_lo = optics.alpha_for_disparity(lo * d_max, N_C, N_R, 0.2, width, A_MAX)
    a_hi = optics.alpha_for_disparity(hi * d_max, N_C, N_R, 0.2, width, A_MAX)
    assert a_lo <= a_hi
    if hi - lo > 1e-6:
        assert a_lo < a_hi
    # odd: negative disparity mirrors the prism
    assert optics.alpha_for_disparity(-hi * d_max, N_C, N_R, 0.2, width, A_MAX) == -a_hi


def test_vectorised_inverse_over_an_image_and_unreachable_targets():
    rng = np.random.default_rng(0)
    a = rng.uniform(-A_MAX, A_MAX, (20, 30))
    w = rng.uniform(0, 2e-3, (20, 30))
    d = optics.disparity(a, N_C, N_R, 0.2, w)
    assert d.shape == (20, 30)
    np.testing.assert_allclose(
        optics.alpha_for_disparity(d, N_C, N_R, 0.2, w, A_MAX), a, rtol=0, atol=1e-10
    )
    too_far = optics.disparity(A_MAX, N_C, N_R, 0.2) * 1.01
    assert math.isnan(optics.alpha_for_disparity(too_far, N_C, N_R, 0.2, 0.0, A_MAX))
    # without max_angle, just below the critical angle: 0.2 d_tm is reachable
    dtm = optics.max_theoretical_disparity(N_C, N_R, 0.2)
    assert optics.alpha_for_disparity(0.2 * dtm, N_C, N_R, 0.2) < optics.critical_angle(N_C)


# ----------------------------------------------------------------- Fresnel (Eq. 8)


def ct_from_amplitudes(alpha, n):
    """Polarisation-averaged power transmission from the Fresnel amplitude coefficients."""
    a = abs(alpha)
    b = math.asin(n * math.sin(a))
    ts = 2 * n * math.cos(a) / (n * math.cos(a) + math.cos(b))
    tp = 2 * n * math.cos(a) / (math.cos(a) + n * math.cos(b))
    return 0.5 * (ts**2 + tp**2) * math.cos(b) / (n * math.cos(a))


@settings(max_examples=60, deadline=None)
@given(alpha=st.floats(-A_MAX, A_MAX))
def test_transmission_matches_fresnel_amplitudes(alpha):
    assert optics.transmission(alpha, N_M) == pytest.approx(
        ct_from_amplitudes(alpha, N_M), rel=1e-12
    )


def test_transmission_limits():
    assert optics.transmission(0.0, N_M) == pytest.approx(
        1 - ((N_M - 1) / (N_M + 1)) ** 2, rel=1e-14
    )
    assert optics.transmission(math.radians(42.5), N_M) == 0.0  # beyond total internal reflection
    # falls towards the critical angle
    c = optics.transmission(np.radians([0, 20, 35, 40, 41.5]), N_M)
    assert np.all(np.diff(c) < 0) and np.all(c > 0)


def test_blend_alpha():
    assert optics.blend_alpha(0.2, 0.4, 0.0) == 0.2
    assert optics.blend_alpha(0.2, 0.4, 1.0) == 0.4
    assert optics.blend_alpha(0.2, 0.4, 0.25) == pytest.approx(0.25)
