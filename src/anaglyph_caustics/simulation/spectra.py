"""Spectra for the photon tracer: sunlight, the CIE 1931 observer and the anaglyph filters.

Everything takes vacuum wavelengths in metres and returns plain arrays.

* **Sun.** ``"astm-g173"``: the ASTM G173-03 direct + circumsolar spectrum (AM1.5, the
  sunlight that reaches a lens in the open; ≈ 900 W/m² in total, ≈ 468 W/m² within
  380-780 nm), copied from colour-science
  (``colour.plotting.datasets.astm_g_173.SD_ASTMG173_DIRECT_CIRCUMSOLAR``, W m⁻² nm⁻¹).
  ``"d65"``: CIE illuminant D65 (``colour.SDS_ILLUMINANTS['D65']``, relative). ``"flat"``:
  equal energy per nanometre.
* **Observer.** CIE 1931 2° colour matching functions x̄, ȳ, z̄
  (``colour.MSDS_CMFS['CIE 1931 2 Degree Standard Observer']``, 360-830 nm at 1 nm), zero
  outside that range.
* The tables are the package's copies of colour-science's (:mod:`.tables`, written by
  ``scripts/make_colour_tables.py``), so that no run imports colour-science.
* **Filters.** No measured spectra of anaglyph glasses are public; the defaults are
  shaped like Kodak Wratten #25 (red) and #44A (cyan) from the figures collected in
  ``shared/reference/physical-data.md``: piecewise-linear curves through the listed
  transmittances, with gently falling tails added where the data end (see
  :data:`WRATTEN_25_POINTS`, :data:`WRATTEN_44A_POINTS`). Any other curve can be given as a
  :class:`FilterCurve`.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = [
    "SPECTRA",
    "solar_spectrum",
    "solar_irradiance",
    "cie_cmfs",
    "FilterCurve",
    "filter_red",
    "filter_cyan",
    "DEFAULT_FILTER_RED",
    "DEFAULT_FILTER_CYAN",
    "WRATTEN_25_POINTS",
    "WRATTEN_44A_POINTS",
    "bandpass_filter",
    "NARROWBAND_FWHM",
    "FILTER_SETS",
    "DESIGN_WAVELENGTH_RANGE",
    "transmitted_index",
    "glasses_from_filters",
]

#: Names accepted by :func:`solar_spectrum`.
SPECTRA = ("astm-g173", "d65", "flat")

#: (nm, transmittance) of the default red filter, shaped like Wratten #25: 0 below 580 nm,
#: 0.13 at 590, 0.50 at 600, 0.75 at 610, 0.83-0.90 from 620 nm up (physical-data.md).
WRATTEN_25_POINTS = (
    (360.0, 0.0),
    (575.0, 0.0),
    (580.0, 0.005),
    (590.0, 0.13),
    (600.0, 0.50),
    (610.0, 0.75),
    (620.0, 0.83),
    (650.0, 0.87),
    (700.0, 0.90),
    (830.0, 0.90),
)

#: (nm, transmittance) of the default cyan filter, shaped like Wratten #44A: peak ≈ 0.53
#: at 480 nm, half maximum at ≈ 440 and ≈ 530 nm, below 1 % from 570 nm
#: (physical-data.md); the blue tail falls gently towards the ultraviolet.
WRATTEN_44A_POINTS = (
    (360.0, 0.0),
    (380.0, 0.02),
    (400.0, 0.09),
    (420.0, 0.17),
    (440.0, 0.265),
    (460.0, 0.45),
    (480.0, 0.53),
    (500.0, 0.48),
    (515.0, 0.39),
    (530.0, 0.265),
    (550.0, 0.09),
    (570.0, 0.009),
    (590.0, 0.001),
    (600.0, 0.0),
    (830.0, 0.0),
)


def _as_wavelengths(wavelengths, what="wavelengths"):
    w = np.asarray(wavelengths, dtype=float)
    if w.size and (not np.all(np.isfinite(w)) or np.any(w <= 0)):
        raise InputError(f"{what} must be positive finite numbers of metres")
    if w.size and np.max(w) > 1e-4:
        raise InputError(
            f"{what} look like nanometres ({np.max(w):g}); give them in metres (e.g. 550e-9)"
        )
    return w


def _table(name):
    """(nm, values) of a tabulated spectrum, from the package's colour tables."""
    from .tables import colour_tables

    t = colour_tables()
    key = {"astm-g173": "astm_g173", "d65": "d65", "cmfs": "cmfs"}[name]
    return t[key + "_nm"], t[key]


