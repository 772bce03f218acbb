"""The ideal caustic of a design: where each prism's red and cyan light lands (Eqs. 1-4, 7).

"Ideal" means each prism's light is placed exactly where the optics put the ray through
its facet centre (Eqs. 1-4 at the facet centre's height ``z_c = z_h + (w/2) tan|α|``):

* the red light at ``x_prism + Δx_red``, ``Δx_λ = sign(α) z_c tan(β_λ - |α|)``,
  ``sin β_λ = n_λ sin|α|``, which is ``x_pix - d/2`` for a prism that lands on its pixel;
* the cyan light at ``x_prism + Δx_cyan = x_pix + d/2``;

and spread over a box one pixel wide and one row high, splatted onto a grid ``supersample``
times finer than the pixels with exact fractional coverage (energy is conserved). The
value of a view is the designed intensity I_o of Eq. 7 (``w c_t / (S p_s)``), so that it is
directly comparable with the target intensity; the physical irradiance relative to the
screen next to the lens is ``S`` times this. Light that lands outside the image is not
shown. Blur from the sun's size, the facet width and the filters' bandwidth is left to the
simulation.
"""

from __future__ import annotations

import numpy as np

from .design_types import LensDesign
from .errors import InputError

__all__ = ["ideal_caustic", "landing_positions"]


def landing_positions(design: LensDesign):
    """Screen x of every prism's red and cyan centre ray (Eqs. 1-4), metres.

    Returns
    -------
    x_red, x_cyan : ndarray of shape (H, W)
        NaN where inactive.
    """
    a = np.abs(design.alpha)
    s = np.sign(design.alpha)
    with np.errstate(invalid="ignore"):
        z_c = design.screen_distance + 0.5 * design.prism_width * np.tan(a)
        out = []
        for n in (design.n_red, design.n_cyan):
            beta = np.arcsin(n * np.sin(a))
            out.append(np.where(design.active, design.prism_x + s * z_c * np.tan(beta - a), np.nan))
    return out[0], out[1]


def _splat(x_centre, value, active, x_left, cell, n_cells, supersample):
    """Boxes one pixel (= ``supersample`` cells) wide at ``x_centre`` on one row of cells."""
    row = np.zeros(n_cells + supersample + 2)
    ok = active & np.isfinite(x_centre) & (value > 0)
    if not ok.any():
        return row[:n_cells]
    left = (x_centre[ok] - 0.5 * supersample * cell - x_left) / cell  # in cells
    v = value[ok]
    k0 = np.floor(left).astype(np.int64)
    frac = left - k0
    # cell k0 gets (1 - frac), cells k0+1 .. k0+s-1 get 1, cell k0+s gets frac
    idx = [k0]
    wts = [1.0 - frac]
    for j in range(1, supersample):
        idx.append(k0 + j)
        wts.append(np.ones_like(frac))
    idx.append(k0 + supersample)
    wts.append(frac)
    idx = np.concatenate(idx)
    wts = np.concatenate(wts) * np.tile(v, supersample + 1)
    keep = (idx >= 0) & (idx < n_cells)
    np.add.at(row, idx[keep], wts[keep])
    return row[:n_cells]


def ideal_caustic(design: LensDesign, *, supersample: int = 4) -> dict:
    """Red and cyan views of the ideal caustic, their anaglyph, and the target.

    Parameters
    ----------
    design : LensDesign
    supersample : int
        Grid cells per pixel along each axis (≥ 1).

    Returns
    -------
    dict
        ``"red"``, ``"cyan"``: ndarray (H s, W s), designed intensity (≥ 0; the target's
        scale); ``"anaglyph"``: ndarray (H s, W s, 3) in [0, 1], red channel = red view,
        green and blue = cyan view; ``"target"``: target intensity (H s, W s);
        ``"target_disparity"``: target disparity (H s, W s), metres; ``"extent"``: the
        image's ``[x_min, x_max, y_min, y_max]`` on the screen, metres.
    """
    if not isinstance(design, LensDesign):
        raise InputError("the preview needs a LensDesign; make one with design.design(...)")
    s = int(supersample)
    if s < 1 or s != supersample:
        raise InputError(f"supersample must be a whole number ≥ 1, got {supersample!r}")
    H, W = design.shape
    p_s = design.params.setup.pixel_size
    h_row = design.params.setup.pixel_height
    cell = p_s / s
    x_left = -0.5 * W * p_s
    x_red, x_cyan = landing_positions(design)
    value = np.where(design.active, design.designed_intensity, 0.0)
    red = np.zeros((H, W * s))
    cyan = np.zeros((H, W * s))
    for r in range(H):
        red[r] = _splat(x_red[r], value[r], design.active[r], x_left, cell, W * s, s)
        cyan[r] = _splat(x_cyan[r], value[r], design.active[r], x_left, cell, W * s, s)
    # each cell is 1/s of a pixel wide: a box of height I_o over s cells of width 1/s
    red = np.repeat(red, s, axis=0)
    cyan = np.repeat(cyan, s, axis=0)
    up = lambda a: np.repeat(np.repeat(a, s, axis=0), s, axis=1)  # noqa: E731
    anaglyph = np.clip(np.stack([red, cyan, cyan], axis=-1), 0.0, 1.0)
    return {
        "red": red,
        "cyan": cyan,
        "anaglyph": anaglyph,
        "target": up(design.target_intensity),
        "target_disparity": up(np.where(design.active, design.target_disparity, np.nan)),
        "extent": [x_left, -x_left, -0.5 * H * h_row, 0.5 * H * h_row],
    }
