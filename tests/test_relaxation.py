"""Relaxation (Algorithm A1 lines 5-10): no overlap left, order kept, light on its pixel."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anaglyph_caustics import optics
from anaglyph_caustics._kernels import relax as kr
from anaglyph_caustics.errors import InputError
from anaglyph_caustics.materials import MATERIALS, Glasses
from anaglyph_caustics.relaxation import RELAXATION_OVERLAP_TOLERANCE, relax

N_C, N_R, N_M = Glasses().indices(MATERIALS["pmma"])
P_S = 1e-3
Z_H = 0.2
A_MAX = math.radians(40.0)
D_MAX = optics.disparity(A_MAX, N_C, N_R, Z_H)


def _initial(inten, D, S):
    H, W = inten.shape
    pix = (np.arange(W) + 0.5 - W / 2) * P_S
    a, w, x = kr.init_prisms(
        inten, D, np.zeros_like(D), np.ascontiguousarray(np.broadcast_to(pix, (H, W))),
        kr.TARGET_DISPARITY, 0.0, S, P_S, Z_H, N_C, N_R, N_M, A_MAX
    )
    return pix, a, w, x


def _relax(inten, D, S=1.0, omega=0.9, step_cap=0.48, max_iterations=20000):
    pix, a, w, x = _initial(inten, D, S)
    res = relax(
        x,
        w,
        a,
        pix,
        inten > 0,
        np.where(inten > 0, inten, 1.0),
        D,
        quantity="disparity",
        target_scale=max(np.abs(D).max(), 1e-30),
        overall_intensity=S,
        pixel_size=P_S,
        screen_distance=Z_H,
        n_cyan=N_C,
        n_red=N_R,
        n_mean=N_M,
        max_angle=A_MAX,
        error_balance=omega,
        step_cap=step_cap,
        max_iterations=max_iterations,
    )
    return pix, (a, w, x), res


def _check_row_invariants(pix, init, res, inten, r):
    a0, w0, x0 = init
    act = inten[r] > 0
    cols = np.nonzero(act)[0]
    order = cols[np.argsort(x0[r, cols], kind="stable")]
    x = res.prism_x[r, order]
    w = res.prism_width[r, order]
    # no overlap, in the initial order (this also implies the order is kept)
    delta = (x[:-1] + w[:-1] / 2) - (x[1:] - w[1:] / 2)
    if delta.size:
        assert delta.max() <= RELAXATION_OVERLAP_TOLERANCE
    assert np.all(np.diff(x) >= -RELAXATION_OVERLAP_TOLERANCE)
    # angles within the maximum, widths never grown
    a = res.alpha[r, order]
    assert np.all(np.abs(a) <= A_MAX * (1 + 1e-12))
    assert np.all(w <= w0[r, order] * (1 + 1e-15))
    assert np.all(w >= 0)
    # the light of each prism still lands on its own pixel (Eq. 5)
    shift = optics.mean_shift(a, N_C, N_R, Z_H, w)
    np.testing.assert_allclose(x + shift, pix[order], rtol=0, atol=1e-9)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    W=st.integers(2, 40),
    seed=st.integers(0, 2**31 - 1),
    S=st.floats(0.3, 3.0),
    omega=st.floats(0.3, 0.99),
    spread=st.floats(0.0, 1.0),
)
def test_random_rows_end_without_overlap_and_keep_order(W, seed, S, omega, spread):
    rng = np.random.default_rng(seed)
    H = 3
    inten = rng.uniform(0.05, 1.0, (H, W))
    inten[rng.uniform(size=(H, W)) < 0.1] = 0.0
    # disparities up to the maximum angle, both signs: prisms cross and pile up
    D = rng.uniform(-1, 1, (H, W)) * spread * D_MAX * 0.999
    pix, init, res = _relax(inten, D, S=S, omega=omega)
    for r in range(H):
        _check_row_invariants(pix, init, res, inten, r)
    h = res.history
    assert h.overlaps[-1] == 0
    assert len(h.overlaps) == len(h.intensity_error_mean) == len(h.disparity_error_mean)


def test_prisms_at_maximum_angle_of_opposite_sign_are_resolved_by_scaling():
    # every prism starts at ±max angle, so none can move away from its pixel: prisms of
    # pixels 2 reach(w) apart with opposite signs sit on top of each other
    W = 400
    pix = (np.arange(W) + 0.5 - W / 2) * P_S
    w0 = np.full((1, W), 0.9e-3)
    sign = np.where(np.arange(W) % 2 == 0, 1.0, -1.0)[None, :]
    a0 = sign * A_MAX
    reach = optics.mean_shift(A_MAX, N_C, N_R, Z_H, 0.9e-3)
    x0 = pix[None, :] - sign * reach
    inten = np.full((1, W), 0.9)
    D = optics.disparity(a0, N_C, N_R, Z_H, w0)
    res = relax(
        x0,
        w0,
        a0,
        pix,
        inten > 0,
        inten,
        D,
        quantity="disparity",
        target_scale=np.abs(D).max(),
        overall_intensity=1.0,
        pixel_size=P_S,
        screen_distance=Z_H,
        n_cyan=N_C,
        n_red=N_R,
        n_mean=N_M,
        max_angle=A_MAX,
        error_balance=0.9,
    )
    _check_row_invariants(pix, (a0, w0, x0), res, inten, 0)
    assert res.history.overlaps[0] > 0 and res.history.overlaps[-1] == 0
    # the prisms were scaled, never moved past the maximum angle
    at_max = np.abs(res.alpha) >= A_MAX * (1 - 1e-12)
    assert at_max.sum() > W // 2
    assert (res.prism_width < w0 * (1 - 1e-3)).sum() > 10


def test_max_iterations_forces_scaling():
    rng = np.random.default_rng(3)
    inten = rng.uniform(0.5, 1.0, (4, 30))
    D = rng.uniform(-1, 1, (4, 30)) * D_MAX * 0.5
    pix, init, res = _relax(inten, D, S=2.5, max_iterations=1)
    assert res.history.forced_rows > 0
    assert len(res.history.overlaps) == 2
    for r in range(4):
        _check_row_invariants(pix, init, res, inten, r)


def test_conflict_free_row_is_untouched():
    W = 30
    inten = np.linspace(0.1, 0.9, W)[None, :].repeat(2, axis=0)
    # small smooth disparities: neighbours shift almost alike, no overlap at S = 0.8
    D = np.full((2, W), 0.3e-3)
    D[1] = -np.linspace(0, 0.2e-3, W)
    pix, (a0, w0, x0), res = _relax(inten, D, S=0.8)
    assert res.history.overlaps[0] == 0
    assert len(res.history.overlaps) == 1
    np.testing.assert_array_equal(res.prism_x, x0)
    np.testing.assert_array_equal(res.prism_width, w0)
    np.testing.assert_array_equal(res.alpha, a0)
    assert res.history.intensity_error_mean[0] < 1e-12
    assert res.history.disparity_error_mean[0] < 1e-12


def test_history_starts_with_the_initial_overlaps_and_decreases_to_zero():
    rng = np.random.default_rng(7)
    inten = rng.uniform(0.6, 1.0, (5, 40))
    D = np.cumsum(rng.normal(0, 0.3e-3, (5, 40)), axis=1)
    D = np.clip(D, -0.9 * D_MAX, 0.9 * D_MAX)
    pix, (a0, w0, x0), res = _relax(inten, D, S=1.5)
    n0 = 0
    for r in range(5):
        xs = np.sort(x0[r])
        ws = w0[r][np.argsort(x0[r], kind="stable")]
        overlap = (xs[:-1] + ws[:-1] / 2) - (xs[1:] - ws[1:] / 2)
        n0 += int(np.sum(overlap > RELAXATION_OVERLAP_TOLERANCE))
    h = res.history
    assert h.overlaps[0] == n0 > 0
    assert h.overlaps[-1] == 0
    assert h.rows_iterations.max() == len(h.overlaps) - 1
    # the errors grow from ~0 as overlaps are resolved (Fig. 9)
    assert h.intensity_error_mean[0] < 1e-12
    assert h.intensity_error_mean[-1] > h.intensity_error_mean[0]
    assert h.disparity_error_mean[-1] > h.disparity_error_mean[0]


def test_step_cap_spreads_the_work_over_more_iterations():
    rng = np.random.default_rng(11)
    inten = rng.uniform(0.6, 1.0, (4, 40))
    D = np.clip(np.cumsum(rng.normal(0, 0.5e-3, (4, 40)), axis=1), -0.9 * D_MAX, 0.9 * D_MAX)
    _, _, capped = _relax(inten, D, S=2.0, step_cap=0.48)
    _, _, literal = _relax(inten, D, S=2.0, step_cap=1e6)
    assert len(capped.history.overlaps) > len(literal.history.overlaps)


def test_omega_balances_intensity_against_disparity_error():
    rng = np.random.default_rng(5)
    inten = rng.uniform(0.6, 1.0, (6, 40))
    D = np.clip(np.cumsum(rng.normal(0, 0.5e-3, (6, 40)), axis=1), -0.9 * D_MAX, 0.9 * D_MAX)
    _, _, lo = _relax(inten, D, S=2.0, omega=0.3)
    _, _, hi = _relax(inten, D, S=2.0, omega=0.97)
    assert lo.history.intensity_error_mean[-1] > hi.history.intensity_error_mean[-1]
    assert lo.history.disparity_error_mean[-1] < hi.history.disparity_error_mean[-1]


def test_bad_input_is_refused():
    inten = np.ones((1, 3))
    D = np.zeros((1, 3))
    pix, a, w, x = _initial(inten, D, 1.0)
    kw = dict(
        quantity="disparity",
        target_scale=1.0,
        overall_intensity=1.0,
        pixel_size=P_S,
        screen_distance=Z_H,
        n_cyan=N_C,
        n_red=N_R,
        n_mean=N_M,
        max_angle=A_MAX,
        error_balance=0.9,
    )
    with pytest.raises(InputError, match="shapes"):
        relax(x, w, a, pix, inten > 0, inten, np.zeros((2, 3)), **kw)
    with pytest.raises(InputError, match="method"):
        relax(x, w, a, pix, inten > 0, inten, D, method="nope", **kw)
    with pytest.raises(InputError, match="error balance"):
        relax(x, w, a, pix, inten > 0, inten, D, **{**kw, "error_balance": 1.0})
    with pytest.raises(InputError, match="pixel_x"):
        relax(x, w, a, pix[:2], inten > 0, inten, D, **kw)


def _relax_direct(x0, w0, a0, pix, inten):
    D = optics.disparity(a0, N_C, N_R, Z_H, w0)
    return relax(
        x0,
        w0,
        a0,
        pix,
        inten > 0,
        np.where(inten > 0, inten, 1.0),
        np.where(inten > 0, D, 0.0),
        quantity="disparity",
        target_scale=np.nanmax(np.abs(D)),
        overall_intensity=1.0,
        pixel_size=P_S,
        screen_distance=Z_H,
        n_cyan=N_C,
        n_red=N_R,
        n_mean=N_M,
        max_angle=A_MAX,
        error_balance=0.9,
    )


def test_blocked_pair_that_cannot_be_resolved_by_scaling_is_extinguished():
    # left prism at +max (its pixel to its right), right prism at -max (pixel to its left):
    # neither may move apart, and shrinking pulls their centres past each other (the
    # pull-back of a prism at the maximum angle is tan(a) g(a) = 0.56 of its half-width)
    W = 300
    pix = (np.arange(W) + 0.5 - W / 2) * P_S
    w = 0.9e-3
    reach = optics.mean_shift(A_MAX, N_C, N_R, Z_H, w)
    cA = 290
    xA = pix[cA]
    cB = int(np.argmin(np.abs(pix - (xA - 2 * reach + 0.5 * w))))
    inten = np.zeros((1, W))
    inten[0, [cA, cB]] = 0.9
    a0 = np.full((1, W), np.nan)
    a0[0, cA], a0[0, cB] = A_MAX, -A_MAX
    x0 = np.full((1, W), np.nan)
    x0[0, cA] = xA - reach
    x0[0, cB] = pix[cB] + reach
    w0 = np.where(inten > 0, w, 0.0)
    assert x0[0, cA] < x0[0, cB] < x0[0, cA] + w  # overlapping, + prism on the left
    res = _relax_direct(x0, w0, a0, pix, inten)
    assert res.prism_width[0, cA] == 0 and res.prism_width[0, cB] == 0
    assert res.prism_x[0, cA] <= res.prism_x[0, cB]
    assert res.history.overlaps[-1] == 0


def test_blocked_pair_is_scaled_exactly_enough():
    # as above but with a small overlap: scaling both by the same factor resolves it and
    # leaves the two prisms exactly touching
    W = 300
    pix = (np.arange(W) + 0.5 - W / 2) * P_S
    g_max = optics.mean_shift(A_MAX, N_C, N_R, 1.0)  # reach per unit height at w = 0
    k = math.tan(A_MAX) * g_max
    cA = 290
    cB = int(np.nonzero(pix > pix[cA] - 2 * Z_H * g_max)[0][0])
    gap = pix[cA] - pix[cB] - 2 * Z_H * g_max  # in (-p_s, 0)
    w = -gap / (1 - k - 0.15)  # then the initial overlap is 0.15 w
    reach = optics.mean_shift(A_MAX, N_C, N_R, Z_H, w)
    inten = np.zeros((1, W))
    inten[0, [cA, cB]] = 0.9
    a0 = np.full((1, W), np.nan)
    a0[0, cA], a0[0, cB] = A_MAX, -A_MAX
    x0 = np.full((1, W), np.nan)
    x0[0, cA] = pix[cA] - reach
    x0[0, cB] = pix[cB] + reach
    w0 = np.where(inten > 0, w, 0.0)
    delta0 = (x0[0, cA] + w / 2) - (x0[0, cB] - w / 2)
    assert delta0 == pytest.approx(0.15 * w, rel=1e-6)
    res = _relax_direct(x0, w0, a0, pix, inten)
    f = res.prism_width[0, cA] / w
    # linear in f: overlap(f) = gap + f w (1 - k) = 0
    assert f == pytest.approx(-gap / (w * (1 - k)), rel=1e-9)
    assert res.prism_width[0, cB] == pytest.approx(f * w, rel=1e-12)
    delta = (res.prism_x[0, cA] + res.prism_width[0, cA] / 2) - (
        res.prism_x[0, cB] - res.prism_width[0, cB] / 2
    )
    assert -1e-12 < delta <= RELAXATION_OVERLAP_TOLERANCE  # touching: scaled no more than needed
    np.testing.assert_allclose(np.abs(res.alpha[0, [cA, cB]]), A_MAX, rtol=1e-12)
    _check_row_invariants(pix, (a0, w0, x0), res, inten, 0)


@settings(max_examples=60, deadline=None)
@given(a=st.floats(0.0, A_MAX), w=st.floats(0.0, 5e-3), start=st.floats(0.0, A_MAX))
def test_warm_started_solvers_agree_with_solve_mag(a, w, start):
    from anaglyph_caustics._kernels import prism as kp

    dx = kp.shift_mean_mag(a, w, Z_H, N_C, N_R)
    ref = kp.solve_mag(dx, kp.QUANTITY_SHIFT, w, Z_H, N_C, N_R, A_MAX)
    assert abs(kr.alpha_from_offset(dx, w, Z_H, N_C, N_R, A_MAX, start) - ref) < 1e-12
    assert abs(kr.alpha_from_offset(-dx, w, Z_H, N_C, N_R, A_MAX, start) + ref) < 1e-12
    d = kp.disparity_mag(a, w, Z_H, N_C, N_R)
    ref_d = kp.solve_mag(d, kp.QUANTITY_DISPARITY, w, Z_H, N_C, N_R, A_MAX)
    assert (
        abs(kr.solve_from(d, kp.QUANTITY_DISPARITY, w, Z_H, N_C, N_R, A_MAX, start) - ref_d) < 1e-12
    )
    assert abs(ref_d - a) < 1e-10
