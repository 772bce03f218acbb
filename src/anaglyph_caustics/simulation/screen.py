"""What a viewer sees: each filter's view on the screen against the target's ideal views.

The facet-labelled measurement (:mod:`.measure`) sorts photons by the facet they leave
through, so it credits a pixel with light wherever that light lands. A viewer sees the
screen instead. This module compares the two views through the glasses, as binned on
the design screen by the tracer, with the views the target asks for:

* **Ideal views.** Pixel ``(r, c)`` of the target, with intensity I and disparity D,
  lights a box of ``p_s × h_row`` centred at ``x - D/2`` in the red view and at
  ``x + D/2`` in the cyan view (``D = x_cyan - x_red``, Eq. 3), with irradiance ``S I``
  in units of the direct sun behind the same filter (Eq. 7). The box is then blurred by
  the image of the sun's disc, a uniform disc of diameter ``z_h tan θ_sun`` (0.533° at
  z_h: 1.86 mm at 0.2 m).
* **Scale of the comparison.** Both views, measured and ideal, are smoothed by a
  Gaussian of σ = a quarter of that diameter (the sun disc's own rms radius), so that
  detail finer than the sun's blur, which no lens can put on the screen, and photon
  noise do not count. Statistics are taken over the image area (the target's pixel
  rectangle widened by half the largest |D| and the blur).
* **View metrics.** Pearson correlation, SSIM (:func:`skimage.metrics.structural_similarity`
  with the ideal view's data range) and the mean absolute error in units of the direct
  sun, per filter.
* **Disparity a viewer fuses.** OpenCV's semi-global block matcher
  (:func:`cv2.StereoSGBM_create`, red view = left eye) on both pairs of views, refined
  to sub-pixel precision by Lucas-Kanade steps on the window's squared difference
  (:func:`match_disparity`). Its block is ``2 B + 1`` bins and the refinement's Gaussian
  window has σ = B, B the screen bins per design pixel: it compares one pixel's worth
  of light, the finest detail the target has, whatever the screen's sampling. The
  disparity of the *target* in the red view's coordinates is the intensity-weighted D
  of the ideal red view. The matcher resolves a pixel only where the views have
  texture; the error of the measured views is taken on the pixels that the matcher
  resolves in the ideal views (like a viewer, a matcher has nothing to fuse on a blank
  wall), and the matcher's own error on the ideal views is reported beside it as the
  floor of the measurement. Bins where the red view mixes light of different target
  disparities (spread above :data:`MAX_DEPTH_MIX` of the range: depth edges, widened
  by the sun's blur) have no single target disparity and are left out of both.
* **The material's floor.** A prism's dispersion spreads each pixel's light over the
  landing places of the wavelengths its filter passes (Eqs. 1-2 at its facet angle);
  :func:`dispersed_ideal_views` puts that spread, weighted by sun × filter and centred
  where the design aims each filter's light, into the ideal views, and
  :func:`material_floor` reports the matcher's error on them. The rms spread is about
  ``σ_n / (n_cyan − n_red)`` of the disparity (σ_n the rms index of the filtered light):
  11 % and 34 % for the Wratten-shaped filters in PMMA, 1.3 % and 3.4 % for 10 nm
  band-pass filters.
* **The sun's image through a prism.** A prism images the sun's disc magnified: by
  ``m_x = cos α / (cos β cos²(β − α))`` across the row and ``m_y = 1 / cos(β − α)``
  along it (:func:`sun_image_magnification`, α the facet angle, ``sin β = n sin α``):
  3.77 and 1.19 at 40° in PMMA. :func:`ideal_views` with ``sun_image`` renders the
  views of a lens whose curved prisms focus each pixel's light at x ∓ D/2, spread by
  the sun's image through the prism (that ellipse to first order, skewed near the
  critical angle), and :func:`material_floor` reports the matcher's error on them too:
  the floor of a lens whose prisms are that steep.
* **Sampling.** A prism casts its pixel's light in a spot narrower than the pixel (its
  width grows with the intensity). With fewer than :data:`MIN_BINS_PER_PIXEL` bins per
  pixel the bins alias those spots and the matcher is biased even on a lens that puts
  every spot at x ∓ D/2 (``tests/test_screen.py`` shows it): ``metrics.json`` then
  carries ``sampling_warning``; trace with ``--supersample 4``.

OpenCV (``opencv-python-headless``) and scikit-image are imported only when the metrics
are computed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..errors import InputError

__all__ = [
    "ideal_views",
    "sun_blur_diameter",
    "sun_image_magnification",
    "smooth",
    "view_metrics",
    "match_disparity",
    "screen_metrics",
    "image_area",
    "depth_figure",
    "spectral_samples",
    "spectral_landing",
    "dispersed_ideal_views",
    "material_floor",
]


def sun_blur_diameter(screen_distance: float, sun_diameter: float) -> float:
    """Diameter of the sun's image on the screen, ``z_h tan θ_sun``, metres."""
    return float(screen_distance) * math.tan(float(sun_diameter))


def sun_image_magnification(alpha, n):
    """Magnification of the sun's image on the screen through a prism, across and along.

    A ray of the sun's disc, off the vertical by the small angles ``(u_x, u_y)``, enters
    the flat top (its tangential components divided by n), meets the facet, tilted by α
    about the y axis, at ``α + u_x / n`` inside and leaves at ``β + δβ`` (Snell:
    ``n sin α = sin β``, so ``δβ = u_x cos α / cos β``). The ray, ``β − α`` off the
    vertical, lands ``z tan(β − α + δβ)`` sideways: ``dx = z u_x cos α / (cos β
    cos²(β − α))``. Along y the facet keeps the tangential direction cosine ``u_y``,
    which lands ``dy = z u_y / cos(β − α)``. Against a vertical ray's ``(z u_x, z u_y)``
    the disc is stretched into an ellipse by

    ``m_x = cos α / (cos β cos²(β − α))``,  ``m_y = 1 / cos(β − α)``

    (1 and 1 at α = 0; 3.77 and 1.19 at 40° in PMMA, n = 1.489). The tracer's spots
    agree (``tests/test_screen.py``).

    Parameters
    ----------
    alpha : array_like
        Facet angles, radians (the sign does not matter).
    n : float or array_like
        Refractive index.

    Returns
    -------
    m_x, m_y : ndarray
        The magnifications (NaN where the light is totally reflected, ``n sin|α| ≥ 1``).

    Examples
    --------
    >>> import math
    >>> m_x, m_y = sun_image_magnification(math.radians(40.0), 1.489)
    >>> round(float(m_x), 2), round(float(m_y), 2)
    (3.77, 1.19)
    """
    a = np.abs(np.asarray(alpha, float))
    s = np.asarray(n, float) * np.sin(a)
    with np.errstate(invalid="ignore"):
        b = np.where(s < 1.0, np.arcsin(np.minimum(s, 1.0)), np.nan)
        c = np.cos(b - a)
        return np.cos(a) / (np.cos(b) * c * c), 1.0 / c


