"""Physical tests of the photon tracer: closed forms and the paper's equations."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_tracer_geometries import (
    LAMBDA_C,
    LAMBDA_R,
    PMMA,
    PMMA_C,
    PMMA_R,
    prism,
    prism_row,
    slab,
    slab_row,
    zigzag_strip,
)

from anaglyph_caustics import optics
from anaglyph_caustics._kernels import interface as K
from anaglyph_caustics.geometry_types import SEG_FACET, SEG_OTHER, LensGeometry
from anaglyph_caustics.simulation import SimulationParameters
from anaglyph_caustics.simulation.tracer import TraceLens, trace

PX = 1e-3


def run(geometry, width_px=1, height_px=1, z_h=0.2, **kw):
    params = SimulationParameters(**kw)
    px = (np.arange(width_px) + 0.5 - width_px / 2) * PX
    py = (height_px / 2 - np.arange(height_px) - 0.5) * PX
    return trace(TraceLens(geometry, PMMA, px, py, PX, PX, z_h), params)


def centroid(m, s, r, c, w):
    """(x̄, ȳ, var_x, Σw) of label (r, c) for weight w on screen s."""
    mm = m[s, r, c, w]
    x = mm[1] / mm[0]
    return x, mm[2] / mm[0], mm[3] / mm[0] - x * x, mm[0]


# ---- Fresnel and Snell kernels against independent closed forms -----------------------


def fresnel_by_angles(ti, n1, n2):
    """Fresnel's sine and tangent laws (an independent form of the same equations)."""
    tt = math.asin(n1 / n2 * math.sin(ti))
    if ti == 0.0:
        r = (n1 - n2) / (n1 + n2)
        return r * r
    rs = -math.sin(ti - tt) / math.sin(ti + tt)
    rp = math.tan(ti - tt) / math.tan(ti + tt)
    return 0.5 * (rs * rs + rp * rp)


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-4, 89.0), st.floats(1.3, 1.8), st.booleans())
def test_fresnel_matches_sine_and_tangent_laws(angle_deg, n, into_glass):
    ti = math.radians(angle_deg)
    n1, n2 = (1.0, n) if into_glass else (n, 1.0)
    if n1 * math.sin(ti) >= n2:
        return  # total internal reflection: tested below
    r, ct = K.fresnel_unpolarised(math.cos(ti), n1, n2)
    assert r == pytest.approx(fresnel_by_angles(ti, n1, n2), abs=1e-12)
    assert ct == pytest.approx(math.cos(math.asin(n1 / n2 * math.sin(ti))), abs=1e-12)  # Snell


@pytest.mark.parametrize("n", [1.3, PMMA_C, 1.8])
def test_fresnel_normal_incidence(n):
    expect = ((n - 1) / (n + 1)) ** 2
    assert K.fresnel_unpolarised(1.0, 1.0, n)[0] == pytest.approx(expect, rel=1e-14)
    assert K.fresnel_unpolarised(1.0, n, 1.0)[0] == pytest.approx(expect, rel=1e-14)


@pytest.mark.parametrize("n", [1.33, PMMA_R, 1.7])
def test_fresnel_brewster_angle_has_no_p_reflection(n):
    for n1, n2 in ((1.0, n), (n, 1.0)):
        tb = math.atan(n2 / n1)
        tt = math.asin(n1 / n2 * math.sin(tb))
        rs = math.sin(tb - tt) / math.sin(tb + tt)
        r, _ = K.fresnel_unpolarised(math.cos(tb), n1, n2)
        assert r == pytest.approx(0.5 * rs * rs, rel=1e-10)  # R_p = 0


def test_total_internal_reflection_beyond_the_critical_angle():
    n = PMMA_C
    tc = math.asin(1 / n)
    r, ct = K.fresnel_unpolarised(math.cos(tc + 1e-6), n, 1.0)
    assert (r, ct) == (1.0, -1.0)
    r, ct = K.fresnel_unpolarised(math.cos(tc - 1e-3), n, 1.0)
    assert 0.5 < r < 1.0 and ct > 0


@settings(max_examples=200, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(0, 2 * math.pi),
       st.floats(0.0, 1.2), st.floats(1.3, 1.8))
