"""Measured intensity, disparity and parallax per pixel from the tracer's labelled moments.

The tracer labels every photon that leaves the lens directly (no internal reflection on
the way) by the facet it leaves through, i.e. by the pixel ``(r, c)`` that facet serves,
and accumulates, for three weights ``w`` — energy, energy·T_red(λ), energy·T_cyan(λ) —
and for every screen ``s`` the moments ``[Σw, Σw·x, Σw·y, Σw·x²]`` of the landing points
(``TraceResult.label_moments``, shape (S, H, W, 3, 4)). From them:

* **Intensity** of pixel ``(r, c)``: the energy that leaves through its facet divided by
  the energy that a pixel-sized patch ``p_s × h_row`` of the screen receives from the
  direct sun, and divided by the overall intensity S. The design predicts exactly this:
  the facet passes ``w_p c_t`` of the sun's light per unit length against ``p_s`` for the
  patch, so the ratio is ``w_p c_t / p_s = I_o S`` (Eq. 7) and the measured value divided
  by S compares with ``designed_intensity`` I_o and ``target_intensity`` I.
* **Disparity** (Eq. 3, ``d = x_cyan − x_red``): the x-centroid of the light behind the
  cyan filter minus that behind the red filter, ``Σw_c x / Σw_c − Σw_r x / Σw_r``. Ghost
  photons (internally reflected before leaving) are not labelled and so do not enter.
  A pixel is *valid* if each filtered centroid rests on at least ``min_photons``
  effective photons (default 2, the fewest that give a centroid a variance): Kish's
  effective sample size of the T-weighted mean, ``k n`` with ``k = E[T]²/E[T²]`` over
  the photons' spectrum and n the photons through the facet, or without ``k`` the
  filtered energy / energy per photon (a lower bound). Its standard error is
  ``sqrt(σ_c²/n_c + σ_r²/n_r)``, σ² the spot's variance from the second moments with
  Bessel's correction ``n/(n − 1)``. A spot seen through fewer than
  :data:`SPOT_VARIANCE_PHOTONS` photons has too few samples for its own variance to be
  trusted (two photons can land together by chance): its σ² is taken as at least the 5th
  percentile of the variances of the spots measured with that many, so that a
  dark pixel's standard error is not understated. The standard error, not a photon
  count, says how well each pixel is measured.
* **Parallax motion** (§3.1): the least-squares slope of the unfiltered x-centroid against
  the screen distance over all screens, ``dx̄/dz`` (dimensionless), comparable with
  ``designed_parallax``.

Errors are differences: intensity in units of I; disparity as a fraction of the disparity
range ``max|D|`` over active pixels of the target (the normalisation of Eq. 11, computed by
:func:`~anaglyph_caustics.design.disparity_error_normaliser`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._stats import abs_summary
from ..design import disparity_error_normaliser
from ..errors import InputError
from ..record_types import ErrorSummary

__all__ = [
    "Measurement",
    "measure",
    "label_photon_energy",
    "parallax_slope",
    "error_stats",
    "pearson",
    "compare_with_design",
    "WEIGHT_ENERGY",
    "WEIGHT_RED",
    "WEIGHT_CYAN",
    "SPOT_VARIANCE_PHOTONS",
]

#: Index of the weights in ``label_moments[..., k, :]``.
WEIGHT_ENERGY, WEIGHT_RED, WEIGHT_CYAN = 0, 1, 2
_SW, _SWX, _SWY, _SWXX = 0, 1, 2, 3
#: Effective photons behind a filter from which a spot's own variance is used as it is.
SPOT_VARIANCE_PHOTONS = 20.0


@dataclass(frozen=True)
class Measurement:
    """What the traced lens does, per pixel of the ``(H, W)`` design image.

    Attributes
    ----------
    intensity : ndarray of shape (H, W)
        Measured intensity, comparable with I and I_o (see the module notes).
    disparity : ndarray of shape (H, W)
        x_cyan − x_red at the design screen, metres; NaN where not ``valid``.
    disparity_stderr : ndarray of shape (H, W)
        Standard error of ``disparity`` from photon noise, metres; NaN where not valid.
    valid : ndarray of shape (H, W), bool
        Enough photons in both filtered channels.
    photons_red, photons_cyan : ndarray of shape (H, W)
        Filtered energy / energy per photon (≤ the number of photons behind the filter).
    centroid_x : ndarray of shape (S, H, W)
        Unfiltered x-centroid of each pixel's light on every screen, metres (NaN if none).
    centroid_y : ndarray of shape (S, H, W)
        Unfiltered y-centroid, metres.
    parallax : ndarray of shape (H, W)
        dx̄/dz over the screens (dimensionless); NaN with fewer than two screens.
    screen_distances : ndarray of shape (S,)
        Lens-to-screen distances of the screens, metres.
    design_screen : int
        Index of the screen at the design distance.
    """

    intensity: np.ndarray
    disparity: np.ndarray
    disparity_stderr: np.ndarray
    valid: np.ndarray
    photons_red: np.ndarray
    photons_cyan: np.ndarray
    centroid_x: np.ndarray
    centroid_y: np.ndarray
    parallax: np.ndarray
    screen_distances: np.ndarray
    design_screen: int


def _ratio(num, den):
    out = np.full(np.broadcast(num, den).shape, np.nan)
    np.divide(num, den, out=out, where=den > 0)
    return out


def _spot_variance(var, n_eff, valid):
    """Unbiased spot variance, floored for spots seen through few photons.

    Parameters
    ----------
    var : ndarray of shape (H, W)
        Weighted sample variance ``Σw x²/Σw − x̄²`` of the spot, m².
    n_eff : ndarray of shape (H, W)
        Effective number of photons behind the filter.
    valid : ndarray of shape (H, W), bool
        Pixels measured.

    Returns
    -------
    ndarray of shape (H, W)
        ``var · n/(n − 1)`` (Bessel); where ``n <`` :data:`SPOT_VARIANCE_PHOTONS`, at least
        the 5th percentile of that over the spots with more photons (unchanged when
        there are none).
    """
    n = np.asarray(n_eff, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(n > 1, var * n / (n - 1.0), np.nan)
    well = valid & (n >= SPOT_VARIANCE_PHOTONS) & np.isfinite(v)
    if well.any():
        few = valid & ~(n >= SPOT_VARIANCE_PHOTONS)
        v = np.where(few, np.fmax(v, float(np.percentile(v[well], 5))), v)
    return v


def parallax_slope(centroid_x, screen_distances) -> np.ndarray:
    """Least-squares slope of centroids against screen distance.

    Parameters
    ----------
    centroid_x : ndarray of shape (S, H, W)
        x-centroid per screen, metres (NaN where unmeasured; such pixels give NaN).
    screen_distances : ndarray of shape (S,)
        Metres.

    Returns
    -------
    ndarray of shape (H, W)
        ``Σ (z_s − z̄)(x_s − x̄) / Σ (z_s − z̄)²``, dimensionless; NaN if S < 2.
    """
    z = np.asarray(screen_distances, dtype=float)
    x = np.asarray(centroid_x, dtype=float)
    if z.size < 2:
        return np.full(x.shape[1:], np.nan)
    dz = z - z.mean()
    denom = float(np.sum(dz * dz))
    if denom <= 0:
        return np.full(x.shape[1:], np.nan)
    xm = x.mean(axis=0)
    return np.tensordot(dz, x - xm, axes=(0, 0)) / denom


def label_photon_energy(result) -> float | np.ndarray:
    """Joules of one labelled direct photon of each pixel label, for the photon counts.

    ``result.energy_per_photon`` times ``result.pixel_weight`` (the weight of the photons
    emitted over each pixel's facets under importance-sampled emission, shape (H, W)); the
    run's energy per photon alone where the result has no pixel weights (uniform
    emission: every weight is 1).
    """
    return float(result.energy_per_photon) * np.asarray(
        getattr(result, "pixel_weight", 1.0), dtype=float)


def measure(
    label_moments,
    *,
    screen_distances,
    design_distance: float,
    patch_energy: float,
    energy_per_photon: float | np.ndarray,
    overall_intensity: float = 1.0,
    min_photons: float = 2.0,
    filter_sample_fraction=None,
) -> Measurement:
    """Measured intensity, disparity and parallax from labelled moments.

    Parameters
    ----------
    label_moments : ndarray of shape (S, H, W, 3, 4)
        ``[Σw, Σw·x, Σw·y, Σw·x²]`` for the weights energy, energy·T_red, energy·T_cyan
        (joules, joule·metres, joule·m²), per screen and pixel label.
    screen_distances : array_like of shape (S,)
        Lens-to-screen distance of each screen, metres.
    design_distance : float
        The design's screen distance z_h, metres: the screen closest to it is used for
        intensity and disparity.
    patch_energy : float
        Energy a ``p_s × h_row`` patch receives from the direct sun in this run, joules.
    energy_per_photon : float or ndarray of shape (H, W)
        Joules carried by one photon, or by one direct photon of each pixel label (with
        importance-sampled emission, ``TraceResult.energy_per_photon ·
        TraceResult.pixel_weight``): what a photon's worth means for the counts.
    overall_intensity : float
        The design's S (Eq. 7).
    min_photons : float
        Least effective number of photons behind each filter for a valid disparity (the
        Kish count below when ``filter_sample_fraction`` is given, else the filtered
        energy / energy per photon); at least 2, the fewest that give a centroid a
        variance (default 2).
    filter_sample_fraction : tuple of float, optional
        ``(k_red, k_cyan)`` with ``k = E[T]² / E[T²]`` over the photons' wavelength
        distribution: the effective number of samples of a T-weighted centroid is
        ``k`` times the pixel's photon count (Kish's effective sample size). Used for the
        standard error; without it the standard error uses the filtered energy / energy
        per photon, a lower bound of the effective count, and is an upper bound.

    Returns
    -------
    Measurement
    """
    m = np.asarray(label_moments, dtype=float)
    if m.ndim != 5 or m.shape[-2:] != (3, 4):
        raise InputError(
            f"label moments must have shape (S, H, W, 3, 4), got {m.shape}; "
            "pass TraceResult.label_moments"
        )
    z = np.asarray(screen_distances, dtype=float).ravel()
    if z.size != m.shape[0]:
        raise InputError(
            f"{z.size} screen distances for {m.shape[0]} screens of moments; give one per screen"
        )
    for name, v in (
        ("patch energy", patch_energy),
        ("overall intensity", overall_intensity),
    ):
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"{name} must be a positive number, got {v!r}")
    e_ph = np.asarray(energy_per_photon, dtype=float)
    if not (e_ph.ndim == 0 or e_ph.shape == m.shape[1:3]) or not (
            np.all(np.isfinite(e_ph)) and np.all(e_ph > 0)):
        raise InputError(
            f"energy per photon must be a positive number or an {m.shape[1:3]} array of "
            f"them (one per pixel label), got shape {e_ph.shape}"
        )
    energy_per_photon = float(e_ph) if e_ph.ndim == 0 else e_ph
    s = int(np.argmin(np.abs(z - design_distance)))
    md = m[s]
    energy = md[..., WEIGHT_ENERGY, _SW]
    intensity = energy / patch_energy / overall_intensity

    def centroid(k):
        sw = md[..., k, _SW]
        mean = _ratio(md[..., k, _SWX], sw)
        var = _ratio(md[..., k, _SWXX], sw) - mean**2
        return sw, mean, np.maximum(var, 0.0)

    if not (np.isfinite(min_photons) and min_photons >= 2):
        raise InputError(f"min_photons must be at least 2, got {min_photons!r}")
    sw_r, x_r, var_r = centroid(WEIGHT_RED)
    sw_c, x_c, var_c = centroid(WEIGHT_CYAN)
    n_r = sw_r / energy_per_photon
    n_c = sw_c / energy_per_photon
    if filter_sample_fraction is None:
        ne_r, ne_c = n_r, n_c
    else:
        n_all = md[..., WEIGHT_ENERGY, _SW] / energy_per_photon
        ne_r = n_all * float(filter_sample_fraction[0])
        ne_c = n_all * float(filter_sample_fraction[1])
    # the gate counts the samples of each T-weighted centroid (Kish), as its error does
    valid = (ne_r >= min_photons) & (ne_c >= min_photons) & (sw_r > 0) & (sw_c > 0)
    disparity = np.where(valid, x_c - x_r, np.nan)
    var_r = _spot_variance(var_r, ne_r, valid)
    var_c = _spot_variance(var_c, ne_c, valid)
    stderr = np.where(valid, np.sqrt(_ratio(var_c, ne_c) + _ratio(var_r, ne_r)), np.nan)

    sw_all = m[..., WEIGHT_ENERGY, _SW]
    cx = _ratio(m[..., WEIGHT_ENERGY, _SWX], sw_all)
    cy = _ratio(m[..., WEIGHT_ENERGY, _SWY], sw_all)
    return Measurement(
        intensity=intensity,
        disparity=disparity,
        disparity_stderr=stderr,
        valid=valid,
        photons_red=n_r,
        photons_cyan=n_c,
        centroid_x=cx,
        centroid_y=cy,
        parallax=parallax_slope(cx, z),
        screen_distances=z,
        design_screen=s,
    )


def error_stats(error, mask=None) -> ErrorSummary:
    """Mean, 95th percentile and maximum of ``|error|`` over ``mask`` (NaNs ignored).

    Returns
    -------
    ErrorSummary
        ``{"mean", "p95", "max", "count"}``; values NaN (JSON: null) when nothing is counted.
    """
    return abs_summary(error, mask)


def pearson(a, b, mask=None) -> float:
    """Pearson correlation of two arrays over ``mask`` (finite entries only); NaN if undefined."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    sel = np.isfinite(a) & np.isfinite(b)
    if mask is not None:
        sel &= np.asarray(mask, bool)
    if sel.sum() < 2:
        return float("nan")
    x = a[sel] - a[sel].mean()
    y = b[sel] - b[sel].mean()
    den = np.sqrt(np.sum(x * x) * np.sum(y * y))
    return float(np.sum(x * y) / den) if den > 0 else float("nan")