def _ellipse_kernel(dx_bins: float, dy_bins: float, oversample: int = 8) -> np.ndarray:
    """Normalised uniform ellipse of the given diameters in bins, area-sampled, odd-sized.

    Odd-sized and centred on its middle bin, so that a convolution with ``mode="same"``
    does not shift the image whichever way it is computed.
    """
    rx, ry = 0.5 * float(dx_bins), 0.5 * float(dy_bins)
    nx, ny = int(math.ceil(rx)), int(math.ceil(ry))
    # sub-sample centres across 2n + 1 bins, the middle bin centred on 0
    tx = (np.arange((2 * nx + 1) * oversample) + 0.5) / oversample - (nx + 0.5)
    ty = (np.arange((2 * ny + 1) * oversample) + 0.5) / oversample - (ny + 0.5)
    xx, yy = np.meshgrid(tx, ty)
    inside = ((xx / max(rx, 1e-12)) ** 2 + (yy / max(ry, 1e-12)) ** 2 <= 1.0).astype(float)
    k = inside.reshape(2 * ny + 1, oversample, 2 * nx + 1, oversample).sum(axis=(1, 3))
    if k.sum() == 0:  # smaller than a bin: no blur
        k = np.zeros((1, 1))
        k[0, 0] = 1.0
    return k / k.sum()


def _box_coverage(edges, starts, ends, values):
    """Integral of ``Σ_p v_p 1[a_p, b_p)`` over each bin between ``edges``, per bin width.

    Parameters
    ----------
    edges : ndarray of shape (B + 1,)
        Increasing bin edges, metres.
    starts, ends, values : ndarray of shape (P,)
        The boxes' left and right ends (metres) and heights.

    Returns
    -------
    ndarray of shape (B,)
        Mean height over each bin.
    """

    def ramp(points):
        # F(e) = Σ_{p: points_p < e} v_p (e - points_p), by sorting and cumulative sums
        order = np.argsort(points)
        pt = points[order]
        v = values[order]
        c0 = np.concatenate([[0.0], np.cumsum(v)])
        c1 = np.concatenate([[0.0], np.cumsum(v * pt)])
        k = np.searchsorted(pt, edges, side="left")
        return edges * c0[k] - c1[k]

    f = ramp(starts) - ramp(ends)
    return np.diff(f) / np.diff(edges)


def _box_coverage_rows(edges, starts, ends, values):
    """:func:`_box_coverage` of every row at once, for several value sets of the same boxes.

    Parameters
    ----------
    edges : ndarray of shape (B + 1,)
        Increasing bin edges, metres.
    starts, ends : ndarray of shape (R, P)
        Each row's boxes' left and right ends, metres.
    values : sequence of ndarray of shape (R, P)
        Heights of the boxes, one array per value set.

    Returns
    -------
    list of ndarray of shape (R, B)
        Mean height over each bin, per value set; row ``r`` is bit-identical to
        ``_box_coverage(edges, starts[r], ends[r], values[k][r])`` (the same sort, sums
        and search, row by row), at a fraction of the cost of a Python loop over rows.
    """
    n_rows = starts.shape[0]
    zero = np.zeros((n_rows, 1))
    width = np.diff(edges)

    def ramps(points):
        order = np.argsort(points, axis=1)
        n_p = order.shape[1]
        # gathers by flat index (np.take): the elements of take_along_axis, faster
        flat = (order + n_p * np.arange(n_rows)[:, None]).ravel()
        pt = np.take(points, flat).reshape(order.shape)
        k = np.stack([np.searchsorted(pt[r], edges, side="left") for r in range(n_rows)])
        k += (n_p + 1) * np.arange(n_rows)[:, None]
        out = []
        for vals in values:
            v = np.take(vals, flat).reshape(order.shape)
            c0 = np.concatenate([zero, np.cumsum(v, axis=1)], axis=1)
            c1 = np.concatenate([zero, np.cumsum(v * pt, axis=1)], axis=1)
            out.append(edges * np.take(c0, k) - np.take(c1, k))
        return out

    return [np.diff(fa - fb, axis=1) / width
            for fa, fb in zip(ramps(starts), ramps(ends), strict=True)]


def _disc_kernel(diameter_bins: float, oversample: int = 8) -> np.ndarray:
    """Normalised uniform disc of the given diameter in bins, area-sampled.

    Odd-sized and centred on its middle bin (:func:`_ellipse_kernel` with equal diameters).
    """
    return _ellipse_kernel(diameter_bins, diameter_bins, oversample)


class _ViewGrid(NamedTuple):
    """The target's pixels and the screen grid that the ideal views are rendered on."""

    xe: np.ndarray  # (Ws + 1,) bin edges across, metres
    cy: np.ndarray  # (Hs, H) coverage of each grid row by each image row
    px: np.ndarray  # (W,) pixel centres across, metres
    inten: np.ndarray  # (H, W) target intensity, 0 where inactive
    disp: np.ndarray  # (H, W) target disparity, metres, 0 where inactive
    active: np.ndarray  # (H, W) bool
    S: float  # overall intensity
    p_s: float  # pixel pitch, metres
    bin_x: float  # bin width, metres
    bin_y: float  # bin height, metres
    shape: tuple  # (Hs, Ws)


def _rows_mix(cy, v):
    """``cy @ v`` of the grid's row coverage ``cy`` (Hs, H) and image rows ``v`` (H, Ws).

    :func:`~anaglyph_caustics._kernels.spline.rows_mix`: summed in a fixed order, so the
    ideal views (and the screen metrics) have the same bits on every machine, whatever
    BLAS does.
    """
    from .._kernels.spline import rows_mix

    return rows_mix(cy, np.ascontiguousarray(v, dtype=np.float64))


def _view_grid(design, extent, grid_shape) -> _ViewGrid:
    """:class:`_ViewGrid` of ``design`` on the grid of ``extent`` (x0, x1, y0, y1) and shape."""
    x0, x1, y0, y1 = (float(v) for v in extent)
    hs, ws = (int(v) for v in grid_shape)
    sp = design.params.setup
    h_row = sp.pixel_height
    active = np.asarray(design.active, bool)
    ye = np.linspace(y1, y0, hs + 1)  # top to bottom
    # rows: coverage of each grid row by each image row (boxes of height h_row), all
    # image rows at once (:func:`_rows_mix` sums with it, row by row)
    py = np.asarray(design.pixel_y, float)[:, None]
    (cov,) = _box_coverage_rows(-ye, -(py + 0.5 * h_row), -(py - 0.5 * h_row),
                                (np.ones(py.shape),))
    cy = np.ascontiguousarray(cov.T)
    return _ViewGrid(
        xe=np.linspace(x0, x1, ws + 1), cy=cy, px=np.asarray(design.pixel_x, float),
        inten=np.where(active, np.asarray(design.target_intensity, float), 0.0),
        disp=np.where(active, np.asarray(design.target_disparity, float), 0.0),
        active=active, S=float(design.params.overall_intensity), p_s=float(sp.pixel_size),
        bin_x=(x1 - x0) / ws, bin_y=(y1 - y0) / hs, shape=(hs, ws))


#: Relative width of the classes of sun-image magnification that :func:`ideal_views`
#: blurs with one ellipse each (the diameters within ±2.5 % of each pixel's own).
SUN_IMAGE_STEP = 0.05