def test_refract_obeys_snell_in_3d(a, b, c, phi, theta, n):
    d = np.array([a, b, c])
    if np.linalg.norm(d) < 1e-3:
        return
    nrm = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                    math.cos(theta)])
    d = d / np.linalg.norm(d)
    cs = float(d @ nrm)
    if abs(cs) < 1e-6:
        return
    f = nrm if cs < 0 else -nrm
    ci = abs(cs)
    _, ct = K.fresnel_unpolarised(ci, 1.0, n)
    t = np.array(K.refract(*d, *f, ci, ct, 1.0 / n))
    assert np.linalg.norm(t) == pytest.approx(1.0, abs=1e-12)
    sin_i = np.linalg.norm(np.cross(d, f))
    sin_t = np.linalg.norm(np.cross(t, f))
    assert sin_i == pytest.approx(n * sin_t, abs=1e-12)
    assert float(t @ f) < 0  # through the surface
    assert abs(np.dot(t, np.cross(d, f))) < 1e-12  # in the plane of incidence
    rr = np.array(K.reflect(*d, *f, ci))
    assert float(rr @ f) == pytest.approx(ci, abs=1e-12)
    np.testing.assert_allclose(np.cross(rr, f), np.cross(d, f), atol=1e-12)


# ---- a flat slab: light passes straight, returns 2R/(1+R) ------------------------------


def test_slab_returns_the_multiple_reflection_fraction():
    # parallel, monochromatic light at normal incidence: R at each face, incoherent sum of
    # the multiple reflections gives the slab reflectance 2R/(1+R)
    n = float(PMMA.refractive_index(550e-9))
    res = run(slab(), photons=200_000, sun_diameter=0.0, wavelengths=(550e-9,))
    r = ((n - 1) / (n + 1)) ** 2
    expect = 2 * r / (1 + r)
    sigma = math.sqrt(expect * (1 - expect) / res.emitted)
    assert abs(res.returned_up / res.emitted - expect) < 4 * sigma
    # transmitted straight through: direct = (1 - R)^2 exactly in expectation
    direct = (1 - r) ** 2
    sd = math.sqrt(direct * (1 - direct) / res.emitted)
    assert abs(res.to_screen_direct / res.emitted - direct) < 4 * sd
    assert res.lost_side == 0 and res.stray_max_bounces == 0


def test_slab_only_blurs_by_the_sun_disc():
    # a 1 mm slab at 0.2 m: no shift; the spread is the slab width (w²/12) plus the sun
    # disc's projection ((ρ (t/n + z_b))²/4 per axis for a uniform disc of radius ρ)
    t, zb, w = 2e-3, 0.2, 1e-3
    res = run(slab(width=w, thickness=t, z_bottom=zb), photons=300_000, spectrum="flat")
    x, y, var, e = centroid(res.label_moments, 0, 0, 0, 0)
    n = float(np.mean(res.refractive_index))
    rho = 0.5 * math.radians(0.533)
    blur_var = (rho * (t / n + zb)) ** 2 / 4
    expect = w * w / 12 + blur_var
    std_err = math.sqrt(expect / (e / res.energy_per_photon))
    assert abs(x) < 5 * std_err and abs(y) < 5 * std_err * 2
    assert var == pytest.approx(expect, rel=0.03)
    # the blur is the paper's ≈ 0.0093 z_p sun disc: its full diameter on the screen
    assert 4 * math.sqrt(blur_var) == pytest.approx(0.0093 * (zb + t / n), rel=0.01)


def test_parallel_light_through_a_slab_keeps_the_footprint():
    res = run(slab(width=1e-3), photons=50_000, sun_diameter=0.0, supersample=4)
    img = res.images[0, ..., 0]
    x0, x1, y0, y1 = res.extent
    xc = x0 + (np.arange(img.shape[1]) + 0.5) * res.bin_size[0]
    lit = img.sum(axis=0) > 0
    # exactly the 4 bins of 0.25 mm under the 1 mm slab get light
    assert np.all(np.abs(xc[lit]) < 0.5e-3) and lit.sum() == 4


# ---- a prism: red and cyan spots where Eqs. 1-5 put them ------------------------------


@pytest.mark.parametrize("alpha_deg", [20.0, 35.0, 39.0])
def test_single_prism_spots_follow_eqs_1_to_5(alpha_deg):
    a = math.radians(alpha_deg)
    w, z_h = 1e-3, 0.2
    res = run(prism(a, width=w, z_h=z_h), photons=100_000, sun_diameter=0.0,
              wavelengths=(LAMBDA_C, LAMBDA_R), width_px=1)
    # with the default filters, T_red(486 nm) = 0 and T_cyan(656 nm) = 0: the red and cyan
    # label moments hold exactly the two monochromatic spots
    xr, _, vr, er = centroid(res.label_moments, 0, 0, 0, 1)
    xc, _, vc, ec = centroid(res.label_moments, 0, 0, 0, 2)
    n_c, n_r = res.refractive_index
    assert (n_c, n_r) == (PMMA_C, PMMA_R)
    d = optics.disparity(a, n_c, n_r, z_h, width=w)
    dx = optics.mean_shift(a, n_c, n_r, z_h, width=w)
    k = res.energy_per_photon
    tol = 5 * math.sqrt(vr / (er / k / 0.88) + vc / (ec / k / 0.53))  # 5 sigma
    assert xc - xr == pytest.approx(d, abs=tol)
    assert 0.5 * (xc + xr) == pytest.approx(dx, abs=tol)
    assert tol < 0.02 * abs(d)  # the test resolves the disparity