def solar_spectrum(name, wavelengths):
    """Spectral power of the light source at the given wavelengths.

    Parameters
    ----------
    name : {"astm-g173", "d65", "flat"}
        The spectrum (see the module docstring).
    wavelengths : array_like of shape (L,)
        Vacuum wavelengths, metres.

    Returns
    -------
    ndarray of shape (L,)
        Spectral power: W m⁻² nm⁻¹ for ``"astm-g173"``; relative units (D65 = 100 at
        560 nm, flat = 1) otherwise. Linear interpolation between the tabulated points;
        zero outside the table.
    """
    w = _as_wavelengths(wavelengths)
    key = str(name).strip().lower()
    if key == "flat":
        return np.ones_like(w)
    if key not in SPECTRA:
        raise InputError(f"unknown spectrum {name!r}; use one of {', '.join(SPECTRA)}")
    nm, val = _table(key)
    return np.interp(w * 1e9, nm, val, left=0.0, right=0.0)


def solar_irradiance(wavelength_range):
    """Irradiance of the ASTM G173 direct + circumsolar sun within a wavelength range.

    The integral ``∫ E_λ dλ`` over ``[lo, hi]`` by the trapezoidal rule on a 1-nm grid.
    About 468 W/m² for 380-780 nm and 376 W/m² for 400-700 nm.

    Parameters
    ----------
    wavelength_range : tuple of float
        ``(lo, hi)``, metres.

    Returns
    -------
    float
        W/m².
    """
    lo, hi = (float(v) for v in _as_wavelengths(wavelength_range, "wavelength range"))
    if not lo < hi:
        raise InputError(f"wavelength range ({lo}, {hi}) m is empty; give lo < hi")
    nm = np.linspace(lo * 1e9, hi * 1e9, max(2, int(round((hi - lo) * 1e9)) + 1))
    e = solar_spectrum("astm-g173", nm * 1e-9)
    return float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(nm)))


def cie_cmfs(wavelengths):
    """CIE 1931 2° colour matching functions.

    Parameters
    ----------
    wavelengths : array_like of shape (L,)
        Vacuum wavelengths, metres.

    Returns
    -------
    ndarray of shape (L, 3)
        x̄, ȳ, z̄ (dimensionless, ȳ(555 nm) = 1), linearly interpolated, zero outside
        360-830 nm.
    """
    w = _as_wavelengths(wavelengths)
    nm, val = _table("cmfs")
    out = np.empty(w.shape + (3,))
    for j in range(3):
        out[..., j] = np.interp(w * 1e9, nm, val[:, j], left=0.0, right=0.0)
    return out


@dataclass(frozen=True)
class FilterCurve:
    """Spectral transmittance of one filter of the glasses.

    Parameters
    ----------
    wavelengths : tuple of float
        Increasing vacuum wavelengths, metres.
    transmittance : tuple of float
        Transmittance in [0, 1] at those wavelengths.
    name : str
        A label for reports.

    Notes
    -----
    Evaluated by linear interpolation; the end values are held outside the table.
    """

    wavelengths: tuple
    transmittance: tuple
    name: str = "custom"

    def __post_init__(self):
        w = np.asarray(self.wavelengths, dtype=float)
        t = np.asarray(self.transmittance, dtype=float)
        if w.ndim != 1 or w.shape != t.shape or w.size < 2:
            raise InputError(
                "a filter curve needs at least two wavelengths and as many transmittances"
            )
        _as_wavelengths(w, "filter wavelengths")
        if np.any(np.diff(w) <= 0):
            raise InputError("filter wavelengths must increase strictly; sort the table")
        if not np.all(np.isfinite(t)) or np.any(t < 0) or np.any(t > 1):
            raise InputError("filter transmittances must lie in [0, 1]; rescale percentages")
        object.__setattr__(self, "wavelengths", tuple(float(v) for v in w))
        object.__setattr__(self, "transmittance", tuple(float(v) for v in t))

    def __call__(self, wavelengths):
        """Transmittance at ``wavelengths`` (metres), same shape."""
        w = _as_wavelengths(wavelengths)
        return np.interp(w, np.asarray(self.wavelengths), np.asarray(self.transmittance))

    @classmethod
    def from_points_nm(cls, points, name="custom") -> "FilterCurve":
        """From ``(nm, transmittance)`` pairs."""
        p = np.asarray(points, dtype=float)
        return cls(tuple(p[:, 0] * 1e-9), tuple(p[:, 1]), name)

    @classmethod
    def from_csv(cls, path, name=None) -> "FilterCurve":
        """Read a two-column CSV ``wavelength_nm, transmittance`` (header lines skipped).

        Transmittances above 1 are read as percentages.
        """
        rows = []
        try:
            with open(path, newline="") as f:
                for rec in csv.reader(f):
                    try:
                        rows.append((float(rec[0]), float(rec[1])))
                    except (ValueError, IndexError):
                        continue
        except OSError as exc:
            raise InputError(f"cannot read filter file {path} ({exc}); check the path") from exc
        if len(rows) < 2:
            raise InputError(
                f"filter file {path} has fewer than two 'wavelength_nm, transmittance' rows"
            )
        p = np.asarray(sorted(rows))
        if p[:, 1].max() > 1.0:
            p[:, 1] /= 100.0
        return cls.from_points_nm(p, name or Path(path).stem)

    def to_dict(self) -> dict:
        """JSON-ready description."""
        return {
            "name": self.name,
            "wavelengths_m": list(self.wavelengths),
            "transmittance": list(self.transmittance),
        }


