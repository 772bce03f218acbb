"""Synthetic, physically consistent LensDesign objects for the geometry tests.

Built directly from the optics module (Eqs. 1-5), independent of the relaxation: facets
are laid out along each row without overlap (random widths and gaps), each serves a
random pixel of its row, and its angle is solved (``optics.alpha_for_shift``) so that its
centre ray lands on that pixel, exactly as the design stage does after the relaxation.
"""

from __future__ import annotations

import math

import numpy as np

from anaglyph_caustics import optics
from anaglyph_caustics.design_types import LensDesign, RelaxationHistory
from anaglyph_caustics.parameters import DesignParameters, Setup


def make_design(
    shape=(3, 12),
    *,
    seed=0,
    screen_distance=0.2,
    pixel_size=1e-3,
    row_height=None,
    width_range=(0.2, 2.0),
    gap_range=(0.0, 1.0),
    gap_probability=0.5,
    offset=0.06,
    offset_spread=0.08,
    fill=0.8,
    empty_rows=(),
):
    """A random consistent design.

    Parameters
    ----------
    shape : (H, W)
    width_range, gap_range : (float, float)
        Facet widths and gaps between facets, in pixels.
    gap_probability : float
        Chance that two neighbouring facets have a gap between them (else they touch).
    offset, offset_spread : float
        Each row's facets start ``offset ± offset_spread`` metres (random sign mixed in)
        away from the image, so that the shifts and hence |α| are realistic (up to 40°
        at z_h = 0.2 m needs |Δx| up to ~0.13 m).
    fill : float
        Fraction of a row's pixels that get a prism.
    empty_rows : iterable of int
        Rows without any prism.
    """
    rng = np.random.default_rng(seed)
    h, w = shape
    params = DesignParameters(setup=Setup(screen_distance, pixel_size, row_height))
    n_c, n_r, n_m = params.indices
    z_h = screen_distance
    px, py = params.setup.pixel_centres(shape)
    a_lim = params.max_angle
    # largest |Δx| reachable at the largest facet width (conservative)
    dx_max = optics.mean_shift(a_lim * 0.999, n_c, n_r, z_h, 0.0)

    alpha = np.full(shape, np.nan)
    prism_x = np.full(shape, np.nan)
    prism_w = np.zeros(shape)
    active = np.zeros(shape, bool)
    for r in range(h):
        if r in set(empty_rows):
            continue
        n_act = max(1, int(round(fill * w)))
        pix = rng.choice(w, size=n_act, replace=False)
        widths = rng.uniform(*width_range, size=n_act) * pixel_size
        gaps = np.where(rng.random(n_act) < gap_probability,
                        rng.uniform(*gap_range, size=n_act) * pixel_size, 0.0)
        gaps[0] = 0.0
        left = np.cumsum(gaps + np.concatenate([[0.0], widths[:-1]]))
        span = left[-1] + widths[-1]
        start = rng.uniform(-1, 1) * offset_spread + rng.choice([-1.0, 1.0]) * offset
        start = float(np.clip(start, -dx_max * 0.9, dx_max * 0.9)) - 0.5 * span
        xl = start + left
        xc = xl + 0.5 * widths
        # keep only facets whose pixel is reachable
        dx = px[pix] - xc
        ok = np.abs(dx) < 0.95 * dx_max
        pix, widths, xc, dx = pix[ok], widths[ok], xc[ok], dx[ok]
        a = optics.alpha_for_shift(dx, n_c, n_r, z_h, widths, max_angle=a_lim)
        good = np.isfinite(a)
        pix, widths, xc, a = pix[good], widths[good], xc[good], a[good]
        alpha[r, pix] = a
        prism_x[r, pix] = xc
        prism_w[r, pix] = widths
        active[r, pix] = True
    d = np.zeros(shape)
    d[active] = optics.disparity(alpha[active], n_c, n_r, z_h, prism_w[active])
    par = np.zeros(shape)
    par[active] = optics.parallax_motion(alpha[active], n_c, n_r)
    zero = np.zeros(shape)
    hist = RelaxationHistory(np.zeros(1, int), np.zeros(1), np.zeros(1), np.zeros(h, int))
    return LensDesign(
        params=params, n_cyan=n_c, n_red=n_r, n_mean=n_m, pixel_x=px, pixel_y=py,
        target_intensity=active.astype(float), target_disparity=d.copy(),
        target_parallax=par, active=active, alpha=alpha, prism_x=prism_x,
        prism_width=prism_w, designed_intensity=active.astype(float),
        designed_disparity=d, designed_parallax=par, intensity_error=zero,
        disparity_error=zero, initial_prism_x=prism_x.copy(),
        initial_prism_width=prism_w.copy(), initial_alpha=alpha.copy(), history=hist,
    )


def angle_spread(design):
    """Largest |α| of the design in degrees."""
    a = design.alpha[design.active]
    return math.degrees(float(np.max(np.abs(a)))) if a.size else 0.0