def test_prism_parallax_is_straight_lines_with_eq9_slope():
    # screens at several distances: every direct photon's landing point moves linearly,
    # so the red spot moves by tan(β_r - α) per metre of screen distance (§3.1)
    a = math.radians(30.0)
    dists = (0.15, 0.2, 0.27)
    res = run(prism(a), photons=40_000, sun_diameter=0.0, wavelengths=(LAMBDA_R,),
              screen_distances=dists)
    xs = np.array([centroid(res.label_moments, s, 0, 0, 0)[0] for s in range(3)])
    slopes = np.diff(xs) / np.diff(dists)
    assert slopes[0] == pytest.approx(slopes[1], rel=1e-9)
    expect = math.tan(math.asin(PMMA_R * math.sin(a)) - a)
    assert slopes[0] == pytest.approx(expect, rel=1e-9)
    # the design screen (s = z_h) is the plane z = 0
    assert res.screen_z[1] == pytest.approx(0.0, abs=1e-15)


def test_row_of_prisms_sends_each_pixel_where_eq5_says():
    shifts = np.array([0.01, 0.03, 0.05, 0.07])
    row, alphas, zt = prism_row(shifts)
    res = run(LensGeometry((row,), zt), width_px=4, photons=200_000, sun_diameter=0.0,
              wavelengths=(LAMBDA_C, LAMBDA_R))
    for c in range(4):
        xr = centroid(res.label_moments, 0, 0, c, 1)[0]
        xc = centroid(res.label_moments, 0, 0, c, 2)[0]
        pixel_centre = (c + 0.5 - 2) * PX
        assert 0.5 * (xr + xc) - pixel_centre == pytest.approx(shifts[c], abs=2e-5)
        d = optics.disparity(alphas[c], PMMA_C, PMMA_R, 0.2, width=PX)
        assert xc - xr == pytest.approx(d, abs=2e-5)


# ---- the zigzag blocks light ----------------------------------------------------------


def test_zigzag_sends_no_light_to_the_screen():
    # every ray meets the 45° flanks at ≈ 45° > critical angle (41.7° at 400 nm): total
    # internal reflection twice sends it back up; only the top's Fresnel reflection
    # sends it down again, to be returned once more. Nothing reaches the screen.
    res = run(zigzag_strip(), width_px=6, photons=200_000)
    assert res.to_screen / res.emitted < 1e-3
    assert res.returned_up / res.emitted > 0.99


# ---- side faces -----------------------------------------------------------------------


def _steps():
    """Row 0 (y > 0): a thin slab; row 1 (y < 0): a thick slab reaching 15 mm lower."""
    r0 = slab_row(0, -1e-3, 1e-3, 0.215, 0.22, 0.0, 1e-3, bottom_kind=SEG_OTHER)
    r1 = slab_row(1, -1e-3, 1e-3, 0.2, 0.22, -1e-3, 0.0, bottom_kind=SEG_FACET, pixel=0)
    return LensGeometry((r0, r1), 0.22)


def test_side_faces_sheet_mirrors_glued_lets_light_out():
    # light leaving the thin row's bottom meets the thick row's exposed side face from
    # the air and enters it near the critical angle with |d_y| ≈ sqrt(1 - 1/n²). As
    # sheets (perfect mirrors) the thick row traps it until max_bounces (stray) and never
    # loses light sideways; glued, it reaches the solid's outer side faces at the
    # critical angle, where some of it refracts out (lost sideways).
    kw = dict(photons=50_000, sun_diameter=math.radians(10.0), width_px=2, height_px=2,
              wavelengths=(550e-9,))
    sheet = run(_steps(), side_faces="sheet", **kw)
    glued = run(_steps(), side_faces="glued", **kw)
    assert sheet.lost_side == 0 and sheet.stray_max_bounces > 100
    assert glued.lost_side > 100
    for r in (sheet, glued):
        assert r.emitted == r.to_screen + r.returned_up + r.lost_side + r.stray_max_bounces