#: Default red filter (Wratten #25 shape).
DEFAULT_FILTER_RED = FilterCurve.from_points_nm(WRATTEN_25_POINTS, "Wratten #25 (shape)")
#: Default cyan filter (Wratten #44A shape).
DEFAULT_FILTER_CYAN = FilterCurve.from_points_nm(WRATTEN_44A_POINTS, "Wratten #44A (shape)")


def bandpass_filter(centre, fwhm, *, peak=0.9, cavities=3, name=None) -> FilterCurve:
    """Make an interference band-pass filter: a flat-topped pass band of given width.

    A filter of ``m`` coupled Fabry-Pérot cavities has, to a good approximation, the
    Butterworth response ``T(λ) = T_peak / (1 + (2 (λ − λ_c) / FWHM)^(2m))``: ``T_peak / 2``
    at ``λ_c ± FWHM/2`` and 1 % of the peak at ``λ_c ± 99^(1/2m) FWHM/2``. With the
    default three cavities that width ratio is 2.15, as catalogue three-cavity filters
    state (Knight Optical's standard range: 1 % bandwidth / half bandwidth 1.99); the
    default peak 0.9 is what hard-coated visible filters give at their centre
    (Thorlabs' FBH series: > 90 % for 355-694 nm centres, 10 nm FWHM among them).

    Parameters
    ----------
    centre : float
        Centre wavelength λ_c, metres.
    fwhm : float
        Full width at half maximum, metres.
    peak : float
        Transmittance at the centre, in (0, 1].
    cavities : int
        Number of cavities m (the steepness of the edges).
    name : str, optional
        Label (default e.g. ``"band-pass 656.3/10 nm"``).

    Returns
    -------
    FilterCurve
        Tabulated every 0.1 FWHM out to ±5 FWHM, zero beyond.
    """
    c, w = float(centre), float(fwhm)
    if not (c > 0 and w > 0 and 0 < float(peak) <= 1 and int(cavities) >= 1):
        raise InputError(
            f"band-pass filter centre {c!r} m, FWHM {w!r} m, peak {peak!r}, "
            f"cavities {cavities!r}: give positive metres, a peak in (0, 1], one cavity or more")
    u = np.linspace(-5.0, 5.0, 101)
    t = float(peak) / (1.0 + np.abs(2.0 * u) ** (2 * int(cavities)))
    wl = np.concatenate([[c - 6.0 * w], c + u * w, [c + 6.0 * w]])
    t = np.concatenate([[0.0], t, [0.0]])
    return FilterCurve(tuple(wl), tuple(t),
                       name or f"band-pass {c * 1e9:.1f}/{w * 1e9:.0f} nm")


#: FWHM of the built-in narrow-band filters, metres.
NARROWBAND_FWHM = 10e-9

#: Named filter pairs ``(red, cyan)`` of the glasses. ``"wratten"``: the defaults;
#: ``"narrowband"``: interference band-pass filters of :data:`NARROWBAND_FWHM` centred on
#: the Fraunhofer C (656.3 nm) and F (486.1 nm) lines, the default design wavelengths, so
#: that a prism's dispersion spreads each pixel's light over a narrow band only.
FILTER_SETS = {
    "wratten": (DEFAULT_FILTER_RED, DEFAULT_FILTER_CYAN),
    "narrowband": (bandpass_filter(656.3e-9, NARROWBAND_FWHM),
                   bandpass_filter(486.1e-9, NARROWBAND_FWHM)),
}


def filter_red(wavelengths):
    """Transmittance of the default red filter (Wratten #25 shape) at ``wavelengths`` (m)."""
    return DEFAULT_FILTER_RED(wavelengths)


def filter_cyan(wavelengths):
    """Transmittance of the default cyan filter (Wratten #44A shape) at ``wavelengths`` (m)."""
    return DEFAULT_FILTER_CYAN(wavelengths)


#: Wavelength range over which :func:`glasses_from_filters` weighs the filters by default:
#: the tracer's default grid (``SimulationParameters.wavelength_range``), metres.
DESIGN_WAVELENGTH_RANGE = (400e-9, 700e-9)