def ideal_views(design, extent, grid_shape, *, blur_diameter: float, spread: bool = False,
                sun_image=None, views_only: bool = False):
    """Render the target's red and cyan views on the screen grid, and its disparity there.

    Parameters
    ----------
    design : LensDesign
        Supplies ``target_intensity``, ``target_disparity``, ``active``, ``pixel_x``,
        ``pixel_y``, the pixel pitch and S.
    extent : tuple of float
        ``(x0, x1, y0, y1)`` of the grid, metres (row 0 at the top, y1).
    grid_shape : tuple of int
        ``(Hs, Ws)``.
    blur_diameter : float
        Diameter of the sun's image on the screen, metres (0: no blur).
    spread : bool
        Also return the spread of the target disparity within each bin of the red view.
    sun_image : dict, optional
        ``"red"`` and ``"cyan"``: each a pair ``(alpha, n)``, the facet angles (H, W) in
        radians and that filter's refractive index. The views are then those of a lens
        that focuses each pixel's light across its row at x ∓ D/2, as the curved
        profiles do (every piece aims at the pixel's centre): a line as tall as the row,
        blurred by the sun's image through the prism, the disc (angular diameter
        ``atan(blur_diameter / z_h)``) refracted by vector Snell's law at the top and
        the facet (:func:`sun_image_magnification` gives its widths to first order).
        Pixels go in classes of :data:`SUN_IMAGE_STEP` relative width in m_x (and of the
        sign of α), one image per class, at the class's mean |α|; FFT convolution.
        Default: the target's boxes, blurred by the disc.
    views_only : bool
        Return only ``red, cyan`` (with ``sun_image``, a third of the work).

    Returns
    -------
    red, cyan : ndarray of shape (Hs, Ws)
        Ideal views, units of the direct sun behind the same filter.
    disparity_red : ndarray of shape (Hs, Ws)
        Intensity-weighted target disparity of the light in the red view, metres (NaN
        where the red view is dark).
    spread_red : ndarray of shape (Hs, Ws)
        Only with ``spread``: the intensity-weighted standard deviation of the target
        disparity of the light in each bin of the red view, metres (NaN where dark). It is
        nonzero where light of different depths overlaps, at depth edges (occlusions and
        the sun's blur): there the target has no single disparity.
    """
    from scipy.ndimage import convolve

    g = _view_grid(design, extent, grid_shape)
    if sun_image is not None:
        z_h = float(design.screen_distance)
        red, cyan, red_d, red_d2 = _sun_image_views(
            g, sun_image, math.atan(blur_diameter / z_h), z_h, disparity=not views_only)
        if views_only:
            return red, cyan
        blur_diameter = 0.0  # applied, pixel by pixel
    else:
        S, inten, disp, p_s = g.S, g.inten, g.disp, g.p_s
        out = []
        for sign in (-1.0, 1.0):  # red at x - D/2, cyan at x + D/2
            c = g.px[None, :] + sign * 0.5 * disp
            a, b = c - 0.5 * p_s, c + 0.5 * p_s
            # the disparity-weighted light only of the red view, whose disparity is asked
            weights = ((S * inten, S * inten * disp, S * inten * disp ** 2) if sign < 0
                       else (S * inten,))
            out.append([_rows_mix(g.cy, v) for v in _box_coverage_rows(g.xe, a, b, weights)])
        (red, red_d, red_d2), (cyan,) = out
    if blur_diameter > 0:
        k = _disc_kernel(blur_diameter / g.bin_x)
        red, cyan = (convolve(v, k, mode="constant") for v in (red, cyan))
        if not views_only:
            red_d, red_d2 = (convolve(v, k, mode="constant") for v in (red_d, red_d2))
    if views_only:
        return red, cyan
    with np.errstate(invalid="ignore", divide="ignore"):
        lit = red > 1e-6 * max(float(red.max()), 1e-300)
        d_red = np.where(lit, red_d / red, np.nan)
        if not spread:
            return red, cyan, d_red
        s_red = np.where(lit, np.sqrt(np.maximum(red_d2 / red - d_red**2, 0.0)), np.nan)
    return red, cyan, d_red, s_red


def _sun_image_kernel(alpha: float, n: float, sun_diameter: float, z: float, bin_x: float,
                      bin_y: float, samples: int = 96) -> np.ndarray:
    """Render the sun's image on the screen through a planar facet, on the screen bins.

    The sun's disc (angular diameter ``sun_diameter``, uniform) is sampled on a polar grid
    of ``samples`` radii × ``2 samples`` angles of equal solid angle; each direction is
    refracted by vector Snell's law at the flat top and at the facet (tilted by ``alpha``
    about y, index ``n``) and landed ``z`` below it, relative to where the disc's centre
    lands; rays beyond the critical angle are dropped. The landings are deposited with
    bilinear weights into an odd-sized grid of bins centred on that landing, summing to
    1. To first order in the sun's radius this is the ellipse of
    :func:`sun_image_magnification`; near the critical angle it is skewed and peaked.
    """
    rho = 0.5 * float(sun_diameter)
    nr, na = int(samples), 2 * int(samples)
    r = rho * np.sqrt((np.arange(nr) + 0.5) / nr)  # equal areas of the disc
    th = 2.0 * np.pi * (np.arange(na) + 0.5) / na
    ux = (r[:, None] * np.cos(th)[None, :]).ravel()
    uy = (r[:, None] * np.sin(th)[None, :]).ravel()
    a = abs(float(alpha))

    def land(dx, dy):
        d = np.stack([dx, dy, -np.ones_like(dx)])
        d /= np.linalg.norm(d, axis=0)
        # the top: normal (0, 0, 1), from air into the glass
        eta = 1.0 / n
        ci = -d[2]  # cos of incidence against the upward normal
        ct = np.sqrt(1.0 - eta * eta * (1.0 - ci * ci))
        t = eta * d + (eta * ci - ct) * np.array([0.0, 0.0, 1.0])[:, None]
        # the facet: normal (sin a, 0, cos a) on the glass side, into the air
        nrm = np.array([math.sin(a), 0.0, math.cos(a)])[:, None]
        ci = -(nrm * t).sum(axis=0)
        k = 1.0 - n * n * (1.0 - ci * ci)
        ok = k > 0.0
        ct = np.sqrt(np.where(ok, k, 0.0))
        o = n * t + (n * ci - ct) * nrm
        return z * o[0] / -o[2], z * o[1] / -o[2], ok

    x0, y0, ok0 = land(np.zeros(1), np.zeros(1))
    if not ok0[0]:
        return np.ones((1, 1))
    x, y, ok = land(ux, uy)
    px = (x[ok] - x0[0]) / bin_x * (1.0 if alpha >= 0 else -1.0)
    py = -(y[ok] - y0[0]) / bin_y  # rows run downwards
    hx = int(math.ceil(np.abs(px).max())) + 1 if px.size else 1
    hy = int(math.ceil(np.abs(py).max())) + 1 if py.size else 1
    kern = np.zeros((2 * hy + 1, 2 * hx + 1))
    fx, fy = px + hx, py + hy
    ix, iy = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
    wx, wy = fx - ix, fy - iy
    for dy_, wy_ in ((0, 1.0 - wy), (1, wy)):
        for dx_, wx_ in ((0, 1.0 - wx), (1, wx)):
            np.add.at(kern, (iy + dy_, ix + dx_), wy_ * wx_)
    total = kern.sum()
    return kern / total if total > 0 else np.ones((1, 1))