def compare_with_design(measurement: Measurement, design) -> tuple[dict, dict]:
    """Error maps and statistics against the target and against the design's prediction.

    Parameters
    ----------
    measurement : Measurement
    design : LensDesign
        Supplies ``target_intensity``, ``target_disparity``, ``designed_intensity``,
        ``designed_disparity``, ``designed_parallax`` and ``active``, all (H, W).

    Returns
    -------
    maps : dict of ndarray of shape (H, W)
        ``intensity_error_target`` = I_meas − I, ``intensity_error_design`` = I_meas − I_o
        (units of I); ``disparity_error_target`` = (D_meas − D)/range,
        ``disparity_error_design`` = (D_meas − D_o)/range (fractions of the range, NaN
        where invalid or inactive); ``parallax_error_design`` = P_meas − P_o.
    stats : dict
        For each map its :func:`error_stats` over active pixels; ``intensity_correlation``
        (Pearson, measured vs designed intensity over all pixels, inactive ones included
        as zeros), ``intensity_correlation_target``; ``disparity_range_m``;
        ``disparity_error_mean_percent_of_range`` (against the design, and
        ``..._target``); ``valid_fraction`` of active pixels with a valid disparity;
        ``parallax_designed_vs_measured_slope`` (least-squares fit through 0);
        ``disparity_designed_vs_measured_slope`` (the same for D_meas against D_o: a
        systematic scale error shows here, photon noise averages out);
        ``disparity_stderr_mean_percent_of_range`` (mean photon-noise standard error of
        the valid pixels' disparity: the part of the mean error that noise alone gives).
    """
    meas = measurement
    shape = np.shape(design.target_intensity)
    if meas.intensity.shape != shape:
        raise InputError(
            f"measurement grid {meas.intensity.shape} differs from the design's {shape}; "
            "trace with the design's pixel grid"
        )
    active = np.asarray(design.active, bool)
    d_t = np.asarray(design.target_disparity, float)
    d_o = np.asarray(design.designed_disparity, float)
    prm = design.params
    rng = disparity_error_normaliser(
        d_t, active, "disparity", max_angle=float(prm.max_angle),
        screen_distance=float(prm.setup.screen_distance), n_cyan=float(design.n_cyan),
        n_red=float(design.n_red))
    inv = 1.0 / rng
    ok = active & meas.valid
    i_t = np.where(active, design.target_intensity, 0.0)
    i_o = np.where(active, design.designed_intensity, 0.0)
    maps = {
        "intensity_error_target": meas.intensity - i_t,
        "intensity_error_design": meas.intensity - i_o,
        "disparity_error_target": np.where(ok, (meas.disparity - d_t) * inv, np.nan),
        "disparity_error_design": np.where(ok, (meas.disparity - d_o) * inv, np.nan),
        "parallax_error_design": np.where(active, meas.parallax - design.designed_parallax, np.nan),
    }
    stats = {name: error_stats(v, active) for name, v in maps.items()}
    stats["intensity_correlation"] = pearson(meas.intensity, i_o)
    stats["intensity_correlation_target"] = pearson(meas.intensity, i_t)
    stats["disparity_range_m"] = rng
    stats["disparity_error_mean_percent_of_range"] = 100.0 * stats["disparity_error_design"]["mean"]
    stats["disparity_error_mean_percent_of_range_target"] = (
        100.0 * stats["disparity_error_target"]["mean"]
    )
    stats["valid_fraction"] = float(ok.sum() / active.sum()) if active.any() else float("nan")
    p_o = np.asarray(design.designed_parallax, float)
    sel = active & np.isfinite(meas.parallax) & np.isfinite(p_o)
    den = float(np.sum(p_o[sel] ** 2))
    stats["parallax_designed_vs_measured_slope"] = (
        float(np.sum(p_o[sel] * meas.parallax[sel]) / den) if den > 0 else float("nan")
    )
    dd = float(np.sum(d_o[ok] ** 2))
    stats["disparity_designed_vs_measured_slope"] = (
        float(np.sum(d_o[ok] * meas.disparity[ok]) / dd) if dd > 0 else float("nan")
    )
    stats["disparity_stderr_mean_percent_of_range"] = (
        100.0 * float(np.mean(meas.disparity_stderr[ok])) * inv if ok.any() else float("nan")
    )
    return maps, stats