def test_glued_rows_of_one_slab_trace_like_one_row():
    # a slab cut into two glued rows is the same solid as the unsplit slab: light crosses
    # the cut without interaction, so the fates agree within noise (wide sun: ≈ 1 mm of
    # y travel in 20 mm of glass, many crossings)
    one = LensGeometry((slab_row(0, -20e-3, 20e-3, 0.2, 0.22, -1e-3, 1e-3, pixel=0),), 0.22)
    two = LensGeometry((slab_row(0, -20e-3, 20e-3, 0.2, 0.22, 0.0, 1e-3, pixel=0),
                        slab_row(1, -20e-3, 20e-3, 0.2, 0.22, -1e-3, 0.0, pixel=0)), 0.22)
    kw = dict(photons=100_000, sun_diameter=math.radians(10.0), width_px=1, height_px=2,
              wavelengths=(550e-9,), side_faces="glued")
    a = run(one, **kw)
    b = run(two, **kw)
    for f in ("to_screen_direct", "to_screen_ghost", "returned_up"):
        na, nb = getattr(a, f), getattr(b, f)
        assert abs(na - nb) < 5 * math.sqrt(na + nb + 1), f
    assert b.lost_side == 0


# ---- fabrication errors ----------------------------------------------------------------


def _image_y_variance(res):
    img = res.images[0, ..., 0]
    x0, x1, y0, y1 = res.extent
    yc = y1 - (np.arange(img.shape[0]) + 0.5) * res.bin_size[1]
    p = img.sum(axis=1)
    m = np.sum(p * yc) / p.sum()
    return np.sum(p * (yc - m) ** 2) / p.sum()


def test_ripple_spreads_light_along_y_by_the_bump_slope():
    # slope amplitude s = A 2π/P tilts the facet normal by s cos(2π y/P); at normal
    # incidence the exit ray turns by (n - 1) s cos(·): extra variance ((n-1) s z)² / 2
    amp, period = 3e-6, 1e-3
    kw = dict(photons=200_000, sun_diameter=0.0, wavelengths=(550e-9,), supersample=8)
    g = slab(width=1e-3, thickness=2e-3, z_bottom=0.2, height=1e-3)
    flat = run(g, **kw)
    rip = run(g, ripple_amplitude=amp, ripple_period=period, **kw)
    n = float(PMMA.refractive_index(550e-9))
    s = amp * 2 * math.pi / period
    extra = ((n - 1) * s * 0.2) ** 2 / 2
    got = _image_y_variance(rip) - _image_y_variance(flat)
    assert got == pytest.approx(extra, rel=0.05)
    assert rip.emitted == rip.to_screen + rip.returned_up + rip.lost_side + rip.stray_max_bounces


def test_rounded_edges_scatter_light_near_the_row_faces():
    # within r of the side faces the bottom edge is rounded: the normal tilts towards ±y
    # (up to 90°), which throws that light far out of the row's band on the screen
    r_edge, h = 0.1e-3, 1e-3
    kw = dict(photons=200_000, sun_diameter=0.0, wavelengths=(550e-9,), width_px=10)
    g = slab(width=10e-3, height=h)  # wide: the rounded x-ends hardly matter
    sharp = run(g, **kw)
    round_ = run(g, edge_radius=r_edge, **kw)

    def in_band(res):
        img = res.images[0, ..., 0]
        y1 = res.extent[3]
        yc = y1 - (np.arange(img.shape[0]) + 0.5) * res.bin_size[1]
        return img[np.abs(yc) < h / 2].sum() / res.energy_per_photon

    drop = 1 - in_band(round_) / in_band(sharp)
    # at most the light within r of the faces, plus that within r of the rounded x-ends
    assert 0.85 * 2 * r_edge / h < drop < 2 * r_edge / h + 2 * r_edge / 10e-3


def test_rounded_corners_widen_a_prism_spot():
    a = math.radians(30.0)
    kw = dict(photons=100_000, sun_diameter=0.0, wavelengths=(LAMBDA_R,))
    sharp = run(prism(a, height=20e-3), **kw)
    rnd = run(prism(a, height=20e-3), edge_radius=0.05e-3, **kw)
    vs = centroid(sharp.label_moments, 0, 0, 0, 0)[2]
    vr = centroid(rnd.label_moments, 0, 0, 0, 0)[2]
    assert vr > 1.2 * vs


def test_start_above_a_lower_top_matches_the_direct_start():
    # when a row's top is below the lens's z_top the photons start in the air above and
    # are traced down to it (the general path). With parallel light each photon meets
    # the top at the same point as with the known-first-hit start and draws the same
    # random numbers, so every fate is the same.
    g = slab(width=2e-3)
    raised = LensGeometry(g.rows, g.z_top + 5e-3)
    kw = dict(photons=50_000, wavelengths=(550e-9,), width_px=2, sun_diameter=0.0)
    a = run(g, **kw)
    b = run(raised, **kw)
    for f in ("to_screen_direct", "to_screen_ghost", "returned_up", "stray_max_bounces"):
        assert getattr(a, f) == getattr(b, f), f
    np.testing.assert_allclose(b.label_moments, a.label_moments, rtol=1e-9, atol=0)