def transmitted_index(material, curve, *, spectrum="astm-g173",
                      wavelength_range=DESIGN_WAVELENGTH_RANGE):
    """Mean refractive index of the sunlight one filter passes, and its wavelength.

    The light behind a filter lands, for each wavelength, where the prism's index n(λ)
    sends it; over the narrow range of indices of one filter that position is linear in
    n (Eqs. 1-2 linearised), so the centroid of the filtered spot is where the mean index

        n̄ = Σ_λ n(λ) E(λ) T(λ) / Σ_λ E(λ) T(λ)

    sends light (E the source spectrum, T the filter, sums over the tracer's 1-nm grid).
    The design wavelength that reproduces the centroid is the λ* with n(λ*) = n̄. This is
    not the radiometric wavelength centroid Σ λ E T / Σ E T: n(λ) is convex, so the
    wavelength centroid of the red filter (≈ 649 nm for Wratten #25 under the ASTM sun
    on 400-700 nm) lies too far to the red and predicts a disparity 1.4 % too small.

    Parameters
    ----------
    material : Material
        The lens material (its formula is used outside its stated range, as the tracer
        does).
    curve : FilterCurve
        The filter.
    spectrum : str
        Source spectrum (:data:`SPECTRA`).
    wavelength_range : tuple of float
        ``(lo, hi)``, metres: the range photons are drawn from.

    Returns
    -------
    (float, float)
        ``(λ*, n̄)``: metres, dimensionless.

    Raises
    ------
    InputError
        If the filter passes none of the source's light in the range, or n̄ is not reached
        inside the material's range.
    """
    lo, hi = (float(v) for v in _as_wavelengths(wavelength_range, "wavelength range"))
    if not lo < hi:
        raise InputError(f"wavelength range ({lo}, {hi}) m is empty; give lo < hi")
    nm = np.arange(int(round(lo * 1e9)), int(round(hi * 1e9)) + 1, dtype=float)
    wl = nm * 1e-9
    w = solar_spectrum(spectrum, wl) * curve(wl)
    if not w.sum() > 0:
        raise InputError(
            f"filter {curve.name!r} passes none of the {spectrum} light within "
            f"{lo * 1e9:.0f}-{hi * 1e9:.0f} nm; check its curve (wavelengths in nm)"
        )
    n = np.asarray(material.refractive_index(wl, check=False), dtype=float)
    n_bar = float(np.sum(w * n) / np.sum(w))
    # n(λ) falls monotonically over the visible: invert it by bisection on the grid range
    from scipy.optimize import brentq

    a, b = max(lo, material.wavelength_range[0]), min(hi, material.wavelength_range[1])

    def f(x):
        return float(material.refractive_index(x, check=False)) - n_bar

    if not (a < b and f(a) * f(b) <= 0):
        raise InputError(
            f"the mean index {n_bar:.5f} behind filter {curve.name!r} is not reached by "
            f"{material.name} within {a * 1e9:.1f}-{b * 1e9:.1f} nm; give the design "
            "wavelengths by hand (--lambda-cyan-nm, --lambda-red-nm)"
        )
    return float(brentq(f, a, b, xtol=1e-14)), n_bar


def glasses_from_filters(material, filter_red=None, filter_cyan=None, *,
                         spectrum="astm-g173", wavelength_range=DESIGN_WAVELENGTH_RANGE):
    """Design wavelengths λ_cyan, λ_red from the filters of the glasses.

    Each is the wavelength whose index is the mean index of the sunlight the filter
    passes (:func:`transmitted_index`), so that the designed disparity (Eqs. 1-4 at
    λ_cyan, λ_red) is the one measured between the filtered spots' centroids.

    Parameters
    ----------
    material : Material or str
        Lens material (anything :func:`~anaglyph_caustics.materials.get_material` takes).
    filter_red, filter_cyan : FilterCurve, optional
        Default: :data:`DEFAULT_FILTER_RED`, :data:`DEFAULT_FILTER_CYAN`.
    spectrum : str
        Source spectrum.
    wavelength_range : tuple of float
        Metres; the tracer's range (default 400-700 nm).

    Returns
    -------
    Glasses
        With ``source`` naming the filters, spectrum and range.
    """
    from ..materials import Glasses, get_material

    mat = get_material(material)
    fr = filter_red or DEFAULT_FILTER_RED
    fc = filter_cyan or DEFAULT_FILTER_CYAN
    lam_r, n_r = transmitted_index(mat, fr, spectrum=spectrum, wavelength_range=wavelength_range)
    lam_c, n_c = transmitted_index(mat, fc, spectrum=spectrum, wavelength_range=wavelength_range)
    lo, hi = wavelength_range
    src = (
        f"filters: wavelengths of the mean index of the {spectrum} light within "
        f"{lo * 1e9:.0f}-{hi * 1e9:.0f} nm behind {fc.name} (n={n_c:.6f}) and "
        f"{fr.name} (n={n_r:.6f}) in {mat.name}"
    )
    return Glasses(lam_c, lam_r, src)