def _sun_image_views(g, sun_image, sun_diameter, z, disparity=True):
    """:func:`ideal_views` of a focusing lens, blurred by the sun's image in each prism.

    Each pixel's light is focused across the row at x ∓ D/2 and as tall as its row.
    Returns the red and cyan views and, with ``disparity``, the red view's D- and
    D²-weighted light (else None for both).
    """
    from scipy.signal import fftconvolve

    inten, disp, active, cy, xe = g.inten, g.disp, g.active, g.cy, g.xe
    # a box a thousandth of a bin wide, as bright as the pixel's box is in all: the
    # pixel's light at one point across the row, area-sampled into the bins
    narrow = 1e-3 * g.bin_x
    gain = g.p_s / narrow
    out = []
    for name, sign in (("red", -1.0), ("cyan", 1.0)):
        alpha, n = sun_image[name]
        alpha = np.where(active, np.asarray(alpha, float), 0.0)
        m_x, _ = sun_image_magnification(alpha, n)
        ok = active & np.isfinite(m_x) & (inten > 0)
        # classes of equal log m_x (one |α| per class), apart for each sign of α
        step = np.floor(np.log(np.where(ok, m_x, 1.0)) / math.log1p(SUN_IMAGE_STEP) + 0.5)
        cls = np.where(ok, 2 * step.astype(np.int64) + (alpha < 0), -1).astype(np.int64)
        labels = np.unique(cls[ok])
        c = g.px[None, :] + sign * 0.5 * disp
        a, b = c - 0.5 * narrow, c + 0.5 * narrow
        vals = []
        for lab in labels:
            w = np.where(cls == lab, gain * g.S * inten, 0.0)
            vals.extend([w, w * disp, w * disp ** 2] if name == "red" and disparity else [w])
        rows = _box_coverage_rows(xe, a, b, vals) if vals else []
        per = 3 if name == "red" and disparity else 1
        acc = [np.zeros((cy.shape[0], xe.size - 1)) for _ in range(per)]
        for j, lab in enumerate(labels):
            sel = cls == lab
            a_g = float(np.mean(np.abs(alpha[sel]))) * (-1.0 if lab % 2 else 1.0)
            kern = _sun_image_kernel(a_g, float(n), sun_diameter, z, g.bin_x, g.bin_y)
            for q in range(per):
                acc[q] += fftconvolve(_rows_mix(cy, rows[per * j + q]), kern, mode="same")
        out.append(acc)
    # FFT rounding leaves ~1e-17 of either sign where there is no light; the weighted
    # disparity red_d has a sign of its own
    red, cyan = np.maximum(out[0][0], 0.0), np.maximum(out[1][0], 0.0)
    if not disparity:
        return red, cyan, None, None
    return red, cyan, out[0][1], np.maximum(out[0][2], 0.0)


def smooth(view, sigma_bins: float) -> np.ndarray:
    """Gaussian smoothing of a view by ``sigma_bins`` bins (zero outside the grid)."""
    from scipy.ndimage import gaussian_filter

    v = np.asarray(view, float)
    return gaussian_filter(v, sigma_bins, mode="constant") if sigma_bins > 0 else v


def view_metrics(measured, ideal, mask=None) -> dict:
    """Correlation, SSIM and mean absolute error of a view against its ideal.

    Parameters
    ----------
    measured, ideal : ndarray of shape (Hs, Ws)
        Views in the same units.
    mask : ndarray of shape (Hs, Ws), bool, optional
        Where to take the statistics (SSIM is computed on the bounding box of the mask).

    Returns
    -------
    dict
        ``correlation`` (Pearson), ``ssim``, ``mae`` (mean |measured − ideal|),
        ``mae_relative`` (``mae`` / mean ideal over the mask).
    """
    from skimage.metrics import structural_similarity

    from .measure import pearson

    m = np.asarray(measured, float)
    i = np.asarray(ideal, float)
    if m.shape != i.shape:
        raise InputError(f"views of shapes {m.shape} and {i.shape}; give views of one grid")
    sel = np.ones(m.shape, bool) if mask is None else np.asarray(mask, bool)
    rows, cols = np.nonzero(sel)
    if rows.size < 49:
        nan = float("nan")
        return {"correlation": nan, "ssim": nan, "mae": nan, "mae_relative": nan}
    box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
    rng = float(np.ptp(i[box])) or 1.0
    ssim = float(structural_similarity(m[box], i[box], data_range=rng))
    mae = float(np.mean(np.abs(m[sel] - i[sel])))
    mean_i = float(np.mean(i[sel]))
    return {
        "correlation": pearson(m, i, sel),
        "ssim": ssim,
        "mae": mae,
        "mae_relative": mae / mean_i if mean_i > 0 else float("nan"),
    }


def _to_u8(view, scale):
    return np.clip(np.rint(np.asarray(view, float) * (255.0 / scale)), 0, 255).astype(np.uint8)


def match_disparity(left, right, *, max_disparity: float, block_size: int = 5,
                    refine_iterations: int = 5, scale=None, window_sigma=None):
    """Disparity ``x_right − x_left`` in bins by semi-global matching with sub-pixel refinement.

    OpenCV's SGBM (:func:`cv2.StereoSGBM_create`, full 8-direction mode, its own
    parabolic sub-pixel step, left-right check of one bin) gives a disparity per left
    pixel; then Lucas-Kanade steps minimise the squared difference
    ``Σ_window (L(x) − R(x + d))²`` over d in a window of ``block_size`` bins (R sampled
    by cubic interpolation), which removes the quarter-pixel bias of the parabola.
    Pixels whose refinement moves more than one bin from SGBM's value, or where the
    window has no gradient, are left unresolved.

    Parameters
    ----------
    left, right : ndarray of shape (Hs, Ws)
        The views of the left (red) and right (cyan) eye, non-negative.
    max_disparity : float
        Largest |disparity| expected, bins.
    block_size : int
        Odd window size, bins.
    refine_iterations : int
        Lucas-Kanade steps.
    scale : float, optional
        View value mapped to 255 for the matcher (default: the 99.5th percentile of
        both views).
    window_sigma : float, optional
        σ of the Gaussian window of the sub-pixel refinement, bins (default
        ``block_size / 4``).

    Returns
    -------
    disparity : ndarray of shape (Hs, Ws)
        ``x_right − x_left`` in bins (the project's sign: negative = in front of the
        screen), NaN where unresolved.
    """
    import cv2
    from scipy.ndimage import gaussian_filter, spline_filter

    from .._kernels.spline import refine_step, refine_terms

    L = np.asarray(left, float)
    R = np.asarray(right, float)
    if L.shape != R.shape or L.ndim != 2:
        raise InputError(f"stereo views of shapes {L.shape} and {R.shape}; give two 2-D views")
    if scale is None:
        scale = float(np.percentile(np.concatenate([L.ravel(), R.ravel()]), 99.5))
    if not scale > 0:
        return np.full(L.shape, np.nan)
    md = int(math.ceil(abs(float(max_disparity)))) + 2
    num = 16 * int(math.ceil((2 * md + 1) / 16.0))
    bs = int(block_size) | 1
    sgbm = cv2.StereoSGBM_create(
        minDisparity=-(num // 2), numDisparities=num, blockSize=bs,
        P1=8 * bs * bs, P2=32 * bs * bs, disp12MaxDiff=1, uniquenessRatio=5,
        speckleWindowSize=0, speckleRange=0, mode=cv2.STEREO_SGBM_MODE_HH,
    )
    pad = num  # room for the disparity search at the left edge
    lu = cv2.copyMakeBorder(_to_u8(L, scale), 0, 0, pad, pad, cv2.BORDER_CONSTANT, value=0)
    ru = cv2.copyMakeBorder(_to_u8(R, scale), 0, 0, pad, pad, cv2.BORDER_CONSTANT, value=0)
    raw = sgbm.compute(lu, ru).astype(float)[:, pad:-pad] / 16.0
    valid = raw > (-(num // 2) - 1 + 0.5)
    d0 = np.where(valid, -raw, np.nan)  # OpenCV: x_right = x_left - disp
    # Lucas-Kanade refinement of d on the squared difference over the window
    Ls, Rs = L / scale, R / scale
    # the cubic spline's coefficients once (map_coordinates would filter R on every call;
    # in "constant" mode it filters the unpadded view exactly so)
    Rc = spline_filter(Rs, 3, output=np.float64, mode="constant")
    d = np.where(valid, d0, 0.0)
    ok = valid.copy()
    ws_ = bs / 4.0 if window_sigma is None else float(window_sigma)
    num, den = np.empty(L.shape), np.empty(L.shape)
    for _ in range(int(refine_iterations)):
        # e = L - R(x + d) and the slope g of R by central differences over ±0.1 bin (R
        # the numbers of scipy.ndimage.map_coordinates(Rc, ..., order=3, mode="constant",
        # prefilter=False)): e g and g² at every pixel, then their window sums
        refine_terms(Rc, Ls, d, 0.1, num, den)
        num_w = gaussian_filter(num, ws_, mode="constant")
        den_w = gaussian_filter(den, ws_, mode="constant")
        # d += clip(num_w / den_w, ±0.5) where the window has a gradient; unresolved where not
        refine_step(num_w, den_w, 1e-8, 0.5, d, ok)
    ok &= np.abs(d - np.where(valid, d0, 0.0)) <= 1.0
    return np.where(ok, d, np.nan)


#: Largest spread of the target disparity within a bin of the red view, as a fraction of
#: the range, at which the target still has one disparity there (see :func:`screen_metrics`).
MAX_DEPTH_MIX = 0.05

#: Fewest screen bins per design pixel along x at which the views resolve the pixel's spot.
MIN_BINS_PER_PIXEL = 4


def screen_ideal_views(design, extent, grid_shape, *, sun_diameter: float) -> tuple:
    """Render the ideal views that :func:`screen_metrics` compares a lens's views with.

    :func:`ideal_views` of ``design`` on the grid, blurred by the sun's image at the design
    distance (:func:`sun_blur_diameter`), with the spread of the red view's disparity.

    Parameters
    ----------
    design : LensDesign
    extent : tuple of float
        ``(x0, x1, y0, y1)`` of the grid, metres.
    grid_shape : tuple of int
        ``(Hs, Ws)``.
    sun_diameter : float
        Angular diameter of the sun, radians.

    Returns
    -------
    tuple of 4 ndarray of shape (Hs, Ws)
        ``red, cyan, disparity_red, spread_red`` (see :func:`ideal_views`).
    """
    blur = sun_blur_diameter(float(design.screen_distance), sun_diameter)
    return ideal_views(design, extent, tuple(grid_shape), blur_diameter=blur, spread=True)


def image_area(design, extent, grid_shape, disparity_range: float, blur: float) -> np.ndarray:
    """Bins of the grid in the image area, where :func:`screen_metrics` takes its statistics.

    The target's pixel rectangle widened across by half the largest |D|
    (``disparity_range``, metres) and the sun's blur diameter ``blur`` (metres), and
    along by the blur.

    Returns
    -------
    ndarray of shape (Hs, Ws), bool
    """
    x0, x1, y0, y1 = (float(v) for v in extent)
    hs, ws = (int(v) for v in grid_shape)
    bin_x = (x1 - x0) / ws
    sp = design.params.setup
    px, py = np.asarray(design.pixel_x), np.asarray(design.pixel_y)
    grow = 0.5 * disparity_range + blur
    xc = x0 + (np.arange(ws) + 0.5) * bin_x
    yc = y1 - (np.arange(hs) + 0.5) * (y1 - y0) / hs
    inx = (xc >= px.min() - 0.5 * sp.pixel_size - grow) & (xc <= px.max() + 0.5 * sp.pixel_size
                                                           + grow)
    iny = (yc >= py.min() - 0.5 * sp.pixel_height - blur) & (
        yc <= py.max() + 0.5 * sp.pixel_height + blur)
    return iny[:, None] & inx[None, :]


def screen_metrics(view_red, view_cyan, design, extent, *, sun_diameter: float,
                   block_size=None, smoothing: float = 0.25,
                   max_depth_mix: float = MAX_DEPTH_MIX, ideal=None) -> tuple:
    """All screen-space metrics of the measured views of a lens (see the module notes).

    Parameters
    ----------
    view_red, view_cyan : ndarray of shape (Hs, Ws)
        Measured views on the design screen, units of the direct sun behind each filter.
    design : LensDesign
        The target (intensity, disparity, active pixels, grid of pixels, S).
    extent : tuple of float
        ``(x0, x1, y0, y1)`` of the views' grid, metres.
    sun_diameter : float
        Angular diameter of the sun, radians.
    block_size : int, optional
        The matcher's block, bins (odd). Default ``2 B + 1`` with ``B = p_s / bin`` the
        bins per design pixel, and the sub-pixel refinement's Gaussian window σ = B: the
        matcher compares one design pixel's worth of light, the finest detail the target
        has, whatever the screen's sampling.
    smoothing : float
        σ of the Gaussian that both views are smoothed with, as a fraction of the sun's
        blur diameter (default 1/4, the disc's rms radius per axis).
    max_depth_mix : float
        Bins of the red view whose light mixes target disparities with a spread above
        this fraction of the range (depth edges, blurred by the sun) have no single
        target disparity and are not counted (default :data:`MAX_DEPTH_MIX`).
    ideal : tuple of 4 ndarray, optional
        :func:`screen_ideal_views` of the same design, extent, grid and sun, if already
        rendered (default: rendered here).

    Returns
    -------
    metrics : dict
        JSON-ready: ``view_correlation`` {red, cyan}, ``view_ssim`` {red, cyan},
        ``view_mae`` {red, cyan}, ``view_mae_relative`` {red, cyan},
        ``disparity_error_fraction_of_range`` {mean, p95, max, count, median},
        ``matcher_floor_fraction_of_range`` {mean, p95, max, count, median},
        ``matched_fraction`` (pixels resolved in the measured views among those
        resolved in the ideal ones), ``blur_diameter_m``, ``smoothing_sigma_m``,
        ``bins_per_pixel`` (screen bins per design pixel along x; below
        :data:`MIN_BINS_PER_PIXEL` the bins alias the spots, narrower than a pixel, that
        the prisms cast, and ``sampling_warning`` says so), ``depth_mixed_fraction``
        (lit bins left out as depth edges), ``matcher`` (what was run).
    maps : dict of ndarray of shape (Hs, Ws)
        ``ideal_red``, ``ideal_cyan``, ``target_disparity`` (red-view coordinates,
        fraction of range), ``ideal_disparity`` and ``perceived_disparity`` (the
        matcher's, fraction of range, NaN where unresolved).
    """
    from .measure import error_stats

    red = np.asarray(view_red, float)
    cyan = np.asarray(view_cyan, float)
    if red.shape != cyan.shape or red.ndim != 2:
        raise InputError(f"views of shapes {red.shape} and {cyan.shape}; give two 2-D views")
    hs, ws = red.shape
    x0, x1, y0, y1 = (float(v) for v in extent)
    bin_x = (x1 - x0) / ws
    z_h = float(design.screen_distance)
    blur = sun_blur_diameter(z_h, sun_diameter)
    if ideal is None:
        ideal = screen_ideal_views(design, extent, (hs, ws), sun_diameter=sun_diameter)
    i_red, i_cyan, d_red, mix_red = ideal
    sigma = float(smoothing) * blur / bin_x
    m_red, m_cyan, s_red, s_cyan = (smooth(v, sigma) for v in (red, cyan, i_red, i_cyan))

    active = np.asarray(design.active, bool)
    d_t = np.asarray(design.target_disparity, float)
    rng = float(np.max(np.abs(d_t[active]))) if active.any() else 0.0
    sp = design.params.setup
    area = image_area(design, extent, (hs, ws), rng, blur)
    vm = {"red": view_metrics(m_red, s_red, area), "cyan": view_metrics(m_cyan, s_cyan, area)}

    # disparity by the matcher, in bins → metres → fraction of range
    max_bins = rng / bin_x
    scale = float(np.percentile(np.concatenate([s_red[area], s_cyan[area]]), 99.5)) \
        if area.any() else None
    scale = scale if scale and scale > 0 else None
    bpp = float(sp.pixel_size) / bin_x
    bs = (2 * max(int(round(bpp)), 1) + 1) if block_size is None else int(block_size) | 1
    sigma_w = max(bpp, 1.0) if block_size is None else None
    def matched(left, right):
        return bin_x * match_disparity(left, right, max_disparity=max_bins, scale=scale,
                                       block_size=bs, window_sigma=sigma_w)

    # the two pairs are independent: matched side by side (OpenCV's matcher, the spline
    # kernel and SciPy's filters, most of the time, release the GIL); the same numbers
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1) as pool:
        ideal_job = pool.submit(matched, s_red, s_cyan)
        d_meas = matched(m_red, m_cyan)
        d_ideal = ideal_job.result()
    inv = 1.0 / rng if rng > 0 else float("nan")
    lit_all = np.isfinite(d_red) & (s_red > 0.05 * (scale or 1.0)) & area
    # one target disparity per bin: not where the light of different depths overlaps
    lit = lit_all & (mix_red <= float(max_depth_mix) * rng)
    resolved = lit & np.isfinite(d_ideal)
    got = resolved & np.isfinite(d_meas)
    err = (d_meas - d_red) * inv
    floor = (d_ideal - d_red) * inv
    def stats(e, mask):
        out = error_stats(e, mask)
        v = np.abs(e[mask & np.isfinite(e)])
        out["median"] = float(np.median(v)) if v.size else float("nan")
        return out

    metrics = {
        "view_correlation": {k: v["correlation"] for k, v in vm.items()},
        "view_ssim": {k: v["ssim"] for k, v in vm.items()},
        "view_mae": {k: v["mae"] for k, v in vm.items()},
        "view_mae_relative": {k: v["mae_relative"] for k, v in vm.items()},
        "disparity_error_fraction_of_range": stats(err, got),
        "matcher_floor_fraction_of_range": stats(floor, resolved),
        "matched_fraction": float(got.sum() / resolved.sum()) if resolved.any()
        else float("nan"),
        "disparity_range_m": rng,
        "blur_diameter_m": blur,
        "smoothing_sigma_m": sigma * bin_x,
        "bins_per_pixel": bpp,
        "depth_mixed_fraction": float(1.0 - lit.sum() / lit_all.sum()) if lit_all.any()
        else float("nan"),
        "matcher": f"OpenCV StereoSGBM (HH mode, {bs}-bin blocks, left = red view) + "
        "Lucas-Kanade sub-pixel refinement (Gaussian window σ = "
        f"{(bs / 4.0 if sigma_w is None else sigma_w):.3g} bins); errors on the bins it "
        "resolves in the ideal views, depth edges left out",
    }
    if bpp < MIN_BINS_PER_PIXEL - 1e-9:
        metrics["sampling_warning"] = (
            f"{bpp:.3g} screen bins per pixel: the bins alias the prisms' spots and bias "
            f"the matcher; trace with supersample >= {MIN_BINS_PER_PIXEL}")
    maps = {
        "ideal_red": i_red,
        "ideal_cyan": i_cyan,
        "target_disparity": np.where(lit, d_red * inv, np.nan),
        "ideal_disparity": np.where(resolved, d_ideal * inv, np.nan),
        "perceived_disparity": np.where(lit & np.isfinite(d_meas), d_meas * inv, np.nan),
    }
    return metrics, maps


def depth_figure(arrays, path):
    """Write the perceived-depth figure: target, matcher floor, perceived, error (PNG).

    Parameters
    ----------
    arrays : dict
        ``screen_target_disparity``, ``screen_ideal_disparity``,
        ``screen_perceived_disparity`` (Hs, Ws), fractions of the range.
    path : str or Path
        The PNG to write.
    """
    from . import colour as col
    from .figures import error_figure

    t = np.asarray(arrays["screen_target_disparity"], float)
    panels = (
        (t, "target disparity in the red view", "PuOr_r", 1.0),
        (arrays["screen_ideal_disparity"], "matcher on the ideal views (floor)", "PuOr_r", 1.0),
        (arrays["screen_perceived_disparity"], "matcher on the traced views (perceived)",
         "PuOr_r", 1.0),
        (np.asarray(arrays["screen_perceived_disparity"], float) - t,
         "perceived - target", "RdBu_r", 0.5),
    )
    # drawn with Pillow, as error_maps.png: importing matplotlib would cost most of a second
    img = error_figure([(v, f"{title} (fraction of range)", cmap, lim)
                        for v, title, cmap, lim in panels])
    col.write_png(path, img.astype(float) / 255.0)


# --- the material's floor: ideal views with the spread of the filters' bands -----------

#: Equal-weight wavelength samples per filter that :func:`spectral_samples` takes from a
#: continuous spectrum (quantiles of the filtered light's distribution).
DISPERSION_SAMPLES = 48


def spectral_samples(wavelengths, weights, *, samples: int = DISPERSION_SAMPLES):
    """Wavelengths and weights that represent the light behind one filter.

    A continuous spectrum (more lit wavelengths than ``samples``) is represented by the
    midpoint quantiles ``(k + 1/2) / samples`` of its cumulative distribution, each of
    weight ``1 / samples``; a few discrete wavelengths (the tracer's monochromatic
    passes) are kept as they are.

    Parameters
    ----------
    wavelengths : ndarray of shape (L,)
        Increasing vacuum wavelengths, metres.
    weights : ndarray of shape (L,)
        Non-negative spectral weights (source power × filter transmittance).
    samples : int
        Samples taken from a continuous spectrum.

    Returns
    -------
    (ndarray of shape (K,), ndarray of shape (K,))
        Wavelengths (metres) and weights summing to 1; both empty if no light passes.
    """
    wl = np.asarray(wavelengths, float)
    w = np.clip(np.asarray(weights, float), 0.0, None)
    if wl.shape != w.shape or wl.ndim != 1 or wl.size < 1:
        raise InputError("give spectral weights as one array per wavelength, of one shape")
    if not w.sum() > 0:  # a filter that passes none of the light
        return np.zeros(0), np.zeros(0)
    lit = w > 0
    if lit.sum() <= int(samples):
        return wl[lit], w[lit] / w[lit].sum()
    # the cumulative distribution of a piecewise-constant density on the grid's cells
    edges = np.concatenate([[wl[0] - 0.5 * (wl[1] - wl[0])], 0.5 * (wl[1:] + wl[:-1]),
                            [wl[-1] + 0.5 * (wl[-1] - wl[-2])]])
    cdf = np.concatenate([[0.0], np.cumsum(w)]) / w.sum()
    q = (np.arange(int(samples)) + 0.5) / int(samples)
    return np.interp(q, cdf, edges), np.full(int(samples), 1.0 / int(samples))


def spectral_landing(design, wavelengths, weights):
    """Where each prism sends each wavelength of one filter's light (Eqs. 1-2).

    The centre ray of pixel ``(r, c)``'s facet (angle α, width w_p) lands
    ``Δx_λ = sign(α) z_c tan(asin(n(λ) sin|α|) − |α|)`` sideways of the facet centre,
    ``z_c = z_h + (w_p/2) tan|α|`` (Fig. 8a), with n(λ) the design's material. Light of
    a wavelength that meets the facet beyond its critical angle is totally reflected and
    gets weight 0.

    Parameters
    ----------
    design : LensDesign
        Supplies ``alpha``, ``prism_width``, ``active``, the screen distance and material.
    wavelengths, weights : ndarray of shape (K,)
        The filter's light (:func:`spectral_samples`), metres and weights.

    Returns
    -------
    shift : ndarray of shape (H, W, K)
        Δx_λ, metres (0 where the light does not leave).
    weight : ndarray of shape (H, W, K)
        The samples' weights, 0 where totally reflected or the pixel is inactive.
    centroid, variance : ndarray of shape (H, W)
        Weighted mean of Δx_λ (metres) and its weighted variance (m²); NaN where no light
        leaves.
    """
    mat = design.params.material
    n = np.asarray(mat.refractive_index(np.asarray(wavelengths, float), check=False), float)
    wts = np.asarray(weights, float)
    active = np.asarray(design.active, bool)
    alpha = np.where(active, np.asarray(design.alpha, float), 0.0)
    a = np.abs(alpha)[..., None]
    z_c = float(design.screen_distance) + 0.5 * np.where(
        active, np.asarray(design.prism_width, float), 0.0)[..., None] * np.tan(a)
    s = n[None, None, :] * np.sin(a)
    leaves = (s < 1.0) & active[..., None]
    beta = np.arcsin(np.where(leaves, s, 0.0))
    shift = np.where(leaves, np.sign(alpha)[..., None] * z_c * np.tan(beta - a), 0.0)
    weight = np.where(leaves, wts[None, None, :], 0.0)
    tot = weight.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.where(tot > 0, (weight * shift).sum(axis=-1) / tot, np.nan)
        variance = np.where(
            tot > 0, (weight * (shift - centroid[..., None]) ** 2).sum(axis=-1) / tot, np.nan)
    return shift, weight, centroid, variance


def dispersed_ideal_views(design, extent, grid_shape, *, blur_diameter: float, spectra):
    """Render the ideal views with the spread that every prism of the material gives.

    :func:`ideal_views` puts pixel ``(r, c)``'s light, behind each filter, in one box at
    ``x ∓ D/2``. A prism cannot: its dispersion sends each wavelength λ the filter passes
    to its own place, ``Δx_λ`` (:func:`spectral_landing`, Eqs. 1-2 with the pixel's own
    facet angle). Here the box is spread over those places, each with the weight of its
    light (sun spectrum × filter transmittance, the tracer's channel weights), and moved
    so that the filtered centroid lies at ``x ∓ D/2``, where the design aims it. The sun's
    blur is then applied as in :func:`ideal_views`. Any lens of this material seen
    through these filters casts at best these views.

    Parameters
    ----------
    design : LensDesign
        As for :func:`ideal_views`, and ``alpha``, ``prism_width``, the material.
    extent, grid_shape, blur_diameter
        As for :func:`ideal_views`.
    spectra : dict
        ``"red"`` and ``"cyan"``: each a pair ``(wavelengths, weights)`` of arrays of
        shape (K,) (:func:`spectral_samples`).

    Returns
    -------
    red, cyan : ndarray of shape (Hs, Ws)
        Dispersed ideal views, units of the direct sun behind the same filter.
    spread : dict
        ``"red"``, ``"cyan"``: ndarray of shape (H, W), the rms spread of each pixel's
        filtered light by dispersion, metres (NaN where inactive).
    """
    from scipy.ndimage import convolve

    g = _view_grid(design, extent, grid_shape)
    hs, ws = g.shape
    active, inten, disp, p_s = g.active, g.inten, g.disp, g.p_s
    views, spread = [], {}
    for name, sign in (("red", -1.0), ("cyan", 1.0)):
        wl, wt = spectra[name]
        if len(wl) == 0:  # the filter passes nothing: a dark view
            views.append(np.zeros((hs, ws)))
            spread[name] = np.full(active.shape, np.nan)
            continue
        shift, weight, centroid, var = spectral_landing(design, wl, wt)
        spread[name] = np.where(active, np.sqrt(var), np.nan)
        offset = shift - np.nan_to_num(centroid)[..., None]
        c = (g.px[None, :] + sign * 0.5 * disp)[..., None] + offset  # (H, W, K)
        h, w, k = c.shape
        (v,) = _box_coverage_rows(g.xe, (c - 0.5 * p_s).reshape(h, w * k),
                                  (c + 0.5 * p_s).reshape(h, w * k),
                                  ((g.S * inten)[..., None] * weight).reshape(h, w * k)[None])
        views.append(_rows_mix(g.cy, v))
    red, cyan = views
    if blur_diameter > 0:
        kern = _disc_kernel(blur_diameter / g.bin_x)
        red, cyan = (convolve(v, kern, mode="constant") for v in (red, cyan))
    return red, cyan, spread


def _abs_stats(e, mask):
    """:func:`.measure.error_stats` of ``e`` over ``mask`` with the median of ``|e|``."""
    from .measure import error_stats

    out = error_stats(e, mask)
    v = np.abs(e[mask & np.isfinite(e)])
    out["median"] = float(np.median(v)) if v.size else float("nan")
    return out


def _finite_mean(v) -> float:
    """Mean of the finite entries of ``v``; NaN if there are none."""
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def material_floor(screen, maps, design, extent, *, sun_diameter: float, spectra) -> tuple:
    """Match the dispersed ideal views, and those blurred by the sun's image in each prism.

    The floors of the error that the material and the prisms' steepness set.

    Parameters
    ----------
    screen, maps : dict
        What :func:`screen_metrics` returned for the traced views (its ``maps`` give the
        target disparity, the pixels the matcher resolves on the ideal views and the
        perceived disparity; ``screen`` the range, smoothing and block).
    design : LensDesign
    extent : tuple of float
        ``(x0, x1, y0, y1)`` of the views' grid, metres.
    sun_diameter : float
        Angular diameter of the sun, radians.
    spectra : dict
        ``"red"``, ``"cyan"``: ``(wavelengths, weights)`` of the light behind each filter
        (:func:`spectral_samples` of the tracer's source spectrum × filter).

    Returns
    -------
    metrics : dict
        JSON-ready, to be merged into ``screen``:
        ``disparity_floor_dispersed_fraction_of_range``
        {mean, p95, max, count, median} (the matcher on :func:`dispersed_ideal_views`
        against the target, on the bins it resolves in the ideal views and in these),
        ``disparity_error_on_dispersed_pixels_fraction_of_range`` (the traced error on
        the bins resolved in both and in the traced views),
        ``disparity_floor_dispersed_on_same_pixels_fraction_of_range`` (the dispersed
        floor on those bins), ``disparity_error_above_dispersed_floor`` (difference of their means),
        ``perceived_vs_dispersed_fraction_of_range`` (traced perceived disparity minus
        the matcher's on the dispersed views), ``dispersion_rms_fraction_of_range``
        {red, cyan} (mean rms spread of a pixel's filtered light, Eqs. 1-2); the same
        for the ideal views blurred by the sun's image through each prism
        (:func:`ideal_views` with ``sun_image``, no dispersion):
        ``disparity_floor_sun_image_fraction_of_range``,
        ``disparity_error_on_sun_image_pixels_fraction_of_range``,
        ``disparity_floor_sun_image_on_same_pixels_fraction_of_range``,
        ``disparity_error_above_sun_image_floor``, ``sun_image_matched_fraction``, and
        ``sun_image_magnification`` (``{red,cyan}_{x,y}_{mean,max}``: the magnification
        of :func:`sun_image_magnification`, its mean weighted by the target intensity).
    maps : dict of ndarray of shape (Hs, Ws)
        ``dispersed_red``, ``dispersed_cyan`` (the dispersed ideal views) and
        ``dispersed_disparity`` (the matcher on them, fraction of the range);
        ``sun_image_red``, ``sun_image_cyan`` and ``sun_image_disparity`` likewise.
    """
    red_t = np.asarray(maps["target_disparity"], float)
    hs, ws = red_t.shape
    x0, x1, y0, y1 = (float(v) for v in extent)
    bin_x = (x1 - x0) / ws
    blur = sun_blur_diameter(float(design.screen_distance), sun_diameter)
    d_red, d_cyan, spread = dispersed_ideal_views(design, extent, (hs, ws),
                                                  blur_diameter=blur, spectra=spectra)
    sigma = float(screen["smoothing_sigma_m"]) / bin_x
    rng = float(screen["disparity_range_m"])
    inv = 1.0 / rng if rng > 0 else float("nan")
    lit = np.isfinite(red_t)
    bpp = float(screen["bins_per_pixel"])
    bs = 2 * max(int(round(bpp)), 1) + 1  # as screen_metrics' default block

    def matched(v_red, v_cyan):  # the matcher as screen_metrics runs it, fraction of range
        s_red, s_cyan = smooth(v_red, sigma), smooth(v_cyan, sigma)
        vals = np.concatenate([s_red[lit], s_cyan[lit]])
        scale = float(np.percentile(vals, 99.5)) if vals.size else 0.0
        return inv * bin_x * match_disparity(
            s_red, s_cyan, max_disparity=rng / bin_x, scale=scale if scale > 0 else None,
            block_size=bs, window_sigma=max(bpp, 1.0))

    d_disp = matched(d_red, d_cyan)
    resolved = np.isfinite(np.asarray(maps["ideal_disparity"], float))
    perceived = np.asarray(maps["perceived_disparity"], float)
    both = resolved & np.isfinite(d_disp)
    common = both & np.isfinite(perceived)
    floor = d_disp - red_t
    err = perceived - red_t
    e_c, f_c = _abs_stats(err, common), _abs_stats(floor, common)
    active = np.asarray(design.active, bool)
    # the sun's image through each prism (its own index per filter)
    alpha = np.where(active, design.alpha, 0.0)
    idx = {"red": float(design.n_red), "cyan": float(design.n_cyan)}
    mag = {k: sun_image_magnification(alpha, n) for k, n in idx.items()}
    i_red, i_cyan = ideal_views(design, extent, (hs, ws), blur_diameter=blur,
                                sun_image={k: (alpha, n) for k, n in idx.items()},
                                views_only=True)
    si_disp = matched(i_red, i_cyan)
    si_both = resolved & np.isfinite(si_disp)
    si_common = si_both & np.isfinite(perceived)
    si_floor = si_disp - red_t
    e_s, f_s = _abs_stats(err, si_common), _abs_stats(si_floor, si_common)
    # each pixel's magnification weighted by its light
    w = np.where(active, np.asarray(design.target_intensity, float), 0.0)
    m_stats = {}
    for k, (m_x, m_y) in mag.items():
        ok = active & np.isfinite(m_x) & (w > 0)
        for axis, m in (("x", m_x), ("y", m_y)):
            m_stats[f"{k}_{axis}_mean"] = (float(np.sum(w[ok] * m[ok]) / np.sum(w[ok]))
                                          if ok.any() else float("nan"))
            m_stats[f"{k}_{axis}_max"] = float(m[ok].max()) if ok.any() else float("nan")
    metrics = {
        "disparity_floor_dispersed_fraction_of_range": _abs_stats(floor, both),
        "disparity_error_on_dispersed_pixels_fraction_of_range": e_c,
        "disparity_floor_dispersed_on_same_pixels_fraction_of_range": f_c,
        "disparity_error_above_dispersed_floor": e_c["mean"] - f_c["mean"],
        "perceived_vs_dispersed_fraction_of_range": _abs_stats(perceived - d_disp, common),
        "dispersed_matched_fraction": float(both.sum() / resolved.sum()) if resolved.any()
        else float("nan"),
        "dispersion_rms_fraction_of_range": {
            k: _finite_mean(v[active]) * inv for k, v in spread.items()},
        "dispersion_samples": {k: int(len(v[0])) for k, v in spectra.items()},
        "disparity_floor_sun_image_fraction_of_range": _abs_stats(si_floor, si_both),
        "disparity_error_on_sun_image_pixels_fraction_of_range": e_s,
        "disparity_floor_sun_image_on_same_pixels_fraction_of_range": f_s,
        "disparity_error_above_sun_image_floor": e_s["mean"] - f_s["mean"],
        "sun_image_matched_fraction": float(si_both.sum() / resolved.sum())
        if resolved.any() else float("nan"),
        "sun_image_magnification": m_stats,
    }
    out_maps = {"dispersed_red": d_red, "dispersed_cyan": d_cyan,
                "dispersed_disparity": np.where(both, d_disp, np.nan),
                "sun_image_red": i_red, "sun_image_cyan": i_cyan,
                "sun_image_disparity": np.where(si_both, si_disp, np.nan)}
    return metrics, out_maps
